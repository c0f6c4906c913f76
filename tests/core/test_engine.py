# SPDX-License-Identifier: GPL-2.0-or-later
"""The engine on real terrain: every guarantee of the core, checked independently."""
import functools
import hashlib

import numpy as np
import pytest

from core import Cancelled, InputError, build_hierarchy, read_dem
from core.hierarchy import CENTRE, EDGE, FLIPPED, INITIAL
from core.engine.raster_stats import Grid
from core.engine.start import grid_start

import data
from invariants import check_hierarchy

DEM = str(data.DEM_DIR)
# The paper-like 75 x 75 windows of MANIFEST.md: (file, row, col).
WINDOWS = {
    "plateaus": ("S17W069.hgt", 600, 960),
    "flat": ("pysheds_dem.tif", 195, 165),
    "foothills": ("N47E011.hgt", 345, 420),
    "rugged": ("N45E006.hgt", 660, 345),
}
OPTIONS = {  # the paper's options 1 to 4
    1: dict(significance="tolerance", centre="edge"),
    2: dict(significance="percent", centre="edge"),
    3: dict(significance="tolerance", centre="usual"),
    4: dict(significance="percent", centre="usual"),
}
TOLERANCES = (80, 40, 20, 10)
# The paper's algorithm exactly, and the defaults with one part left out at a time.
PAPER = dict(start="rectangle", flips=False, guard=False, worst_first=False)
CONFIGS = {
    "default": {},
    "paper": PAPER,
    "grid, no flips": dict(flips=False),
    "rectangle, flips": dict(start="rectangle"),
    "no guard, no worst first": dict(guard=False, worst_first=False),
}


@functools.lru_cache(maxsize=None)
def dem(name):
    return read_dem(f"{DEM}/{name}")


def window(name, row, col, rows, cols=None):
    d = dem(name)
    cols = cols or rows
    return d.z[row:row + rows, col:col + cols], d.valid[row:row + rows, col:col + cols], d.spacing


@functools.lru_cache(maxsize=None)
def built(name, row, col, size, method="adaptive", option=1, tolerances=TOLERANCES, config="default"):
    z, valid, spacing = window(name, row, col, size)
    kw = OPTIONS[option] if method == "adaptive" else {}
    return build_hierarchy(z, valid, spacing, tolerances, method=method, **kw, **CONFIGS[config]), z, valid


@pytest.mark.parametrize("terrain", WINDOWS)
@pytest.mark.parametrize("method, option", [("adaptive", 1), ("adaptive", 2), ("adaptive", 3),
                                            ("adaptive", 4), ("defloriani", 1)])
@pytest.mark.parametrize("config", ["default", "paper"])
def test_paper_windows_keep_every_guarantee(terrain, method, option, config):
    h, z, valid = built(*WINDOWS[terrain], 75, method, option, config=config)
    check_hierarchy(h, z, valid, overlap_with_shapely=True)
    assert [level.tolerance for level in h.levels] == list(TOLERANCES)
    assert all(level.met for level in h.levels)


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("method", ["adaptive", "defloriani"])
def test_every_configuration_keeps_every_guarantee(config, method):
    for terrain in ("rugged", "plateaus"):
        h, z, valid = built(*WINDOWS[terrain], 75, method, config=config)
        check_hierarchy(h, z, valid, overlap_with_shapely=True)
        codes = set(np.unique(np.concatenate([level.split for level in h.levels])).tolist())
        assert (FLIPPED in codes) == CONFIGS[config].get("flips", True), codes


