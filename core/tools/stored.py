# SPDX-License-Identifier: GPL-2.0-or-later
"""A hierarchy GeoPackage opened for use: the hierarchy, its CRS, and where its posts are on the map.

The posts' georeferencing is read back from the points themselves (each has its post's row and
column and its map position), so it needs nothing the schema does not hold.
"""
import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geopackage import read_with_points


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
    h, xyz, crs = read_with_points(path)
    try:
        if crs:
            _check_crs(crs)
        geotransform = _geotransform(h, xyz)
    except InputError as e:
        raise InputError(f"{path}: {e}") from None
    return Stored(hierarchy=h, crs_wkt=crs, geotransform=geotransform, path=path, point_x=xyz[:, 0],
                  point_y=xyz[:, 1])


def _check_crs(wkt):
    import pyproj

    try:
        pyproj.CRS.from_wkt(wkt)
    except pyproj.exceptions.CRSError:
        raise InputError(f"header.crs: expected the WKT of a CRS (or nothing), got {wkt[:60]!r}") from None


# How far a point may lie from its post, in posts: the writer computes it from this very formula, so
# only rounding separates them; a point moved to another post (its row, col or x, y changed) is a
# whole post off.
_FIT = 1e-6


def _geotransform(h, xyz):
    """x = gt0 + (col + 0.5) gt1, y = gt3 + (row + 0.5) gt5, from the points that span the most;
    InputError unless every point is at its post on that grid."""
    cols, rows = h.point_col.astype(np.float64), h.point_row.astype(np.float64)
    a, b = np.argmin(cols), np.argmax(cols)
    c, d = np.argmin(rows), np.argmax(rows)
    if cols[a] == cols[b] or rows[c] == rows[d]:
        raise InputError("points: expected them to span more than one row and one column")
    gt1 = (xyz[b, 0] - xyz[a, 0]) / (cols[b] - cols[a])
    gt5 = (xyz[d, 1] - xyz[c, 1]) / (rows[d] - rows[c])
    gt = (float(xyz[a, 0] - (cols[a] + 0.5) * gt1), float(gt1), 0.0,
          float(xyz[c, 1] - (rows[c] + 0.5) * gt5), 0.0, float(gt5))
    off_x = np.abs(xyz[:, 0] - (gt[0] + (cols + 0.5) * gt1)) / abs(gt1) if gt1 else np.inf
    off_y = np.abs(xyz[:, 1] - (gt[3] + (rows + 0.5) * gt5)) / abs(gt5) if gt5 else np.inf
    worst = float(np.max(np.maximum(off_x, off_y)))
    if not worst <= _FIT:
        raise InputError(f"points: the points' positions do not fit one grid: expected each at its post "
                         f"(row, col) of the grid they span, got one off by {worst:.3g} times the post spacing")
    return gt
