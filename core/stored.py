# SPDX-License-Identifier: GPL-2.0-or-later
"""A hierarchy GeoPackage opened for use: the hierarchy, its CRS, and where its posts are on the map.

The posts' georeferencing is read back from the points themselves (each has its post's row and
column and its map position), so it needs nothing the schema does not hold.
"""
import os
import sqlite3
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .geopackage import GEOMETRY_COLUMN, point_xyz, read_geopackage


@dataclass(frozen=True, eq=False)
class Stored:
    hierarchy: object       # Hierarchy
    crs_wkt: str            # '' without a CRS
    geotransform: tuple     # GDAL's six numbers of the DEM the hierarchy was built on
    path: str
    point_x: np.ndarray     # (m,) map coordinates of the points
    point_y: np.ndarray

    @property
    def n_levels(self):
        return len(self.hierarchy.levels)

    def first_id(self, level):
        """tri_id of the first triangle of `level` (1-based): they are numbered level after level."""
        return 1 + sum(lv.n_triangles for lv in self.hierarchy.levels[:level - 1])

    def to_grid(self, x, y):
        """(row, col) in post units of map coordinates (posts at whole numbers)."""
        gt = self.geotransform
        return (np.asarray(y, np.float64) - gt[3]) / gt[5] - 0.5, (np.asarray(x, np.float64) - gt[0]) / gt[1] - 0.5

    def to_map(self, row, col):
        gt = self.geotransform
        return gt[0] + (np.asarray(col, np.float64) + 0.5) * gt[1], gt[3] + (np.asarray(row, np.float64) + 0.5) * gt[5]

    def check_level(self, level, name="level"):
        """`level` (1-based) if the file has it, else InputError naming the range."""
        if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or not 1 <= level <= self.n_levels:
            raise InputError(f"{name}: expected a level from 1 (coarsest) to {self.n_levels} (finest), "
                             f"got {level!r}")
        return int(level)


def open_hierarchy(path):
    """Read an aht GeoPackage; InputError when it is not one."""
    path = os.fspath(path)
    h = read_geopackage(path)
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        crs = con.execute("SELECT crs FROM header").fetchone()[0] or ""
        blobs = [b for (b,) in con.execute(f"SELECT {GEOMETRY_COLUMN} FROM points ORDER BY pt_id")]
    except sqlite3.DatabaseError as e:
        raise InputError(f"{path}: expected a GeoPackage written by aht, cannot read it ({e})") from None
    finally:
        con.close()
    xyz = point_xyz(blobs)
    return Stored(hierarchy=h, crs_wkt=crs, geotransform=_geotransform(h, xyz), path=path,
                  point_x=xyz[:, 0], point_y=xyz[:, 1])


def _geotransform(h, xyz):
    """x = gt0 + (col + 0.5) gt1, y = gt3 + (row + 0.5) gt5, from the points that span the most."""
    cols, rows = h.point_col.astype(np.float64), h.point_row.astype(np.float64)
    a, b = np.argmin(cols), np.argmax(cols)
    c, d = np.argmin(rows), np.argmax(rows)
    gt1 = (xyz[b, 0] - xyz[a, 0]) / (cols[b] - cols[a])
    gt5 = (xyz[d, 1] - xyz[c, 1]) / (rows[d] - rows[c])
    return (float(xyz[a, 0] - (cols[a] + 0.5) * gt1), float(gt1), 0.0,
            float(xyz[c, 1] - (rows[c] + 0.5) * gt5), 0.0, float(gt5))
