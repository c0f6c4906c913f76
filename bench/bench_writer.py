# SPDX-License-Identifier: GPL-2.0-or-later
"""Throughput of core.write_geopackage against a plain per-feature OGR loop writing the same features.

    /usr/bin/python3 -m bench.bench_writer                      # N44W072, tolerances 80,40,20,10
    /usr/bin/python3 -m bench.bench_writer --synthetic 500000   # a regular-grid hierarchy, no engine

Run it as a module from the repository root, so that `core` imports. The plain
loop is what one writes first with OGR: one transaction per layer, per triangle
ogr.Geometry + AddPoint per vertex, SetField per field, CreateFeature, and
GDAL's default spatial index (built when the layer is closed). It writes the
same level layers and points layer with the same fields; it leaves out the
small tables, which favours the loop. Each writer runs --runs times (default 3)
and the medians are compared.
"""
import argparse
import os
import platform
import sqlite3
import statistics
import sys
import tempfile
import time

import numpy as np
from osgeo import gdal, ogr, osr

from core import SPLIT_NAMES, Dem, Hierarchy, Level, build_hierarchy, parse_tolerances, read_dem, write_geopackage

from .common import DEM


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dem", default=os.path.join(DEM, "N44W072.hgt"))
    parser.add_argument("--tolerances", default="80,40,20,10")
    parser.add_argument("--synthetic", type=int, default=0, metavar="N",
                        help="instead of the DEM, a regular-grid hierarchy of about N triangles (3 levels)")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--dir", default=None, help="where to write (default: a temporary folder)")
    args = parser.parse_args()

    if args.synthetic:
        t = time.perf_counter()
        h, dem = synthetic(args.synthetic)
        source = (f"synthetic regular grid {dem.shape[0]} x {dem.shape[1]} posts "
                  f"(built in {time.perf_counter() - t:.1f} s)")
    else:
        dem = read_dem(args.dem)
        tolerances = parse_tolerances(args.tolerances)
        t = time.perf_counter()
        h = build_hierarchy(dem.z, dem.valid, dem.spacing, tolerances)
        source = (f"{dem.name} {dem.shape[0]} x {dem.shape[1]} posts, tolerances {args.tolerances}, "
                  f"build_hierarchy {time.perf_counter() - t:.1f} s")
    triangles = h.total_triangles
    rows = triangles + h.n_points
    print(f"data:       {source}")
    print(f"hierarchy:  {len(h.levels)} levels, triangles {[lv.n_triangles for lv in h.levels]} "
          f"= {triangles}, points {h.n_points}, features {rows}")
    print(f"software:   Python {platform.python_version()}, numpy {np.__version__}, GDAL {gdal.__version__}, "
          f"SQLite {sqlite3.sqlite_version}, {platform.machine()} {os.cpu_count()} CPUs")

    with tempfile.TemporaryDirectory(dir=args.dir) as folder:
        fast, plain = [], []
        for run in range(args.runs):
            path = os.path.join(folder, f"fast{run}.gpkg")
            t = time.perf_counter()
            write_geopackage(path, h, dem, styles={})
            fast.append(time.perf_counter() - t)
            size = os.path.getsize(path)
            os.remove(path)
            path = os.path.join(folder, f"plain{run}.gpkg")
            t = time.perf_counter()
            plain_loop(path, h, dem)
            plain.append(time.perf_counter() - t)
            os.remove(path)
            print(f"run {run + 1}:      write_geopackage {fast[-1]:.2f} s ({size / 1e6:.0f} MB), "
                  f"plain OGR loop {plain[-1]:.2f} s", flush=True)
    f, p = statistics.median(fast), statistics.median(plain)
    print(f"median:     write_geopackage {f:.2f} s = {rows / f:,.0f} features/s; "
          f"plain OGR loop {p:.2f} s = {rows / p:,.0f} features/s")
    print(f"ratio:      {p / f:.1f}x  (plain loop time / write_geopackage time, median of {args.runs})")


