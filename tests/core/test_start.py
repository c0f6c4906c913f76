# SPDX-License-Identifier: GPL-2.0-or-later
"""The grid start: conforming by construction, and sized from the DEM so that level 1 is not forced."""
import functools

import numpy as np
import pytest
from hypothesis import given, strategies as st

from core import build_hierarchy, read_dem
from core.hierarchy import INITIAL
from core.engine.raster_stats import Grid
from core.engine import start
from core.engine.start import LADDER, FLAT_SHARE, automatic_cell, choose_cell, grid_start

import data


@functools.lru_cache(maxsize=None)
def dem(name):
    return read_dem(f"{data.DEM_DIR}/{name}")


def orient(r0, c0, r1, c1, r2, c2):
    return (r1 - r0) * (c2 - c0) - (c1 - c0) * (r2 - r0)


@given(st.integers(2, 400), st.integers(2, 400), st.integers(2, 120),
       st.sampled_from([(1.0, 1.0), (66.27, 92.6), (30.0, 30.0), (92.6, 20.0)]))
def test_grid_start_tiles_the_rectangle_without_gaps_overlaps_or_t_junctions(rows, cols, cell, spacing):
    grid = Grid(np.zeros((rows, cols)), np.ones((rows, cols), bool), spacing)
    points, triangles = grid_start(grid, cell)
    R, C = points[triangles, 0], points[triangles, 1]
    area = orient(R[:, 0], C[:, 0], R[:, 1], C[:, 1], R[:, 2], C[:, 2])
    assert (area > 0).all(), "every triangle counter-clockwise and not degenerate"
    assert area.sum() == 2 * (rows - 1) * (cols - 1), "the triangles cover the rectangle exactly once"
    assert len(np.unique(points, axis=0)) == len(points)
    assert set(points[:, 0]) >= {0, rows - 1} and set(points[:, 1]) >= {0, cols - 1}
    # Every edge is used twice (inside) or once (on the rectangle's border), never by a
    # vertex lying inside it: each edge joins neighbouring grid lines.
    edges = np.sort(np.stack([triangles, np.roll(triangles, -1, axis=1)], 2).reshape(-1, 2), axis=1)
    keys, uses = np.unique(edges, axis=0, return_counts=True)
    assert uses.max() <= 2
    a, b = points[keys[uses == 1, 0]], points[keys[uses == 1, 1]]
    on_border = ((a[:, 0] == b[:, 0]) & np.isin(a[:, 0], [0, rows - 1])) | \
                ((a[:, 1] == b[:, 1]) & np.isin(a[:, 1], [0, cols - 1]))
    assert on_border.all(), "an edge used once that is not on the border: a gap or a T-junction"
    lines_r, lines_c = np.unique(points[:, 0]), np.unique(points[:, 1])
    assert len(points) == len(lines_r) * len(lines_c)


def test_cells_are_square_on_the_ground():
    grid = Grid(np.zeros((1201, 1201)), np.ones((1201, 1201), bool), (66.27, 92.6))  # N44W072
    points, _ = grid_start(grid, 48)
    step_r = np.diff(np.unique(points[:, 0])).mean() * 92.6
    step_c = np.diff(np.unique(points[:, 1])).mean() * 66.27
    assert step_r == pytest.approx(48 * 92.6, rel=0.05) and step_c == pytest.approx(step_r, rel=0.05)


def test_a_flat_dem_starts_from_the_rectangle():
    d = dem("pysheds_dem.tif")  # 150 m of relief in all
    h = build_hierarchy(d.z, d.valid, d.spacing, (80, 40))
    assert h.options["start"] == "grid" and h.options["cell"] == 0
    assert h.levels[0].n_triangles == 2


@pytest.mark.parametrize("name", ["N44W072.hgt", "N45E006.hgt", "SainteHelens.dem"])
def test_the_automatic_cell_forces_almost_nothing_on_level_1(name):
    d = dem(name)
    h = build_hierarchy(d.z, d.valid, d.spacing, (80,))
    assert h.options["cell"] >= 8
    # Level 1 keeps every start vertex; of the start's triangles, few survive as they were.
    kept = int((h.levels[0].split == INITIAL).sum())
    assert kept <= 0.1 * h.initial_triangles, (kept, h.initial_triangles)
    assert h.levels[0].n_triangles > 5 * h.initial_triangles


def test_rougher_terrain_gets_smaller_cells():
    alps, hills = dem("N45E006.hgt"), dem("N44W072.hgt")
    cell = [automatic_cell(Grid(d.z, d.valid, d.spacing), 80.0) for d in (alps, hills)]
    assert 0 < cell[0] < cell[1], cell
    assert automatic_cell(Grid(hills.z, hills.valid, hills.spacing), 20.0) < cell[1]


def test_a_given_cell_is_used_and_recorded():
    z = dem("N45E006.hgt").z[:200, :200]
    h = build_hierarchy(z, None, (66.3, 92.6), (40,), cell=50)
    assert h.options["cell"] == 50
    h = build_hierarchy(z, None, (66.3, 92.6), (40,), start="rectangle", cell=50)
    assert h.options["cell"] == 0 and h.options["start"] == "rectangle"


def _reference_cell(d, tolerance):
    """automatic_cell's rule spelt out: each cell of the ladder counted over the whole DEM at once."""
    rows, cols = d.z.shape
    dx, dy = d.spacing
    for cell in LADDER:
        sr, sc = (max(1, int(round(cell * max(dx, dy) / s))) for s in (dy, dx))
        if sr >= rows - 1 and sc >= cols - 1:
            break
        flat, usable = start._flat_counts(d.z, d.valid, sr, sc, tolerance)
        if usable and flat / usable <= FLAT_SHARE:
            return cell
    return 0


@pytest.mark.parametrize("name, tolerance", [("N44W072.hgt", 80.0), ("N44W072.hgt", 5.0), ("N45E006.hgt", 80.0),
                                             ("SainteHelens.dem", 20.0), ("pysheds_dem.tif", 80.0)])
def test_the_cell_chosen_from_strips_is_the_one_counted_over_the_whole_dem(name, tolerance, monkeypatch):
    d = dem(name)
    rows, cols = d.z.shape
    monkeypatch.setattr(start, "_STRIP_POSTS", 20 * cols)  # strips of a few dozen rows, as on a long strip of tiles
    read = []

    def strip(row, n):
        read.append(n * cols)
        return d.z[row:row + n], d.valid[row:row + n]

    cell = choose_cell(rows, cols, *d.spacing, tolerance, strip)
    assert cell == _reference_cell(d, tolerance)
    tried = LADDER.index(cell) + 1 if cell else len(LADDER)
    if cell != LADDER[0]:  # the cells ruled out are ruled out before the whole DEM is read for each
        assert sum(read) < 0.9 * tried * rows * cols, (sum(read), tried)
