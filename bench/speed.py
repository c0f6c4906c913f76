# SPDX-License-Identifier: GPL-2.0-or-later
"""Speed, memory and scale: every time is a median, every ratio against pydelatin in the same run."""
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from core import build_hierarchy, read_dem, write_geopackage
from core.engine import compiled

from .anchors import delatin_mesh
from .common import filled, growth_exponent, median_time, nlogn_exponent, window

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The engine / pydelatin ratio before numba, for the numpy path's target (issue 32: no slower than
# before): N44W072 at 80/40/20/10/5 m in the last bench before the kernels, docs/benchmarks.md
# "Speed and memory" (make bench on d5e0bfe, 2026-12-17; git show 9a38689:docs/benchmarks.md):
# engine 8.17 s, pydelatin 0.72 s, printed as 11.3. Ratios, not seconds: machines and days differ.
BEFORE_NUMBA_RATIO = 11.3
SPREAD = 1.05  # the run-to-run spread allowed on that ratio: 5 %


def engine_against_delatin(path, tolerances, repeat):
    """Engine time and whole-run time (read, build, write) as ratios to pydelatin's mesh at the
    finest tolerance of the same DEM."""
    d = read_dem(path)
    gaps = CancelGaps()
    engine, engine_numpy, h = both_paths(
        lambda: build_hierarchy(d.z, d.valid, d.spacing, tolerances, is_cancelled=gaps), repeat)
    delatin, (r, c, t) = median_time(lambda: delatin_mesh(d.z, tolerances[-1]), repeat)
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run.gpkg")

        def whole_run():
            dem = read_dem(path)
            write_geopackage(out, build_hierarchy(dem.z, dem.valid, dem.spacing, tolerances), dem)
        whole, _ = median_time(whole_run, repeat)
    return {"dem": os.path.basename(path), "shape": d.z.shape, "tolerances": list(tolerances), "repeat": repeat,
            "engine_s": engine, "engine_numpy_s": engine_numpy, "engine_path": compiled.describe(),
            "whole_run_s": whole, "delatin_s": delatin, "delatin_triangles": len(t),
            "engine_ratio": engine / delatin, "whole_ratio": whole / delatin,
            "levels": [level.n_triangles for level in h.levels], "cancel_gap_s": gaps.widest}


def both_paths(fn, repeat):
    """(median seconds on the engine's chosen path, on the numpy path, the last result): run by run,
    numpy then the chosen path, so that a loaded machine weighs on both alike. The numpy figure
    is None where the chosen path is numpy (numba missing, or AHT_NUMBA=0)."""
    if compiled.kernels() is None:
        seconds, result = median_time(fn, repeat)
        return seconds, None, result
    chosen, plain, result = [], [], None
    for _ in range(repeat):
        with compiled.running(None):
            plain.append(median_time(fn, 1)[0])
        seconds, result = median_time(fn, 1)
        chosen.append(seconds)
    return statistics.median(chosen), statistics.median(plain), result


class CancelGaps:
    """An is_cancelled() that never cancels but records the widest gap between two of its calls:
    how long a cancel can wait."""

    def __init__(self):
        self.last, self.widest = None, 0.0

    def __call__(self):
        now = time.perf_counter()
        if self.last is not None:
            self.widest = max(self.widest, now - self.last)
        self.last = now
        return False


def peak_memory(path, tolerances):
    """Peak resident memory of a fresh process that reads the DEM and builds the hierarchy.

    From /proc/self/status VmHWM: getrusage's maxrss survives exec on Linux, so a child
    would report its parent's peak."""
    code = ("import json, sys\n"
            "def peak():\n"
            "    return next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')) / 1024\n"
            "from core import read_dem, build_hierarchy\n"
            "before = peak()\n"
            "d = read_dem(sys.argv[1])\n"
            "read = peak()\n"
            "build_hierarchy(d.z, d.valid, d.spacing, json.loads(sys.argv[2]))\n"
            "print(json.dumps({'imports_mb': before, 'read_mb': read, 'peak_mb': peak()}))\n")
    out = subprocess.run([sys.executable, "-c", code, path, json.dumps(list(tolerances))], cwd=REPO,
                         capture_output=True, text=True, check=True, env=dict(os.environ, GDAL_PAM_ENABLED="NO"))
    return json.loads(out.stdout.strip().splitlines()[-1])


def growth(path, sizes, tolerances, repeat):
    """Engine time on growing top-left crops, on both paths (both_paths: the chosen one and numpy,
    run by run in turn), each one's fitted exponent, and pydelatin's beside them. engine_numpy_s
    and numpy_exponent are None where the chosen path is numpy."""
    rows = []
    for size in sizes:
        z, valid, spacing = window(path, 0, 0, size)
        seconds, numpy_s, h = both_paths(lambda: build_hierarchy(z, valid, spacing, tolerances), repeat)
        delatin, _ = median_time(lambda: delatin_mesh(z, tolerances[-1]), repeat)
        rows.append({"size": size, "posts": z.size, "engine_s": seconds, "engine_numpy_s": numpy_s,
                     "delatin_s": delatin, "finest": h.levels[-1].n_triangles})
    posts = [row["posts"] for row in rows]
    both = rows[0]["engine_numpy_s"] is not None
    return {"rows": rows, "exponent": growth_exponent(posts, [row["engine_s"] for row in rows]),
            "numpy_exponent": growth_exponent(posts, [row["engine_numpy_s"] for row in rows]) if both else None,
            "delatin_exponent": growth_exponent(posts, [row["delatin_s"] for row in rows]),
            "nlogn_exponent": nlogn_exponent(posts), "tolerances": list(tolerances), "repeat": repeat,
            "engine_path": compiled.describe()}


def mosaic(folder, out):
    """A VRT of the tiles in `folder`, for the 8401 x 1201 Borneo strip."""
    from osgeo import gdal

    tiles = sorted(os.path.join(folder, name) for name in os.listdir(folder) if name.endswith(".hgt"))
    gdal.BuildVRT(out, tiles).FlushCache()
    return out


def large(path, tolerances, repeat):
    d = read_dem(path)
    seconds, h = median_time(lambda: build_hierarchy(d.z, d.valid, d.spacing, tolerances), repeat)
    fill = filled(d.z, d.valid)  # pydelatin knows no nodata
    delatin, (r, c, t) = median_time(lambda: delatin_mesh(fill, tolerances[-1]), repeat)
    return {"dem": os.path.basename(path), "shape": d.z.shape, "posts": d.z.size, "engine_s": seconds,
            "delatin_s": delatin, "ratio": seconds / delatin, "levels": [level.n_triangles for level in h.levels],
            "memory": peak_memory(path, tolerances), "tolerances": list(tolerances), "repeat": repeat}
