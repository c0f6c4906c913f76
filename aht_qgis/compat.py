# SPDX-License-Identifier: GPL-2.0-or-later
"""Names that moved in newer QGIS (enums into the Qgis namespace in 3.36, field types to QMetaType in 3.38):
the new name where it exists, 3.22's otherwise."""
from qgis.core import Qgis, QgsProcessingParameterDefinition, QgsProcessingParameterNumber

if hasattr(Qgis, "ProcessingParameterFlag"):
    ADVANCED = Qgis.ProcessingParameterFlag.Advanced
else:
    ADVANCED = QgsProcessingParameterDefinition.FlagAdvanced

if hasattr(Qgis, "ProcessingNumberParameterType"):
    INTEGER = Qgis.ProcessingNumberParameterType.Integer
    DOUBLE = Qgis.ProcessingNumberParameterType.Double
else:
    INTEGER = QgsProcessingParameterNumber.Integer
    DOUBLE = QgsProcessingParameterNumber.Double

# Field types: QMetaType since QGIS 3.38 (QVariant's are deprecated there), QVariant before.
if Qgis.QGIS_VERSION_INT >= 33800:
    from qgis.PyQt.QtCore import QMetaType
    FIELD_INT, FIELD_LONG, FIELD_DOUBLE = QMetaType.Type.Int, QMetaType.Type.LongLong, QMetaType.Type.Double
else:
    from qgis.PyQt.QtCore import QVariant
    FIELD_INT, FIELD_LONG, FIELD_DOUBLE = QVariant.Int, QVariant.LongLong, QVariant.Double

# Source types and field filters: the Qgis namespace since 3.36; WKB and geometry types since 3.30.
if hasattr(Qgis, "ProcessingSourceType"):
    POLYGON_SOURCE, POINT_SOURCE = Qgis.ProcessingSourceType.VectorPolygon, Qgis.ProcessingSourceType.VectorPoint
    NUMERIC_FIELD = Qgis.ProcessingFieldParameterDataType.Numeric
else:
    from qgis.core import QgsProcessing, QgsProcessingParameterField
    POLYGON_SOURCE, POINT_SOURCE = QgsProcessing.TypeVectorPolygon, QgsProcessing.TypeVectorPoint
    NUMERIC_FIELD = QgsProcessingParameterField.Numeric
if hasattr(Qgis, "WkbType"):
    POLYGON_Z, POLYGON_GEOMETRY = Qgis.WkbType.PolygonZ, Qgis.GeometryType.Polygon
else:
    from qgis.core import QgsWkbTypes
    POLYGON_Z, POLYGON_GEOMETRY = QgsWkbTypes.PolygonZ, QgsWkbTypes.PolygonGeometry
