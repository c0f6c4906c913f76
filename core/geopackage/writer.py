# SPDX-License-Identifier: GPL-2.0-or-later
"""Write a Hierarchy as one GeoPackage.

OGR creates the file, its layers, fields, SRS, empty spatial indexes and the
small tables (schema.py); the triangles and points are then bulk-inserted with sqlite3
from geometry blobs built by numpy (parts.py: every triangle has the same
byte layout), and each R*tree is packed in bulk instead of row by row (rtree.py). About 14x
faster than feeding OGR one feature at a time (bench/bench_writer.py, N44W072).
With workers, other processes bind the rows into part files that this one copies.

The file is written in the run's private directory beside the target, with the workers'
part files, and moved onto it only when complete (safe_output.py), so a failure, a cancel
or a full disk never leaves a partial file and never damages an existing one.
"""
import contextlib
import functools
import os
import sqlite3

import numpy as np
from osgeo import gdal

from ..errors import Cancelled
from ..hierarchy import LEVEL_ARRAYS, check_hierarchy
from ..parallel.pool import ordered_results
from ..safe_output import check_output_path, run_directory, written_atomically
from .parts import (CHUNK, GEOMETRY_COLUMN, Bound, Copied, Loaded, PartJob, PointPart, create_part, level_rows,
                    point_rows, triangle_boxes, widened, write_part)
from .rtree import PackJob, PointBoxes, TileBoxes, bulk_rtree, fill, node_size, packed, rtree_box, write_packed
from .schema import POINT_COLUMNS, create_schema, default_styles, level_columns, level_tables


def write_geopackage(path, hierarchy, dem, *, progress=None, is_cancelled=None, log=None, styles=None,
                     workers=1, run=None):
    """Write `hierarchy` (built on `dem`) to the GeoPackage `path`, replacing any file there.

    styles: {layer-name pattern: QML text}, e.g. {"level_*": qml}; None uses
    resources/level.qml and resources/points.qml when they exist, {} writes none.
    workers: processes that bind the rows (parts.py; 1: this one, 0: one per core).
    run: the run's directory beside `path` (safe_output.RunDirectory) for the part files; None: one
    of the write's own.
    """
    progress = progress or (lambda fraction: None)
    is_cancelled = is_cancelled or (lambda: False)
    log = log or (lambda message: None)
    target = os.path.abspath(os.fspath(path))
    check_output_path(target)
    if not hierarchy.is_merged:  # a merged one is checked as its tiles are merged
        check_hierarchy(hierarchy, dem)
    styles = default_styles() if styles is None else dict(styles)
    with contextlib.ExitStack() as stack:
        if run is None:
            run = stack.enter_context(run_directory(os.path.dirname(target), log))
        with written_atomically(target, log, run) as part:
            if is_cancelled():
                raise Cancelled()
            _Writer(part, run, hierarchy, dem, styles, progress, is_cancelled, workers or os.cpu_count() or 1).run()
    progress(1.0)


