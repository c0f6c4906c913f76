# SPDX-License-Identifier: GPL-2.0-or-later
"""Write a Hierarchy as one GeoPackage, and read it back.

OGR creates the file, its layers, fields, SRS, empty spatial indexes and the
small tables; the triangles and points are then bulk-inserted with sqlite3
from geometry blobs built by numpy (gpkg_rows.py: every triangle has the same
byte layout), and each R*tree is packed in bulk instead of row by row. About 14x
faster than feeding OGR one feature at a time (bench/bench_writer.py, N44W072).
With workers, other processes bind the rows into part files that this one copies.

The file is written under a hidden part name beside the target and moved onto
it only when complete (safe_output.py), so a failure, a cancel or a full disk
never leaves a partial file and never damages an existing one.
"""
import configparser
import contextlib
import datetime
import fnmatch
import functools
import itertools
import json
import os
import sqlite3

import numpy as np
from osgeo import gdal, ogr, osr

from .errors import Cancelled, InputError
from .gpkg_rows import (CHUNK, GEOMETRY_COLUMN, PAGE_SIZE, Bound, Copied, Loaded, PartJob, PointPart, create_part,
                        level_rows, point_rows, triangle_boxes, widened, write_part)
from .hierarchy import LEVEL_ARRAYS, SPLIT_NAMES, Hierarchy, Level
from .rtree import PackJob, PointBoxes, TileBoxes, bulk_rtree, fill, node_size, packed, rtree_box, write_packed
from .safe_output import check_output_path, part_sibling, written_atomically
from .workers import ordered_results
from .styles import level_style

_PACKAGE = os.path.dirname(os.path.abspath(__file__))

_LEVEL_FIELDS = (("tri_id", ogr.OFTInteger), ("parent_id", ogr.OFTInteger),
                 ("nbr1", ogr.OFTInteger), ("nbr2", ogr.OFTInteger), ("nbr3", ogr.OFTInteger),
                 ("v1", ogr.OFTInteger), ("v2", ogr.OFTInteger), ("v3", ogr.OFTInteger),
                 ("max_error", ogr.OFTReal), ("sliver", ogr.OFTReal), ("split", ogr.OFTString))
_POINT_FIELDS = (("pt_id", ogr.OFTInteger), ("row", ogr.OFTInteger), ("col", ogr.OFTInteger),
                 ("level", ogr.OFTInteger), ("filled", ogr.OFTInteger), ("z", ogr.OFTReal))
_LEVELS_FIELDS = (("level", ogr.OFTInteger), ("tolerance", ogr.OFTReal), ("n_points", ogr.OFTInteger),
                  ("n_triangles", ogr.OFTInteger), ("max_error", ogr.OFTReal), ("rmse", ogr.OFTReal),
                  ("mean_sliver", ogr.OFTReal), ("mean_children", ogr.OFTReal), ("met", ogr.OFTInteger))
_HEADER_FIELDS = (("origin_x", ogr.OFTReal), ("origin_y", ogr.OFTReal), ("spacing_x", ogr.OFTReal),
                  ("spacing_y", ogr.OFTReal), ("rows", ogr.OFTInteger), ("cols", ogr.OFTInteger),
                  ("z_min", ogr.OFTReal), ("z_max", ogr.OFTReal), ("n_levels", ogr.OFTInteger),
                  ("crs", ogr.OFTString), ("method", ogr.OFTString), ("options", ogr.OFTString),
                  ("source", ogr.OFTString), ("band", ogr.OFTInteger), ("version", ogr.OFTString),
                  ("tile_size", ogr.OFTInteger))
# A tiled run's triangles also record their tile (merge.py), numbered row by row from 0.
_TILE_FIELD = (("tile", ogr.OFTInteger),)
# QGIS's own layer_styles schema (QgsOgrProviderMetadata::saveStyle): QGIS applies the
# row with useAsDefault = 1 when it opens the layer.
_STYLE_FIELDS = (("f_table_catalog", ogr.OFTString, 256), ("f_table_schema", ogr.OFTString, 256),
                 ("f_table_name", ogr.OFTString, 256), ("f_geometry_column", ogr.OFTString, 256),
                 ("styleName", ogr.OFTString, 30), ("styleQML", ogr.OFTString, 0),
                 ("styleSLD", ogr.OFTString, 0), ("useAsDefault", ogr.OFTInteger, 0),
                 ("description", ogr.OFTString, 0), ("owner", ogr.OFTString, 30),
                 ("ui", ogr.OFTString, 30), ("update_time", ogr.OFTDateTime, 0))