# What the paper's configuration gave before the start, flips, guard and worst-first order
# existed (levels 160/80/40/20/10 m): it must stay exactly that, so that the paper's tables
# can be reproduced. (triangles per level, sha256 of every level's arrays and the points)
PAPER_OUTPUT = {
    "plateaus option 1": ([6, 63, 200, 516, 1169], "9f233789872919b4"),
    "plateaus option 2": ([8, 77, 194, 500, 1145], "5ae854596ee2491d"),
    "plateaus option 3": ([8, 77, 234, 566, 1187], "a24a5b01a3217596"),
    "plateaus option 4": ([12, 93, 212, 532, 1169], "6e4562981da4b2ea"),
    "flat option 1": ([2, 2, 2, 6, 45], "c29450712da03dd5"),
    "flat option 2": ([2, 2, 2, 6, 41], "c92b4a1e52a9270e"),
    "flat option 3": ([2, 2, 2, 6, 55], "cbac4f1796eaf33c"),
    "flat option 4": ([2, 2, 2, 6, 53], "36db703da3213ef7"),
    "foothills option 1": ([6, 16, 89, 304, 757], "4312e834f809a787"),
    "foothills option 2": ([6, 16, 95, 326, 791], "86006fb06fb9dd97"),
    "foothills option 3": ([6, 26, 125, 368, 843], "273ea16ecd544713"),
    "foothills option 4": ([14, 32, 141, 316, 817], "1b4f1745bb1cb664"),
    "rugged option 1": ([55, 245, 711, 1910, 3634], "bfe983437a389e88"),
    "rugged option 2": ([71, 307, 861, 1986, 3816], "0715bff1f00fe635"),
    "rugged option 3": ([71, 313, 861, 2068, 3892], "66bd668daba11960"),
    "rugged option 4": ([97, 367, 979, 2156, 3888], "8959445d8ec6fc0f"),
}


@pytest.mark.parametrize("case", PAPER_OUTPUT)
def test_the_paper_configuration_is_exactly_the_paper_algorithm_as_before(case):
    terrain, _, option = case.split()
    z, valid, spacing = window(*WINDOWS[terrain], 75)
    h = build_hierarchy(z, valid, spacing, (160, 80, 40, 20, 10), **OPTIONS[int(option)], **PAPER)
    digest = hashlib.sha256()
    for level in h.levels:
        for a in (level.triangles, level.parent, level.neighbours, level.max_error, level.split):
            digest.update(np.ascontiguousarray(a).tobytes())
    digest.update(h.point_row.tobytes())
    digest.update(h.point_col.tobytes())
    assert ([level.n_triangles for level in h.levels], digest.hexdigest()[:16]) == PAPER_OUTPUT[case]


@pytest.mark.parametrize("name, row, col, size", [
    ("N45E006.hgt", 80, 1040, 160),            # voids on the peaks
    ("S17W069.hgt", 360, 200, 160),            # Lake Titicaca, perfectly flat, beside its shore; voids
    ("n00_e006_3arc_v2.dt1", 720, 480, 160),   # DTED: island, sea, voids
    ("SainteHelens.dem", 0, 0, 200),           # USGS: skewed nodata corners of the quad
])
def test_real_voids_sea_and_skewed_borders(name, row, col, size):
    z, valid, spacing = window(name, row, col, size)
    assert (~valid).any(), "the window was chosen to hold nodata"
    for method in ("adaptive", "defloriani"):
        for config in ("default", "paper"):
            h = build_hierarchy(z, valid, spacing, TOLERANCES, method=method, **CONFIGS[config])
            check_hierarchy(h, z, valid)
            # A vertex on nodata only where the start put one: the domain's corners, or the grid's.
            if h.options["cell"]:
                points, _ = grid_start(Grid(z, valid, spacing), h.options["cell"])
                start = set(map(tuple, points.tolist()))
            else:
                start = {(0, 0), (0, z.shape[1] - 1), (z.shape[0] - 1, 0), (z.shape[0] - 1, z.shape[1] - 1)}
            filled = set(zip(h.point_row[h.point_filled].tolist(), h.point_col[h.point_filled].tolist()))
            assert filled <= start


def test_nodata_corner_is_filled_from_valid_neighbours():
    z = np.add.outer(np.arange(20.0), np.arange(30.0)) * 3
    valid = np.ones(z.shape, bool)
    valid[:4, :4] = False  # a void at the top-left corner
    h = build_hierarchy(z, valid, (30, 30), (5, 1))
    check_hierarchy(h, z, valid)
    corner = np.flatnonzero((h.point_row == 0) & (h.point_col == 0))
    assert h.point_filled[corner].all()
    # Filled from the void's valid rim (heights 12..21 here), not from the nodata value.
    assert 10 <= h.point_z[corner][0] <= 25


