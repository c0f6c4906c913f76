# SPDX-License-Identifier: GPL-2.0-or-later
"""A GeoPackage written by writer.py read back into a Hierarchy, with its points' coordinates.

Plain sqlite3 on the file opened read-only: reading needs no OGR.
"""
import contextlib
import json
import os
import sqlite3

import numpy as np

from ..errors import InputError
from ..hierarchy import SPLIT_NAMES, Hierarchy, Level, check_consistent, check_structure
from .parts import GEOMETRY_COLUMN


def read_geopackage(path):
    """Read a file written by write_geopackage back into a Hierarchy.

    Level.passes, Level.created and Hierarchy.initial_triangles are not stored:
    they come back as 0.
    """
    return read_with_points(path)[0]


def read_with_points(path):
    """(Hierarchy, (n, 3) x, y, z of its points, the header's CRS WKT) of a file written by
    write_geopackage."""
    with connected(path) as con:
        return _read(con)


@contextlib.contextmanager
def connected(path):
    """The file opened read-only; what is wrong in it an InputError that names it."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file: expected a GeoPackage written by aht")
    con = sqlite3.connect(f"file:{_uri_path(path)}?mode=ro", uri=True)
    try:
        yield con
    except InputError as e:  # the file is aht's, but a value in it is wrong
        raise InputError(f"{path}: {e}") from None
    except sqlite3.DatabaseError as e:
        raise InputError(f"{path}: expected a GeoPackage written by aht, cannot read it ({e})") from None
    finally:
        con.close()


def _uri_path(path):
    from urllib.request import pathname2url
    return pathname2url(os.path.abspath(path))


# The values a reader takes from each table, with what each must be: "int" an integer, "real" a finite
# number, "text" and "blob" themselves; "?" after it: NULL is allowed too.
_HEADER = {"rows": "int", "cols": "int", "spacing_x": "real", "spacing_y": "real", "n_levels": "int",
           "method": "text", "options": "text?", "crs": "text?"}
_LEVELS = {"level": "int", "tolerance": "real", "n_points": "int", "n_triangles": "int", "max_error": "real",
           "rmse": "real", "met": "int", "mean_children": "real?"}
_POINTS = {"pt_id": "int", "row": "int", "col": "int", "level": "int", "filled": "int", "z": "real",
           GEOMETRY_COLUMN: "blob"}
_TRIANGLES = {"tri_id": "int", "parent_id": "int?", "nbr1": "int?", "nbr2": "int?", "nbr3": "int?", "v1": "int",
              "v2": "int", "v3": "int", "max_error": "real", "sliver": "real", "split": "text"}
_SQL_KINDS = {"int": "typeof({0}) = 'integer'",
              "real": "typeof({0}) IN ('integer', 'real') AND abs({0}) <= 1.7976931348623157e308",
              "text": "typeof({0}) = 'text'", "blob": "typeof({0}) = 'blob'"}
_NAMES = {"int": "an integer", "real": "a finite number", "text": "text", "blob": "a geometry blob"}
_LARGEST = 2 ** 31 - 1  # rows, columns and counts are int32 in the Hierarchy


def real_tables(con):
    """{name: CREATE statement} of the file's real tables: a view (which may run any query, without end)
    or a virtual table is no table aht wrote."""
    return {name: sql for name, sql in con.execute("SELECT name, sql FROM sqlite_master WHERE type = 'table'")
            if not (sql or "").upper().startswith("CREATE VIRTUAL")}


def _rows(con, tables, table, columns, count, what):
    """The rows of `table` (columns: _HEADER and the like), in fid order, each value of the kind its
    column must hold; exactly `count` of them, never more read: InputError otherwise."""
    if table not in tables:
        kind = con.execute("SELECT type FROM sqlite_master WHERE name = ?", (table,)).fetchone()
        if kind is None:  # another file: not aht's at all
            raise sqlite3.DatabaseError(f"no such table: {table}")
        raise InputError(f"{table}: expected a table, got a {'virtual table' if kind[0] == 'table' else kind[0]}")
    names = ", ".join(f'"{c}"' for c in columns)
    try:
        rows = con.execute(f'SELECT {names} FROM "{table}" ORDER BY fid LIMIT ?', (count + 1,)).fetchall()
    except sqlite3.OperationalError as e:  # a column or the fid missing
        raise InputError(f"{table}: expected the columns {', '.join(columns)} of aht, cannot read them ({e})") \
            from None
    if len(rows) != count:
        raise InputError(f"{table}: expected {what}, got {'more' if len(rows) > count else len(rows)}")
    tests = " OR ".join(f"NOT ({_SQL_KINDS[kind.rstrip('?')].format(f'c{i}')}"
                        + (f" OR c{i} IS NULL)" if kind.endswith("?") else ")")
                        for i, kind in enumerate(columns.values()))
    aliased = ", ".join(f'"{c}" AS c{i}' for i, c in enumerate(columns))
    bad = con.execute(f'SELECT {", ".join(f"c{i}" for i in range(len(columns)))} FROM '
                      f'(SELECT {aliased} FROM "{table}" ORDER BY fid LIMIT ?) WHERE {tests} LIMIT 1',
                      (count,)).fetchone()
    if bad is not None:
        for value, (column, kind) in zip(bad, columns.items()):
            if not _is_kind(value, kind):
                shown = f"{len(value)} bytes" if isinstance(value, bytes) else repr(value)
                raise InputError(f"{table}.{column}: expected {_NAMES[kind.rstrip('?')]}"
                                 f"{' or NULL' if kind.endswith('?') else ''}, got {shown}")
    return rows


def _is_kind(value, kind):
    if value is None:
        return kind.endswith("?")
    return {"int": isinstance(value, int), "real": isinstance(value, (int, float)) and np.isfinite(value),
            "text": isinstance(value, str), "blob": isinstance(value, bytes)}[kind.rstrip("?")]


def _within(name, value, lo, hi):
    if not lo <= value <= hi:
        raise InputError(f"{name}: expected {lo}..{hi}, got {value}")
    return value


def read_summary(con):
    """(header values: rows, cols, spacing_x, spacing_y, n_levels, method, options, crs; the levels
    table's rows: level, tolerance, n_points, n_triangles, max_error, rmse, met, mean_children) of an
    open file, checked as read_with_points checks them: what a reader of a window of the file
    (window.py) needs first, without reading its triangles."""
    tables = real_tables(con)
    (rows, cols, sx, sy, n_levels, method, options, crs), = _rows(con, tables, "header", _HEADER, 1, "one row")
    _within("header.rows", rows, 1, _LARGEST)
    _within("header.cols", cols, 1, _LARGEST)
    if not (sx > 0 and sy > 0):
        raise InputError(f"header.spacing_x, spacing_y: expected positive spacings, got {sx}, {sy}")
    _within("header.n_levels", n_levels, 1, _LARGEST)  # then as many rows in levels, and level_N tables
    if method not in ("adaptive", "defloriani"):
        raise InputError(f"header.method: expected adaptive or defloriani, got {method!r}")
    try:
        options = json.loads(options or "{}")
    except ValueError as e:
        raise InputError(f"header.options: expected JSON, got {options[:40]!r} ({e})") from None
    if not isinstance(options, dict):
        raise InputError(f"header.options: expected a JSON object, got {type(options).__name__}")
    stats = _rows(con, tables, "levels", _LEVELS, n_levels, f"{n_levels} rows, one per level")
    if [s[0] for s in stats] != list(range(1, n_levels + 1)):
        raise InputError(f"levels.level: expected 1..{n_levels} in order, got {[s[0] for s in stats]}")
    for name, i, lo in (("n_points", 2, 3), ("n_triangles", 3, 1), ("met", 6, 0)):
        for s in stats:
            _within(f"levels.{name} of level {s[0]}", s[i], lo, 1 if name == "met" else _LARGEST)
    for s in stats:
        if s[4] < 0 or s[5] < 0 or s[7] is not None and s[7] < 1:
            raise InputError(f"levels: expected max_error and rmse of at least 0 and mean_children of at least 1 "
                             f"(each triangle has a child), got {s[4]}, {s[5]}, {s[7]} on level {s[0]}")
    tolerances = [s[1] for s in stats]
    if not all(t > 0 for t in tolerances) or any(a <= b for a, b in zip(tolerances, tolerances[1:])):
        raise InputError(f"levels.tolerance: expected positive tolerances, decreasing level after level, got "
                         f"{tolerances}")
    return (rows, cols, sx, sy, n_levels, method, options, crs), stats


def _read(con):
    tables = real_tables(con)
    (rows, cols, sx, sy, n_levels, method, options, crs), stats = read_summary(con)
    m = stats[-1][2]  # the finest level uses every point
    points = _rows(con, tables, "points", _POINTS, m, f"{m} rows (levels.n_points of the finest level)")
    numbers = np.array([p[:6] for p in points], np.float64)
    if (numbers[:, 0] != np.arange(1, m + 1)).any():
        raise InputError("points.pt_id: expected 1..n in fid order")
    xyz = point_xyz([p[6] for p in points])
    if (numbers[:, 5] != xyz[:, 2]).any():
        at = int(np.flatnonzero(numbers[:, 5] != xyz[:, 2])[0])
        raise InputError(f"points.z of point {at + 1}: expected its geometry's Z, {xyz[at, 2]}, got {numbers[at, 5]}")
    for name, i, lo, hi in (("row", 1, 0, rows - 1), ("col", 2, 0, cols - 1), ("level", 3, 1, n_levels),
                            ("filled", 4, 0, 1)):
        if m and (numbers[:, i].min() < lo or numbers[:, i].max() > hi):
            raise InputError(f"points.{name}: expected {lo}..{hi}, got {numbers[:, i].min():.17g}.."
                             f"{numbers[:, i].max():.17g}")
    points = numbers[:, :5].astype(np.int64)
    levels, first = [], 1
    codes = {name: i for i, name in enumerate(SPLIT_NAMES)}
    for k in range(1, n_levels + 1):
        n = stats[k - 1][3]
        data = _rows(con, tables, f"level_{k}", _TRIANGLES, n, f"{n} rows (levels.n_triangles of level {k})")
        if any(row[10] not in codes for row in data):
            raise InputError(f"level_{k}.split: expected one of {', '.join(SPLIT_NAMES)}, got "
                             f"{next(row[10] for row in data if row[10] not in codes)!r}")
        # All numeric (NULL -> NaN; a neighbour's, on the border, -> 0, never a tri_id), so one float64
        # array takes it all exactly.
        data = np.array([row[:10] + (codes[row[10]],) for row in data], np.float64).reshape(-1, 11)
        data[:, 2:5] = np.nan_to_num(data[:, 2:5], nan=0.0)
        # An error is at least 0, and no triangle is better shaped than the equilateral one, 1 (to rounding).
        if not ((data[:, 8] >= 0).all() and (data[:, 9] >= 1 - 1e-9).all()):
            at = int(np.flatnonzero((data[:, 8] < 0) | (data[:, 9] < 1 - 1e-9))[0])
            raise InputError(f"level_{k}: expected max_error of at least 0 and sliver of at least 1, got "
                             f"{data[at, 8]}, {data[at, 9]} (tri_id {first + at})")
        if (data[:, 0] != first + np.arange(n)).any():
            raise InputError(f"level_{k}.tri_id: expected {first}..{first + n - 1} in fid order (numbered level "
                             "after level)")
        above = first - stats[k - 2][3] if k > 1 else 0
        tolerance, n_points, n_triangles, error, rmse, met, mean_children = stats[k - 1][1:]
        levels.append(Level(
            tolerance=tolerance,
            triangles=_references(data[:, 5:8], 1, n_points, f"level_{k}.v1..v3", "points of the level") - 1,
            parent=(_references(data[:, 1], above, first - 1, f"level_{k}.parent_id", f"triangles of level {k - 1}")
                    - above if k > 1 else np.full(n, -1, np.int32)),
            neighbours=_references(data[:, 2:5], first, first + n - 1, f"level_{k}.nbr1..nbr3",
                                   f"triangles of level {k}", border=True) - first,
            max_error=data[:, 8].copy(), split=data[:, 10].astype(np.int8), sliver=data[:, 9].copy(),
            n_points=n_points, error=error, rmse=rmse, met=bool(met),
            mean_children=float("nan") if mean_children is None else mean_children,
            passes=0, created=0))
        first += n
    h = Hierarchy(shape=(rows, cols), spacing=(sx, sy), point_row=points[:, 1].astype(np.int32),
                  point_col=points[:, 2].astype(np.int32), point_z=xyz[:, 2].copy(),
                  point_level=points[:, 3].astype(np.int16), point_filled=points[:, 4].astype(bool),
                  levels=tuple(levels), method=method, options=options)
    check_structure(h)
    check_consistent(h)
    return h, xyz, crs or ""


def _references(values, lo, hi, name, what, border=False):
    """1-based references (tri_ids, pt_ids) as int32, each within lo..hi (0, a NULL, allowed on the
    border): InputError naming the first that is not."""
    bad = ~((values >= lo) & (values <= hi))
    if border:
        bad &= values != 0
    if bad.any():
        first = np.asarray(values)[bad].ravel()[0]
        raise InputError(f"{name}: expected references to the {what}, {lo}..{hi}"
                         f"{' or NULL' if border else ''}, got {'NULL' if np.isnan(first) else f'{first:.17g}'}")
    return np.where(values == 0, lo - 1, values).astype(np.int64).astype(np.int32)


def point_xyz(blobs):
    """(n, 3) x, y, z of GeoPackage POINT Z blobs, whatever their envelope and byte order; InputError
    naming the first that is no such blob, or whose coordinates are not finite."""
    xyz = np.empty((len(blobs), 3))
    if blobs and all(len(b) == len(blobs[0]) and b[3] == blobs[0][3] for b in blobs):
        # One layout, as written: checked and read all at once.
        raw = np.frombuffer(b"".join(blobs), np.uint8).reshape(len(blobs), -1)
        at = _wkb_at(blobs[0])
        if at is not None and (raw[:, :3] == raw[0, :3]).all() and (raw[:, at] == raw[0, at]).all() \
                and (raw[:, at + 1:at + 5] == raw[0, at + 1:at + 5]).all() and _xyz(blobs[0]) is not None:
            xyz = raw[:, at + 5:at + 29].copy().view("<f8" if raw[0, at] == 1 else ">f8").astype(np.float64)
            blobs = []
    for i, blob in enumerate(blobs):
        one = _xyz(blob) if isinstance(blob, bytes) else None
        if one is None:
            raise InputError(f"points.{GEOMETRY_COLUMN} of point {i + 1}: expected a GeoPackage POINT Z, got "
                             f"{len(blob)} bytes that are none")
        xyz[i] = one
    if not np.isfinite(xyz).all():
        at = int(np.flatnonzero(~np.isfinite(xyz).all(axis=1))[0])
        raise InputError(f"points.{GEOMETRY_COLUMN} of point {at + 1}: expected finite coordinates, got "
                         f"{xyz[at].tolist()}")
    return xyz


def _wkb_at(blob):
    """Where the WKB starts in a GeoPackage geometry blob (None: not one, or empty)."""
    if len(blob) < 8 or blob[:2] != b"GP" or blob[2] != 0 or blob[3] & 0x10 or (blob[3] >> 1) & 7 > 4:
        return None
    return 8 + (0, 32, 48, 48, 64)[(blob[3] >> 1) & 7]


def _xyz(blob):
    """x, y, z of one POINT Z blob (ISO 1001 or the Z flag 0x80000001), None when it is none."""
    at = _wkb_at(blob)
    if at is None or len(blob) != at + 29 or blob[at] not in (0, 1):
        return None
    order = "<" if blob[at] == 1 else ">"
    if int(np.frombuffer(blob, order + "u4", 1, at + 1)[0]) not in (1001, 0x80000001):
        return None
    return np.frombuffer(blob, order + "f8", 3, at + 5)