def write_geopackage(path, hierarchy, dem, *, progress=None, is_cancelled=None, log=None, styles=None,
                     workers=1):
    """Write `hierarchy` (built on `dem`) to the GeoPackage `path`, replacing any file there.

    styles: {layer-name pattern: QML text}, e.g. {"level_*": qml}; None uses
    resources/level.qml and resources/points.qml when they exist, {} writes none.
    workers: processes that bind the rows (gpkg_rows; 1: this one, 0: one per core).
    """
    progress = progress or (lambda fraction: None)
    is_cancelled = is_cancelled or (lambda: False)
    log = log or (lambda message: None)
    target = os.path.abspath(os.fspath(path))
    check_output_path(target)
    if isinstance(hierarchy, Hierarchy):  # a merged one is checked as its tiles are merged
        _check_hierarchy(hierarchy, dem)
    styles = _default_styles() if styles is None else dict(styles)
    with written_atomically(target, log) as part:
        if is_cancelled():
            raise Cancelled()
        _Writer(part, hierarchy, dem, styles, progress, is_cancelled, workers or os.cpu_count() or 1).run()
    progress(1.0)


def read_geopackage(path):
    """Read a file written by write_geopackage back into a Hierarchy.

    Level.passes, Level.created and Hierarchy.initial_triangles are not stored:
    they come back as 0.
    """
    return read_with_points(path)[0]


