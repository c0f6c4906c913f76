# SPDX-License-Identifier: GPL-2.0-or-later
"""A GeoPackage written by writer.py read back into a Hierarchy, with its points' coordinates.

Plain sqlite3 on the file opened read-only: reading needs no OGR.
"""
import json
import os
import sqlite3

import numpy as np

from ..errors import InputError
from ..hierarchy import SPLIT_NAMES, Hierarchy, Level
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


def _uri_path(path):
    from urllib.request import pathname2url
    return pathname2url(os.path.abspath(path))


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
