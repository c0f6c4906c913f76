# SPDX-License-Identifier: GPL-2.0-or-later
"""A window of one level of an aht GeoPackage, read through the level's R*tree: the triangles whose
boxes meet a box, and the points they use, without reading the rest of the file (the terrain export's
workers each read their own rectangle this way).

What is read is checked as reader.py checks the whole file: integers where integers belong,
references within their ranges, the R*tree the table GeoPackage defines. That the R*tree misses no
triangle is the caller's to check (tools/terrain.py: each triangle is found by the window that owns it).
"""
import json
import re

import numpy as np

from ..errors import InputError
from .parts import GEOMETRY_COLUMN
from .reader import point_xyz, real_tables

_RTREE = re.compile(r'CREATE VIRTUAL TABLE "?(\w+)"? USING rtree\s*\(\s*id\s*,\s*minx\s*,\s*maxx\s*,\s*miny\s*,'
                    r'\s*maxy\s*\)', re.IGNORECASE)
_MMAP = 2 ** 31 - 2 ** 16  # bytes: SQLite's largest by default


def prepare(con):
    """A connection made for windows: the file mapped in memory, so that reading rows here and there
    is not a system call per page."""
    con.execute(f"PRAGMA mmap_size = {_MMAP}")


def rtree_name(con, table):
    """The name of `table`'s R*tree, once checked to be an R*tree of the GeoPackage kind over a real
    table: InputError otherwise."""
    name = f"rtree_{table}_{GEOMETRY_COLUMN}"
    if table not in real_tables(con):
        raise InputError(f"{table}: expected a table, got none or a view")
    row = con.execute("SELECT sql FROM sqlite_master WHERE name = ?", (name,)).fetchone()
    match = _RTREE.fullmatch((row[0] or "").strip()) if row else None
    if match is None or match.group(1) != name:
        raise InputError(f"{name}: expected the GeoPackage R*tree of {table} (its spatial index), got "
                         f"{'none' if row is None else repr((row[0] or '')[:60])}")
    return name


def level_extent(con, k, n_triangles):
    """(minx, maxx, miny, maxy) of level k's boxes in the R*tree (rounded outwards: the R*tree holds
    32-bit floats), and the widest and tallest box; InputError unless it holds n_triangles boxes."""
    name = rtree_name(con, f"level_{k}")
    count, *extent = con.execute(f'SELECT count(*), min(minx), max(maxx), min(miny), max(maxy), '
                                 f'max(maxx - minx), max(maxy - miny) FROM "{name}"').fetchone()
    if count != n_triangles:
        raise InputError(f"{name}: expected a box for each of level {k}'s {n_triangles} triangles, got {count}")
    if not all(isinstance(v, (int, float)) and np.isfinite(v) for v in extent):
        raise InputError(f"{name}: expected finite boxes, got {extent}")
    return tuple(float(v) for v in extent[:4]), (float(extent[4]), float(extent[5]))


def triangle_ids(con, k, n_triangles, boxes):
    """The fids, ascending, of level k's triangles whose R*tree boxes meet any of `boxes`, each
    (minx, maxx, miny, maxy)."""
    name = rtree_name(con, f"level_{k}")
    found = set()
    for box in boxes:
        rows = con.execute(f'SELECT id FROM "{name}" WHERE maxx >= ? AND minx <= ? AND maxy >= ? AND miny <= ? '
                           'LIMIT ?', (*map(float, box), n_triangles + 1)).fetchall()
        found.update(i for i, in rows)
        if len(found) > n_triangles:
            raise InputError(f"{name}: expected {n_triangles} boxes, got more")
    return np.array(sorted(found), np.int64)


def triangles(con, k, first, n_triangles, n_points, fids):
    """(level indexes 0..n_triangles-1 in the level's order, (m, 3) corners as point indexes from 0,
    (m, 3) neighbours as level indexes, -1 on the border) of level k's triangles (tri_id first..) of
    the fids `fids` (ascending, from triangle_ids)."""
    # By fid in order: the rows are read page after page, not in the R*tree's order (3 times faster).
    rows = con.execute(f'SELECT fid, tri_id, v1, v2, v3, nbr1, nbr2, nbr3 FROM "level_{k}" WHERE fid IN '
                       '(SELECT value FROM json_each(?)) ORDER BY fid', (json.dumps(fids.tolist()),)).fetchall()
    if len(rows) != len(fids):
        raise InputError(f"rtree_level_{k}_{GEOMETRY_COLUMN}: expected the fids of level_{k}'s rows, got "
                         f"{len(fids) - len(rows)} that are none")
    try:
        # NULL, a neighbour's on the border, becomes NaN; text or a blob raises.
        data = np.array(rows, np.float64).reshape(-1, 8)
    except (TypeError, ValueError):
        bad = next(v for row in rows for v in row if v is not None and not isinstance(v, (int, float)))
        raise InputError(f"level_{k}: expected integers in tri_id, v1..v3 and nbr1..nbr3, got {bad!r}") from None
    data[:, 5:] = np.nan_to_num(data[:, 5:], nan=0.0)
    last = first + n_triangles - 1
    checks = ((1, 2, first, last, "tri_id", f"{first}..{last}, its fid"),
              (2, 5, 1, n_points, "v1..v3", f"the points of the level, 1..{n_points}"),
              (5, 8, first, last, "nbr1..nbr3", f"the triangles of level {k}, {first}..{last} or NULL"))
    for lo_col, hi_col, lo, hi, what, expected in checks:
        values = data[:, lo_col:hi_col]
        bad = ~((values >= lo) & (values <= hi) & (values == np.floor(values)))
        if what == "nbr1..nbr3":
            bad &= values != 0
        if what == "tri_id":
            bad |= values != data[:, :1]
        if bad.any():
            raise InputError(f"level_{k}.{what}: expected {expected}, got {values[bad][0]:.17g}")
    ids = data[:, 1].astype(np.int64) - first
    neighbours = np.where(data[:, 5:] > 0, data[:, 5:] - first, -1).astype(np.int64)
    return ids, data[:, 2:5].astype(np.int64) - 1, neighbours


def points(con, ids):
    """(len(ids), 3) x, y, z of the points of indexes `ids` (from 0; unique, ascending), read by their fid
    (pt_id = fid, as written)."""
    ids = np.asarray(ids, np.int64)
    if "points" not in real_tables(con):  # a view may run any query, without end
        raise InputError("points: expected a table, got none or a view")
    rows = con.execute(f'SELECT fid, pt_id, "{GEOMETRY_COLUMN}" FROM points WHERE fid IN '
                       '(SELECT value FROM json_each(?)) ORDER BY fid LIMIT ?',
                       (json.dumps((ids + 1).tolist()), len(ids) + 1)).fetchall()
    found = np.array([row[0] for row in rows], np.int64)
    if len(found) != len(ids) or (found != ids + 1).any():
        missing = np.setdiff1d(ids + 1, found)
        raise InputError(f"points: expected a row of fid {missing[0] if len(missing) else ids[0] + 1} "
                         "(a corner of a triangle), got none")
    if any(row[1] != row[0] for row in rows):
        bad = next(row for row in rows if row[1] != row[0])
        raise InputError(f"points.pt_id of fid {bad[0]}: expected {bad[0]}, got {bad[1]!r}")
    bad = next((row for row in rows if not isinstance(row[2], bytes)), None)
    if bad is not None:
        shown = "NULL" if bad[2] is None else repr(bad[2])
        raise InputError(f"points.{GEOMETRY_COLUMN} of fid {bad[0]}: expected a geometry blob, got {shown}")
    return point_xyz([row[2] for row in rows])
