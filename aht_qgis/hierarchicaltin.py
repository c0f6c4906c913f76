# SPDX-License-Identifier: GPL-2.0-or-later
"""Processing algorithm aht:hierarchicaltin: a DEM raster in, a multi-level TIN GeoPackage out.

It only translates: Processing parameters into core arguments, core progress and
cancellation into Processing feedback, core errors into QgsProcessingException.
"""
from pathlib import Path

from qgis.core import (
    QgsApplication,
    QgsProcessing,
    QgsProcessingAlgorithm,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingOutputLayerDefinition,
    QgsProcessingOutputNumber,
    QgsProcessingOutputVectorLayer,
    QgsProcessingParameterBand,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterString,
    QgsProcessingUtils,
    QgsProviderRegistry,
)
from qgis.PyQt.QtCore import QCoreApplication, QUrl
from qgis.PyQt.QtGui import QIcon

from .compat import ADVANCED, DOUBLE, INTEGER
from .core import (Cancelled, InputError, OutputError, build_hierarchy, check_output_path, parse_tolerances,
                   read_dem, write_geopackage)
from .core.inputs import parse_caps
from .core.tiles import write_tiled
from .core.styles import level_style
from .layer_styling import style_loaded_layer
from .signals import stop_on_sigterm
from .resource_paths import HELP, ICON, LEVEL_STYLE, POINTS_STYLE

# Share of the progress bar for each stage, about their share of the time on a whole SRTM tile.
READ_END, BUILD_END = 2.0, 60.0


