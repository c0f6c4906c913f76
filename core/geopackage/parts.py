# SPDX-License-Identifier: GPL-2.0-or-later
"""The GeoPackage's rows, built from numpy arrays and bound into SQLite.

Binding a row's values from Python is most of a write. With worker processes, each
binds a part of a table (a tile's triangles of one level, or a run of rows) into a part
file of its own, and the writer copies it into the GeoPackage with one INSERT ... SELECT,
which SQLite runs about ten times faster than Python binds the same rows.
"""
import itertools
import math
import os
import sqlite3
from dataclasses import dataclass

import numpy as np

from ..dem import post_xy
from ..errors import Cancelled
from ..hierarchy import SPLIT_NAMES

CHUNK = 50_000  # rows built at a time: bounds memory, and how often is_cancelled() is asked
# Rows per INSERT: binding a row's values from Python costs more than SQLite storing it, and one
# statement of many rows pays the per-statement part once (1.5x faster than executemany, measured).
# 64 rows of at most 13 bound values stay under the 999 variables the oldest SQLite builds allow.
ROWS_PER_INSERT = 64
_PART_CHUNK = 10_000  # a writer's worker builds fewer rows at a time: it is one of several processes
PAGE_SIZE = 65536  # bytes per SQLite page of the part files, and of a large GeoPackage (schema.py)
GEOMETRY_COLUMN = "geom"

# GeoPackage geometry blobs: 8-byte GP header (little endian, flags 0x01 = no envelope),
# then ISO WKB. Packed (numpy's default), so one record is one blob. No envelope: the spec
# makes it optional, GDAL and QGIS take a layer's extent from gpkg_contents and each feature's
# box from the R*tree or the WKB, and 32 bytes of 149 per triangle is a fifth of the file.
_WKB_TRIANGLE = np.dtype([("order", "u1"), ("type", "<u4"), ("rings", "<u4"), ("count", "<u4"),
                          ("xyz", "<f8", (4, 3))])
_TRIANGLE = np.dtype([("gp", "S2"), ("version", "u1"), ("flags", "u1"), ("srs_id", "<i4"),
                      ("wkb", _WKB_TRIANGLE)])
_POINT = np.dtype([("gp", "S2"), ("version", "u1"), ("flags", "u1"), ("srs_id", "<i4"),
                   ("order", "u1"), ("type", "<u4"), ("xyz", "<f8", 3)])
_WKB_POLYGON_Z, _WKB_POINT_Z = 1003, 1001


def level_rows(piece, x, y, z, level_offset, start, above, srs_id, tiled, chunk=CHUNK):
    """(values, boxes) per chunk of the rows start, start + 1, ... of a level (values: bind_rows's);
    boxes: minx, maxx, miny, maxy.

    piece: triangles (point ids), parent (index in the level above), neighbours (index in this
    level, -1: none), max_error, sliver, split, and tile when tiled; corners, when there, index
    x, y, z in place of triangles. A level's tri_ids are level_offset + index + 1; above: the level
    above's offset, None for level 1 (no parents)."""
    names = np.array(SPLIT_NAMES, dtype=object)
    corners = piece.get("corners", piece["triangles"])
    n = len(piece["triangles"])
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        c = np.asarray(corners[a:b], np.int64)
        box = triangle_boxes(x, y, c)
        blobs = _triangle_blobs(x[c], y[c], z[c], srs_id)
        ids = np.arange(level_offset + start + a + 1, level_offset + start + b + 1).tolist()
        parent = [None] * (b - a) if above is None else _ids(piece["parent"][a:b], above)
        nbr = np.asarray(piece["neighbours"][a:b])
        v = (np.asarray(piece["triangles"][a:b], np.int64) + 1).T.tolist()
        values = [ids, blobs, parent, _ids(nbr[:, 0], level_offset), _ids(nbr[:, 1], level_offset),
                  _ids(nbr[:, 2], level_offset), v[0], v[1], v[2],
                  np.asarray(piece["max_error"][a:b], np.float64).tolist(),
                  np.asarray(piece["sliver"][a:b], np.float64).tolist(),
                  names[np.asarray(piece["split"][a:b], np.intp)].tolist()]
        if tiled:
            tile = np.asarray(piece["tile"][a:b])
            # A tile's piece is one tile: a value written into the statement, not bound once per row.
            values.append(int(tile[0]) if len(tile) and (tile == tile[0]).all() else tile.tolist())
        yield values, box