def read_with_points(path):
    """(Hierarchy, (n, 3) x, y, z of its points, the header's CRS WKT) of a file written by
    write_geopackage."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file: expected a GeoPackage written by aht")
    con = sqlite3.connect(f"file:{_uri_path(path)}?mode=ro", uri=True)
    try:
        return _read(con)
    except (sqlite3.DatabaseError, KeyError) as e:
        raise InputError(f"{path}: expected a GeoPackage written by aht, cannot read it ({e})") from None
    finally:
        con.close()


def plugin_version():
    """The `version` of metadata.txt beside the package (repository or plugin zip), else '0'."""
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    try:
        parser.read(os.path.join(os.path.dirname(_PACKAGE), "metadata.txt"), encoding="utf-8")
        return parser.get("general", "version", fallback="0").strip() or "0"
    except (configparser.Error, OSError, UnicodeError):
        return "0"


def _check_hierarchy(h, dem):
    if tuple(h.shape) != tuple(dem.shape):
        raise InputError(f"the hierarchy is for a {h.shape[0]} x {h.shape[1]} grid, "
                         f"the DEM is {dem.shape[0]} x {dem.shape[1]}: expected the DEM it was built on")
    if not h.levels:
        raise InputError("the hierarchy has no level: expected at least one")
    m = h.n_points
    for name in ("point_col", "point_z", "point_level", "point_filled"):
        if len(getattr(h, name)) != m:
            raise InputError(f"Hierarchy.{name}: expected {m} values (one per point), got {len(getattr(h, name))}")
    rows, cols = h.shape
    if m and (h.point_row.min() < 0 or h.point_row.max() >= rows or h.point_col.min() < 0
              or h.point_col.max() >= cols):
        raise InputError(f"Hierarchy points: expected rows 0..{rows - 1} and columns 0..{cols - 1}")
    above = 0
    for k, level in enumerate(h.levels, 1):
        n = level.n_triangles
        t = np.asarray(level.triangles)
        if t.ndim != 2 or t.shape[1] != 3:
            raise InputError(f"level {k}: expected (n, 3) triangles, got shape {t.shape}")
        if not 0 < level.n_points <= m:
            raise InputError(f"level {k}: expected n_points in 1..{m}, got {level.n_points}")
        if n and (t.min() < 0 or t.max() >= level.n_points):
            raise InputError(f"level {k}: expected vertex indices in 0..{level.n_points - 1}, "
                             f"got {t.min()}..{t.max()}")
        for name, shape in (("parent", (n,)), ("neighbours", (n, 3)), ("max_error", (n,)),
                            ("split", (n,)), ("sliver", (n,))):
            got = np.shape(getattr(level, name))
            if got != shape:
                raise InputError(f"level {k}: expected {name} of shape {shape}, got {got}")
        if n and (level.neighbours.min() < -1 or level.neighbours.max() >= n):
            raise InputError(f"level {k}: expected neighbours in -1..{n - 1}")
        if n and k > 1 and (level.parent.min() < 0 or level.parent.max() >= above):
            raise InputError(f"level {k}: expected parents in 0..{above - 1}, "
                             f"got {level.parent.min()}..{level.parent.max()}")
        if n and (level.split.min() < 0 or level.split.max() >= len(SPLIT_NAMES)):
            raise InputError(f"level {k}: expected split codes in 0..{len(SPLIT_NAMES) - 1}")
        above = n


class _Writer:
    def __init__(self, tmp, hierarchy, dem, styles, progress, is_cancelled, workers):
        self.tmp, self.h, self.dem, self.styles = tmp, hierarchy, dem, styles
        self.progress, self.is_cancelled, self.workers = progress, is_cancelled, workers
        self.layers = [f"level_{k}" for k in range(1, len(hierarchy.levels) + 1)]
        # The tables in the order they are written (by their index in layers + ["points"]): the points,
        # then the levels from the finest. The last is then the smallest: with workers, what this process
        # does alone after their last part (its R*tree and index) is short: on the Borneo strip, with the
        # points last, their copy and R*tree after the finest level's R*tree and index took 13 s.
        self.order = [len(self.layers)] + list(range(len(self.layers) - 1, -1, -1))
        self.tile_size = getattr(hierarchy, "tile_size", 0)
        self.level_fields = _LEVEL_FIELDS + (_TILE_FIELD if self.tile_size else ())
        # tri_id: consecutive over the levels, from 1: offsets[k] + index + 1.
        self.offsets = np.concatenate([[0], np.cumsum([lv.n_triangles for lv in hierarchy.levels])]).astype(int)
        # Progress in rows: each is inserted, then indexed (_INDEX_SHARE of the work).
        self.total = (int(self.offsets[-1]) + hierarchy.n_points) * (1 + _INDEX_SHARE) or 1
        self.done = 0
        self.z = np.asarray(hierarchy.point_z, np.float64)

    @functools.cached_property
    def _xy(self):
        """The points' coordinates, made when first needed: a tiled run's workers make their own."""
        return self.dem.post_xy(self.h.point_row, self.h.point_col)

    @property
    def x(self):
        return self._xy[0]

    @property
    def y(self):
        return self._xy[1]

    def run(self):
        # Failures are raised with GDAL's message; printing each of them too (on a full disk, twenty
        # lines) would only bury the one line that says what happened.
        gdal.PushErrorHandler("CPLQuietErrorHandler")
        try:
            self._write()
        finally:
            gdal.PopErrorHandler()

    def _write(self):
        self._create_schema()
        con = sqlite3.connect(self.tmp, isolation_level=None)
        try:
            # The file is a temporary one, discarded on any failure: no journal needed.
            con.execute("PRAGMA journal_mode = OFF")
            con.execute("PRAGMA synchronous = OFF")
            # CREATE INDEX's sorter may then sort in helper threads: the Borneo strip's five parent_id
            # indexes took 10.3-12.1 s with them, 15.1-15.7 s without (measured on 2 cores).
            con.execute("PRAGMA threads = 2")
            tables = self.layers + ["points"]
            marks = ", ".join("?" * len(tables))
            if not self.dem.crs_wkt:
                # GDAL files a layer without SRS under 0, "undefined geographic"; nothing says
                # the DEM is geographic: -1 is GeoPackage's "undefined Cartesian".
                con.execute(f"UPDATE gpkg_geometry_columns SET srs_id = -1 WHERE table_name IN ({marks})", tables)
                con.execute(f"UPDATE gpkg_contents SET srs_id = -1 WHERE table_name IN ({marks})", tables)
            found = dict(con.execute(f"SELECT table_name, srs_id FROM gpkg_geometry_columns "
                                     f"WHERE table_name IN ({marks})", tables))
            srs_id = [found[name] for name in tables]
            columns = [tuple(name for name, _ in self.level_fields)] * len(self.layers) + [
                tuple(name for name, _ in _POINT_FIELDS)]
            with self._chunks(con, tables, columns, srs_id) as chunks:
                for k in self.order:
                    table, level = tables[k], k < len(self.layers)
                    rows, tree = chunks[k]
                    self._insert(con, table, columns[k], rows, int(self.offsets[k]) + 1 if level else 1,
                                 self.h.levels[k].n_triangles if level else self.h.n_points, tree)
                    if level:
                        # "The children of triangle t" is then an indexed query (the paper keeps child pointers).
                        con.execute(f'CREATE INDEX "{table}_parent_id" ON "{table}" (parent_id)')
        finally:
            con.close()

    @contextlib.contextmanager
    def _chunks(self, con, tables, columns, srs_id):
        """Per table: its rows' chunks (gpkg_rows.Bound or Copied) in order, and None or the file its
        R*tree is packed into by a worker (rtree.write_packed), there once the chunks are drawn."""
        if self.workers == 1:
            chunks = [(Bound(values, box) for values, box in self._level_rows(k, level, srs_id[k]))
                      for k, level in enumerate(self.h.levels)]
            chunks.append(Bound(values, box) for values, box in
                          point_rows(self._points(0, self.h.n_points), self.x, self.y, 0, srs_id[-1]))
            yield [(rows, None) for rows in chunks]
            return
        # Workers bind the rows into part files, copied here in order: a part is being bound while
        # the one before it is copied.
        parts = self._parts()
        paths = [[part_sibling(self.tmp, f"{table}-{j}", ".sqlite") for j in range(len(p))]
                 for table, p in zip(tables, parts)]
        trees = [part_sibling(self.tmp, f"{table}-rtree", ".pickle") for table in tables]
        creates = [create_part(con, table) for table in tables]
        node_bytes = [node_size(con, f"rtree_{table}_{GEOMETRY_COLUMN}") for table in tables]
        jobs = self._part_jobs(parts, columns, creates, srs_id, paths, node_bytes, trees)
        # A tiled run's parts are small jobs (a tile's piece, its rows loaded by the worker): the workers
        # may then bind far ahead, through the R*trees and indexes this process fills meanwhile. An
        # untiled level's jobs carry their rows, held here until sent: a few at a time.
        done = ordered_results(_run_job, jobs, self.workers, self.is_cancelled,
                               ahead=_TILED_AHEAD if self.tile_size else 2)

        def table_rows(names):
            next(done)  # the table's R*tree, its first job: ready (or nearly) when its rows are copied
            for _ in names:
                yield Copied(next(done))
        try:
            yield list(zip(map(table_rows, paths), trees))
        finally:
            done.close()  # stops the workers; then what they left is removed
            for path in itertools.chain(trees, *paths):
                try:
                    os.remove(path)
                except OSError:
                    pass

    def _parts(self):
        """Per level, then for the points, what each of the workers' parts holds: a merged level's
        tile pieces (merge.TilePiece), or the first row of a run of _PART_ROWS rows."""
        parts = [level.sources(self.dem.geotransform) if hasattr(level, "sources")
                 else range(0, level.n_triangles, _PART_ROWS) for level in self.h.levels]
        return parts + [range(0, self.h.n_points, _PART_ROWS)]

    def _part_jobs(self, parts, columns, creates, srs_id, paths, node_bytes, trees):
        """The workers' jobs, table after table in the order written, made as they are drawn: the table's
        R*tree (rtree.PackJob) first, then its PartJobs."""
        for k in self.order:
            if k == len(self.h.levels):
                yield from self._point_jobs(parts[k], columns[k], creates[k], srs_id[k], paths[k], node_bytes[k],
                                            trees[k])
                continue
            level = self.h.levels[k]
            offset, above = int(self.offsets[k]), int(self.offsets[k - 1]) if k else None
            boxes = (TileBoxes(tuple(parts[k]), level.n_triangles) if hasattr(level, "sources")
                     else Loaded(self._level_boxes(level)))
            yield PackJob(boxes, node_bytes[k], offset + 1, trees[k])
            for part, path in zip(parts[k], paths[k]):
                if hasattr(level, "sources"):  # a merged level: each tile's piece is loaded by its worker
                    yield PartJob(level_rows, part, (offset, part.start, above, srs_id[k], bool(self.tile_size)),
                                  columns[k], creates[k], path)
                    continue
                b = min(part + _PART_ROWS, level.n_triangles)
                piece = {name: getattr(level, name)[part:b] for name in LEVEL_ARRAYS}
                corners = piece["triangles"].astype(np.int64)
                piece["corners"] = np.arange(3 * (b - part)).reshape(-1, 3)
                data = (piece, self.x[corners].ravel(), self.y[corners].ravel(), self.z[corners].ravel())
                yield PartJob(level_rows, Loaded(data), (offset, part, above, srs_id[k], False), columns[k],
                              creates[k], path)

    def _point_jobs(self, parts, columns, create, srs_id, paths, node_bytes, tree):
        h = self.h
        yield PackJob(PointBoxes(h.point_row, h.point_col, self.dem.geotransform), node_bytes, 1, tree)
        for a, path in zip(parts, paths):
            b = min(a + _PART_ROWS, self.h.n_points)
            yield PartJob(point_rows, PointPart(self._points(a, b), self.dem.geotransform), (a, srs_id), columns,
                          create, path)

    def _level_boxes(self, level):
        """An untiled level's triangles' boxes as its R*tree holds them."""
        boxes = np.empty((level.n_triangles, 4), np.float32)
        for a in range(0, level.n_triangles, _PART_ROWS):
            boxes[a:a + _PART_ROWS] = rtree_box(triangle_boxes(self.x, self.y, level.triangles[a:a + _PART_ROWS]))
        return boxes

    def _points(self, a, b):
        h = self.h
        return {"row": h.point_row[a:b], "col": h.point_col[a:b], "level": h.point_level[a:b],
                "filled": h.point_filled[a:b], "z": self.z[a:b]}

    def _tick(self, rows):
        if self.is_cancelled():
            raise Cancelled()
        self.done += rows
        self.progress(min(self.done / self.total, 0.999))

    # -- OGR: file, layers, fields, SRS, empty spatial indexes, the small tables ---------

    def _create_schema(self):
        # The page size is fixed when the file is made: GDAL applies this pragma before its first table.
        # In this thread only (QGIS runs algorithms in threads), before the host's own pragmas if any.
        rows = int(self.offsets[-1]) + self.h.n_points
        pages = f"page_size={PAGE_SIZE if rows >= _LARGE_PAGES_FROM else _SMALL_PAGE_SIZE}"
        before = gdal.GetThreadLocalConfigOption(_PRAGMA_OPTION, None)
        pragmas = ",".join(filter(None, [pages, gdal.GetConfigOption(_PRAGMA_OPTION)]))
        gdal.SetThreadLocalConfigOption(_PRAGMA_OPTION, pragmas)
        try:
            ds = _ogr_call(ogr.GetDriverByName("GPKG").CreateDataSource, self.tmp)
        finally:
            gdal.SetThreadLocalConfigOption(_PRAGMA_OPTION, before)
        try:
            self._fill_schema(ds)
        finally:
            # Closed before sqlite3 opens the file, or before a failed one is removed (which
            # Windows refuses while it is open). Close() since GDAL 3.8, when layers hold
            # their dataset; before, dropping the last reference closes it.
            if hasattr(ds, "Close"):
                ds.Close()
            ds = None

    def _fill_schema(self, ds):
        h, dem = self.h, self.dem
        srs = None
        if dem.crs_wkt:
            srs = osr.SpatialReference()
            if srs.ImportFromWkt(dem.crs_wkt) != 0:
                raise InputError(f"{dem.name}: its CRS cannot be parsed, expected WKT")
        options = ["SPATIAL_INDEX=NO", f"GEOMETRY_NAME={GEOMETRY_COLUMN}", "FID=fid"]
        n = len(h.levels)
        for k, level in enumerate(h.levels, 1):
            layer = _ogr_call(ds.CreateLayer, f"level_{k}", srs, ogr.wkbPolygon25D,
                              options + [f"DESCRIPTION=level {k} of {n}: tolerance {level.tolerance:g}"])
            _add_fields(layer, self.level_fields)
        layer = _ogr_call(ds.CreateLayer, "points", srs, ogr.wkbPoint25D,
                          options + ["DESCRIPTION=points of the triangulation; level L uses pt_id 1..n_points"])
        _add_fields(layer, _POINT_FIELDS)
        # GDAL makes each spatial index (R*tree, triggers, extension row) while the
        # table is empty, which is instant; rtree.py fills it after the inserts.
        for name in self.layers + ["points"]:
            _ogr_sql(ds, f"SELECT CreateSpatialIndex('{name}', '{GEOMETRY_COLUMN}')")

        table = _ogr_call(ds.CreateLayer, "levels", None, ogr.wkbNone, ["FID=fid", "DESCRIPTION=one row per level"])
        _add_fields(table, _LEVELS_FIELDS)
        for k, level in enumerate(h.levels, 1):
            _add_row(table, dict(level=k, tolerance=float(level.tolerance), n_points=int(level.n_points),
                                 n_triangles=int(level.n_triangles), max_error=float(level.error),
                                 rmse=float(level.rmse), mean_sliver=float(level.mean_sliver),
                                 # Level 1 has no parent level: "children per parent" means nothing there.
                                 mean_children=None if k == 1 else float(level.mean_children),
                                 met=int(bool(level.met))))
        table = _ogr_call(ds.CreateLayer, "header", None, ogr.wkbNone, ["FID=fid", "DESCRIPTION=header record"])
        _add_fields(table, _HEADER_FIELDS)
        ox, oy = dem.post_xy(dem.shape[0] - 1, 0)
        z = self.z
        _add_row(table, dict(origin_x=float(ox), origin_y=float(oy), spacing_x=float(dem.spacing[0]),
                             spacing_y=float(dem.spacing[1]), rows=int(h.shape[0]), cols=int(h.shape[1]),
                             z_min=float(z.min()) if len(z) else None, z_max=float(z.max()) if len(z) else None,
                             n_levels=n, crs=dem.crs_wkt or "", method=str(h.method),
                             options=json.dumps(h.options, sort_keys=True, default=_json_default),
                             source=dem.name, band=int(dem.band), version=plugin_version(),
                             tile_size=int(self.tile_size)))
        self._write_styles(ds)

    def _write_styles(self, ds):
        rows = []
        for k, name in enumerate(self.layers + ["points"]):
            # An exact name wins over a pattern; otherwise the first pattern that matches.
            qml = self.styles.get(name)
            if qml is None:
                qml = next((q for pattern, q in self.styles.items() if fnmatch.fnmatchcase(name, pattern)), None)
            if qml and k < len(self.layers):  # a level's classes are in fractions of its tolerance
                qml = level_style(qml, self.h.levels[k].tolerance)
            if qml:
                rows.append((name, qml))
        if not rows:
            return
        table = _ogr_call(ds.CreateLayer, "layer_styles", None, ogr.wkbNone, ["FID=id"])
        for name, kind, width in _STYLE_FIELDS:
            field = ogr.FieldDefn(name, kind)
            field.SetWidth(width)
            if name == "useAsDefault":
                field.SetSubType(ogr.OFSTBoolean)
            _ogr_ok(table.CreateField(field), f"field {name}")
        now = datetime.datetime.now(datetime.timezone.utc)
        for name, qml in rows:
            feature = ogr.Feature(table.GetLayerDefn())
            for key, value in dict(f_table_catalog="", f_table_schema="", f_table_name=name,
                                   f_geometry_column=GEOMETRY_COLUMN, styleName=name, styleQML=qml,
                                   styleSLD="", useAsDefault=1, description="aht default style",
                                   owner="", ui="").items():
                feature.SetField(key, value)
            feature.SetField("update_time", now.year, now.month, now.day, now.hour, now.minute,
                             float(now.second), 100)
            _ogr_ok(table.CreateFeature(feature), "style row")

    # -- sqlite3: the bulk rows and their R*tree -----------------------------------------

    def _insert(self, con, table, columns, chunks, first_id, n, tree=None):
        """Insert the table's rows from their chunks, and fill its R*tree: from tree, the file a worker
        packed it into, or else packed here from the chunks' boxes."""
        # GDAL's triggers would run once per row (feature count) or call SQL functions
        # plain sqlite3 lacks (R*tree): drop them, do their work in bulk, put them back.
        triggers = con.execute("SELECT name, sql FROM sqlite_master WHERE type = 'trigger' AND tbl_name = ?",
                               (table,)).fetchall()
        # As the R*tree stores them: half the memory of doubles.
        boxes = np.empty((n, 4), np.float32) if tree is None else None
        extent = [np.inf, -np.inf, np.inf, -np.inf]
        con.execute("BEGIN")
        for name, _ in triggers:
            con.execute(f'DROP TRIGGER "{name}"')
        done = 0
        for chunk in chunks:
            rows, box = chunk.insert(con, table, columns)  # box: the rows' boxes, or their extent as one
            if boxes is not None:
                boxes[done:done + rows] = rtree_box(box)
            extent = widened(extent, box)
            done += rows
            self._tick(rows)
        rtree = f"rtree_{table}_{GEOMETRY_COLUMN}"
        if tree is None:
            bulk_rtree(con, rtree, first_id, boxes)
        else:
            fill(con, rtree, packed(tree))
            os.remove(tree)
        self._tick(n * _INDEX_SHARE)
        for _, trigger in triggers:
            con.execute(trigger)
        extent = (float(extent[0]), float(extent[2]), float(extent[1]), float(extent[3])) if n else (None,) * 4
        con.execute("UPDATE gpkg_ogr_contents SET feature_count = ? WHERE lower(table_name) = lower(?)", (n, table))
        con.execute("UPDATE gpkg_contents SET min_x = ?, min_y = ?, max_x = ?, max_y = ?, "
                    "last_change = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE table_name = ?", (*extent, table))
        con.execute("COMMIT")

    def _level_rows(self, k, level, srs_id):
        """(rows, boxes) per chunk of level k's triangles (k 0-based)."""
        above = int(self.offsets[k - 1]) if k else None
        start = 0
        for piece in _pieces(level):
            yield from level_rows(piece, self.x, self.y, self.z, int(self.offsets[k]), start, above, srs_id,
                                  bool(self.tile_size))
            start += len(piece["triangles"])


