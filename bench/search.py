# SPDX-License-Identifier: GPL-2.0-or-later
"""The paper's "fast spatial search": heights at random points by descending the tree, beside a flat
search over the finest level with a library index (shapely's STRtree) and GDAL's own bilinear
sampling of the DEM, all on the same points in the same run."""
import os
import tempfile
import time
import warnings

import numpy as np
from osgeo import gdal

from core import build_hierarchy, read_dem
from core.tools.locate import heights_in, locate
from core.engine.geometry import orient

from .common import median_time


def heights(path, tolerances, n_points, repeat, seed=1):
    d = read_dem(path)
    h = build_hierarchy(d.z, d.valid, d.spacing, tolerances)
    rows, cols = d.z.shape
    rng = np.random.default_rng(seed)
    row, col = rng.uniform(0, rows - 1, n_points), rng.uniform(0, cols - 1, n_points)
    levels = []
    for k in range(1, len(h.levels) + 1):
        seconds, found = median_time(lambda: locate(h, k, row, col), repeat)
        levels.append({"level": k, "tolerance": h.levels[k - 1].tolerance, "triangles": h.levels[k - 1].n_triangles,
                       "seconds": seconds, "per_s": n_points / seconds, "steps": float(found.steps.mean())})
    finest = found
    build_s, query_s, flat = _flat_strtree(h, row, col)
    flat_z = heights_in(h, h.levels[-1], flat, row, col)
    agree = bool(np.array_equal(flat >= 0, finest.triangle >= 0)
                 and np.allclose(flat_z, finest.z, equal_nan=True, rtol=0, atol=1e-9))
    gdal_s = _gdal_bilinear(path, row, col)
    return {"dem": d.name, "shape": d.z.shape, "tolerances": list(tolerances), "points": n_points, "repeat": repeat,
            "levels": levels, "strtree_build_s": build_s, "strtree_s": query_s, "strtree_per_s": n_points / query_s,
            "strtree_agrees": agree, "gdal_s": gdal_s, "gdal_per_s": n_points / gdal_s}


def _flat_strtree(h, row, col):
    """(build s, query s, triangle of the finest level holding each point or -1): the index finds the
    triangles whose box holds the point, an exact test (vectorised) keeps the one that holds it."""
    import shapely
    from shapely.geometry import Point, Polygon
    from shapely.strtree import STRtree

    lv = h.levels[-1]
    R, C = h.point_row[lv.triangles].astype(np.float64), h.point_col[lv.triangles].astype(np.float64)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # shapely 1.8 warns that STRtree changes in 2.0
        tree = STRtree([Polygon(np.column_stack([c, r])) for r, c in zip(R, C)])
    build = time.perf_counter() - start
    start = time.perf_counter()
    if int(shapely.__version__.split(".")[0]) >= 2:
        point_index, candidate = tree.query(shapely.points(col, row))  # one call for every point
    else:
        hits = [tree.query_items(Point(c, r)) for r, c in zip(row.tolist(), col.tolist())]
        point_index = np.repeat(np.arange(len(row)), [len(x) for x in hits])
        candidate = np.fromiter((t for x in hits for t in x), np.int64, len(point_index))
    r, c = row[point_index], col[point_index]
    holds = np.all([orient(R[candidate, e], C[candidate, e], R[candidate, (e + 1) % 3], C[candidate, (e + 1) % 3],
                           r, c) >= -1e-7 for e in range(3)], axis=0)
    found = np.full(len(row), -1, np.int64)
    found[point_index[holds]] = candidate[holds]  # any holder: on an edge both give the same height
    query = time.perf_counter() - start
    return build, query, found


def _gdal_bilinear(path, row, col):
    """Seconds for GDAL to sample the DEM bilinearly at the points: one RasterIO of a 1 x 1 window
    centred on each. GDAL resamples in the band's type, so the DEM is first copied as Float64."""
    with tempfile.TemporaryDirectory() as folder:
        copy = gdal.Translate(os.path.join(folder, "dem.tif"), path, outputType=gdal.GDT_Float64)
        band = copy.GetRasterBand(1)
        start = time.perf_counter()
        for r, c in zip(row.tolist(), col.tolist()):
            band.ReadAsArray(c, r, 1, 1, buf_xsize=1, buf_ysize=1, buf_type=gdal.GDT_Float64,
                             resample_alg=gdal.GRIORA_Bilinear)
        seconds = time.perf_counter() - start
        copy = None
    return seconds