def test_triangles_holding_no_valid_post_are_left_out():
    z = np.zeros((40, 40))
    z[:, 20:] = np.add.outer(np.arange(40.0), np.arange(20.0)) ** 1.5
    valid = np.zeros(z.shape, bool)
    valid[:, 20:] = True  # the left half is a void
    h = build_hierarchy(z, valid, (30, 30), (20, 5, 1))
    check_hierarchy(h, z, valid)
    for level in h.levels:
        cols = h.point_col[level.triangles]
        assert (cols.max(axis=1) >= 20).all(), "a triangle over the void alone was written"


def test_option_1_is_five_times_less_slivery_than_de_floriani():
    for terrain, where in WINDOWS.items():
        adaptive = built(*where, 75, "adaptive", 1, config="paper")[0].levels[-1]
        baseline = built(*where, 75, "defloriani", 1, config="paper")[0].levels[-1]
        if baseline.n_triangles > 10:  # the flat window is two triangles until 10 m
            assert adaptive.mean_sliver <= baseline.mean_sliver / 5, terrain


def test_same_input_same_output_bit_for_bit():
    z, valid, spacing = window("N47E011.hgt", 300, 400, 120)
    a = build_hierarchy(z, valid, spacing, TOLERANCES, significance="percent")
    b = build_hierarchy(z.copy(), valid.copy(), spacing, TOLERANCES, significance="percent")
    for name in ("point_row", "point_col", "point_z", "point_level", "point_filled"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    for la, lb in zip(a.levels, b.levels):
        for name in ("triangles", "parent", "neighbours", "max_error", "split", "sliver"):
            assert getattr(la, name).tobytes() == getattr(lb, name).tobytes()
        assert (la.error, la.rmse, la.passes, la.created) == (lb.error, lb.rmse, lb.passes, lb.created)


def test_cap_stops_a_level_and_records_the_error_reached():
    z, valid, spacing = window("N45E006.hgt", 600, 300, 120)
    free = build_hierarchy(z, valid, spacing, TOLERANCES)
    cap = int(free.levels[1].n_triangles * 0.85)
    h = build_hierarchy(z, valid, spacing, TOLERANCES, max_triangles=cap)
    check_hierarchy(h, z, valid)
    assert h.levels[0].met and h.levels[0].n_triangles <= cap
    for level in h.levels[1:]:
        assert not level.met
        assert level.n_triangles <= cap
        assert level.error > level.tolerance
    assert h.levels[1].n_triangles > 0.9 * cap, "the cap should be approached, not stopped far below"
    # Never worse than the level above: a capped level keeps no state that raised the error.
    errors = [level.error for level in h.levels]
    assert errors == sorted(errors, reverse=True) and errors[1] < errors[0], errors


def test_progress_rises_to_one_and_cancel_stops_the_work():
    z, valid, spacing = window("N45E006.hgt", 600, 300, 100)
    seen = []
    build_hierarchy(z, valid, spacing, TOLERANCES, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) > 10
    calls = []

    def cancel_after_some():
        calls.append(1)
        return len(calls) > 20

    with pytest.raises(Cancelled):
        build_hierarchy(z, valid, spacing, TOLERANCES, is_cancelled=cancel_after_some)
    assert len(calls) == 21


def test_split_patterns_and_parents():
    h, z, valid = built(*WINDOWS["rugged"], 75, config="paper")
    assert (h.levels[0].parent == -1).all()
    used = set()
    for level in h.levels:
        used |= set(np.unique(level.split).tolist())
    assert {CENTRE, EDGE} <= used and INITIAL not in used and FLIPPED not in used
    for terrain in WINDOWS:
        # De Floriani inserts one point per triangle and pass: inside it (three children) or on
        # an edge (two on each side), never the adaptive patterns with two or more points.
        baseline = built(*WINDOWS[terrain], 75, "defloriani", config="paper")[0]
        for level in baseline.levels:
            assert set(np.unique(level.split).tolist()) <= {INITIAL, CENTRE, EDGE}, terrain
    assert {CENTRE, EDGE} <= set(np.unique(built(*WINDOWS["rugged"], 75, "defloriani",
                                                 config="paper")[0].levels[-1].split).tolist())


def test_small_and_flat_grids():
    h = build_hierarchy(np.array([[1.0, 2.0], [3.0, 5.0]]), None, (1, 1), (10, 1, 0.5))
    assert [level.n_triangles for level in h.levels] == [2, 2, 2]
    flat = np.full((50, 70), 3815.0)  # Lake Titicaca is this flat
    h = build_hierarchy(flat, None, (90, 90), TOLERANCES)
    check_hierarchy(h, flat, None)
    assert all(level.n_triangles == 2 and level.error == 0 for level in h.levels)
    bowl = np.add.outer(np.arange(30.0), np.arange(30.0)) ** 2
    nan = np.where(np.add.outer(np.arange(30), np.arange(30)) % 7 == 0, np.nan, bowl)
    h = build_hierarchy(nan, None, (30, 30), (50, 10, 2))
    check_hierarchy(h, nan, None)


def test_given_initial_triangulation():
    z, valid, spacing = window("N47E011.hgt", 300, 400, 61)
    points = np.array([[0, 0], [60, 0], [60, 60], [0, 60], [30, 30]])
    triangles = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    h = build_hierarchy(z, valid, spacing, TOLERANCES, initial=(points, triangles))
    check_hierarchy(h, z, valid)
    assert h.initial_triangles == 4
    with pytest.raises(InputError, match="overlap"):
        build_hierarchy(z, valid, spacing, TOLERANCES, initial=(points, np.array([[0, 1, 2], [0, 2, 3], [0, 1, 4]])))
    # The middle of the diagonal is a vertex on one side only: a T-junction.
    with pytest.raises(InputError, match="T-junction"):
        build_hierarchy(z, valid, spacing, TOLERANCES,
                        initial=(points, np.array([[0, 1, 2], [0, 4, 3], [4, 2, 3]])))


@pytest.mark.parametrize("z, valid, spacing, tolerances, kw, message", [
    (np.zeros((1, 5)), None, (1, 1), (1,), {}, "no triangle can be made"),
    (np.zeros((5,)), None, (1, 1), (1,), {}, "2-D"),
    (np.full((4, 4), np.nan), None, (1, 1), (1,), {}, "every post is nodata"),
    (np.where(np.eye(4), np.inf, 1.0), None, (1, 1), (1,), {}, "nodata value the file does not declare"),
    (np.where(np.eye(4), 3.4e38, 1.0), None, (1, 1), (1,), {}, "nodata value the file does not declare"),
    (np.zeros((4, 4)), np.ones((3, 3), bool), (1, 1), (1,), {}, "shape"),
    (np.zeros((4, 4)), None, (0, 1), (1,), {}, "spacing"),
    (np.zeros((4, 4)), None, (1, 1), (), {}, "got nothing"),
    (np.zeros((4, 4)), None, (1, 1), (10, 20), {}, "decrease"),
    (np.zeros((4, 4)), None, (1, 1), (10, 10), {}, "appears twice"),
    (np.zeros((4, 4)), None, (1, 1), (10, -1), {}, "positive"),
    (np.zeros((4, 4)), None, (1, 1), ("ten",), {}, "numbers"),
    (np.zeros((4, 4)), None, (1, 1), tuple(range(20, 0, -1)), {}, "at most 16"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"method": "greedy"}, "method"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"percent": 0}, "percent"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"percent": 101}, "percent"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"max_triangles": -1}, "max_triangles"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"significance": "loud"}, "significance"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"start": "hexagons"}, "start: expected one of"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"cell": 1}, "cell: expected 0"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"cell": -3}, "cell: expected 0"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"cell": 2.5}, "cell: expected 0"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"cell": True}, "cell: expected 0"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"flips": "yes"}, "flips: expected True or False"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"guard": 1}, "guard: expected True or False"),
    (np.zeros((4, 4)), None, (1, 1), (1,), {"worst_first": None}, "worst_first: expected True or False"),
])
def test_bad_input_is_named(z, valid, spacing, tolerances, kw, message):
    with pytest.raises(InputError, match=message):
        build_hierarchy(z, valid, spacing, tolerances, **kw)


def test_the_core_runs_without_qgis():
    import subprocess
    import sys

    code = ("import sys, core, core.__main__\n"
            "assert not [m for m in sys.modules if m.split('.')[0] in ('qgis', 'PyQt5')], 'the core imported QGIS'\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(data.REPO))
    assert done.returncode == 0, done.stderr
