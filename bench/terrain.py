# SPDX-License-Identifier: GPL-2.0-or-later
"""Cesium terrain from a hierarchy (issue 33), on N44W072 and the Borneo strip, levels 80/40/20/10 m:
the tiles per zoom, the worst |DEM - tile| over the valid posts per zoom, tiles per second with 1 and 2
workers (the command line, in turn) and their ratio, and the same bytes both ways.

python3 -m bench.terrain [--quick]   (--quick: N44W072 only, one run each)
"""
import argparse
import gzip
import json
import os
import statistics
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

from core import read_dem
from core.tools import terrain

from .common import DEM, Printed, work_folder
from .end_to_end import timed
from .tiles import borneo_vrt

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOLERANCES = (80, 40, 20, 10)
PAIRS = 2  # runs with 1 and 2 workers, in turn


def decode(data, rect):
    """(lon, lat, height, (n, 3) triangles) of a gzipped quantized-mesh-1.0 tile, by the specification."""
    data = gzip.decompress(data)
    lo_h, hi_h = struct.unpack_from("<2f", data, 24)
    n = struct.unpack_from("<I", data, 88)[0]
    u, v, h = (np.cumsum(_unzigzag(np.frombuffer(data, "<u2", n, 92 + 2 * n * k))) for k in range(3))
    at, size = 92 + 6 * n, (4 if n > 65536 else 2)
    at += (-at) % size
    count = struct.unpack_from("<I", data, at)[0]
    codes = np.frombuffer(data, "<u4" if size == 4 else "<u2", 3 * count, at + 4).astype(np.int64)
    new = codes == 0  # high-water mark: each index is the highest so far less its code; a 0 is a new vertex
    indices = np.cumsum(new) - new - codes
    w, s, e, n_ = rect
    q = terrain.QUANTUM
    return (w + u / q * (e - w), s + v / q * (n_ - s), lo_h + h / q * (hi_h - lo_h), indices.reshape(-1, 3))


def _unzigzag(values):
    values = values.astype(np.int64)
    return (values >> 1) ^ -(values & 1)


def worst_errors(dem_path, tiles_dir):
    """{zoom: the largest |DEM - tile| over the valid posts inside the zoom's tiles} for the zooms whose
    16-bit grid is finer than a tenth of the posts' spacing (the tests' rule)."""
    import matplotlib.tri as mtri

    dem = read_dem(str(dem_path))
    z, valid, gt = dem.z, dem.valid, dem.geotransform
    worst = {}
    for path in sorted(Path(tiles_dir).glob("*/*/*.terrain")):
        zoom, x, y = int(path.parts[-3]), int(path.parts[-2]), int(path.stem)
        w, s, e, n = rect = terrain.tile_rectangle(zoom, x, y)
        if (e - w) / terrain.QUANTUM > gt[1] / 10:
            continue
        lon, lat, h, tri = decode(path.read_bytes(), rect)
        if not len(tri):
            continue
        c0, c1 = (int(np.clip(np.floor((v - gt[0]) / gt[1] - 0.5), 0, z.shape[1] - 1)) for v in (w, e))
        r0, r1 = (int(np.clip(np.floor((v - gt[3]) / gt[5] - 0.5), 0, z.shape[0] - 1)) for v in (n, s))
        rows, cols = np.mgrid[r0:r1 + 2, c0:c1 + 2]
        rows, cols = np.minimum(rows, z.shape[0] - 1).ravel(), np.minimum(cols, z.shape[1] - 1).ravel()
        px, py = dem.post_xy(rows, cols)
        keep = valid[rows, cols] & (px >= w) & (px <= e) & (py >= s) & (py <= n)
        px, py, pz = px[keep], py[keep], z[rows[keep], cols[keep]]
        mesh = mtri.Triangulation(lon, lat, tri)
        try:
            found = mesh.get_trifinder()(px, py)
            tin = np.asarray(mtri.LinearTriInterpolator(mesh, h)(px[found >= 0], py[found >= 0]))
            error = np.abs(tin - pz[found >= 0])
        except RuntimeError:  # a sliver cut at a border that the 16-bit grid turned over: triangle by triangle
            error = _errors_by_triangle(lon, lat, h, tri, px, py, pz)
        if len(error):
            worst[zoom] = max(worst.get(zoom, 0.0), float(np.nanmax(error)))
    return worst


