# SPDX-License-Identifier: GPL-2.0-or-later
"""The output parameter of aht:hierarchicaltin: a vector destination, as QGIS's own algorithms have, that
takes GeoPackage files only.

A vector destination is what QGIS loads on completion: the dialog offers "Open output file after
running algorithm" and [Save to temporary file] for it, the batch interface's "Load layers on
completion" and processing.runAndLoadResults() ask for loading through it. Its formats are the
provider's (every OGR format, for the provider's feature sinks) and its temporary file takes the
user's default vector format; the hierarchy is one GeoPackage, so here the format is GeoPackage alone.
"""
from qgis.core import QgsProcessingParameterVectorDestination
from qgis.PyQt.QtCore import QCoreApplication


class GeoPackageDestination(QgsProcessingParameterVectorDestination):
    """A vector destination that is always a .gpkg file: no memory layer, no database table, no
    other format in the file dialog, and a temporary output named *.gpkg.

    QGIS calls these overrides from C++. A copy QGIS makes with clone() (a model's own output
    parameter) is a plain vector destination: there the core still refuses a file that is no .gpkg.
    """

    def __init__(self, name, description, **keywords):
        super().__init__(name, description, **keywords)
        self.setSupportsNonFileBasedOutput(False)

    def defaultFileExtension(self):  # noqa: N802 - QGIS API
        return "gpkg"

    def supportedOutputVectorLayerExtensions(self):  # noqa: N802 - QGIS API
        return ["gpkg"]

    def createFileFilter(self):  # noqa: N802 - QGIS API
        return QCoreApplication.translate("GeoPackageDestination", "GeoPackage (*.gpkg *.GPKG)")