class _Writer:
    def __init__(self, tmp, run, hierarchy, dem, styles, progress, is_cancelled, workers):
        self.tmp, self.directory, self.h, self.dem, self.styles = tmp, run, hierarchy, dem, styles
        self.progress, self.is_cancelled, self.workers = progress, is_cancelled, workers
        self.layers = level_tables(len(hierarchy.levels))
        # The tables in the order they are written (by their index in layers + ["points"]): the points,
        # then the levels from the finest. The last is then the smallest: with workers, what this process
        # does alone after their last part (its R*tree and index) is short: on the Borneo strip, with the
        # points last, their copy and R*tree after the finest level's R*tree and index took 13 s.
        self.order = [len(self.layers)] + list(range(len(self.layers) - 1, -1, -1))
        self.tile_size = hierarchy.tile_size if hierarchy.is_merged else 0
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
        create_schema(self.tmp, self.h, self.dem, self.styles, self.tile_size)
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
            columns = [level_columns(bool(self.tile_size))] * len(self.layers) + [POINT_COLUMNS]
            with self._chunks(con, tables, columns, srs_id) as chunks:
                for k in self.order:
                    table, level = tables[k], k < len(self.layers)
                    rows, tree = chunks[k]
                    self._insert(con, table, columns[k], rows, int(self.offsets[k]) + 1 if level else 1,
                                 self.h.levels[k].n_triangles if level else self.h.n_points, tree)
                    if level:
                        # "The children of triangle t" is then an indexed query (the paper keeps child pointers).
                        con.execute(f'CREATE INDEX "{table}_parent_id" ON "{table}" (parent_id)')
            self.directory.check_open(os.path.basename(self.tmp))  # opened by its path: this very file
        finally:
            con.close()

    @contextlib.contextmanager
    def _chunks(self, con, tables, columns, srs_id):
        """Per table: its rows' chunks (parts.Bound or Copied) in order, and None or the name of the file
        (in the run's directory) its R*tree is packed into by a worker (rtree.write_packed), there once
        the chunks are drawn."""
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
        paths = [[self.directory.file(f"{table}-{j}.sqlite") for j in range(len(p))] for table, p in zip(tables, parts)]
        trees = [self.directory.file(f"{table}-rtree.npy") for table in tables]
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
                name = next(done).name
                yield Copied(self.directory.path(name), functools.partial(self.directory.check_open, name))
        try:
            yield list(zip(map(table_rows, paths), (tree.name for tree in trees)))
        finally:
            done.close()  # stops the workers; then what they left is removed
            for part in trees + [path for table in paths for path in table]:
                self.directory.remove(part.name)

    def _parts(self):
        """Per level, then for the points, what each of the workers' parts holds: a merged level's
        tile pieces (merge.TilePiece), or the first row of a run of PART_ROWS rows."""
        parts = [level.sources(self.dem.geotransform) if level.is_merged
                 else range(0, level.n_triangles, PART_ROWS) for level in self.h.levels]
        return parts + [range(0, self.h.n_points, PART_ROWS)]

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
            boxes = (TileBoxes(tuple(parts[k]), level.n_triangles) if level.is_merged
                     else Loaded(self._level_boxes(level)))
            yield PackJob(boxes, node_bytes[k], offset + 1, trees[k])
            for part, path in zip(parts[k], paths[k]):
                if level.is_merged:  # a merged level: each tile's piece is loaded by its worker
                    yield PartJob(level_rows, part, (offset, part.start, above, srs_id[k], bool(self.tile_size)),
                                  columns[k], creates[k], path)
                    continue
                b = min(part + PART_ROWS, level.n_triangles)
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
            b = min(a + PART_ROWS, self.h.n_points)
            yield PartJob(point_rows, PointPart(self._points(a, b), self.dem.geotransform), (a, srs_id), columns,
                          create, path)

    def _level_boxes(self, level):
        """An untiled level's triangles' boxes as its R*tree holds them."""
        boxes = np.empty((level.n_triangles, 4), np.float32)
        for a in range(0, level.n_triangles, PART_ROWS):
            boxes[a:a + PART_ROWS] = rtree_box(triangle_boxes(self.x, self.y, level.triangles[a:a + PART_ROWS]))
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

    def _insert(self, con, table, columns, chunks, first_id, n, tree=None):
        """Insert the table's rows from their chunks, and fill its R*tree: from tree, the file (in the run's
        directory) a worker packed it into, or else packed here from the chunks' boxes."""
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
            with self.directory.open(tree) as f:
                fill(con, rtree, packed(f))
            self.directory.remove(tree)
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
    """In a worker: a table's part (parts.write_part) or R*tree (rtree.write_packed)."""
    return (write_packed if isinstance(job, PackJob) else write_part)(job, is_cancelled)


# Parts a tiled run's workers may bind ahead of the copy, per worker: on the Borneo strip's writer,
# with 2 this process waited 12 s for them, and the writer took 52.6 s, 46.1 s with 16. The parts wait on disk.
_TILED_AHEAD = 16
PART_ROWS = 2 * CHUNK  # rows of an untiled level per worker's part: small parts share the work out evenly
_INDEX_SHARE = 0.25  # building an R*tree in bulk costs about a quarter of inserting its rows (measured)


def _pieces(level):
    """A level's arrays in parts: a merged level's tile by tile, a Level's at once."""
    if level.is_merged:
        yield from level.pieces()
    else:
        yield {name: getattr(level, name) for name in LEVEL_ARRAYS}
