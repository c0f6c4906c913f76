# SPDX-License-Identifier: GPL-2.0-or-later
"""Processing algorithm aht:exportmesh: a level as a mesh file (2DM for QGIS, OBJ, PLY), for meshes and 3D."""
from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingLayerPostProcessorInterface,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterCrs,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFileDestination,
    QgsProcessingUtils,
)
from qgis.PyQt.QtCore import QCoreApplication
from pathlib import Path

from .algorithm import core_errors
from .core.tools.export import FORMATS, level_mesh, utm_zone, write_mesh
from .hierarchy_parameters import HierarchyAlgorithm, hierarchy_parameter, level_of, level_parameter, opened
from .layer_styling import kept_alive


class ExportMesh(HierarchyAlgorithm):
    FORMAT = "FORMAT"
    TARGET_CRS = "TARGET_CRS"
    LOAD_MESH = "LOAD_MESH"
    OUTPUT = "OUTPUT"

    FORMATS = tuple(FORMATS)  # the enum's order: 2dm, obj, ply

    def name(self):
        return "exportmesh"

    def displayName(self):  # noqa: N802 - QGIS API
        return self.tr("Export hierarchy level as mesh")

    def tags(self):
        return self.tr("mesh,2dm,obj,ply,3d,3d view,tin,export,mdal,contours,game engine,blender").split(",")

    def shortDescription(self):  # noqa: N802 - QGIS API
        return self.tr("Writes one level of a hierarchy as a mesh: 2DM for QGIS mesh layers and the 3D view, "
                       "OBJ or PLY for 3D tools.")

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.addParameter(hierarchy_parameter(self.tr))
        self.addParameter(level_parameter(self.tr))
        self.addParameter(QgsProcessingParameterEnum(
            self.FORMAT, self.tr("Format"), options=[self.tr("2DM (QGIS mesh, MDAL)"), self.tr("Wavefront OBJ"),
                                                     self.tr("PLY")], defaultValue=0))
        target = QgsProcessingParameterCrs(self.TARGET_CRS, self.tr("Target CRS (empty: the hierarchy's)"),
                                           optional=True)
        target.setHelp(self.tr("QGIS's 3D view needs a projected CRS: for a geographic hierarchy (any SRTM or DTED "
                               "tile) its UTM zone, EPSG:326zz north of the equator or EPSG:327zz south, with "
                               "zz = floor((longitude + 180) / 6) + 1, e.g. EPSG:32619 for 72° to 66° W. "
                               "Left empty on a geographic hierarchy, the log names the zone."))
        self.addParameter(target)
        self.addParameter(QgsProcessingParameterBoolean(
            self.LOAD_MESH, self.tr("Open the mesh (2DM) in the project"), defaultValue=False))
        self.addParameter(QgsProcessingParameterFileDestination(
            self.OUTPUT, self.tr("Mesh file"),
            fileFilter=self.tr("2DM mesh (*.2dm);;Wavefront OBJ (*.obj);;PLY (*.ply)")))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802 - QGIS API
        stored = opened(self, parameters, context)
        level = level_of(self, parameters, context, stored)
        fmt = self.FORMATS[self.parameterAsEnum(parameters, self.FORMAT, context)]
        target = self.parameterAsCrs(parameters, self.TARGET_CRS, context)
        asked = parameters.get(self.TARGET_CRS)
        if isinstance(asked, str) and asked.strip() and not target.isValid():
            # QGIS gives an invalid CRS for a code or text it does not know, which would read as "none".
            raise QgsProcessingException(self.tr("TARGET_CRS: expected a CRS QGIS knows (e.g. EPSG:32619), got {!r}")
                                         .format(asked))
        output = self.parameterAsFileOutput(parameters, self.OUTPUT, context)
        if Path(QgsProcessingUtils.tempFolder()) in Path(output).parents:
            output = str(Path(output).with_suffix(FORMATS[fmt]))  # a temporary output in the format asked for
        zone = utm_zone(stored)
        if zone and not target.isValid():
            feedback.pushWarning(self.tr("The hierarchy is geographic: QGIS's 3D view needs a projected CRS, "
                                         "so for a 3D view export with its UTM zone EPSG:{} as TARGET_CRS")
                                 .format(zone))
        with core_errors(self.tr):
            vertices, faces = level_mesh(stored, level, target.toWkt() if target.isValid() else None)
            feedback.setProgress(30)
            write_mesh(output, vertices, faces, fmt, name=f"aht level {level}")
        feedback.pushInfo(self.tr("Level {}: {:,} vertices, {:,} triangles, written as {}").format(
            level, len(vertices), len(faces), fmt.upper()))
        if self.parameterAsBool(parameters, self.LOAD_MESH, context):
            if fmt != "2dm":
                feedback.pushWarning(self.tr("Only a 2DM output opens as a QGIS mesh layer: not loaded"))
            elif context.project() is not None:
                crs = target if target.isValid() else QgsCoordinateReferenceSystem.fromWkt(stored.crs_wkt)
                details = QgsProcessingContext.LayerDetails(
                    self.tr("{} level {} mesh").format(Path(stored.path).stem, level),
                    context.project(), self.OUTPUT, QgsProcessingUtils.LayerHint.Mesh)
                details.setPostProcessor(_mesh_3d(crs, zone))
                context.addLayerToLoadOnCompletion(output, details)
        return {self.OUTPUT: output}


