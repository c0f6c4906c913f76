# SPDX-License-Identifier: GPL-2.0-or-later
"""Tiled runs: seams that conform at every level, the same output every way it is run, and nothing
left behind when a tile is cancelled or fails."""
import concurrent.futures
import functools
import itertools
import os
import sqlite3
import subprocess
import sys
import uuid
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from osgeo import gdal

import data
import core.pipeline
from core import Cancelled, InputError, Options, read_dem, read_geopackage, write_geopackage
from core.tiling.merge import TileScan, merge_tiles
from core.tiling.seams import refine_profile
from core.tiling.tiles import bounds, plan_tiles, run_tile
from core.pipeline import build_hierarchy
from core.parallel.pool import ordered_results, shared_pool
from core.safe_output import run_directory
from invariants import check_hierarchy
from part_files import part_files
from test_random_terrain import nodata, terrain

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def write_tif(path, z, dx=30.0, dy=30.0):
    """A Float64 GeoTIFF (NaN: nodata), no CRS, posts dx by dy map units apart."""
    rows, cols = z.shape
    ds = gdal.GetDriverByName("GTiff").Create(str(path), cols, rows, 1, gdal.GDT_Float64)
    ds.SetGeoTransform((500000.0, dx, 0.0, 5000000.0, 0.0, -dy))
    ds.GetRasterBand(1).WriteArray(z)
    ds = None
    return str(path)


def write_tiled(dem, output, tolerances, tile_size, *, workers=1, scheduler=None, progress=None, is_cancelled=None,
                **options):
    """A tiled run of the pipeline: (merged hierarchy, warnings)."""
    made = core.pipeline.run(dem, output, tolerances, Options(**options), tile_size=tile_size, workers=workers,
                             scheduler=scheduler, progress=progress, is_cancelled=is_cancelled)
    return made.hierarchy, made.warnings


def merged(path, size, tolerances, **options):
    """The merged hierarchy of a tiled run, in this process and in memory."""
    plan = plan_tiles(path, size, tolerances, Options(**options))
    results = [run_tile(task) for task in plan.tasks]
    m = merge_tiles(lambda i: results[i].arrays, len(results), plan.dem.shape, plan.dem.spacing, plan.tolerances,
                    options.get("method", "adaptive"), plan.options, size)
    return m.to_hierarchy(), plan


def grid_of(path):
    dem = read_dem(path)
    return np.where(dem.valid, dem.z, np.nan), dem


@pytest.fixture(scope="module")
def seam_voids(tmp_path_factory):
    """251 x 301 posts of SRTM N44W072 with voids across, along and at the corner of the seams of
    tiles of 101 posts (seams at row 100 and 200, columns 100 and 200)."""
    ds = gdal.Open(str(data.DEM_DIR / "N44W072.hgt"))
    z = ds.GetRasterBand(1).ReadAsArray(300, 300, 301, 251).astype(np.float64)
    z[40:140, 95:110] = np.nan     # across the seam at column 100
    z[98:103, 150:260] = np.nan    # along the seam at row 100
    z[195:215, 190:212] = np.nan   # over the corner of four tiles
    z[0:60, 0:60] = np.nan         # a corner of the DEM
    path = tmp_path_factory.mktemp("tiles") / "seam_voids.tif"
    out = gdal.GetDriverByName("GTiff").Create(str(path), 301, 251, 1, gdal.GDT_Float64)
    out.SetGeoTransform(ds.GetGeoTransform())
    out.SetProjection(ds.GetProjection())
    out.GetRasterBand(1).WriteArray(z)
    out = None
    return str(path)


def test_bounds_share_borders_and_cover_the_axis():
    assert bounds(11, 4) == [(0, 3), (3, 6), (6, 9), (9, 10)]  # the last one narrower: 2 posts
    assert bounds(10, 4) == [(0, 3), (3, 6), (6, 9)]
    assert bounds(2, 2) == [(0, 1)]
    assert bounds(5, 100) == [(0, 4)]


