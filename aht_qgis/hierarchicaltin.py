# SPDX-License-Identifier: GPL-2.0-or-later
"""Processing algorithm aht:hierarchicaltin: a DEM raster in, a multi-level TIN GeoPackage out.

It only translates: Processing parameters into core arguments, core progress and
cancellation into Processing feedback, core errors into QgsProcessingException.
"""
from pathlib import Path

from qgis.core import (
    QgsApplication,
    QgsProcessing,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingOutputLayerDefinition,
    QgsProcessingOutputNumber,
    QgsProcessingOutputVectorLayer,
    QgsProcessingParameterBand,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterString,
    QgsProcessingUtils,
    QgsProviderRegistry,
)

from .algorithm import AhtAlgorithm, core_errors, named
from .compat import ADVANCED, DOUBLE, INTEGER, POLYGON_SOURCE
from .core import InputError, Options, parse_tolerances, read_dem, run
from .core.geopackage.styles import level_style
from .core.options import option_fields
from .core.parallel.pool import check_workers
from .core.tiling.tiles import MAX_TILE_SIZE, check_tile_size
from .geopackage_destination import GeoPackageDestination
from .layer_styling import loaded_run, style_loaded_layer
from .signals import stop_on_sigterm
from .resource_paths import LEVEL_STYLE, POINTS_STYLE