def _errors_by_triangle(lon, lat, h, tri, px, py, pz):
    """|height - tile| at the posts (px, py, pz) inside each triangle, over every triangle."""
    out = []
    for a, b, c in tri.tolist():
        inside = ((px >= min(lon[a], lon[b], lon[c])) & (px <= max(lon[a], lon[b], lon[c]))
                  & (py >= min(lat[a], lat[b], lat[c])) & (py <= max(lat[a], lat[b], lat[c])))
        x, y = px[inside], py[inside]
        det = (lon[b] - lon[a]) * (lat[c] - lat[a]) - (lon[c] - lon[a]) * (lat[b] - lat[a])
        if not len(x) or det == 0:
            continue
        l1 = ((x - lon[a]) * (lat[c] - lat[a]) - (lon[c] - lon[a]) * (y - lat[a])) / det
        l2 = ((lon[b] - lon[a]) * (y - lat[a]) - (x - lon[a]) * (lat[b] - lat[a])) / det
        on = (l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1)
        out.append(np.abs(h[a] + l1[on] * (h[b] - h[a]) + l2[on] * (h[c] - h[a]) - pz[inside][on]))
    return np.concatenate(out) if out else np.zeros(0)


def build(dem_path, gpkg):
    subprocess.run([sys.executable, "-m", "core", str(dem_path), str(gpkg), "--tolerances",
                    ",".join(map(str, TOLERANCES)), "--quiet"], check=True, cwd=REPO, stdin=subprocess.DEVNULL,
                   stdout=subprocess.DEVNULL, env=dict(os.environ, GDAL_PAM_ENABLED="NO"))


def pyramid(gpkg, out, workers):
    """(seconds, peak MB summed over the processes) of `python3 -m core terrain` into `out`."""
    seconds, mb, _ = timed([sys.executable, "-m", "core", "terrain", str(gpkg), str(out), "--workers", str(workers)],
                           dict(os.environ, GDAL_PAM_ENABLED="NO"), tree=True)
    return seconds, mb


def same_files(a, b):
    files = sorted(p.relative_to(a) for p in Path(a).rglob("*") if p.is_file())
    return files == sorted(p.relative_to(b) for p in Path(b).rglob("*") if p.is_file()) and all(
        (Path(a) / f).read_bytes() == (Path(b) / f).read_bytes() for f in files)


def measure(quick=False):
    """The figures, as printed lines (also returned, for docs/benchmarks.md)."""
    lines = say = Printed()
    with work_folder() as work:
        dems = [("N44W072", os.path.join(DEM, "N44W072.hgt"))]
        if not quick:
            dems.append(("the Borneo strip (8401 x 1201 posts)", borneo_vrt(work)))
        for k, (name, dem_path) in enumerate(dems):
            gpkg = os.path.join(work, f"tin-{k}.gpkg")
            build(dem_path, gpkg)
            runs = {1: [], 2: []}
            for i in range(1 if quick else PAIRS):
                for workers in (1, 2):
                    out = os.path.join(work, f"tiles-{k}-{workers}-{i}")
                    runs[workers].append(pyramid(gpkg, out, workers))
            one, two = os.path.join(work, f"tiles-{k}-1-0"), os.path.join(work, f"tiles-{k}-2-0")
            zooms = json.loads((Path(one) / "layer.json").read_text())["maxzoom"] + 1
            counts = [len(list(Path(one).glob(f"{z}/*/*.terrain"))) for z in range(zooms)]
            total = sum(counts)
            s1, s2 = (statistics.median(s for s, _ in runs[w]) for w in (1, 2))
            m1, m2 = (max(m for _, m in runs[w]) for w in (1, 2))
            say(f"{name}, levels {'/'.join(map(str, TOLERANCES))} m: {total} tiles, zooms 0-{len(counts) - 1}: "
                + ", ".join(map(str, counts)))
            say(f"  1 worker:  {s1:6.1f} s, {total / s1:5.1f} tiles/s, {m1:5.0f} MB")
            say(f"  2 workers: {s2:6.1f} s, {total / s2:5.1f} tiles/s, {m2:5.0f} MB (summed over the processes)")
            say(f"  2 workers / 1 worker: {s2 / s1:.2f} (medians of {len(runs[1])} runs each, in turn); the same "
                f"bytes: {'yes' if same_files(one, two) else 'NO'}")
            worst = worst_errors(dem_path, one)
            say("  worst |DEM - tile| over the valid posts: " + ", ".join(
                f"zoom {z} {worst[z]:.2f} m" for z in sorted(worst)))
            say()
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 -m bench.terrain")
    parser.add_argument("--quick", action="store_true", help="N44W072 only, one run each")
    measure(parser.parse_args(argv).quick)


if __name__ == "__main__":
    main()