def _run_job(job, is_cancelled):
    """In a worker: a table's part (gpkg_rows.write_part) or R*tree (rtree.write_packed)."""
    return (write_packed if isinstance(job, PackJob) else write_part)(job, is_cancelled)


# Parts a tiled run's workers may bind ahead of the copy, per worker: on the Borneo strip's writer,
# with 2 this process waited 12 s for them, and the writer took 52.6 s, 46.1 s with 16. The parts wait on disk.
_TILED_AHEAD = 16
_PART_ROWS = 2 * CHUNK  # rows of an untiled level per worker's part: small parts share the work out evenly
_INDEX_SHARE = 0.25  # building an R*tree in bulk costs about a quarter of inserting its rows (measured)
# A large GeoPackage has 64 KiB pages (gpkg_rows.PAGE_SIZE), as the workers' part files: a sixteenth
# of the page reads and writes per row. Copying a part's rows took 0.62 us a row, 0.97 with 4 KiB pages;
# the Borneo strip's 2-worker writer 98.5-100.0 s, 113.3-117.4 s with 4 KiB pages (measured). A small
# one keeps SQLite's 4 KiB: each table and index takes a page at least (the shipped sample's file, at
# 40/20 m: 1.95 MB, 3.87 MB with 64 KiB pages).
_LARGE_PAGES_FROM = 1_000_000  # rows (triangles and points)
_SMALL_PAGE_SIZE = 4096
_PRAGMA_OPTION = "OGR_SQLITE_PRAGMA"


