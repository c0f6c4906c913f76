# SPDX-License-Identifier: GPL-2.0-or-later
"""What the algorithms that use a hierarchy share: its file, its level, its CRS."""
import os

from qgis.core import (QgsCoordinateReferenceSystem, QgsMapLayer, QgsProcessingException,
                       QgsProcessingParameterNumber, QgsProcessingParameterVectorLayer, QgsProcessingUtils,
                       QgsProviderRegistry)

from .algorithm import AhtAlgorithm, core_errors
from .compat import INTEGER
from .core.tools.stored import open_hierarchy

HIERARCHY = "HIERARCHY"
LEVEL = "LEVEL"


class HierarchyAlgorithm(AhtAlgorithm):
    """The toolbox group of the algorithms that take a hierarchy."""
    HIERARCHY = HIERARCHY
    LEVEL = LEVEL

    def group(self):
        return self.tr("Using a hierarchy")

    def groupId(self):  # noqa: N802 - QGIS API
        return "hierarchy"

    def checkParameterValues(self, parameters, context):  # noqa: N802 - QGIS API
        """QGIS refuses a file it cannot load as a layer with no reason given: say why it is no
        hierarchy, as the run would."""
        ok, message = super().checkParameterValues(parameters, context)
        hierarchy = self.parameterDefinition(HIERARCHY)
        if not ok and not hierarchy.checkValueIsAcceptable(parameters.get(HIERARCHY), context):
            try:
                opened(self, parameters, context)
            except QgsProcessingException as error:
                return False, str(error)
        return ok, message


def hierarchy_parameter(tr):
    """A layer parameter, so that the dialog offers the loaded layers of a hierarchy (level_N, points)
    beside a file browser; a path works as before (qgis_process HIERARCHY=tin.gpkg)."""
    return QgsProcessingParameterVectorLayer(
        HIERARCHY, tr("Hierarchy (GeoPackage written by aht, or one of its loaded layers)"))


def level_parameter(tr, by_area=False):
    description = (tr("Level (empty: the finest; 0: by area)") if by_area else tr("Level (empty: the finest)"))
    return QgsProcessingParameterNumber(LEVEL, description, type=INTEGER, minValue=0 if by_area else 1,
                                        optional=True)


def opened(algorithm, parameters, context):
    """The hierarchy of HIERARCHY, or QgsProcessingException saying why the file is not one."""
    with core_errors(algorithm.tr, HIERARCHY):
        return open_hierarchy(hierarchy_path(parameters.get(HIERARCHY), context))


def hierarchy_path(value, context):
    """The file of HIERARCHY: a path as given (the core then says what is wrong with it), else the
    GeoPackage of a layer (a loaded level_N layer, by id or name, or a layer object)."""
    if isinstance(value, str) and value and not isinstance(value, QgsMapLayer):
        path = value.split("|")[0]
        if os.path.exists(path) or os.sep in path or path.lower().endswith(".gpkg"):
            return path
    layer = value
    if not isinstance(layer, QgsMapLayer):
        layer = QgsProcessingUtils.mapLayerFromString(str(value or ""), context)
    if layer is None:
        return str(value or "")  # the core's message: no such file
    parts = QgsProviderRegistry.instance().decodeUri(layer.providerType(), layer.source())
    return parts.get("path") or layer.source().split("|")[0]


def level_of(algorithm, parameters, context, stored, by_area=False):
    """LEVEL as a 1-based level (the finest when empty), or 0 for "by area"; checked against the file."""
    if parameters.get(LEVEL) in (None, ""):
        return stored.n_levels
    level = algorithm.parameterAsInt(parameters, LEVEL, context)
    if by_area and level == 0:
        return 0
    with core_errors(algorithm.tr):
        return stored.check_level(level, "LEVEL")


def crs_of(stored):
    crs = QgsCoordinateReferenceSystem()
    if stored.crs_wkt:
        crs = QgsCoordinateReferenceSystem.fromWkt(stored.crs_wkt)
    return crs


def to_hierarchy_crs(source_crs, stored, context, name):
    """The transform from a layer's CRS to the hierarchy's (None: none needed), or
    QgsProcessingException when one of them has no CRS and the other has."""
    from qgis.core import QgsCoordinateTransform

    target = crs_of(stored)
    if source_crs.isValid() and target.isValid():
        return None if source_crs == target else QgsCoordinateTransform(source_crs, target,
                                                                        context.transformContext())
    if source_crs.isValid() != target.isValid():
        has, lacks = (name, "the hierarchy") if source_crs.isValid() else ("the hierarchy", name)
        raise QgsProcessingException(
            f"{name}: {has} has a CRS and {lacks} has none, so there is no transform between them; "
            "assign the right CRS (Layer Properties > Source, or gdal_translate -a_srs for the DEM)")
    return None
