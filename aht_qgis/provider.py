# SPDX-License-Identifier: GPL-2.0-or-later
"""Processing provider "aht"."""
from qgis.core import QgsProcessingProvider
from qgis.PyQt.QtGui import QIcon

from .exportmesh import ExportMesh
from .exportterrain import ExportTerrain
from .extracttin import ExtractTin
from .hierarchicaltin import HierarchicalTin
from .sampleheights import SampleHeights
from .resource_paths import ICON


class AhtProvider(QgsProcessingProvider):
    def id(self):
        return "aht"

    def name(self):
        return "Adaptive hierarchical triangulation"

    def longName(self):  # noqa: N802 - QGIS API
        return self.name()

    def icon(self):
        return QIcon(str(ICON))

    def svgIconPath(self):  # noqa: N802 - QGIS API
        return str(ICON)

    def loadAlgorithms(self):  # noqa: N802 - QGIS API
        # Fresh instances on every (re)load: QGIS owns them once added.
        for algorithm in (HierarchicalTin(), ExtractTin(), SampleHeights(), ExportMesh(), ExportTerrain()):
            self.addAlgorithm(algorithm)