def triangle_boxes(x, y, corners):
    """(n, 4) boxes minx, maxx, miny, maxy of the triangles whose (n, 3) corners index x and y."""
    c = np.asarray(corners, np.int64)
    box = np.empty((len(c), 4))
    for j, v in ((0, x), (2, y)):
        # Corner by corner: a reduction along an axis of three is several times slower (measured).
        a, b, d = v[c[:, 0]], v[c[:, 1]], v[c[:, 2]]
        box[:, j] = np.minimum(np.minimum(a, b), d)
        box[:, j + 1] = np.maximum(np.maximum(a, b), d)
    return box


def point_rows(points, x, y, start, srs_id, chunk=CHUNK):
    """(values, boxes) per chunk of the points start + 1, start + 2, ... (values: bind_rows's): points
    holds row, col, level, filled and z, x and y their coordinates."""
    n = len(x)
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        record = np.zeros(b - a, _POINT)
        record["gp"], record["flags"], record["srs_id"] = b"GP", 0x01, srs_id
        record["order"], record["type"] = 1, _WKB_POINT_Z
        record["xyz"] = np.stack([x[a:b], y[a:b], points["z"][a:b]], axis=1)
        ids = np.arange(start + a + 1, start + b + 1).tolist()
        values = [ids, split_records(record), points["row"][a:b].tolist(), points["col"][a:b].tolist(),
                  points["level"][a:b].tolist(), np.asarray(points["filled"][a:b]).astype(np.int8).tolist(),
                  np.asarray(points["z"][a:b], np.float64).tolist()]
        yield values, np.stack([x[a:b], x[a:b], y[a:b], y[a:b]], axis=1)