class HierarchicalTin(AhtAlgorithm):
    INPUT = "INPUT"
    BAND = "BAND"
    TOLERANCES = "TOLERANCES"
    METHOD = "METHOD"
    SIGNIFICANCE = "SIGNIFICANCE"
    PERCENT = "PERCENT"
    CENTER = "CENTER"
    MAX_TRIANGLES = "MAX_TRIANGLES"
    START = "START"
    CELL = "CELL"
    FLIPS = "FLIPS"
    GUARD = "GUARD"
    WORST_FIRST = "WORST_FIRST"
    TILE_SIZE = "TILE_SIZE"
    WORKERS = "WORKERS"
    OUTPUT = "OUTPUT"
    LEVELS = "LEVELS"
    FINEST = "FINEST"

    # The engine's options (core/options.py) by parameter name; the constants above name the same.
    OPTIONS = {f.metadata["qgis"]: f for f in option_fields()}
    # A core message naming an option, a tile size or workers names the dialog's label and the
    # parameter instead ("percent: ..." -> "Percentage of the triangle's largest error (PERCENT): ...").
    CORE_NAMES = {**{f.name: f"{f.metadata['label'].split(':')[0].split(' (')[0]} ({f.metadata['qgis']})"
                     for f in option_fields()},
                  "tolerances": f"Tolerances ({TOLERANCES})", "tile size": f"Tile size ({TILE_SIZE})",
                  "workers": f"Worker processes ({WORKERS})"}

    def name(self):
        return "hierarchicaltin"

    def displayName(self):  # noqa: N802 - QGIS API
        return self.tr("Adaptive hierarchical TIN from DEM")

    def group(self):
        return self.tr("Triangulation")

    def groupId(self):  # noqa: N802 - QGIS API
        return "triangulation"

    def tags(self):
        return self.tr("dem,tin,triangulation,triangles,terrain,elevation,height,mesh,srtm,dted,lod,level of detail,"
                       "levels of detail,multiresolution,hierarchy,hierarchical,delaunay,surface,simplify,"
                       "generalise,geopackage").split(",")

    def shortDescription(self):  # noqa: N802 - QGIS API
        return self.tr("Turns a DEM into TINs at several levels of detail, each within its tolerance of the DEM "
                       "and nested in the level above.")

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.addParameter(QgsProcessingParameterRasterLayer(self.INPUT, self.tr("DEM")))
        # qgis_process 3.22 refuses a band parameter left out, default or not: there alone BAND is
        # optional (band 1 all the same); elsewhere the dialog must not call a defaulted band optional.
        self.addParameter(QgsProcessingParameterBand(
            self.BAND, self.tr("Band"), defaultValue=1, parentLayerParameterName=self.INPUT,
            optional=QgsApplication.platform() == "qgis_process"))
        self.addParameter(QgsProcessingParameterString(
            self.TOLERANCES, self.tr("Tolerances (m), coarsest level first, separated by commas, semicolons or "
                                     "spaces; auto: from the DEM's relief"),
            defaultValue="auto"))
        # The engine's options, as core/options.py names, explains and bounds them; all but the
        # method are advanced.
        advanced = [self.option_parameter(f) for f in option_fields()]
        self.addParameter(advanced.pop(0))
        advanced += [
            QgsProcessingParameterNumber(
                self.TILE_SIZE, self.tr("Tile size in posts, for DEMs too large for memory (0: no tiles)"),
                type=INTEGER, defaultValue=0, minValue=0),
            QgsProcessingParameterNumber(
                self.WORKERS, self.tr("Worker processes for tiles and their rows (0: one per core)"), type=INTEGER,
                defaultValue=0, minValue=0),
        ]
        for parameter in advanced:
            parameter.setFlags(parameter.flags() | ADVANCED)
            self.addParameter(parameter)

        # A vector destination, as QGIS's own algorithms have, so that QGIS decides what loads: the
        # dialog's "Open output file after running algorithm", the batch interface's "Load layers on
        # completion", processing.runAndLoadResults() (destination_project).
        self.addParameter(GeoPackageDestination(self.OUTPUT, self.tr("Hierarchical TIN"), type=POLYGON_SOURCE))
        self.addOutput(QgsProcessingOutputNumber(self.LEVELS, self.tr("Number of levels")))
        # For models: the layer users most often chain onto (the file itself is OUTPUT).
        self.addOutput(QgsProcessingOutputVectorLayer(self.FINEST, self.tr("Finest level")))

    def option_parameter(self, option):
        """The Processing parameter of one of the engine's options (a field of core.options.Options)."""
        m = option.metadata
        name, label, (least, most) = m["qgis"], self.tr(m["label"]), m["bounds"]
        if m["choices"]:
            return QgsProcessingParameterEnum(name, label, options=[self.tr(text) for text in m["labels"]],
                                              defaultValue=m["choices"].index(option.default))
        if option.type is bool:
            return QgsProcessingParameterBoolean(name, label, defaultValue=option.default)
        if option.type in (int, float):
            bounds = {k: v for k, v in (("minValue", least), ("maxValue", most)) if v is not None}
            parameter = QgsProcessingParameterNumber(name, label, type=INTEGER if option.type is int else DOUBLE,
                                                     defaultValue=option.default, **bounds)
            if option.type is float:
                parameter.setMetadata({"widget_wrapper": {"decimals": 1}})
            return parameter
        return QgsProcessingParameterString(name, label, defaultValue=",".join(map(str, option.default)))

    def option_value(self, parameters, option, context):
        """The value of an engine option as the core takes it: keywords for enums, numbers, text."""
        m = option.metadata
        name = m["qgis"]
        if m["choices"]:
            return m["choices"][self.parameterAsEnum(parameters, name, context)]
        if option.type is bool:
            return self.parameterAsBool(parameters, name, context)
        if option.type is int:
            return self.parameterAsInt(parameters, name, context)
        if option.type is float:
            return self.parameterAsDouble(parameters, name, context)
        given = parameters.get(name)
        if isinstance(given, (int, float, list, tuple)):  # processing.run() may pass numbers
            return given
        return self.parameterAsString(parameters, name, context)

    def checkParameterValues(self, parameters, context):  # noqa: N802 - QGIS API
        """QGIS's own checks, which run first; where QGIS only names the parameter it refuses (or says
        "not found" of a file that is there but no raster), say what is wrong and what to do."""
        if parameters.get(self.BAND) is None:
            # QGIS 3.22 refuses a band parameter left out even when it has a default (band 1 here).
            parameters = dict(parameters, **{self.BAND: 1})
        band = parameters.get(self.BAND)
        if not self.is_whole_number(band):
            return False, self.tr("BAND: expected a whole number such as 1, got {!r}").format(band)
        for name in (self.TILE_SIZE, self.WORKERS, self.CELL):
            refused = self.whole_refusal(name, parameters.get(name))
            if refused:
                return False, refused
        ok, message = super().checkParameterValues(parameters, context)
        if not ok:
            for definition in self.parameterDefinitions():
                value = parameters.get(definition.name())
                if not definition.checkValueIsAcceptable(value, context):
                    return False, self.refusal(definition.name(), value) or message
        return ok, message

    def refusal(self, name, value):
        """Why QGIS refuses `value` for the parameter `name`; None keeps QGIS's own message."""
        if name == self.INPUT and isinstance(value, str) and value:
            try:
                read_dem(value)  # stops at the open: QGIS could not load it
            except InputError as error:
                return self.tr("INPUT: {}").format(error)
            except Exception:  # broad on purpose: only a better message was sought; else QGIS's own stands
                return None
        elif name == self.TOLERANCES:
            try:
                parse_tolerances(value if isinstance(value, (str, list, tuple)) else "")
            except InputError as error:
                return named(error, self.CORE_NAMES)
        elif name == self.PERCENT:
            try:
                Options(percent=value)
            except InputError as error:
                return named(error, self.CORE_NAMES)
        elif name in self.OPTIONS and self.OPTIONS[name].metadata["choices"]:
            options = self.parameterDefinition(name).options()
            listed = "; ".join(f"{i}: {option}" for i, option in enumerate(options))
            return self.tr("{}: expected one of {} ({}), got {}").format(
                name, ", ".join(map(str, range(len(options)))), listed, value)
        return None

    def whole_refusal(self, name, value):
        """Why `value` is refused for the whole-number parameter `name` (TILE_SIZE, WORKERS, CELL), the
        core's message; None if it is not. QGIS would round 1.5 to 2 without a word, and turn a number
        beyond its int (2147483647) into 0: no tiles, one worker per core, a cell chosen from the DEM."""
        if value is None or not isinstance(value, (bool, int, float, str)):
            return None  # left out (the default), or what QGIS evaluates itself (an expression)
        number = self.whole_number(value)
        given = value if number is None else number
        try:
            if name == self.TILE_SIZE and given != 0:
                check_tile_size(given)
            elif name == self.WORKERS:
                check_workers(given)
            elif name == self.CELL:
                Options(cell=given)
                if number is not None and number > MAX_TILE_SIZE:
                    raise InputError(f"cell: expected 0 (chosen from the DEM) or a whole number of posts >= 2, at "
                                     f"most {MAX_TILE_SIZE}, got {value!r}")
        except InputError as error:
            return named(error, self.CORE_NAMES)
        return None

    @staticmethod
    def whole_number(value):
        """`value` as an int when it is a whole number (2, 2.0, "2", " 2 ", "2.0"), else None."""
        if isinstance(value, bool):
            return None
        if isinstance(value, int):
            return value
        if isinstance(value, str):
            text = value.strip()
            try:
                return int(text)
            except ValueError:
                try:
                    value = float(text)
                except ValueError:
                    return None
        if isinstance(value, float) and value.is_integer():
            return int(value)
        return None

    @classmethod
    def is_whole_number(cls, value):
        """QGIS rounds 1.5 to band 2 and reads "abc" as band 1: only whole numbers are bands."""
        return cls.whole_number(value) is not None

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802 - QGIS API
        # Everything cheap is checked before the DEM is read: here what only QGIS knows, the rest
        # by the core's pipeline.
        layer = self.parameterAsRasterLayer(parameters, self.INPUT, context)
        if layer is None:
            raise QgsProcessingException(self.invalidRasterError(parameters, self.INPUT))
        dataset = self.dem_dataset(layer)

        band = self.parameterAsInt(parameters, self.BAND, context)
        if not 1 <= band <= layer.bandCount():
            count = layer.bandCount()
            raise QgsProcessingException(self.tr("BAND: band {} does not exist; {} has {} band{}.").format(
                band, layer.name(), count, "" if count == 1 else "s"))

        given = parameters.get(self.TOLERANCES)
        if not isinstance(given, (list, tuple)):  # processing.run() may pass a list of numbers
            given = self.parameterAsString(parameters, self.TOLERANCES, context)
        output = self.parameterAsOutputLayer(parameters, self.OUTPUT, context)  # a temporary output: a new .gpkg
        project = self.destination_project(context, output)
        with core_errors(self.tr, names=self.CORE_NAMES):
            options = Options(**{f.name: self.option_value(parameters, f, context) for f in option_fields()})
            try:
                stop_on_sigterm(feedback)
                made = run(dataset, output, given, options, band=band,
                           tile_size=self.parameterAsInt(parameters, self.TILE_SIZE, context),
                           workers=self.parameterAsInt(parameters, self.WORKERS, context),
                           progress=lambda fraction: feedback.setProgress(100.0 * fraction),
                           is_cancelled=feedback.isCanceled, log=feedback.pushDebugInfo, on_info=feedback.pushInfo,
                           on_stage=self.stage_text(feedback), on_level=self.level_done(feedback),
                           on_warning=feedback.pushWarning)
            finally:
                stop_on_sigterm(None)
        hierarchy = made.hierarchy
        self.report_levels(hierarchy, options.caps(len(hierarchy.levels)), feedback)

        if project is not None:
            self.load_on_completion(output, hierarchy, context, project, self.layer_stem(parameters, layer, output),
                                    layer.name())
        return {self.OUTPUT: output, self.LEVELS: len(hierarchy.levels),
                self.FINEST: f"{output}|layername=level_{len(hierarchy.levels)}"}

    def stage_text(self, feedback):
        """The progress text of each of the pipeline's stages."""
        def stage(name, **details):
            if name == "read":
                feedback.setProgressText(self.tr("Reading the DEM"))
            elif name == "level":
                feedback.setProgressText(self.tr("Level {} of {} ({:g} m)").format(
                    details["number"], details["count"], details["tolerance"]))
            elif name == "tiles":
                feedback.setProgressText(self.tr("Triangulating tiles of {} posts").format(details["tile_size"]))
            elif name == "write":
                feedback.setProgressText(self.tr("Writing the GeoPackage"))
        return stage

    def destination_project(self, context, output):
        """The project QGIS is to load the output into, or None.

        QGIS decides, as for its own algorithms: parameterAsOutputLayer() registered the file as a
        layer to load when the destination asked for it (the dialog's "Open output file after running
        algorithm", the batch interface's "Load layers on completion", processing.runAndLoadResults(),
        a model's final output; not an intermediate output, not qgis_process). That one layer would be
        the whole file: it is withdrawn now, so that a failed run loads nothing, and load_on_completion
        registers one layer per table once the file is written."""
        if not context.willLoadLayerOnCompletion(output):
            return None
        project = context.layerToLoadOnCompletionDetails(output).project
        layers = context.layersToLoadOnCompletion()
        del layers[output]
        context.setLayersToLoadOnCompletion(layers)
        return project

    def layer_stem(self, parameters, dem_layer, output):
        """Layer names start with the file's name, or the DEM's when the file is a temporary one."""
        value = parameters.get(self.OUTPUT)
        sink = value.sink.staticValue() if isinstance(value, QgsProcessingOutputLayerDefinition) else value
        if sink == QgsProcessing.TEMPORARY_OUTPUT:
            return dem_layer.name()
        return Path(output).stem

    def dem_dataset(self, layer):
        """The name GDAL opens the raster by; only file rasters read through GDAL qualify."""
        if layer.providerType() != "gdal":
            raise QgsProcessingException(self.tr(
                "INPUT: {} is served by the '{}' provider, but the triangulation reads DEM files through "
                "GDAL. Save the layer as a GeoTIFF (Export > Save As...) and run the algorithm on that "
                "file.").format(layer.name(), layer.providerType()))
        source = layer.source()
        if "|" in source:  # QGIS appends its own options after '|'; GDAL wants the path alone
            source = QgsProviderRegistry.instance().decodeUri("gdal", source).get("path") or source
        return source

    def level_done(self, feedback):
        """As each level ends, that it did (its figures come once, at the end: report_levels)."""
        def done(number, summary):
            feedback.pushInfo(self.tr("Level {} of {} done: {} split passes").format(
                number, summary["count"], summary["passes"]))
        return done

    def report_levels(self, hierarchy, max_triangles, feedback):
        for number, level in enumerate(hierarchy.levels, start=1):
            if level.met:
                outcome = self.tr("tolerance met")
            else:
                outcome = self.tr("capped at {:,} triangles: the tolerance is missed by {:.2f} m").format(
                    max_triangles[number - 1], level.error - level.tolerance)
            feedback.pushInfo(self.tr(
                "Level {}: tolerance {:g} m, {:,} triangles, {:,} points, largest error {:.2f} m, RMSE {:.2f} m, "
                "{}").format(number, level.tolerance, level.n_triangles, level.n_points, level.error, level.rmse,
                             outcome))

    def load_on_completion(self, output, hierarchy, context, project, stem, group):
        """Asks QGIS to add the level and points layers and the levels table to `project` once the
        run has finished, in the group `group` (the DEM's name), in this order: points, levels
        from coarse to fine, the levels table."""
        count = len(hierarchy.levels)
        template = LEVEL_STYLE.read_text(encoding="utf-8") if LEVEL_STYLE.is_file() else None
        # Only the finest level starts visible: the levels overlap, and the points of every level at
        # once hide the triangles.
        points_style = POINTS_STYLE.read_text(encoding="utf-8") if POINTS_STYLE.is_file() else None
        layers = [("points", self.tr("{} points").format(stem), points_style, False)]
        layers += [(f"level_{number}", self.tr("{} level {} ({:g} m)").format(stem, number, level.tolerance),
                    template and level_style(template, level.tolerance), number == count)
                   for number, level in enumerate(hierarchy.levels, start=1)]
        layers.append(("levels", self.tr("{} levels").format(stem), None, True))
        run = loaded_run(group)
        for order, (table, name, style, visible) in enumerate(layers):
            details = QgsProcessingContext.LayerDetails(
                name, project, self.OUTPUT, QgsProcessingUtils.LayerHint.Vector)
            details.forceName = True  # otherwise "use file name as layer name" gives every level the same name
            if hasattr(QgsProcessingContext.LayerDetails, "groupName"):  # newer QGIS groups them itself
                details.groupName = group
                details.layerSortKey = order
            details.setPostProcessor(style_loaded_layer(style, visible, run, order))
            context.addLayerToLoadOnCompletion(f"{output}|layername={table}", details)