def _pieces(level):
    """A level's arrays in parts: a merged level's tile by tile, a Level's at once."""
    if hasattr(level, "pieces"):
        yield from level.pieces()
    else:
        yield {name: getattr(level, name) for name in LEVEL_ARRAYS}


def _default_styles():
    styles = {}
    for pattern, file in (("level_*", "level.qml"), ("points", "points.qml")):
        path = os.path.join(os.path.dirname(_PACKAGE), "resources", file)
        if os.path.isfile(path):
            with open(path, encoding="utf-8") as f:
                styles[pattern] = f.read()
    return styles


def _add_fields(layer, fields):
    for name, kind in fields:
        field = ogr.FieldDefn(name, kind)
        if name in ("tri_id", "v1", "v2", "v3", "pt_id", "level"):
            field.SetNullable(False)
        _ogr_ok(layer.CreateField(field), f"field {name}")


def _add_row(table, values):
    feature = ogr.Feature(table.GetLayerDefn())
    for key, value in values.items():
        if value is None:
            feature.SetFieldNull(key)
        else:
            feature.SetField(key, value)
    _ogr_ok(table.CreateFeature(feature), f"row of {table.GetName()}")


def _ogr_call(fn, *args):
    """GDAL returns None on failure unless the host enabled exceptions; both end here."""
    gdal.ErrorReset()
    result = fn(*args)
    if result is None:
        raise OSError(f"GDAL: {gdal.GetLastErrorMsg() or 'failed'}")
    return result