def bind_rows(con, table, columns, values, n):
    """Insert n rows into `table`: values holds, per column, a list of n values or one int for every
    row; first the fid, then the geometry, then the columns' but the first (an id: the fid again)."""
    # Binding a value from Python is what costs: the id takes the fid's parameter (numbered
    # parameters), and a column of one value is written into the statement.
    bound = [v for v in values if isinstance(v, list)]
    width = len(bound)
    number = itertools.count(1)
    cells = [next(number) if isinstance(v, list) else str(int(v)) for v in values]
    cells.insert(2, cells[0])

    def many(k):
        return ", ".join("(" + ", ".join(f"?{r * width + c}" if isinstance(c, int) else c for c in cells) + ")"
                         for r in range(k))
    flat = [None] * (n * width)
    for k, v in enumerate(bound):
        flat[k::width] = v  # a list of other than n values is refused here
    sql = f'INSERT INTO "{table}" (fid, {GEOMETRY_COLUMN}, {", ".join(columns)}) VALUES '
    whole = n // ROWS_PER_INSERT * ROWS_PER_INSERT * width
    step = ROWS_PER_INSERT * width
    con.executemany(sql + many(ROWS_PER_INSERT), (flat[i:i + step] for i in range(0, whole, step)))
    if whole < len(flat):
        con.execute(sql + many((len(flat) - whole) // width), flat[whole:])


@dataclass(frozen=True)
class Bound:
    """Rows bound here, in the writer's process."""

    values: object
    box: np.ndarray

    def insert(self, con, table, columns):
        """Insert the rows: (their number, their boxes)."""
        bind_rows(con, table, columns, self.values, len(self.box))
        return len(self.box), self.box


@dataclass(frozen=True)
class Copied:
    """Rows a worker bound into the part file at `path` (write_part; a RunDirectory's path() in this
    process): copied, then the file removed. check(): raises unless the file attached is the run's own
    (RunDirectory.check_open)."""

    path: str
    check: object = None

    def insert(self, con, table, columns):
        """Copy the rows: (their number, their extent as one box)."""
        con.execute("COMMIT")  # SQLite refuses ATTACH inside a transaction
        con.execute("ATTACH DATABASE ? AS part", (self.path,))
        try:
            if self.check is not None:
                self.check()
            # The very statement SQLite copies as stored records, without decoding them: the part's
            # table is the target's (create_part), no column list, no ORDER BY (it goes in fid order).
            con.execute(f'INSERT INTO "{table}" SELECT * FROM part.rows')
            rows, *extent = con.execute("SELECT * FROM part.extent").fetchone()
        finally:
            con.execute("DETACH DATABASE part")
        con.execute("BEGIN")
        os.remove(self.path)
        return rows, np.array([extent] if rows else np.zeros((0, 4)), np.float64)


def create_part(con, table):
    """The CREATE TABLE of a part table `rows` with the columns, types and constraints of `table`."""
    (sql,) = con.execute("SELECT sql FROM sqlite_master WHERE type = 'table' AND name = ?", (table,)).fetchone()
    head = f'CREATE TABLE "{table}"'
    if not sql.startswith(head):
        raise ValueError(f"{table}: expected its CREATE TABLE to start with {head}, got {sql[:60]!r}")
    return "CREATE TABLE rows" + sql[len(head):]


@dataclass(frozen=True)
class PartJob:
    """What a worker binds into its part file: the chunks of rows(*source(), *args).

    rows: level_rows or point_rows; source() gives their data (loaded in the worker: a tile's
    from its file, merge.TilePiece), args the numbers after it."""

    rows: object
    source: object
    args: tuple
    columns: tuple
    create: str         # the target table's CREATE TABLE, for a part table of the same columns
    path: object        # safe_output.RunFile: the part file, in the run's directory


def write_part(job, is_cancelled):
    """In a worker: bind the job's rows into a new SQLite file job.path (made here, in the run's
    directory, checked to be the run's), with their number and extent; returns job.path."""
    with job.path.reached() as run:
        con = sqlite3.connect(run.reserve(job.path.name), isolation_level=None)
        try:
            con.execute(f"PRAGMA page_size = {PAGE_SIZE}")  # before any table, which fixes it
            con.execute("PRAGMA journal_mode = OFF")  # a scratch file, removed on any failure
            con.execute("PRAGMA synchronous = OFF")
            con.execute(job.create)
            con.execute("CREATE TABLE extent (rows INTEGER, minx REAL, maxx REAL, miny REAL, maxy REAL)")
            con.execute("BEGIN")
            n, extent = 0, [math.inf, -math.inf, math.inf, -math.inf]
            for values, box in job.rows(*job.source(), *job.args, chunk=_PART_CHUNK):
                if is_cancelled():
                    raise Cancelled()
                bind_rows(con, "rows", job.columns, values, len(box))
                extent = widened(extent, box)  # the writer needs only this: the R*tree is packed from boxes of its own
                n += len(box)
            con.execute("INSERT INTO extent VALUES (?, ?, ?, ?, ?)", (n, *map(float, extent)))
            con.execute("COMMIT")
            run.check_open(job.path.name)  # SQLite opened it by its path: this very file
        except BaseException:
            con.close()
            run.remove(job.path.name)
            raise
        con.close()
    return job.path


def widened(extent, boxes):
    """The extent [minx, maxx, miny, maxy] grown to hold the (n, 4) boxes."""
    if not len(boxes):
        return extent
    return [min(extent[0], boxes[:, 0].min()), max(extent[1], boxes[:, 1].max()),
            min(extent[2], boxes[:, 2].min()), max(extent[3], boxes[:, 3].max())]


@dataclass(frozen=True)
class PointPart:
    """A run of points (row, col, level, filled, z) whose coordinates are made where they are written:
    what travels is half as much (a worker's jobs wait in a queue, up to 32 of them)."""

    points: dict
    geotransform: tuple

    def __call__(self):
        return (self.points, *post_xy(self.geotransform, self.points["row"], self.points["col"]))


@dataclass(frozen=True)
class Loaded:
    """A source whose data travels with the job (an untiled level's rows, a run of points)."""

    data: tuple

    def __call__(self):
        return self.data


def triangle_wkb(x, y, z):
    """ISO WKB POLYGON Z of triangles from (n, 3) vertex coordinates, one bytes object each."""
    record = np.zeros(len(x), _WKB_TRIANGLE)
    _fill_wkb(record, x, y, z)
    return split_records(record)


def _triangle_blobs(x, y, z, srs_id):
    """GeoPackage blobs of POLYGON Z triangles from (n, 3) vertex coordinates."""
    record = np.zeros(len(x), _TRIANGLE)
    record["gp"], record["flags"], record["srs_id"] = b"GP", 0x01, srs_id
    _fill_wkb(record["wkb"], x, y, z)
    return split_records(record)


def _fill_wkb(wkb, x, y, z):
    wkb["order"], wkb["type"], wkb["rings"], wkb["count"] = 1, _WKB_POLYGON_Z, 1, 4
    xyz = wkb["xyz"]
    xyz[:, :3, 0], xyz[:, :3, 1], xyz[:, :3, 2] = x, y, z
    xyz[:, 3] = xyz[:, 0]  # the ring is closed


def split_records(record):
    """One bytes object per record."""
    data, size = record.tobytes(), record.dtype.itemsize
    return [data[i:i + size] for i in range(0, len(data), size)]


def _ids(index, offset):
    """0-based indices into a level whose first tri_id is offset + 1; -1 -> NULL."""
    index = np.asarray(index, np.int64)
    ids = (index + (offset + 1)).tolist()
    for i in np.flatnonzero(index < 0).tolist():  # few: the border's neighbours, level 1's parents
        ids[i] = None
    return ids
