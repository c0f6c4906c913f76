# SPDX-License-Identifier: GPL-2.0-or-later
"""Processing algorithm aht:sampleheights: the TIN's height under each point, found by descending the tree."""
import numpy as np
from qgis.core import (
    QgsFeature,
    QgsFeatureSink,
    QgsField,
    QgsFields,
    QgsProcessingException,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterFeatureSource,
    QgsWkbTypes,
)

from .compat import FIELD_DOUBLE, FIELD_LONG, POINT_SOURCE
from .core.tools.locate import locate
from .hierarchy_parameters import (HierarchyAlgorithm, hierarchy_parameter, level_of, level_parameter, opened,
                                   to_hierarchy_crs)


class SampleHeights(HierarchyAlgorithm):
    INPUT = "INPUT"
    OUTPUT = "OUTPUT"

    def name(self):
        return "sampleheights"

    def displayName(self):  # noqa: N802 - QGIS API
        return self.tr("Heights from hierarchy at points")

    def tags(self):
        return self.tr("height,elevation,sample,points,tin,interpolate,drape,z,terrain,spatial search").split(",")

    def shortDescription(self):  # noqa: N802 - QGIS API
        return self.tr("Adds to each point the height of a hierarchy's level under it.")

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.addParameter(hierarchy_parameter(self.tr))
        self.addParameter(QgsProcessingParameterFeatureSource(
            self.INPUT, self.tr("Points"), [POINT_SOURCE]))
        self.addParameter(level_parameter(self.tr))
        self.addParameter(QgsProcessingParameterFeatureSink(
            self.OUTPUT, self.tr("Points with heights"), POINT_SOURCE))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802 - QGIS API
        stored = opened(self, parameters, context)
        level = level_of(self, parameters, context, stored)
        source = self.parameterAsSource(parameters, self.INPUT, context)
        if source is None:
            raise QgsProcessingException(self.invalidSourceError(parameters, self.INPUT))
        if QgsWkbTypes.isMultiType(source.wkbType()):
            raise QgsProcessingException(self.tr("INPUT: expected single points, got {}: split them first "
                                                 "(Vector geometry > Multipart to singleparts)")
                                         .format(QgsWkbTypes.displayString(source.wkbType())))
        transform = to_hierarchy_crs(source.sourceCrs(), stored, context, "INPUT")
        features = list(source.getFeatures())
        x = np.full(len(features), np.nan)
        y = np.full(len(features), np.nan)
        for i, feature in enumerate(features):
            if i % 10000 == 0 and feedback.isCanceled():
                raise QgsProcessingException(self.tr("Cancelled."))
            geometry = feature.geometry()
            if geometry.isEmpty():
                continue
            if QgsWkbTypes.flatType(geometry.wkbType()) != QgsWkbTypes.Point:
                # A layer declared Point may hold other geometries (GeoPackage allows it with a warning):
                # refused, not guessed.
                raise QgsProcessingException(
                    self.tr("INPUT: feature {} is a {}, expected a point (the layer is declared {}); make its "
                            "features single points first (Vector geometry > Multipart to singleparts)")
                    .format(feature.id(), QgsWkbTypes.displayString(geometry.wkbType()),
                            QgsWkbTypes.displayString(source.wkbType())))
            point = geometry.asPoint() if transform is None else transform.transform(geometry.asPoint())
            x[i], y[i] = point.x(), point.y()
        feedback.setProgress(20)
        row, col = stored.to_grid(x, y)
        found = locate(stored.hierarchy, level, np.nan_to_num(row, nan=-1e9), np.nan_to_num(col, nan=-1e9))
        feedback.setProgress(60)

        # The input's fields, but for its own z_tin and tri_id (a run on a sampled layer): they are replaced.
        kept = [i for i, field in enumerate(source.fields()) if field.name() not in ("z_tin", "tri_id")]
        fields = QgsFields()
        for i in kept:
            fields.append(source.fields().at(i))
        for name, kind in (("z_tin", FIELD_DOUBLE), ("tri_id", FIELD_LONG)):
            fields.append(QgsField(name, kind))
        sink, dest = self.parameterAsSink(parameters, self.OUTPUT, context, fields, source.wkbType(),
                                          source.sourceCrs())
        if sink is None:
            raise QgsProcessingException(self.invalidSinkError(parameters, self.OUTPUT))
        first = stored.first_id(level)
        z, tri = found.z.tolist(), found.triangle.tolist()
        for i, feature in enumerate(features):
            if feedback.isCanceled():
                raise QgsProcessingException(self.tr("Cancelled."))
            out = QgsFeature(fields)
            out.setGeometry(feature.geometry())
            inside = tri[i] >= 0
            attributes = feature.attributes()
            out.setAttributes([attributes[j] for j in kept] + [z[i] if inside else None,
                                                               first + tri[i] if inside else None])
            sink.addFeature(out, QgsFeatureSink.FastInsert)
        self.name_output(dest, parameters, context, level)
        outside = int((found.triangle < 0).sum())
        feedback.pushInfo(self.tr("{:,} points sampled on level {}; {:,} outside the TIN got NULL").format(
            len(features) - outside, level, outside))
        return {self.OUTPUT: dest}

    def name_output(self, dest, parameters, context, level):
        """The loaded points are named after the layer they were sampled from."""
        if not context.willLoadLayerOnCompletion(dest):
            return
        layer = self.parameterAsVectorLayer(parameters, self.INPUT, context)  # a file path opens as a layer too
        if layer is None:
            return
        details = context.layerToLoadOnCompletionDetails(dest)
        details.name = self.tr("{} with heights (level {})").format(layer.name(), level)
        details.forceName = True
