# SPDX-License-Identifier: GPL-2.0-or-later
"""numba's kernels (core/engine/kernels.py) against the numpy path: exactly the same arrays, on
real DEMs and on hypothesis grids; and how the path is chosen (core/engine/compiled.py)."""
import dataclasses
import os
import re
import subprocess
import sys
import types

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from core import InputError, build_hierarchy, run
from core.engine import compiled, geometry, guard, planning
from core.pipeline import warm_engine_in_background
from core.engine.raster_stats import Grid, _setup, triangle_stats

import data
from golden import GOLDEN, GOLDEN_CASES, content_digest
from test_engine import window
from test_random_terrain import cases

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def kernels():
    module = compiled.kernels()
    if module is None:
        pytest.skip(compiled.describe())
    return module


def assert_same(a, b, where="hierarchy"):
    """Every field of two hierarchies (or levels) equal, arrays bit for bit."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, tuple) and x and dataclasses.is_dataclass(x[0]):
            assert len(x) == len(y)
            for i, (p, q) in enumerate(zip(x, y)):
                assert_same(p, q, f"{where}.{f.name}[{i}]")
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f"{where}.{f.name}"
        else:
            assert x == y or (x != x and y != y), f"{where}.{f.name}: {x} != {y}"


def both_paths(kernels, build):
    with compiled.running(None):
        expected = build()
    with compiled.running(kernels):
        got = build()
    return expected, got


# Real terrain: voids (N47E011, N45E006), a flat lake (S17W069), low relief; every option at stake.
CROPS = {
    "alps_voids": ("N47E011.hgt", 300, 420, 120),
    "mont_blanc_voids": ("N45E006.hgt", 300, 300, 100),
    "altiplano_lake": ("S17W069.hgt", 200, 360, 100),
    "prairie": ("pysheds_dem.tif", 150, 150, 90),
}
CONFIGS = {
    "default": {},
    "paper": dict(start="rectangle", flips=False, guard=False, worst_first=False),
    "defloriani": dict(method="defloriani"),
    "percent_usual_capped": dict(significance="percent", percent=60.0, centre="usual",
                                 max_triangles=(400, 1200, 3000, 0, 0)),
    "rectangle_no_flips": dict(start="rectangle", flips=False),
    "cell_5": dict(cell=5),
}


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("crop", CROPS)
def test_real_dems_give_the_same_hierarchy_on_both_paths(kernels, crop, config):
    z, valid, spacing = window(*CROPS[crop])
    assert_same(*both_paths(kernels, lambda: build_hierarchy(z, valid, spacing, (80, 40, 20, 10, 5),
                                                             **CONFIGS[config])))


@settings(max_examples=40, deadline=None)
@given(cases())
def test_random_grids_give_the_same_hierarchy_on_both_paths(kernels, case):
    z, valid, spacing, tolerances, options = case

    def build():
        try:
            return build_hierarchy(z, valid, spacing, tolerances, **options)
        except InputError as e:  # a cap below the start's triangle count is refused, rightly
            assume("the start has" not in str(e))
            raise
    assert_same(*both_paths(kernels, build))


@st.composite
def triangles(draw):
    """Triangles over a real crop with voids (large ones too), with random exact and owned edges."""
    rows, cols = 260, 300
    n = draw(st.integers(1, 30))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    reach = draw(st.sampled_from([3, 12, 60, 250]))
    R = rng.integers(0, rows, (n, 1)) + rng.integers(-reach, reach + 1, (n, 3))
    C = rng.integers(0, cols, (n, 1)) + rng.integers(-reach, reach + 1, (n, 3))
    R, C = np.clip(R, 0, rows - 1), np.clip(C, 0, cols - 1)
    area = (R[:, 1] - R[:, 0]) * (C[:, 2] - C[:, 0]) - (C[:, 1] - C[:, 0]) * (R[:, 2] - R[:, 0])
    R, C = R[area != 0], C[area != 0]
    turn = area[area != 0] < 0  # counter-clockwise on the map
    R[turn], C[turn] = R[turn][:, [0, 2, 1]], C[turn][:, [0, 2, 1]]
    exact, own = rng.random((len(R), 3)) < 0.3, rng.random((len(R), 3)) < 0.5
    return R, C, exact, own, draw(st.booleans()), draw(st.sampled_from([(1.0, 1.0), (66.3, 92.6), (30.0, 7.5)]))


@settings(max_examples=150, deadline=None)
@given(triangles())
def test_triangle_stats_are_the_same_on_both_paths(kernels, case):
    R, C, exact, own, full, spacing = case
    z, valid, _ = window("N47E011.hgt", 300, 420, 260, 300)
    grid = Grid(z, valid, spacing)
    Z = grid.z[R * grid.cols + C]
    expected = triangle_stats(grid, R, C, Z, exact, own, full=full, kernels=None)
    got = triangle_stats(grid, R, C, Z, exact, own, full=full, kernels=kernels)
    for name, a, b in zip(("region_error", "region_post", "sse", "count", "n_valid"), expected, got):
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    # The set-up too, whose last bits the outputs above seldom show (an obtuse corner's reach).
    R, C, m = R.astype(grid.int), C.astype(grid.int), len(R)
    setup = (np.empty((15, m), grid.int), np.empty((7, m)), np.empty((m, 6)), np.empty(m, np.int8),
             np.empty(m, np.int64))
    kernels.triangle_setup(R, C, Z, exact, own, grid.valid, grid.cols, grid.dx, grid.dy, grid.near, *setup)
    for name, a, b in zip(("ints", "floats", "corner", "valid_vertices", "counts"),
                          _setup(grid, R, C, Z, exact, own), setup):
        assert np.array_equal(a, b), name


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 60), st.integers(0, 2 ** 32 - 1),
       st.sampled_from([(1.0, 1.0), (30.0, 30.0), (23.2, 30.9), (0.1, 7.0), (1e-3, 1e3)]))
def test_slivers_and_longest_edges_are_the_same_on_both_paths(kernels, n, seed, spacing):
    """geometry.sliver and guard's thin triangles and longest edges, bit for bit: on small grids,
    so that collinear and repeated corners (inf, nan) and edges of equal length (ties) are common."""
    rng = np.random.default_rng(seed)
    size = int(rng.integers(2, 6))
    pr, pc = rng.integers(0, size, 3 * n), rng.integers(0, size, 3 * n)
    V = rng.permutation(3 * n).reshape(n, 3).astype(np.int32)
    grid = Grid(np.zeros((size, size)), np.ones((size, size), bool), spacing)
    mesh = types.SimpleNamespace(grid=grid, V=V, pr=pr, pc=pc)
    ids = rng.permutation(n)[:int(rng.integers(0, n + 1))]
    r, c = pr[V[ids]], pc[V[ids]]
    with np.errstate(all="ignore"):
        with compiled.running(None):
            expected = geometry.sliver(grid, r, c), guard._thin_longest(mesh, ids)
            nested = geometry.sliver(grid, r.reshape(-1, 1, 3), c.reshape(-1, 1, 3))
        with compiled.running(kernels):
            got = geometry.sliver(grid, r, c), guard._thin_longest(mesh, ids)
            nested_got = geometry.sliver(grid, r.reshape(-1, 1, 3), c.reshape(-1, 1, 3))
    np.testing.assert_array_equal(got[0], expected[0])  # nan where nan, bit for bit elsewhere
    np.testing.assert_array_equal(nested_got, nested)
    for a, b in zip(got[1], expected[1]):
        assert np.array_equal(a, b)


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 60), st.integers(0, 2 ** 32 - 1), st.sampled_from([(1.0, 1.0), (23.2, 30.9), (0.1, 7.0)]))
def test_diagonals_and_turned_children_are_the_same_on_both_paths(kernels, n, seed, spacing):
    """planning's choice of diagonal and its check for children turned over, on random corners,
    split points and centres of a small grid (many collinear and turned-over children, many ties)."""
    rng = np.random.default_rng(seed)
    size = int(rng.integers(2, 7))
    grid = Grid(np.zeros((size, size)), np.ones((size, size), bool), spacing)
    plan = planning.Plan(ids=np.arange(n), Rv=rng.integers(0, size, (n, 3)), Cv=rng.integers(0, size, (n, 3)),
                         EA=rng.integers(-1, size * size, (n, 3)), centre_post=rng.integers(-1, size * size, n),
                         sig=np.zeros((n, 3), bool), kind=rng.integers(0, 7, n).astype(np.int8),
                         rot=rng.integers(0, 3, n))
    rows = np.flatnonzero(rng.random(n) < 0.8)
    bent = rng.random((n, 3)) < 0.3
    results = []
    for path in (None, kernels):
        p = dataclasses.replace(plan, kind=plan.kind.copy())
        with compiled.running(path), np.errstate(all="ignore"):
            results.append((planning._choose_and_check(grid, p, rows, bent), p.kind))
    (bad, kind), (bad_got, kind_got) = results
    assert bad_got.dtype == bad.dtype and np.array_equal(bad_got, bad)
    assert kind_got.dtype == kind.dtype and np.array_equal(kind_got, kind)


def test_one_large_triangle_sums_as_reduceat_does(kernels):
    """Above 8192 posts np.add.reduce sums in buffers and rounds otherwise: the kernel follows reduceat."""
    z, valid, spacing = window("N45E006.hgt", 0, 0, 700)
    grid = Grid(z, valid, spacing)
    R, C = np.array([[0, 699, 699], [0, 699, 0]]), np.array([[0, 0, 699], [0, 699, 699]])
    Z = grid.z[R * grid.cols + C]
    exact, own = np.ones((2, 3), bool), np.ones((2, 3), bool)
    expected = triangle_stats(grid, R, C, Z, exact, own, full=True, kernels=None)
    got = triangle_stats(grid, R, C, Z, exact, own, full=True, kernels=kernels)
    for a, b in zip(expected, got):
        assert np.array_equal(a, b)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 40000), st.integers(0, 2 ** 32 - 1))
def test_the_sum_is_np_add_reduceat_s(kernels, n, seed):
    a = np.random.default_rng(seed).random(n) * 1e3
    a[a < 300] = 0.0
    assert kernels.reduceat_sum(a, n) == np.add.reduceat(np.r_[a, 1.0], [0, n])[0]


def chosen(env, code="print(compiled.describe())"):
    done = subprocess.run([sys.executable, "-c", f"from core.engine import compiled\n{code}"], cwd=REPO,
                          env={**os.environ, **env}, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


# What the log says of the measuring kernel's threads: one per core, on a thread-safe layer.
ON = f"{os.cpu_count()} threads" if (os.cpu_count() or 1) > 1 else "one thread"


def test_the_kernels_measure_on_a_thread_per_core_and_on_one_in_a_pool_or_dask_worker(kernels, tmp_path):
    said = chosen({}, "print(compiled.describe(), compiled.kernels().measure_posts.__name__)")
    if (os.cpu_count() or 1) > 1:
        assert re.fullmatch(rf"engine: numba \S+ kernels on {ON} \(cached in .*\) measure_posts", said), said
    # A pool's worker process: the workers are the run's parallelism.
    (tmp_path / "path_of_worker.py").write_text(
        "def describe(task, is_cancelled):\n"
        "    from core.engine import compiled\n"
        "    return compiled.describe(), compiled.kernels().measure_posts.__name__\n")
    code = ("from core.parallel.pool import run_tasks\nfrom path_of_worker import describe\n"
            "run_tasks(describe, [0, 1], workers=2, on_result=print)")
    said = chosen({"PYTHONPATH": f"{tmp_path}:{REPO}"}, code).splitlines()
    one = r"\('engine: numba \S+ kernels on one thread \(cached in .*\)', 'measure_small'\)"
    assert len(said) == 2 and all(re.fullmatch(one, line) for line in said), said
    # A Dask worker: the workers are the parallelism there too.
    code = ("import distributed\nfrom core.parallel.pool import run_tasks\nfrom path_of_worker import describe\n"
            "with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,\n"
            "                              dashboard_address=None) as cluster:\n"
            "    run_tasks(describe, [0, 1], scheduler=cluster.scheduler_address, on_result=print)")
    said = chosen({"PYTHONPATH": f"{tmp_path}:{REPO}"}, code).splitlines()
    assert len(said) == 2 and all(re.fullmatch(one, line) for line in said), said
    said = chosen({"NUMBA_THREADING_LAYER": "workqueue"}, "print(compiled.describe())")
    assert " kernels on one thread " in said, said  # numba's own layer: not for several threads (QGIS's)


def test_aht_numba_0_runs_numpy():
    assert chosen({"AHT_NUMBA": "0"}) == "engine: numpy (AHT_NUMBA=0)"


def test_without_a_writable_cache_the_kernels_are_compiled_all_the_same(kernels):
    # /dev/null is not a folder, not even for root.
    said = chosen({"NUMBA_CACHE_DIR": "/dev/null/aht"}, "print(compiled.describe(), compiled.kernels() is None)")
    assert re.fullmatch(rf"engine: numba \S+ kernels on {ON} \(no usable cache folder: compiled in each run\) False",
                        said), said


def test_a_cache_that_fails_compiles_without_it_rather_than_run_numpy(kernels, tmp_path):
    code = ("real, calls = compiled._warm_up, []\n"
            "def failing_once(module, measure=None):\n"
            "    calls.append(compiled.caching())\n"
            "    if len(calls) == 1:\n"
            "        raise OSError('a cache numba cannot read')\n"
            "    real(module, measure)\n"
            "compiled._warm_up = failing_once\n"
            "print(compiled.describe(), compiled.kernels() is None, calls)")
    said = chosen({"NUMBA_CACHE_DIR": str(tmp_path)}, code)
    assert re.fullmatch(rf"engine: numba \S+ kernels on {ON} \(no usable cache folder: compiled in each run\) "
                        r"False \[True, False, False\]", said), said


def test_the_cache_folder_is_numba_cache_dir_or_the_given_one_or_the_user_cache(tmp_path, monkeypatch):
    monkeypatch.delenv(compiled.FOLDER_VARIABLE, raising=False)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert compiled.cache_folder() == str(tmp_path / "numba")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled.cache_folder() == str(tmp_path / "xdg" / "aht" / "numba")
    monkeypatch.setenv(compiled.FOLDER_VARIABLE, "")  # set_cache_folder's: undone after the test
    compiled.set_cache_folder(str(tmp_path / "profile"))
    assert compiled.cache_folder() == str(tmp_path / "profile")
    assert os.path.isdir(tmp_path / "profile")


def test_a_run_on_a_small_dem_takes_the_numpy_path_unless_told(kernels, tmp_path, monkeypatch):
    demo = os.path.join(REPO, "resources", "mount_washington_srtm3.tif")  # 200 x 200 posts
    for value, expected in (("", "engine: numpy (a DEM of 40,000 posts, under the 250,000 from which numba's "
                                 "kernels pay for their loading)"), ("1", compiled.describe())):
        monkeypatch.setenv("AHT_NUMBA", value)
        said = []
        run(demo, tmp_path / "tin.gpkg", "80,40", on_info=said.append)
        assert said[1] == expected and compiled.describe() == compiled._choose()[1]
    assert compiled.describe().startswith("engine: numba ")


def test_without_numba_the_numpy_path_runs_and_says_how_to_get_numba(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba raises ImportError
    monkeypatch.delenv("AHT_NUMBA", raising=False)
    module, said = compiled._load()
    assert module is None
    assert said.startswith("engine: numpy (numba not installed: apt install python3-numba, or pip install numba")


def test_a_run_without_numba_writes_the_golden_file(tmp_path):
    """A Python without numba (a QGIS without it): the numpy path, said so, and the same file."""
    file, _, options = GOLDEN_CASES["helens_cell12"]
    out = tmp_path / "tin.gpkg"
    code = ("import sys\nsys.modules['numba'] = None  # import numba raises ImportError\n"
            "from core.__main__ import main\nsys.exit(main(sys.argv[1:]))")
    done = subprocess.run([sys.executable, "-c", code, str(data.DEM_DIR / file), str(out), "--tolerances",
                           "80,40,20,10", "-q", *options], cwd=REPO, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "AHT_NUMBA": "1", "GDAL_PAM_ENABLED": "NO"})
    assert done.returncode == 0, done.stderr
    assert "engine: numpy (numba not installed: apt install python3-numba" in done.stderr
    assert content_digest(out) == GOLDEN["helens_cell12"]


def test_the_kernels_are_warmed_in_the_background_once(kernels, tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    process = warm_engine_in_background(sys.executable)
    assert process is not None and process.wait(timeout=600) == 0
    cached = [name for _, _, names in os.walk(tmp_path / "cache") for name in names]
    assert any(name.startswith("kernels.measure_small") for name in cached), cached
    assert warm_engine_in_background(sys.executable) is None  # nothing left to do
    monkeypatch.setenv("AHT_NUMBA", "0")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "other"))
    assert warm_engine_in_background(sys.executable) is None
