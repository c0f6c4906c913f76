# SPDX-License-Identifier: GPL-2.0-or-later
"""What a tile size costs, for choosing one: per size, the tiles' engine time in one process and
the triangles against the untiled engine in the same run, and the peak memory of a worker on the
largest, roughest tile.

python3 -m bench.tile_sizes [--dem PATH] [--sizes 101,201,401,1201]
"""
import argparse
import os
import pickle
import sys
import tempfile
import time

from core import build_hierarchy, read_dem
from core.tiling.tiles import plan_tiles, roughness, run_tile

from .end_to_end import timed

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEM = os.path.join(REPO, "..", "shared", "dem", "N44W072.hgt")
TOLERANCES = (80, 40, 20, 10, 5)
SIZES = (101, 201, 401, 1201)

# A worker's peak: a fresh process that runs one tile, as a worker process does.
_ONE_TILE = ("import pickle, sys\nfrom core.tiling.tiles import run_tile\n"
             "run_tile(pickle.load(open(sys.argv[1], 'rb')))\n")


def worker_peak_mb(task):
    with tempfile.NamedTemporaryFile(suffix=".pickle") as f:
        pickle.dump(task, f)
        f.flush()
        env = dict(os.environ, GDAL_PAM_ENABLED="NO", PYTHONPATH=REPO)
        _, mb = timed([sys.executable, "-c", _ONE_TILE, f.name], env)
    return mb


def measure(path=DEM, sizes=SIZES):
    """The figures, as printed lines."""
    lines = []

    def say(line=""):
        print(line, flush=True)
        lines.append(line)

    d = read_dem(path)
    start = time.perf_counter()
    whole = build_hierarchy(d.z, d.valid, d.spacing, TOLERANCES)
    untiled_s, untiled_n = time.perf_counter() - start, whole.levels[-1].n_triangles
    rows, cols = d.z.shape
    say(f"{os.path.basename(path)}, {rows} x {cols} posts, {'/'.join(map(str, TOLERANCES))} m, one process")
    say(f"untiled engine: {untiled_s:.1f} s, {untiled_n} triangles at {TOLERANCES[-1]} m")
    say("tile size  tiles  seconds (x untiled)  triangles at the finest level (x untiled)  a worker's peak")
    for size in sizes:
        plan = plan_tiles(path, size, TOLERANCES)
        start = time.perf_counter()
        n = sum(int(run_tile(task).arrays["n_triangles"][-1]) for task in plan.tasks)
        seconds = time.perf_counter() - start
        largest = max(plan.tasks, key=lambda task: (task.window[2] * task.window[3], roughness(task)))
        say(f"{size:9d} {len(plan.tasks):6d} {seconds:9.1f} ({seconds / untiled_s:5.2f})"
            f"{n:24d} ({n / untiled_n:.3f}){worker_peak_mb(largest):26.0f} MB")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 -m bench.tile_sizes")
    parser.add_argument("--dem", default=DEM)
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)),
                        type=lambda text: [int(s) for s in text.split(",")])
    args = parser.parse_args(argv)
    measure(args.dem, args.sizes)


if __name__ == "__main__":
    main()