@pytest.mark.parametrize("size", [101, 64])
def test_real_dem_with_voids_on_the_seams_conforms_at_every_level(seam_voids, tmp_path, size):
    out = tmp_path / "tiled.gpkg"
    m, warnings = write_tiled(seam_voids, out, [40, 20, 10], size)
    h = read_geopackage(out)
    z, dem = grid_of(seam_voids)
    check_hierarchy(h, z, overlap_with_shapely=True)  # no gap, overlap or T-junction across the seams
    assert all(level.met for level in h.levels)
    whole = build_hierarchy(dem.z, dem.valid, dem.spacing, [40, 20, 10])
    for tiled, untiled in zip(h.levels, whole.levels):
        assert abs(tiled.n_triangles / untiled.n_triangles - 1) < 0.1, (tiled.n_triangles, untiled.n_triangles)
    con = sqlite3.connect(out)
    try:
        assert con.execute("SELECT tile_size FROM header").fetchone() == (size,)
        tiles = con.execute("SELECT count(DISTINCT tile), min(tile), max(tile) FROM level_3").fetchone()
        assert tiles[1] == 0 and tiles[2] == len(bounds(251, size)) * len(bounds(301, size)) - 1
        # Neighbours across seams: every triangle edge shared by two triangles names the other one.
        linked = con.execute("SELECT count(*) FROM level_3 a JOIN level_3 b ON b.tri_id = a.nbr1 "
                             "WHERE a.tile != b.tile").fetchone()[0]
        assert linked > 0
    finally:
        con.close()


def test_a_tile_of_nodata_only_gives_no_triangles_and_its_neighbours_still_conform(tmp_path):
    rng = np.random.default_rng(3)
    z = terrain("smooth", 41, 61, rng)
    z[:, 21:41] = np.nan  # the middle tile of three (columns 20..40) holds no valid post inside
    path = write_tif(tmp_path / "hole.tif", z)
    h, plan = merged(path, 21, [20, 5])
    check_hierarchy(h, z, overlap_with_shapely=True)


@st.composite
def tiled_cases(draw):
    rows, cols = draw(st.integers(2, 40)), draw(st.integers(2, 40))
    size = draw(st.sampled_from([2, 3, 4, 5, 7, 9, 16, 23]))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    z = terrain(draw(st.sampled_from(["smooth", "noisy", "integer", "terraced", "cliff", "spikes"])), rows, cols, rng)
    valid = nodata(draw(st.sampled_from(["none", "sparse", "blob", "border"])), rows, cols, rng)
    n = draw(st.integers(1, 3))
    tolerances = sorted(draw(st.lists(st.floats(0.5, 200), min_size=n, max_size=n, unique=True)), reverse=True)
    options = draw(st.fixed_dictionaries({
        "method": st.sampled_from(["adaptive", "defloriani"]),
        "significance": st.sampled_from(["tolerance", "percent"]),
        "start": st.sampled_from(["grid", "rectangle"]),
        "cell": st.sampled_from([0, 2, 3, 8]),
        "flips": st.booleans(), "guard": st.booleans(), "worst_first": st.booleans()}))
    return np.where(valid, z, np.nan), size, tolerances, options


@settings(max_examples=60)
@given(tiled_cases())
def test_random_tilings_conform_at_every_level(case):
    """Tiles of 2 posts, a last tile narrower than the rest, nodata anywhere: one conforming TIN."""
    z, size, tolerances, options = case
    path = f"/vsimem/{uuid.uuid4().hex}.tif"
    write_tif(path, z, 30.0, 92.6)
    try:
        try:
            h, plan = merged(path, size, tolerances, **options)
        except InputError as e:
            assert "every post" in str(e) or "nodata" in str(e)
            return
        check_hierarchy(h, z, overlap_with_shapely=True)
        assert all(level.met for level in h.levels)
    finally:
        gdal.Unlink(path)