def _ogr_sql(ds, sql):
    gdal.ErrorReset()
    result = ds.ExecuteSQL(sql)
    if result is not None:
        ds.ReleaseResultSet(result)
    if gdal.GetLastErrorType() >= gdal.CE_Failure:
        raise OSError(f"GDAL: {sql}: {gdal.GetLastErrorMsg()}")


def _ogr_ok(err, what):
    if err != 0:
        raise OSError(f"GDAL: cannot write {what}: {gdal.GetLastErrorMsg() or f'error {err}'}")


def _json_default(value):
    """numpy values in Hierarchy.options become plain JSON; anything else its text."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    return str(value)


def _uri_path(path):
    from urllib.request import pathname2url
    return pathname2url(os.path.abspath(path))


# -- reading -----------------------------------------------------------------------------

def _read(con):
    header = con.execute("SELECT rows, cols, spacing_x, spacing_y, n_levels, method, options, crs "
                         "FROM header").fetchone()
    if header is None:
        raise sqlite3.DatabaseError("the header table is empty")
    rows, cols, sx, sy, n_levels, method, options, crs = header
    points = con.execute("SELECT pt_id, row, col, level, filled FROM points ORDER BY pt_id").fetchall()
    points = np.array(points, np.int64).reshape(-1, 5)
    if (points[:, 0] != np.arange(1, len(points) + 1)).any():
        raise sqlite3.DatabaseError("points.pt_id is not 1..n")
    xyz = point_xyz([b for (b,) in con.execute(f"SELECT {GEOMETRY_COLUMN} FROM points ORDER BY pt_id")])
    stats = {r[0]: r[1:] for r in con.execute(
        "SELECT level, tolerance, n_points, max_error, rmse, met, mean_children FROM levels")}
    split = "CASE split " + " ".join(f"WHEN '{name}' THEN {i}" for i, name in enumerate(SPLIT_NAMES)) + " END"
    levels, previous_ids = [], None
    for k in range(1, n_levels + 1):
        # All numeric (NULL -> 0, never a tri_id), so one float64 array takes it all exactly.
        data = con.execute(
            "SELECT tri_id, IFNULL(parent_id, 0), IFNULL(nbr1, 0), IFNULL(nbr2, 0), IFNULL(nbr3, 0), "
            f"v1, v2, v3, max_error, sliver, {split} FROM level_{k} ORDER BY tri_id").fetchall()
        data = np.array(data, np.float64).reshape(-1, 11)
        if np.isnan(data[:, 10]).any():
            raise sqlite3.DatabaseError(f"level_{k}.split: expected one of {SPLIT_NAMES}")
        ids = data[:, 0].astype(np.int64)
        tolerance, n_points, error, rmse, met, mean_children = stats[k]
        levels.append(Level(
            tolerance=tolerance,
            triangles=(data[:, 5:8].astype(np.int64) - 1).astype(np.int32),
            parent=(_index_of(data[:, 1].astype(np.int64), previous_ids) if k > 1
                    else np.full(len(data), -1, np.int32)),
            neighbours=_index_of(data[:, 2:5].astype(np.int64), ids),
            max_error=data[:, 8].copy(), split=data[:, 10].astype(np.int8), sliver=data[:, 9].copy(),
            n_points=n_points, error=error, rmse=rmse, met=bool(met),
            mean_children=float("nan") if mean_children is None else mean_children,
            passes=0, created=0))
        previous_ids = ids
    return Hierarchy(shape=(rows, cols), spacing=(sx, sy), point_row=points[:, 1].astype(np.int32),
                     point_col=points[:, 2].astype(np.int32), point_z=xyz[:, 2].copy(),
                     point_level=points[:, 3].astype(np.int16), point_filled=points[:, 4].astype(bool),
                     levels=tuple(levels), method=method, options=json.loads(options or "{}")), xyz, crs or ""


def _index_of(ids, level_ids):
    """tri_ids (0 = NULL) -> 0-based indices into the level holding `level_ids` (sorted); NULL -> -1."""
    if len(level_ids) and level_ids[-1] - level_ids[0] == len(level_ids) - 1:
        at = ids - level_ids[0]  # consecutive, as written
    else:
        at = np.searchsorted(level_ids, ids)
    inside = (at >= 0) & (at < len(level_ids))
    found = inside & (level_ids[np.where(inside, at, 0)] == ids) if len(level_ids) else inside
    if ((ids > 0) & ~found).any():
        raise sqlite3.DatabaseError("a parent_id or nbr refers to no triangle of its level")
    return np.where(found, at, -1).astype(np.int32)


def point_xyz(blobs):
    """(n, 3) x, y, z of GeoPackage POINT Z blobs, whatever their envelope and byte order."""
    if blobs and all(len(b) == len(blobs[0]) and b[3] == blobs[0][3] for b in blobs):
        at = 8 + (0, 32, 48, 48, 64)[(blobs[0][3] >> 1) & 7]  # one layout, as written: read them all at once
        order = "<" if blobs[0][at] == 1 else ">"
        return np.frombuffer(b"".join(blobs), np.uint8).reshape(len(blobs), -1)[:, at + 5:at + 29] \
            .copy().view(order + "f8").astype(np.float64)
    xyz = np.empty((len(blobs), 3))
    for i, blob in enumerate(blobs):
        at = 8 + (0, 32, 48, 48, 64)[(blob[3] >> 1) & 7]
        xyz[i] = np.frombuffer(blob, ("<" if blob[at] == 1 else ">") + "f8", 3, at + 5)
    return xyz
