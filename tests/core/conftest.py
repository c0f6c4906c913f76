# SPDX-License-Identifier: GPL-2.0-or-later
"""Small hierarchies and DEMs for the core's tests, and the engine's path they run."""
import os
import types

import numpy as np
import pytest
from osgeo import gdal, osr

from core import Dem, Hierarchy, Level
import data

DEM_DIR = str(data.DEM_DIR)
# The engine's compiled kernels (where numba is installed) on every DEM, even the small ones a run
# leaves to numpy (core/engine/compiled.py); `make test` runs the engine's tests again with AHT_NUMBA=0.
os.environ.setdefault("AHT_NUMBA", "1")


def wgs84_dem(z, step=3 / 3600, west=-72.0, north=45.0, crs=True):
    """A Dem over z (rows x cols) with 3" posts whose first post is centred on (west, north)."""
    z = np.asarray(z, np.float64)
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(4326)
    gt = (west - step / 2, step, 0.0, north + step / 2, 0.0, -step)
    return Dem(z=z, valid=np.ones(z.shape, bool), geotransform=gt,
               crs_wkt=srs.ExportToWkt() if crs else "", spacing=(66.3, 92.6), geographic=crs,
               name="grid", band=1, nodata=None)


def grid_hierarchy(cells=8, strides=(4, 2, 1)):
    """Levels of regular grids over (cells + 1)^2 posts: each cell a b c d (top left, counter-clockwise
    on the map) split into T0 = a b c and T1 = a c d; parents and neighbours by construction."""
    size = cells + 1
    r, c = np.mgrid[0:size, 0:size]
    first_level = np.select([(r % s == 0) & (c % s == 0) for s in strides], range(1, len(strides) + 1), 0).ravel()
    order = np.lexsort((c.ravel(), r.ravel(), first_level))
    point_id = np.empty(size * size, np.int64)
    point_id[order] = np.arange(size * size)
    point_id = point_id.reshape(size, size)
    z = 10 * r + c + 0.25
    levels = []
    for k, s in enumerate(strides):
        m = cells // s
        i, j = (a.ravel() for a in np.mgrid[0:m, 0:m])
        a, b, cc, d = (point_id[(i + di) * s, (j + dj) * s] for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)))
        cell = i * m + j
        triangles = np.stack([np.stack([a, b, cc], 1), np.stack([a, cc, d], 1)], 1).reshape(-1, 3)
        neighbours = np.stack([
            np.stack([np.where(j > 0, 2 * cell - 1, -1), np.where(i < m - 1, 2 * (cell + m) + 1, -1), 2 * cell + 1], 1),
            np.stack([2 * cell, np.where(j < m - 1, 2 * cell + 2, -1), np.where(i > 0, 2 * (cell - m), -1)], 1),
        ], 1).reshape(-1, 3)
        if k == 0:
            parent = np.full(len(triangles), -1)
        else:
            ratio = strides[k - 1] // s
            pm = m // ratio
            pcell = (i // ratio) * pm + j // ratio
            # Below the parent's diagonal (T0) or above it (T1), by the child's centroid.
            ci, cj = (i % ratio) * 3 + np.array([[2], [1]]), (j % ratio) * 3 + np.array([[1], [2]])
            parent = (2 * pcell + (cj > ci)).T.ravel()
        n = len(triangles)
        levels.append(Level(tolerance=float(2 ** (len(strides) - k)), triangles=triangles.astype(np.int32),
                            parent=parent.astype(np.int32), neighbours=neighbours.astype(np.int32),
                            max_error=np.linspace(0.1, 1.7, n) / 3, split=(np.arange(n) % 6).astype(np.int8),
                            sliver=np.linspace(20.8, 90.1, n), n_points=int((first_level <= k + 1).sum()),
                            error=1.0 / (k + 1), rmse=0.1 / (k + 1), met=k != 1,
                            mean_children=float("nan") if k == 0 else ratio * ratio, passes=k + 1, created=n))
    rows, cols = (a.ravel()[order] for a in (r, c))
    filled = np.zeros(size * size, bool)
    filled[-1] = True
    return Hierarchy(shape=(size, size), spacing=(66.3, 92.6), point_row=rows.astype(np.int32),
                     point_col=cols.astype(np.int32), point_z=z[rows, cols].astype(np.float64),
                     point_level=first_level[order].astype(np.int16), point_filled=filled, levels=tuple(levels),
                     method="adaptive", options={"significance": "tolerance", "percent": 75.0, "note": "grid"})


def two_triangles(rows=5, cols=7, levels=2):
    """What the first stub of build_hierarchy returned: the rectangle's two triangles at every level."""
    pr = np.array([0, rows - 1, rows - 1, 0], np.int32)
    pc = np.array([0, 0, cols - 1, cols - 1], np.int32)
    tris = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    out = tuple(Level(tolerance=float(10 * (levels - i)), triangles=tris,
                      parent=np.array([-1, -1] if i == 0 else [0, 1], np.int32),
                      neighbours=np.array([[-1, -1, 1], [0, -1, -1]], np.int32), max_error=np.zeros(2),
                      split=np.zeros(2, np.int8), sliver=np.ones(2) * 1.5, n_points=4, error=0.0, rmse=0.0,
                      met=True, mean_children=float("nan") if i == 0 else 1.0, passes=0, created=0)
                for i in range(levels))
    z = np.arange(rows * cols, dtype=np.float64).reshape(rows, cols)
    return Hierarchy(shape=(rows, cols), spacing=(66.3, 92.6), point_row=pr, point_col=pc, point_z=z[pr, pc],
                     point_level=np.ones(4, np.int16), point_filled=np.zeros(4, bool), levels=out,
                     method="adaptive", options={}), z


@pytest.fixture(scope="session")
def helens_crop(tmp_path_factory):
    """80 x 60 posts of the USGS St. Helens DEM with its skewed nodata edge (NAD27 / UTM 10N)."""
    path = str(tmp_path_factory.mktemp("dem") / "helens_crop.tif")
    gdal.Translate(path, f"{DEM_DIR}/SainteHelens.dem", srcWin=[0, 0, 80, 60])
    return path


@pytest.fixture
def make():
    """The builders above, for tests: make.grid(), make.two_triangles(), make.dem(z)."""
    return types.SimpleNamespace(grid=grid_hierarchy, two_triangles=two_triangles, dem=wgs84_dem)


# (file, row, col, rows, cols): relief, a lake with voids beside it, a skewed nodata edge in a projected CRS.
CROPS = {
    "alps": ("N45E006.hgt", 300, 300, 260, 300),
    "titicaca": ("S17W069.hgt", 360, 200, 200, 200),
    "helens": ("SainteHelens.dem", 0, 0, 200, 180),
}
CROP_TOLERANCES = (80, 40, 20, 10)


@pytest.fixture(scope="session")
def stored(tmp_path_factory):
    """stored(name) -> (Dem of a crop of a real DEM, Stored of its hierarchy read back from a GeoPackage)."""
    from core import build_hierarchy, read_dem, write_geopackage
    from core.tools.stored import open_hierarchy

    folder = tmp_path_factory.mktemp("hierarchies")
    cache = {}

    def get(name):
        if name not in cache:
            file, row, col, rows, cols = CROPS[name]
            tif = str(folder / f"{name}.tif")
            gdal.Translate(tif, f"{DEM_DIR}/{file}", srcWin=[col, row, cols, rows])
            dem = read_dem(tif)
            h = build_hierarchy(dem.z, dem.valid, dem.spacing, CROP_TOLERANCES)
            write_geopackage(folder / f"{name}.gpkg", h, dem)
            cache[name] = dem, open_hierarchy(folder / f"{name}.gpkg")
        return cache[name]
    return get
