# SPDX-License-Identifier: GPL-2.0-or-later
"""What the benchmarks share: the data, timing, and one checker for every method's mesh."""
import functools
import math
import os
import statistics
import tempfile
import time
import types

import numpy as np

from core import read_dem
from core.dem import filled_heights
from core.engine.geometry import orient, sliver
from core.engine.raster_stats import Grid, rasterise

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# $AHT_DEM_DIR, else shared/dem beside the repository, else the workplace's own copy.
_CANDIDATES = (os.path.join(os.path.dirname(REPO), "shared", "dem"), "/work/shared/dem")
DEM = os.environ.get("AHT_DEM_DIR") or next((p for p in _CANDIDATES if os.path.isdir(p)), _CANDIDATES[0])
# The paper-like 75 x 75 windows of MANIFEST.md, with the AOIs of the paper they stand for.
WINDOWS = {
    "plateaus": ("S17W069.hgt", 600, 960, "AOI 1-2"),
    "flat": ("pysheds_dem.tif", 195, 165, "AOI 3-4"),
    "foothills": ("N47E011.hgt", 345, 420, "AOI 5-6"),
    "rugged": ("N45E006.hgt", 660, 345, "AOI 7-8"),
}
OPTIONS = {  # the paper's options 1-4
    1: dict(significance="tolerance", centre="edge"),
    2: dict(significance="percent", centre="edge"),
    3: dict(significance="tolerance", centre="usual"),
    4: dict(significance="percent", centre="usual"),
}


class Printed(list):
    """A benchmark's lines: each printed as it comes, all kept (for docs/benchmarks.md)."""

    def __call__(self, line=""):
        print(line, flush=True)
        self.append(line)


def work_folder():
    """A temporary folder under build/ for a benchmark's files, gone with the block."""
    os.makedirs(os.path.join(REPO, "build"), exist_ok=True)
    return tempfile.TemporaryDirectory(dir=os.path.join(REPO, "build"))


@functools.lru_cache(maxsize=None)
def dem(name):
    return read_dem(name if name.startswith("/") else f"{DEM}/{name}")


def window(name, row=0, col=0, size=None):
    """(z, valid, spacing) of a square window of a shared DEM (the whole DEM without a size)."""
    d = dem(name)
    if size is None:
        return d.z, d.valid, d.spacing
    return d.z[row:row + size, col:col + size], d.valid[row:row + size, col:col + size], d.spacing


def median_time(fn, repeat):
    """(median seconds, last result) of `repeat` calls."""
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def mesh_quality(z, valid, spacing, rows, cols, heights, triangles):
    """Our checker on any mesh over DEM posts: triangles, vertices, mean sliveriness and the
    largest |DEM - TIN| over every valid post (and whether every valid post is covered).
    rows, cols, heights: the mesh's vertices (post and the height the mesher gave it)."""
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    heights = np.asarray(heights, np.float64)
    T = np.asarray(triangles, np.int64)
    R, C = rows[T], cols[T]
    area = orient(R[:, 0], C[:, 0], R[:, 1], C[:, 1], R[:, 2], C[:, 2])
    T = T[area != 0]
    flip = area[area != 0] < 0
    T[flip] = T[flip][:, [0, 2, 1]]
    R, C = rows[T], cols[T]
    Z = heights[T]
    worst, covered = 0.0, np.zeros(z.shape, bool)
    for lo in range(0, len(T), 20000):
        t, r, c = rasterise(R[lo:lo + 20000], C[lo:lo + 20000])
        t = t + lo
        w = [orient(R[t, k], C[t, k], R[t, (k + 1) % 3], C[t, (k + 1) % 3], r, c) for k in range(3)]
        d = w[0] + w[1] + w[2]
        surface = (w[1] / d) * Z[t, 0] + (w[2] / d) * Z[t, 1] + (w[0] / d) * Z[t, 2]
        ok = valid[r, c]
        covered[r, c] = True
        if ok.any():
            worst = max(worst, float(np.abs(z[r, c][ok] - surface[ok]).max()))
    grid = types.SimpleNamespace(dx=spacing[0], dy=spacing[1])
    used = np.unique(T)
    return {"triangles": len(T), "vertices": len(used), "sliver": float(sliver(grid, R, C).mean()),
            "max_error": worst, "covers": bool(covered[valid].all())}


def filled(z, valid):
    """The DEM with its voids filled by GDAL (for meshers that know no nodata)."""
    if valid.all():
        return np.asarray(z, np.float64)
    grid = Grid(z, valid, (1.0, 1.0))
    out = np.asarray(z, np.float64).copy()
    out[~valid] = filled_heights(grid, np.flatnonzero(~valid.ravel()))
    return out


def growth_exponent(sizes, times):
    """Slope of log(time) against log(posts): 1 is linear; n log n looks like ~1.1 here."""
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])


def nlogn_exponent(sizes):
    """The exponent an exact n log n would show over the same sizes."""
    return growth_exponent(sizes, [n * math.log(n) for n in sizes])