class HierarchicalTin(QgsProcessingAlgorithm):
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

    # Core keywords, in the order of the enum options below.
    METHODS = ("adaptive", "defloriani")
    SIGNIFICANCES = ("tolerance", "percent")
    CENTRES = ("edge", "usual")
    STARTS = ("grid", "rectangle")
    ENUMS = (METHOD, SIGNIFICANCE, CENTER, START)

    def tr(self, text):
        return QCoreApplication.translate("HierarchicalTin", text)

    def createInstance(self):  # noqa: N802 - QGIS API
        return type(self)()

    def name(self):
        return "hierarchicaltin"

    def displayName(self):  # noqa: N802 - QGIS API
        return self.tr("Adaptive hierarchical TIN from DEM")

    def icon(self):
        return QIcon(str(ICON))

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

    def helpUrl(self):  # noqa: N802 - QGIS API
        return QUrl.fromLocalFile(str(HELP)).toString() if HELP.is_file() else ""

    def shortHelpString(self):  # noqa: N802 - QGIS API
        return self.tr(
            "<p>Turns a raster DEM into a hierarchy of triangulated irregular networks (TINs): one TIN per "
            "tolerance, from coarse to fine. Every level is a complete TIN whose vertices are DEM posts and "
            "whose surface stays within that level's tolerance of every valid post; each triangle of a level "
            "lies inside one triangle of the level above (its parent), so the levels nest like a tree. "
            "The adaptive method splits triangles along terrain features such as ridges and valleys, which "
            "gives fewer and less slivery triangles than the classic split at the point of largest "
            "error.</p>"
            "<h3>Parameters</h3>"
            "<ul>"
            "<li><b>DEM</b> and <b>Band</b>: the elevation raster (a file GDAL reads: GeoTIFF, SRTM .hgt, DTED, "
            "USGS DEM, ASCII grid...) and the band holding heights. Nodata posts are not measured; where a "
            "triangle corner falls on one, its height is filled from valid neighbours.</li>"
            "<li><b>Tolerances</b>: in the DEM's height units (metres), strictly decreasing, one per level, "
            "at most 16, separated by commas, semicolons or spaces (decimals with a point); e.g. 80,40,20,10 "
            "makes four levels. The log says how they were read.</li>"
            "<li><b>Method</b>: <i>Adaptive</i> (Scarlatos &amp; Pavlidis) measures each triangle's largest "
            "error in four regions, inside and along each edge, and splits it at the significant ones with "
            "one of five patterns (at the centre, at one edge with or without the centre, at two or three "
            "edges), so that new edges follow ridges and valleys. <i>De Floriani et al. 1984</i>, for "
            "comparison, always joins the corners to the interior post of largest error.</li>"
            "<li><b>Significant error</b>: when a split point counts as significant: its error is above the "
            "level's tolerance, or it is also at least a percentage of the largest error in its "
            "triangle.</li>"
            "<li><b>Percentage</b>: that percentage, greater than 0 and at most 100 (used by the second "
            "choice only).</li>"
            "<li><b>Centre split</b>: a triangle split at an edge is also split at its centre only when the "
            "centre's error is at least that of the edge point (the paper's recommendation), or whenever "
            "the centre is significant by the rule above.</li>"
            "<li><b>Maximum triangles per level</b>: stops refining a level at this many triangles even if its "
            "tolerance is not met yet: one number for every level, or one per level such as 800,1500,2500 "
            "(0: no cap). A capped level is never worse than the level above; the log says by how much "
            "each capped level missed its tolerance.</li>"
            "<li><b>Start</b>: the triangulation level 1 is refined from: a grid of cells, each split in two "
            "(the default), or the DEM's rectangle split in two (the paper's start). <b>Grid cell size</b>: "
            "the cells' side in posts of the DEM's wider spacing (0: the smallest size of which at most a "
            "tenth of the cells would already be within the coarsest tolerance; a DEM that flat at every "
            "size starts from the rectangle, since level 1 keeps every vertex of the start).</li>"
            "<li><b>Flip edges inside each parent</b>: after every split pass, two triangles of the same "
            "parent trade their shared edge for the other diagonal when that one is the Delaunay edge, and "
            "keep the trade only if it does not break the tolerance. The levels stay nested exactly.</li>"
            "<li><b>Cut thin triangles at their longest edge</b>: a thin triangle that splits is also cut "
            "at the middle of its longest edge, so that thinness is not handed down from level to "
            "level.</li>"
            "<li><b>Split the worst triangles first</b>: in each pass only the triangles whose error is the "
            "largest among their neighbours split; the others wait for the next pass, when the splits "
            "around them may have fixed them. Fewer triangles for more passes. Turn this, the two options "
            "above and the grid off (start from the rectangle) to run the paper's algorithm exactly.</li>"
            "<li><b>Tile size</b> (advanced): for a DEM too large for memory, the posts of a tile's side "
            "(0: no tiles). Tiles share their borders, whose vertices are fixed first for every level, are "
            "triangulated apart in worker processes and are joined into the same file. Small tiles cost "
            "time, since each runs the engine's passes again (on an SRTM tile, tiles of 201 posts took 2.2 "
            "times the untiled run, tiles of 401 1.3 times); large ones cost memory, a worker holding one "
            "tile (on rough terrain about 170 MB with tiles of 401, 560 MB with 1201). Take the largest size "
            "whose workers fit in memory together. <b>Worker processes</b>: how many run the tiles and "
            "write their rows (0: one per core); without tiles, the DEM is triangulated in this process.</li>"
            "<li><b>Output</b>: the GeoPackage (.gpkg) to write; an existing file is replaced only when the "
            "run succeeds.</li>"
            "</ul>"
            "<h3>Output</h3>"
            "<p>One GeoPackage in the DEM's CRS with a polygon Z layer per level, <b>level_1</b> (coarsest) to "
            "<b>level_N</b>. Fields: tri_id (unique in the file); parent_id (the tri_id of the triangle of the "
            "previous level it lies in, empty on level 1); nbr1, nbr2, nbr3 (the triangles across its three "
            "edges, empty on the border); v1, v2, v3 (its corner points, pt_id "
            "of the points layer); max_error (largest height difference between the DEM and the triangle "
            "over the posts it covers); sliver (perimeter&sup2;/area scaled so an equilateral triangle is 1); "
            "split (the split pattern that created it). The <b>points</b> layer holds every vertex once "
            "(pt_id, row, col, level: the first level using it, filled: its height was filled because the "
            "post is nodata). The <b>levels</b> table summarises each level (tolerance, triangles, errors "
            "reached, whether the tolerance was met) and <b>header</b> records the DEM and the options. "
            "When <i>Open output file after running algorithm</i> (or, in a batch, <i>Load layers on "
            "completion</i>) is ticked, the level and points layers and the levels table are added to the "
            "project, styled by error with a legend in fractions of each level's tolerance. The algorithm "
            "also returns the number of levels and the finest level's layer (FINEST), for models.</p>"
            "<h3>Reference</h3>"
            "<p>L. Scarlatos and T. Pavlidis, <i>Adaptive hierarchical triangulation</i>, Proceedings of "
            "Auto-Carto 10 (Technical Papers of the 1991 ACSM-ASPRS Annual Convention, vol. 6), pp. 234-246, "
            "1991. Baseline: L. De Floriani, B. Falcidieno, G. Nagy and C. Pienovi, <i>A hierarchical "
            "structure for surface approximation</i>, Computers and Graphics 8(2), 183-193, 1984.</p>"
        )

    def initAlgorithm(self, config=None):  # noqa: N802 - QGIS API
        self.addParameter(QgsProcessingParameterRasterLayer(self.INPUT, self.tr("DEM")))
        # qgis_process 3.22 refuses a band parameter left out, default or not: there alone BAND is
        # optional (band 1 all the same); elsewhere the dialog must not call a defaulted band optional.
        self.addParameter(QgsProcessingParameterBand(
            self.BAND, self.tr("Band"), defaultValue=1, parentLayerParameterName=self.INPUT,
            optional=QgsApplication.platform() == "qgis_process"))
        self.addParameter(QgsProcessingParameterString(
            self.TOLERANCES, self.tr("Tolerances (m), coarsest level first, separated by commas, semicolons or "
                                     "spaces"),
            defaultValue="80,40,20,10"))
        self.addParameter(QgsProcessingParameterEnum(
            self.METHOD, self.tr("Method"),
            options=[self.tr("Adaptive (Scarlatos & Pavlidis)"), self.tr("De Floriani et al. 1984")],
            defaultValue=0))

        advanced = [
            QgsProcessingParameterEnum(
                self.SIGNIFICANCE, self.tr("Significant error"),
                options=[self.tr("Above the level tolerance"),
                         self.tr("Above a percentage of the triangle's largest error")],
                defaultValue=0),
            self.percent_parameter(),
            QgsProcessingParameterEnum(
                self.CENTER, self.tr("Also split at the centre, with one split edge"),
                options=[self.tr("Only when the centre's error is at least the edge point's (the paper's advice)"),
                         self.tr("Whenever the centre's error is significant")],
                defaultValue=0),
            QgsProcessingParameterString(
                self.MAX_TRIANGLES, self.tr("Maximum triangles per level: one for all, or one per level "
                                            "(0: no cap)"), defaultValue="0"),
            QgsProcessingParameterEnum(
                self.START, self.tr("Start"),
                options=[self.tr("Grid of cells"), self.tr("Rectangle split in two (the paper)")],
                defaultValue=0),
            QgsProcessingParameterNumber(
                self.CELL, self.tr("Grid cell size in posts (0: chosen from the DEM)"), type=INTEGER,
                defaultValue=0, minValue=0),
            QgsProcessingParameterBoolean(
                self.FLIPS, self.tr("Flip edges inside each parent for better shapes"), defaultValue=True),
            QgsProcessingParameterBoolean(
                self.GUARD, self.tr("Also cut thin triangles at their longest edge"), defaultValue=True),
            QgsProcessingParameterBoolean(
                self.WORST_FIRST, self.tr("Split the worst triangles first (fewer triangles)"),
                defaultValue=True),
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

        self.addParameter(QgsProcessingParameterFileDestination(
            self.OUTPUT, self.tr("Hierarchical TIN"), fileFilter=self.tr("GeoPackage (*.gpkg *.GPKG)")))
        self.addOutput(QgsProcessingOutputNumber(self.LEVELS, self.tr("Number of levels")))
        # For models: the layer users most often chain onto (the file itself is OUTPUT).
        self.addOutput(QgsProcessingOutputVectorLayer(self.FINEST, self.tr("Finest level")))

    def percent_parameter(self):
        parameter = QgsProcessingParameterNumber(
            self.PERCENT, self.tr("Percentage of the triangle's largest error"), type=DOUBLE,
            defaultValue=75.0, minValue=0.0, maxValue=100.0)
        parameter.setMetadata({"widget_wrapper": {"decimals": 1}})
        return parameter

    def checkParameterValues(self, parameters, context):  # noqa: N802 - QGIS API
        """QGIS's own checks, which run first; where QGIS only names the parameter it refuses (or says
        "not found" of a file that is there but no raster), say what is wrong and what to do."""
        if parameters.get(self.BAND) is None:
            # QGIS 3.22 refuses a band parameter left out even when it has a default (band 1 here).
            parameters = dict(parameters, **{self.BAND: 1})
        band = parameters.get(self.BAND)
        if not self.is_whole_number(band):
            return False, self.tr("BAND: expected a whole number such as 1, got {!r}").format(band)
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
            except Exception:  # noqa: BLE001 - only a better message was sought
                return None
        elif name == self.TOLERANCES:
            try:
                parse_tolerances(value if isinstance(value, (str, list, tuple)) else "")
            except InputError as error:
                return str(error)
        elif name == self.PERCENT:
            return self.percent_error(value)
        elif name in self.ENUMS:
            options = self.parameterDefinition(name).options()
            listed = "; ".join(f"{i}: {option}" for i, option in enumerate(options))
            return self.tr("{}: expected one of {} ({}), got {}").format(
                name, ", ".join(map(str, range(len(options)))), listed, value)
        return None

    @staticmethod
    def is_whole_number(value):
        """QGIS rounds 1.5 to band 2 and reads "abc" as band 1: only whole numbers are bands."""
        if isinstance(value, bool):
            return False
        if isinstance(value, int):
            return True
        if isinstance(value, float):
            return value.is_integer()
        return isinstance(value, str) and value.strip().isdigit()

    def percent_error(self, shown):
        return self.tr("PERCENT must be greater than 0 and at most 100 (got {}).").format(shown)

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802 - QGIS API
        # Everything cheap is checked before the DEM is read.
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
        try:
            tolerances = parse_tolerances(given)
        except InputError as error:
            raise QgsProcessingException(str(error)) from None
        feedback.pushInfo(self.tr("Tolerances read as {} (m): {} level{}").format(
            ", ".join(f"{t:g}" for t in tolerances), len(tolerances), "" if len(tolerances) == 1 else "s"))

        percent = self.parameterAsDouble(parameters, self.PERCENT, context)
        if not 0.0 < percent <= 100.0:
            raise QgsProcessingException(self.percent_error(f"{percent:g}"))

        caps = parameters.get(self.MAX_TRIANGLES)
        if not isinstance(caps, (int, float, list, tuple)):  # processing.run() may pass numbers
            caps = self.parameterAsString(parameters, self.MAX_TRIANGLES, context)
        output = self.parameterAsFileOutput(parameters, self.OUTPUT, context)
        try:
            max_triangles = parse_caps(caps, len(tolerances))
            check_output_path(output, inputs=[dataset])  # now, rather than after minutes of triangulation
        except InputError as error:
            raise QgsProcessingException(str(error)) from None

        cell = self.parameterAsInt(parameters, self.CELL, context)
        if cell == 1 or cell < 0:
            raise QgsProcessingException(self.tr(
                "CELL must be 0 (chosen from the DEM) or a cell size of at least 2 posts (got {}).").format(cell))

        tile_size = self.parameterAsInt(parameters, self.TILE_SIZE, context)
        if tile_size == 1 or tile_size < 0:
            raise QgsProcessingException(self.tr(
                "TILE_SIZE must be 0 (no tiles) or a tile size of at least 2 posts (got {}).").format(tile_size))
        workers = self.parameterAsInt(parameters, self.WORKERS, context)
        if workers < 0:
            raise QgsProcessingException(self.tr(
                "WORKERS must be 0 (one per core) or a number of processes (got {}).").format(workers))
        method = self.METHODS[self.parameterAsEnum(parameters, self.METHOD, context)]
        significance = self.SIGNIFICANCES[self.parameterAsEnum(parameters, self.SIGNIFICANCE, context)]
        centre = self.CENTRES[self.parameterAsEnum(parameters, self.CENTER, context)]

        options = dict(method=method, significance=significance, percent=percent, centre=centre,
                       max_triangles=max_triangles,
                       start=self.STARTS[self.parameterAsEnum(parameters, self.START, context)], cell=cell,
                       flips=self.parameterAsBool(parameters, self.FLIPS, context),
                       guard=self.parameterAsBool(parameters, self.GUARD, context),
                       worst_first=self.parameterAsBool(parameters, self.WORST_FIRST, context))
        try:
            stop_on_sigterm(feedback)
            if tile_size:
                hierarchy = self.run_tiled(dataset, band, output, tolerances, tile_size, workers, options,
                                           max_triangles, feedback)
            else:
                hierarchy = self.run_whole(dataset, band, output, tolerances, options, max_triangles, feedback)
        except (InputError, OutputError) as error:
            raise QgsProcessingException(str(error)) from None
        except Cancelled:
            # The core writes atomically, so a cancelled run leaves no partial GeoPackage to return.
            raise QgsProcessingException(self.tr("Cancelled: nothing was written.")) from None
        finally:
            stop_on_sigterm(None)

        project = self.destination_project(parameters)
        if project is not None:
            self.load_on_completion(output, hierarchy, context, project, self.layer_stem(parameters, layer, output))
        return {self.OUTPUT: output, self.LEVELS: len(hierarchy.levels),
                self.FINEST: f"{output}|layername=level_{len(hierarchy.levels)}"}

    def run_whole(self, dataset, band, output, tolerances, options, max_triangles, feedback):
        """The DEM in one piece, in this process."""
        feedback.setProgressText(self.tr("Reading the DEM"))
        dem = read_dem(dataset, band=band)
        for warning in dem.warnings:
            feedback.pushWarning(warning)
        feedback.setProgress(READ_END)

        hierarchy = build_hierarchy(
            dem.z, dem.valid, dem.spacing, tolerances, progress=self.level_progress(feedback, tolerances),
            is_cancelled=feedback.isCanceled, on_level=self.level_done(feedback, tolerances), **options)
        self.report_levels(hierarchy, max_triangles, feedback)

        feedback.setProgressText(self.tr("Writing the GeoPackage"))
        write_geopackage(
            output, hierarchy, dem, progress=self.progress_between(feedback, BUILD_END, 100.0),
            is_cancelled=feedback.isCanceled, log=feedback.pushDebugInfo)
        return hierarchy

    def run_tiled(self, dataset, band, output, tolerances, tile_size, workers, options, max_triangles, feedback):
        """Tiles with their seams fixed first, in worker processes (the core's tiles.py); Dask is
        imported only by the core's cluster runs, never here."""
        feedback.setProgressText(self.tr("Triangulating tiles of {} posts").format(tile_size))
        hierarchy, warnings = write_tiled(
            dataset, output, tolerances, tile_size, band=band, workers=workers,
            progress=self.progress_between(feedback, 0.0, 100.0), is_cancelled=feedback.isCanceled,
            log=feedback.pushDebugInfo, **options)
        for warning in warnings:
            feedback.pushWarning(warning)
        self.report_levels(hierarchy, max_triangles, feedback)
        return hierarchy

    def destination_project(self, parameters):
        """The project the user asked the output to be loaded into, or None: QGIS's rule, as its
        dialog ("Open output file after running algorithm") and batch interface ("Load layers on
        completion") set it, and as models leave it unset for intermediate outputs."""
        value = parameters.get(self.OUTPUT)
        if isinstance(value, QgsProcessingOutputLayerDefinition):
            return value.destinationProject
        return None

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

    @staticmethod
    def progress_between(feedback, start, end):
        def progress(fraction):
            feedback.setProgress(start + (end - start) * min(max(fraction, 0.0), 1.0))
        return progress

    def level_progress(self, feedback, tolerances):
        """The bar over the building stage, and "Level k of n" as each level starts."""
        bar = self.progress_between(feedback, READ_END, BUILD_END)
        shown = [0]

        def progress(fraction):
            level = min(int(fraction * len(tolerances)) + 1, len(tolerances))
            if level != shown[0] and fraction < 1.0:
                shown[0] = level
                feedback.setProgressText(self.tr("Level {} of {} ({:g} m)").format(
                    level, len(tolerances), tolerances[level - 1]))
            bar(fraction)
        return progress

    def level_done(self, feedback, tolerances):
        def done(number, summary):
            feedback.pushInfo(self.tr("Level {} of {} done: {:,} triangles, largest error {:.2f} m, {} passes").format(
                number, len(tolerances), summary["triangles"], summary["error"], summary["passes"]))
        return done

    def report_levels(self, hierarchy, max_triangles, feedback):
        for number, level in enumerate(hierarchy.levels, start=1):
            if level.met:
                outcome = self.tr("tolerance met")
            else:
                outcome = self.tr("capped at {} triangles: the tolerance is missed by {:.2f} m").format(
                    max_triangles[number - 1], level.error - level.tolerance)
            feedback.pushInfo(self.tr(
                "Level {}: tolerance {:g} m, {} triangles, largest error {:.2f} m, RMSE {:.2f} m, {}").format(
                number, level.tolerance, level.n_triangles, level.error, level.rmse, outcome))

    def load_on_completion(self, output, hierarchy, context, project, stem):
        """Asks QGIS to add the level and points layers and the levels table to `project` once the
        run has finished."""
        count = len(hierarchy.levels)
        template = LEVEL_STYLE.read_text(encoding="utf-8") if LEVEL_STYLE.is_file() else None
        layers = [(f"level_{number}", self.tr("{} level {} ({:g} m)").format(stem, number, level.tolerance),
                   template and level_style(template, level.tolerance), number == count, number)
                  for number, level in enumerate(hierarchy.levels, start=1)]
        # Only the finest level starts visible: the levels overlap, and the points of every level at
        # once hide the triangles.
        points_style = POINTS_STYLE.read_text(encoding="utf-8") if POINTS_STYLE.is_file() else None
        layers.append(("points", self.tr("{} points").format(stem), points_style, False, count + 1))
        layers.append(("levels", self.tr("{} levels").format(stem), None, True, count + 2))
        for table, name, style, visible, sort_key in layers:
            details = QgsProcessingContext.LayerDetails(
                name, project, self.OUTPUT, QgsProcessingUtils.LayerHint.Vector)
            details.forceName = True  # otherwise "use file name as layer name" gives every level the same name
            if hasattr(QgsProcessingContext.LayerDetails, "groupName"):  # newer QGIS: group and order them
                details.groupName = stem
                details.layerSortKey = sort_key
            details.setPostProcessor(style_loaded_layer(style, visible))
            context.addLayerToLoadOnCompletion(f"{output}|layername={table}", details)