def plain_loop(path, h, dem):
    """The baseline: OGR feature by feature, one transaction per layer."""
    ds = ogr.GetDriverByName("GPKG").CreateDataSource(path)
    srs = None
    if dem.crs_wkt:
        srs = osr.SpatialReference()
        srs.ImportFromWkt(dem.crs_wkt)
    x, y = dem.post_xy(h.point_row, h.point_col)
    z = h.point_z
    first = 0
    for k, level in enumerate(h.levels, 1):
        layer = ds.CreateLayer(f"level_{k}", srs, ogr.wkbPolygon25D)
        for name in ("tri_id", "parent_id", "nbr1", "nbr2", "nbr3", "v1", "v2", "v3"):
            layer.CreateField(ogr.FieldDefn(name, ogr.OFTInteger))
        for name in ("max_error", "sliver"):
            layer.CreateField(ogr.FieldDefn(name, ogr.OFTReal))
        layer.CreateField(ogr.FieldDefn("split", ogr.OFTString))
        above = first - (h.levels[k - 2].n_triangles if k > 1 else 0)
        layer.StartTransaction()
        defn = layer.GetLayerDefn()
        for i in range(level.n_triangles):
            feature = ogr.Feature(defn)
            ring = ogr.Geometry(ogr.wkbLinearRing)
            a, b, c = (int(v) for v in level.triangles[i])
            for v in (a, b, c, a):
                ring.AddPoint(float(x[v]), float(y[v]), float(z[v]))
            polygon = ogr.Geometry(ogr.wkbPolygon)
            polygon.AddGeometry(ring)
            feature.SetGeometry(polygon)
            feature.SetField("tri_id", first + i + 1)
            if level.parent[i] >= 0:
                feature.SetField("parent_id", above + int(level.parent[i]) + 1)
            for e in range(3):
                if level.neighbours[i, e] >= 0:
                    feature.SetField(f"nbr{e + 1}", first + int(level.neighbours[i, e]) + 1)
            feature.SetField("v1", a + 1)
            feature.SetField("v2", b + 1)
            feature.SetField("v3", c + 1)
            feature.SetField("max_error", float(level.max_error[i]))
            feature.SetField("sliver", float(level.sliver[i]))
            feature.SetField("split", SPLIT_NAMES[level.split[i]])
            layer.CreateFeature(feature)
        layer.CommitTransaction()
        first += level.n_triangles
    layer = ds.CreateLayer("points", srs, ogr.wkbPoint25D)
    for name in ("pt_id", "row", "col", "level", "filled"):
        layer.CreateField(ogr.FieldDefn(name, ogr.OFTInteger))
    layer.StartTransaction()
    defn = layer.GetLayerDefn()
    for i in range(h.n_points):
        feature = ogr.Feature(defn)
        point = ogr.Geometry(ogr.wkbPoint25D)
        point.AddPoint(float(x[i]), float(y[i]), float(z[i]))
        feature.SetGeometry(point)
        feature.SetField("pt_id", i + 1)
        feature.SetField("row", int(h.point_row[i]))
        feature.SetField("col", int(h.point_col[i]))
        feature.SetField("level", int(h.point_level[i]))
        feature.SetField("filled", int(h.point_filled[i]))
        layer.CreateFeature(feature)
    layer.CommitTransaction()
    ds = None  # GDAL builds the spatial indexes here


def synthetic(n):
    """A 3-level hierarchy of regular grids (strides 4, 2, 1) with about n triangles in all, and its Dem."""
    cells = max(4, int(round(np.sqrt(n / 2 / (1 + 1 / 4 + 1 / 16)) / 4)) * 4)  # finest cells per side
    size = cells + 1
    r, c = np.mgrid[0:size, 0:size]
    strides = (4, 2, 1)
    first_level = np.select([(r % s == 0) & (c % s == 0) for s in strides], [1, 2, 3]).ravel()
    order = np.lexsort((c.ravel(), r.ravel(), first_level))  # coarse points first
    point_id = np.empty(size * size, np.int64)
    point_id[order] = np.arange(size * size)
    point_id = point_id.reshape(size, size)
    z = 100 * np.sin(r / 17.0) * np.cos(c / 23.0) + 500.0
    levels = []
    for k, s in enumerate(strides):
        m = cells // s
        i, j = (a.ravel() for a in np.mgrid[0:m, 0:m])
        a, b, cc, d = (point_id[(i + di) * s, (j + dj) * s] for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)))
        cell = i * m + j
        # Cell square a (top left), b, c, d counter-clockwise on the map; T0 = a b c, T1 = a c d.
        triangles = np.stack([np.stack([a, b, cc], 1), np.stack([a, cc, d], 1)], 1).reshape(-1, 3)
        left = np.where(j > 0, 2 * (cell - 1) + 1, -1)
        below = np.where(i < m - 1, 2 * (cell + m) + 1, -1)
        right = np.where(j < m - 1, 2 * (cell + 1), -1)
        above = np.where(i > 0, 2 * (cell - m), -1)
        neighbours = np.stack([np.stack([left, below, 2 * cell + 1], 1),
                               np.stack([2 * cell, right, above], 1)], 1).reshape(-1, 3)
        if k == 0:
            parent = np.full(len(triangles), -1)
        else:
            pm = m // 2
            pcell = (i // 2) * pm + j // 2
            t0 = 2 * pcell + np.where((i % 2 == 0) & (j % 2 == 1), 1, 0)  # top-right quarter: in the upper half
            t1 = 2 * pcell + np.where((i % 2 == 1) & (j % 2 == 0), 0, 1)  # bottom-left quarter: in the lower half
            parent = np.stack([t0, t1], 1).ravel()
        count = len(triangles)
        levels.append(Level(tolerance=float(2 ** (len(strides) - k)), triangles=triangles.astype(np.int32),
                            parent=parent.astype(np.int32), neighbours=neighbours.astype(np.int32),
                            max_error=np.linspace(0, 1, count), split=np.full(count, 3, np.int8),
                            sliver=np.full(count, 23.3), n_points=int((first_level <= k + 1).sum()),
                            error=1.0, rmse=0.5, met=True, mean_children=4.0 if k else 2.0, passes=1, created=count))
    rows, cols = (a.ravel()[order] for a in (r, c))
    h = Hierarchy(shape=(size, size), spacing=(66.3, 92.6), point_row=rows.astype(np.int32),
                  point_col=cols.astype(np.int32), point_z=z[rows, cols],
                  point_level=first_level[order].astype(np.int16),
                  point_filled=np.zeros(size * size, bool), levels=tuple(levels), method="adaptive",
                  options={"synthetic": True})
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(4326)
    step = 3 / 3600
    dem = Dem(z=z, valid=np.ones(z.shape, bool), geotransform=(-72.0, step, 0.0, 45.0, 0.0, -step),
              crs_wkt=srs.ExportToWkt(), spacing=(66.3, 92.6), geographic=True, name="synthetic", band=1, nodata=None)
    return h, dem


if __name__ == "__main__":
    sys.exit(main())