class _Mesh3d(QgsProcessingLayerPostProcessorInterface):
    """Gives the loaded mesh its CRS (a 2DM file holds none) and a 3D renderer on its heights, then says in the
    log how to open it in a 3D view from the project's CRS as it is then (the project's CRS is the user's:
    an algorithm never changes it)."""

    def __init__(self, crs, zone):
        super().__init__()
        self.crs, self.zone = crs, zone

    def postProcessLayer(self, layer, context, feedback):  # noqa: N802 - QGIS API
        if self.crs.isValid():
            layer.setCrs(self.crs)
        renderer = mesh_3d_renderer()
        if renderer is not None:
            layer.setRenderer3D(renderer)
        project = context.project()
        if project is not None and feedback is not None:
            line, warn = route_to_3d(project.crs(), self.crs, self.zone)
            (feedback.pushWarning if warn else feedback.pushInfo)(line)


def _tr(text):
    return QCoreApplication.translate("ExportMesh", text)


def route_to_3d(project_crs, mesh_crs, zone):
    """(the log line that leads to a 3D view of the loaded mesh in fewest steps, whether it is a warning).
    QGIS's New 3D Map View refuses a project in an unprojected CRS, such as a DEM tile's EPSG:4326."""
    route = _tr("View > 3D Map Views > New 3D Map View")
    if project_crs.isValid() and not project_crs.isGeographic():
        return _tr("For a 3D view of the mesh: {}").format(route), False
    if mesh_crs.isValid() and not mesh_crs.isGeographic():
        target = mesh_crs.authid() or mesh_crs.description()
    elif zone:
        target = f"EPSG:{zone}"
    else:
        target = _tr("a projected CRS")
    current = (project_crs.authid() or project_crs.description()) if project_crs.isValid() else _tr("none")
    line = _tr("For a 3D view of the mesh, set the project CRS to {} (Project > Properties > CRS, or click the CRS "
               "in the status bar), then {}: QGIS's 3D view does not support the project's unprojected CRS ({})")
    return line.format(target, route, current), True


# QgsMeshLayer3DRenderer is not in QGIS 3.22's Python bindings: the renderer is made from its XML by the
# 3D renderer registry. Heights as they are (absolute, scale 1), coloured by the 2D style's ramp.
_MESH_3D = ('<renderer-3d type="mesh"><symbol type="mesh">'
            '<data alt-clamping="absolute" height="0" add-back-faces="0"/>'
            '<material diffuse="178,178,178,255" ambient="25,25,25,255" specular="255,255,255,255" shininess="0"/>'
            '<advanced-settings renderer-3d-enabled="1" smoothed-triangle="1" wireframe-enabled="0" '
            'wireframe-line-width="1" wireframe-line-color="128,128,128,255" level-of-detail="0" vertical-scale="1" '
            'vertical-group-index="0" vertical-relative="0" texture-type="2" texture-single-color="0,128,0,255" '
            'arrows-enabled="0"/></symbol></renderer-3d>')


def mesh_3d_renderer():
    """QGIS's 3D renderer of a mesh layer on its vertices' heights (None without QGIS's 3D library)."""
    from qgis.core import QgsApplication, QgsReadWriteContext
    from qgis.PyQt.QtXml import QDomDocument

    registry = QgsApplication.renderer3DRegistry()
    if "mesh" not in registry.renderersList():
        try:  # registered by the QGIS application, not by a bare QgsApplication
            from qgis._3d import Qgs3D
        except ImportError:
            return None
        Qgs3D.initialize()
    document = QDomDocument()
    document.setContent(_MESH_3D)
    return registry.rendererMetadata("mesh").createRenderer(document.documentElement(), QgsReadWriteContext())


def _mesh_3d(crs, zone):
    return kept_alive(_Mesh3d(crs, zone))
