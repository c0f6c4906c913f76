# SPDX-License-Identifier: GPL-2.0-or-later
"""Processing algorithm aht:extracttin: one level, or a crack-free TIN of mixed resolution by area."""
from pathlib import Path

import numpy as np
from qgis.core import (
    QgsFeature,
    QgsFeatureSink,
    QgsField,
    QgsFields,
    QgsGeometry,
    QgsProcessingException,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterField,
    QgsProcessingParameterNumber,
    QgsWkbTypes,
)

from .compat import (DOUBLE, FIELD_DOUBLE, FIELD_INT, FIELD_LONG, NUMERIC_FIELD, POLYGON_GEOMETRY, POLYGON_SOURCE,
                     POLYGON_Z)
from .algorithm import core_errors
from .core.tools.extract import extract_tin
from .core.geopackage.parts import triangle_wkb
from .core.geopackage.styles import extract_style, triangle_sides
from .layer_styling import style_loaded_layer
from .resource_paths import RESOURCES
from .hierarchy_parameters import (HierarchyAlgorithm, crs_of, hierarchy_parameter, level_of, level_parameter, opened,
                                   to_hierarchy_crs)


class ExtractTin(HierarchyAlgorithm):
    AREAS = "AREAS"
    TOLERANCE_FIELD = "TOLERANCE_FIELD"
    OUTSIDE_TOLERANCE = "OUTSIDE_TOLERANCE"
    OUTPUT = "OUTPUT"

    def name(self):
        return "extracttin"

    def displayName(self):  # noqa: N802 - QGIS API
        return self.tr("Extract TIN from hierarchy")

    def tags(self):
        return self.tr("tin,mixed resolution,multiresolution,level of detail,lod,extract,area,tolerance,crack-free,"
                       "terrain,mesh").split(",")

    def shortDescription(self):  # noqa: N802 - QGIS API
        return self.tr("One level of an aht hierarchy, or a crack-free TIN that is finer inside chosen areas.")

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.addParameter(hierarchy_parameter(self.tr))
        self.addParameter(level_parameter(self.tr, by_area=True))
        self.addParameter(QgsProcessingParameterFeatureSource(
            self.AREAS, self.tr("Areas (for level 0)"), [POLYGON_SOURCE], optional=True))
        self.addParameter(QgsProcessingParameterField(
            self.TOLERANCE_FIELD, self.tr("Tolerance field of the areas"), parentLayerParameterName=self.AREAS,
            type=NUMERIC_FIELD, optional=True))
        self.addParameter(QgsProcessingParameterNumber(
            self.OUTSIDE_TOLERANCE, self.tr("Outside tolerance (empty: the coarsest level's)"), type=DOUBLE,
            minValue=0.0, optional=True))
        self.addParameter(QgsProcessingParameterFeatureSink(
            self.OUTPUT, self.tr("TIN"), POLYGON_SOURCE))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802 - QGIS API
        stored = opened(self, parameters, context)
        level = level_of(self, parameters, context, stored, by_area=True)
        areas, outside = [], None
        if level == 0:
            areas = self.areas(parameters, context, stored, feedback)
            if parameters.get(self.OUTSIDE_TOLERANCE) not in (None, ""):
                outside = self.parameterAsDouble(parameters, self.OUTSIDE_TOLERANCE, context)
        with core_errors(self.tr):
            tin = extract_tin(stored, level=level or None, areas=areas, outside=outside,
                              is_cancelled=feedback.isCanceled)

        fields = QgsFields()
        for name, kind in (("tri_id", FIELD_LONG), ("level", FIELD_INT), ("max_error", FIELD_DOUBLE)):
            fields.append(QgsField(name, kind))
        sink, dest = self.parameterAsSink(parameters, self.OUTPUT, context, fields, POLYGON_Z,
                                          crs_of(stored))
        if sink is None:
            raise QgsProcessingException(self.invalidSinkError(parameters, self.OUTPUT))
        h = stored.hierarchy
        T = tin.triangles
        x, y, z = stored.point_x[T], stored.point_y[T], h.point_z[T]
        total = max(len(T), 1)
        for lo in range(0, len(T), 20000):
            if feedback.isCanceled():
                raise QgsProcessingException(self.tr("Cancelled."))
            hi = min(lo + 20000, len(T))
            features = []
            for wkb, tri_id, lv, error in zip(triangle_wkb(x[lo:hi], y[lo:hi], z[lo:hi]), tin.tri_id[lo:hi].tolist(),
                                              tin.level[lo:hi].tolist(), tin.max_error[lo:hi].tolist()):
                feature = QgsFeature(fields)
                geometry = QgsGeometry()
                geometry.fromWkb(wkb)
                feature.setGeometry(geometry)
                feature.setAttributes([tri_id, lv, error])
                features.append(feature)
            sink.addFeatures(features, QgsFeatureSink.FastInsert)
            feedback.setProgress(100.0 * hi / total)
        self.name_and_style(dest, context, stored, level)
        counts = np.bincount(tin.level, minlength=stored.n_levels + 1)[1:]
        feedback.pushInfo(self.tr("{:,} triangles: {}").format(
            len(T), ", ".join(self.tr("{:,} of level {}").format(int(c), k) for k, c in enumerate(counts, 1) if c)))
        return {self.OUTPUT: dest}

    def name_and_style(self, dest, context, stored, level):
        """The loaded TIN is named after the hierarchy and drawn in a category per level
        (resources/extract.qml), whatever the format it was written in."""
        if not context.willLoadLayerOnCompletion(dest):
            return
        details = context.layerToLoadOnCompletionDetails(dest)
        stem = Path(stored.path).stem
        details.name = (self.tr("{} TIN, level {}").format(stem, level) if level
                        else self.tr("{} TIN by area").format(stem))
        details.forceName = True  # "use file name as layer name" would give it the output's file name
        template = RESOURCES / "extract.qml"
        qml = None
        if template.is_file():
            tolerances = [lv.tolerance for lv in stored.hierarchy.levels]
            qml = extract_style(template.read_text(encoding="utf-8"), tolerances, triangle_sides(stored.hierarchy))
        details.setPostProcessor(style_loaded_layer(qml, True))

    def areas(self, parameters, context, stored, feedback):
        """[(shapely polygon in the hierarchy's CRS, tolerance)] of AREAS and TOLERANCE_FIELD."""
        from shapely import wkb

        source = self.parameterAsSource(parameters, self.AREAS, context)
        if source is None:
            raise QgsProcessingException(self.tr("AREAS: level 0 (by area) needs a polygon layer of areas"))
        if QgsWkbTypes.geometryType(source.wkbType()) != POLYGON_GEOMETRY:
            raise QgsProcessingException(self.tr("AREAS: expected a polygon layer, got {}").format(
                QgsWkbTypes.displayString(source.wkbType())))
        field = self.parameterAsString(parameters, self.TOLERANCE_FIELD, context)
        if not field:
            raise QgsProcessingException(self.tr("TOLERANCE_FIELD: level 0 needs the field of AREAS that holds "
                                                 "each area's tolerance"))
        if source.fields().lookupField(field) < 0:
            raise QgsProcessingException(self.tr("TOLERANCE_FIELD: expected a field of AREAS, got {!r}; its fields: {}")
                                         .format(field, ", ".join(source.fields().names()) or self.tr("none")))
        transform = to_hierarchy_crs(source.sourceCrs(), stored, context, "AREAS")
        areas = []
        for feature in source.getFeatures():
            geometry = QgsGeometry(feature.geometry())
            value = feature[field]
            if geometry.isEmpty() or value is None:
                continue
            try:
                tolerance = float(value)
            except (TypeError, ValueError):
                continue
            if transform is not None:
                geometry.transform(transform)
            areas.append((wkb.loads(bytes(geometry.asWkb())), tolerance))
        if not areas:
            raise QgsProcessingException(self.tr("AREAS: expected polygons with a tolerance in {}, found none")
                                         .format(field))
        feedback.pushInfo(self.tr("{} areas").format(len(areas)))
        return areas
