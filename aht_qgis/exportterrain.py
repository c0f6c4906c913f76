# SPDX-License-Identifier: GPL-2.0-or-later
"""Processing algorithm aht:exportterrain: a hierarchy as Cesium terrain, a quantized-mesh-1.0 tile pyramid."""
import time

from qgis.core import QgsProcessingOutputNumber, QgsProcessingParameterFolderDestination, QgsProcessingParameterNumber

from .algorithm import core_errors
from .compat import INTEGER
from .core.tools.terrain import DATUM_NOTE, write_terrain, zoom_error
from .hierarchy_parameters import HIERARCHY, HierarchyAlgorithm, hierarchy_parameter, hierarchy_path


class ExportTerrain(HierarchyAlgorithm):
    WORKERS = "WORKERS"
    OUTPUT = "OUTPUT"
    TILES = "TILES"

    def name(self):
        return "exportterrain"

    def displayName(self):  # noqa: N802 - QGIS API
        return self.tr("Export hierarchy as Cesium terrain")

    def tags(self):
        return self.tr("cesium,terrain,quantized-mesh,3d,tiles,tms,layer.json,web,globe,tin,export").split(",")

    def shortDescription(self):  # noqa: N802 - QGIS API
        return self.tr("Writes a quantized-mesh-1.0 tile pyramid (z/x/y.terrain and layer.json) for CesiumJS, "
                       "cesium-native and QGIS's quantized-mesh terrain: each zoom its fitting level.")

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.addParameter(hierarchy_parameter(self.tr))
        self.addParameter(QgsProcessingParameterNumber(
            self.WORKERS, self.tr("Worker processes for the tiles (0: one per core)"), type=INTEGER,
            defaultValue=1, minValue=0))
        self.addParameter(QgsProcessingParameterFolderDestination(
            self.OUTPUT, self.tr("Tile folder (new, or empty)")))
        self.addOutput(QgsProcessingOutputNumber(self.TILES, self.tr("Tiles written")))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802 - QGIS API
        path = hierarchy_path(parameters.get(HIERARCHY), context)
        workers = self.parameterAsInt(parameters, self.WORKERS, context)
        output = self.parameterAsString(parameters, self.OUTPUT, context)
        start = time.perf_counter()
        with core_errors(self.tr):
            figures = write_terrain(path, output, workers=workers,
                                    progress=lambda fraction: feedback.setProgress(100.0 * fraction),
                                    is_cancelled=feedback.isCanceled, log=feedback.pushDebugInfo)
        seconds = time.perf_counter() - start
        for zoom, (level, tiles) in enumerate(zip(figures["zooms"], figures["tiles"])):
            feedback.pushInfo(self.tr("Zoom {} (geometric error {:.4g} m): level {}, {:,} tiles").format(
                zoom, zoom_error(zoom), level, tiles))
        tiles = sum(figures["tiles"])
        feedback.pushInfo(self.tr("{:,} tiles, {:,} vertices, {:,} triangles in {:.1f} s ({:.1f} tiles/s)").format(
            tiles, figures["vertices"], figures["triangles"], seconds, tiles / max(seconds, 1e-9)))
        feedback.pushInfo(self.tr("Note: {}").format(DATUM_NOTE))
        return {self.OUTPUT: output, self.TILES: tiles}