@settings(max_examples=100)
@given(st.integers(2, 80), st.integers(0, 2 ** 32 - 1),
       st.lists(st.floats(0.1, 100), min_size=1, max_size=4, unique=True))
def test_a_seam_profile_is_nested_and_within_each_tolerance(n, seed, tolerances):
    rng = np.random.default_rng(seed)
    z = np.cumsum(rng.normal(0, 5, n))
    valid = rng.random(n) > 0.2
    tolerances = sorted(tolerances, reverse=True)
    forced = np.unique([0, n - 1, n // 2])
    heights = np.where(valid, z, 0.0)
    level = refine_profile(z, valid, forced, heights.copy(), tolerances)
    assert (level[forced] == 1).all()
    for k, tol in enumerate(tolerances, 1):
        vertex = np.flatnonzero((level > 0) & (level <= k))
        h = np.where(valid, z, 0.0)
        h[forced] = heights[forced]
        surface = np.interp(np.arange(n), vertex, h[vertex])
        assert (np.abs(z - surface)[valid] <= tol).all()
        assert valid[vertex[level[vertex] > 1]].all(), "a seam vertex added on a nodata post"


def content(path):
    con = sqlite3.connect(path)
    try:
        tables = [f"level_{k}" for k in range(1, 4)] + ["points", "levels"]
        found = {t: con.execute(f'SELECT * FROM "{t}" ORDER BY fid').fetchall() for t in tables}
        for t, shadow in itertools.product(tables[:-1], ("node", "rowid", "parent")):  # the R*trees too
            found[t, shadow] = con.execute(f'SELECT * FROM "rtree_{t}_geom_{shadow}" ORDER BY 1').fetchall()
        return found
    finally:
        con.close()


def test_the_merge_is_the_same_whatever_order_the_tiles_end_in(seam_voids):
    plan = plan_tiles(seam_voids, 101, [40, 20, 10])
    results = [run_tile(task) for task in plan.tasks]
    args = (plan.dem.spacing, plan.tolerances, "adaptive", plan.options, 101)

    def merge_in(order):
        scan = TileScan(len(results), plan.dem.shape, len(plan.tolerances))
        for i in order:
            scan.add(i, results[i].arrays)
        m = scan.merge(lambda i: results[i].arrays, *args)
        h = m.to_hierarchy()
        points = [h.point_row, h.point_col, h.point_z, h.point_level, h.point_filled]
        levels = [(lv.n_triangles, lv.n_points, lv.error, lv.rmse, lv.met, lv.passes, lv.created,
                   lv.triangles.tobytes(), lv.parent.tobytes(), lv.neighbours.tobytes()) for lv in h.levels]
        return [p.tobytes() for p in points], levels, [lv.mean_sliver for lv in m.levels]

    in_order = merge_in(range(len(results)))
    assert merge_in(np.random.default_rng(7).permutation(len(results))) == in_order
    assert merge_in(range(len(results) - 1, -1, -1)) == in_order
    # Points are ordered by level, then by post, across the whole DEM.
    h = merge_tiles(lambda i: results[i].arrays, len(results), plan.dem.shape, *args).to_hierarchy()
    key = h.point_level.astype(np.int64) * (251 * 301) + h.point_row.astype(np.int64) * 301 + h.point_col
    assert (np.diff(key) > 0).all()
    scan = TileScan(len(results), plan.dem.shape, len(plan.tolerances))
    scan.add(0, results[0].arrays)
    with pytest.raises(ValueError, match=f"expected the {len(results)} tiles' results, got 1"):
        scan.merge(lambda i: results[i].arrays, *args)


def test_the_same_output_in_process_with_two_workers_and_on_a_local_cluster(seam_voids, tmp_path):
    one, two, cluster = tmp_path / "one.gpkg", tmp_path / "two.gpkg", tmp_path / "cluster.gpkg"
    write_tiled(seam_voids, one, [40, 20, 10], 101, workers=1)
    write_tiled(seam_voids, two, [40, 20, 10], 101, workers=2)
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None,
                                  processes=True) as local:
        write_tiled(seam_voids, cluster, [40, 20, 10], 101, scheduler=local.scheduler_address)
    assert content(one) == content(two) == content(cluster)
    assert sorted(os.listdir(tmp_path)) == ["cluster.gpkg", "one.gpkg", "two.gpkg"]


def test_a_tiled_run_starts_its_worker_processes_once(seam_voids, tmp_path, monkeypatch):
    """The tiles, then the writer's parts and R*trees, run in the same processes: each counts once in
    the memory of the run."""
    pools = []

    class Counted(concurrent.futures.ProcessPoolExecutor):
        def __init__(self, *args, **kwargs):
            pools.append(args)
            super().__init__(*args, **kwargs)
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", Counted)
    write_tiled(seam_voids, tmp_path / "two.gpkg", [40, 20, 10], 101, workers=2)
    assert pools == [(2,)]
    write_tiled(seam_voids, tmp_path / "one.gpkg", [40, 20, 10], 101, workers=1)
    assert pools == [(2,)]
    assert content(tmp_path / "one.gpkg") == content(tmp_path / "two.gpkg")


def test_cancel_after_the_first_tile_leaves_no_output_and_no_part_file(seam_voids, tmp_path):
    out = tmp_path / "cancelled.gpkg"
    seen = []
    for workers in (1, 2):
        with pytest.raises(Cancelled):
            write_tiled(seam_voids, out, [40, 20, 10], 64, workers=workers,
                        progress=seen.append, is_cancelled=lambda: len(seen) > 2)
        assert list(tmp_path.iterdir()) == [] and not part_files(tmp_path)
        seen.clear()


def test_cancel_while_the_workers_write_leaves_no_output_and_no_part_file(seam_voids, tmp_path):
    out = tmp_path / "cancelled.gpkg"
    seen = []
    with pytest.raises(Cancelled):
        write_tiled(seam_voids, out, [40, 20, 10], 64, workers=2, progress=seen.append,
                    is_cancelled=lambda: bool(seen) and seen[-1] > 0.8)
    assert 0.8 < seen[-1] < 1  # in the writing
    assert list(tmp_path.iterdir()) == []


def test_a_tile_file_failing_in_the_writers_workers_leaves_no_output_and_no_part_file(seam_voids, tmp_path):
    """The writer's workers load the tiles' results themselves: one that cannot be read fails the write."""
    plan = plan_tiles(seam_voids, 101, [40, 20])
    parts = {}
    out = tmp_path / "out" / "failed.gpkg"
    out.parent.mkdir()
    with run_directory(tmp_path) as run:  # the tiles' results, as the pipeline keeps them
        for task in plan.tasks:
            with run.create(f"tile{task.index}.npz") as f:
                np.savez(f, **run_tile(task).arrays)
            parts[task.index] = run.file(f"tile{task.index}.npz")
        m = merge_tiles(functools.partial(core.pipeline._load_part, parts), len(parts), plan.dem.shape,
                        plan.dem.spacing, plan.tolerances, "adaptive", plan.options, 101)
        with open(run.path(parts[len(parts) - 1].name), "r+b") as f:  # damaged after the merge read it
            f.truncate(100)
        with pytest.raises(zipfile.BadZipFile, match="not a zip file"):  # numpy's, raised in a worker
            write_geopackage(out, m, plan.dem, workers=2)
    assert list(out.parent.iterdir()) == [] and os.listdir(tmp_path) == ["out"]


def test_a_tiled_run_keeps_its_tile_files_and_the_writers_parts_in_one_private_directory(
        seam_voids, tmp_path, monkeypatch):
    """The tiles' results and the writer's part files wait in one directory of the run's (safe_output),
    which the writer does not take for a killed run's: its process is this one."""
    from core.safe_output import RunDirectory
    made, seen = [], set()
    real = RunDirectory.made.__func__

    def spy(cls, folder, log=lambda message: None):
        made.append(real(cls, folder, log))
        return made[-1]
    monkeypatch.setattr(RunDirectory, "made", classmethod(spy))

    def progress(fraction):
        if made and os.path.isdir(made[0].directory):  # not after the end: then it is gone
            seen.update(os.listdir(made[0].directory))
    out = tmp_path / "long.gpkg"
    write_tiled(seam_voids, out, [40, 20, 10], 64, workers=2, progress=progress)
    assert len(made) == 1 and oct(os.stat(out).st_mode & 0o777) != "0o700"
    assert {"aht-run", "tile-0.npz", "long.gpkg"} <= seen and any(name.endswith(".sqlite") for name in seen), seen
    assert read_geopackage(out).levels[-1].n_triangles > 0 and not part_files(tmp_path)
    assert os.listdir(tmp_path) == ["long.gpkg"]


@pytest.fixture
def failing_tile(seam_voids, tmp_path):
    """A VRT whose middle part (inside one tile, off every seam) comes from a file that is not there:
    planning reads only seams and strips, so the failure happens in that tile's worker."""
    ds = gdal.Open(seam_voids)
    gone = tmp_path / "gone.tif"
    gdal.Translate(str(gone), ds, srcWin=[0, 0, 301, 251])
    ds = None
    vrt = tmp_path / "failing.vrt"
    gdal.BuildVRT(str(vrt), [seam_voids, str(gone)])
    text = vrt.read_text()
    # The second source covers only rows and columns 120..180 of the middle tile.
    head, tail = text.rsplit("<ComplexSource>", 1) if "<ComplexSource>" in text else text.rsplit("<SimpleSource>", 1)
    tail = tail.replace('<DstRect xOff="0" yOff="0" xSize="301" ySize="251"',
                        '<DstRect xOff="120" yOff="120" xSize="60" ySize="60"')
    tail = tail.replace('<SrcRect xOff="0" yOff="0" xSize="301" ySize="251"',
                        '<SrcRect xOff="120" yOff="120" xSize="60" ySize="60"')
    vrt.write_text(head + ("<ComplexSource>" if "<ComplexSource>" in text else "<SimpleSource>") + tail)
    os.remove(gone)
    return vrt


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failed_tile_leaves_no_output_and_no_part_file(failing_tile, tmp_path, workers):
    out = tmp_path / "out" / "failed.gpkg"
    out.parent.mkdir()
    with pytest.raises(InputError, match="GDAL could not read"):
        write_tiled(str(failing_tile), out, [40, 20, 10], 101, workers=workers, cell=16)
    assert list(out.parent.iterdir()) == []


def test_a_failed_tile_on_a_cluster_leaves_no_output(failing_tile, tmp_path):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "out" / "failed.gpkg"
    out.parent.mkdir()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as local:
        with pytest.raises(InputError, match="GDAL could not read"):
            write_tiled(str(failing_tile), out, [40, 20, 10], 101, cell=16, scheduler=local.scheduler_address)
    assert list(out.parent.iterdir()) == []


def _square(task, is_cancelled):
    return task * task


@pytest.mark.parametrize("ahead", [1, 16])
def test_ordered_results_come_in_order_drawing_at_most_ahead_per_worker(ahead):
    drawn = []

    def tasks():
        for i in range(40):
            drawn.append(i)
            yield i
    results = ordered_results(_square, tasks(), 2, ahead=ahead)
    first = next(results)
    # A lazy iterable's tasks are made only so far ahead: an untiled level's carry their rows.
    assert len(drawn) == 2 * ahead
    assert [first] + list(results) == [i * i for i in range(40)]


def test_results_closed_after_the_last_leave_a_shared_pool_running():
    # The writer closes its results when done: the pool it shares must not stop with them.
    with shared_pool(2):
        results = ordered_results(_square, range(3), 2)
        assert [next(results) for _ in range(3)] == [0, 1, 4]
        results.close()
        assert list(ordered_results(_square, range(5), 2)) == [0, 1, 4, 9, 16]


@pytest.mark.parametrize("call, message", [
    (dict(size=1), "tile size: expected a whole number of posts >= 2, got 1"),
    (dict(size=50, max_triangles=500), "a cap counts a whole level"),
    (dict(size=50, method="delaunay"), "method: expected one of"),
])
def test_bad_tiled_runs_are_refused_before_the_work(seam_voids, call, message):
    call = dict(call)
    with pytest.raises(InputError, match=message):
        plan_tiles(seam_voids, call.pop("size"), [40, 20], Options(**call))


def test_the_cli_runs_tiles_and_refuses_a_scheduler_without_them(seam_voids, tmp_path):
    env = dict(os.environ, GDAL_PAM_ENABLED="NO")
    out = tmp_path / "cli.gpkg"
    done = subprocess.run([sys.executable, "-m", "core", seam_voids, str(out), "--tolerances", "40,20",
                           "--tile-size", "101", "--workers", "2"], cwd=REPO, capture_output=True, text=True,
                          env=env, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    assert [line.split()[:2] for line in done.stdout.splitlines()[1:3]] == [["1", "40"], ["2", "20"]]
    untiled = subprocess.run([sys.executable, "-m", "core", seam_voids, str(tmp_path / "untiled.gpkg"), "--tolerances",
                              "40,20", "--workers", "2"], cwd=REPO, capture_output=True, text=True, env=env,
                             stdin=subprocess.DEVNULL)  # without tiles, workers bind the rows
    assert untiled.returncode == 0, untiled.stderr
    assert read_geopackage(tmp_path / "untiled.gpkg").levels[-1].n_triangles > 0
    for extra, message in ((["--scheduler", "tcp://127.0.0.1:1"], "shares out tiles: expected a tile size too"),
                           (["--workers", "-1"], "workers: expected 0 (one per core) or a whole number")):
        refused = subprocess.run([sys.executable, "-m", "core", seam_voids, str(tmp_path / "x.gpkg"), "--tolerances",
                                  "40", *extra], cwd=REPO, capture_output=True, text=True, env=env,
                                 stdin=subprocess.DEVNULL)
        assert refused.returncode == 2 and message in refused.stderr, refused.stderr
    assert not (tmp_path / "x.gpkg").exists()


def test_an_untiled_run_does_not_import_dask(tmp_path):
    code = ("import sys\nfrom core.__main__ import main\n"
            f"main([{str(data.DEM_DIR / 'N44W072.hgt')!r}, {str(tmp_path / 'a.gpkg')!r}, '--tolerances', '400'])\n"
            "assert 'dask' not in sys.modules and 'distributed' not in sys.modules, 'dask imported'\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, env=dict(os.environ, GDAL_PAM_ENABLED="NO"))
    assert done.returncode == 0, done.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc settings")
def test_a_dask_worker_gets_back_glibcs_adaptive_malloc():
    # Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536: every 1 MiB temporary is then
    # mapped afresh, its 256 pages faulted in each time, unless the worker undoes it.
    code = ("import resource, sys, numpy as np\n"
            "from core.parallel import cluster as workers\n"
            "if sys.argv[1] == 'undone':\n"
            "    workers._adaptive_malloc()\n"
            "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
            "for _ in range(200):\n"
            "    np.ones(1 << 17)\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)\n")
    env = dict(os.environ, MALLOC_TRIM_THRESHOLD_="65536")
    faults = {how: int(subprocess.run([sys.executable, "-c", code, how], cwd=REPO, env=env, capture_output=True,
                                      text=True, check=True).stdout)
              for how in ("as set", "undone")}
    assert faults["as set"] > 200 * 200, faults
    assert faults["undone"] < faults["as set"] / 10, faults
