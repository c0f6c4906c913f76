# SPDX-License-Identifier: GPL-2.0-or-later
"""Heights by descending the tree, against brute force over every triangle of the level."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from core.tools.locate import locate

from invariants import orient


def brute_force(h, level, row, col):
    """For each point: a boolean row over the level's triangles (which hold it, edges included) and
    the linear interpolation in each of them."""
    lv = h.levels[level - 1]
    R, C, Z = (a[lv.triangles].astype(np.float64) for a in (h.point_row, h.point_col, h.point_z))
    r, c = row[:, None], col[:, None]
    w = [orient(R[:, (e + 1) % 3], C[:, (e + 1) % 3], R[:, (e + 2) % 3], C[:, (e + 2) % 3], r, c) for e in range(3)]
    area = w[0] + w[1] + w[2]
    holds = (w[0] >= -1e-9 * area) & (w[1] >= -1e-9 * area) & (w[2] >= -1e-9 * area)
    return holds, (w[0] * Z[:, 0] + w[1] * Z[:, 1] + w[2] * Z[:, 2]) / area


def check_against_brute_force(h, level, row, col):
    found = locate(h, level, row, col)
    for lo in range(0, len(row), 500):
        sl = slice(lo, lo + 500)
        holds, z = brute_force(h, level, row[sl], col[sl])
        t = found.triangle[sl]
        inside = holds.any(axis=1)
        assert (inside == (t >= 0)).all(), "a point found outside the TIN, or one inside it not found"
        i = np.flatnonzero(inside)
        assert holds[i, t[i]].all(), "a point given a triangle that does not hold it"
        assert np.allclose(found.z[sl][i], z[i, t[i]], rtol=0, atol=1e-9)
        assert np.isnan(found.z[sl][~inside]).all()
    return found


@pytest.mark.parametrize("crop", ["alps", "titicaca", "helens"])
@pytest.mark.parametrize("level", [1, 2, 3, 4])
def test_random_points_match_brute_force(stored, crop, level):
    _, s = stored(crop)
    h = s.hierarchy
    rows, cols = h.shape
    rng = np.random.default_rng(level)
    row, col = rng.uniform(-3, rows + 2, 3000), rng.uniform(-3, cols + 2, 3000)
    found = check_against_brute_force(h, level, row, col)
    # The paper's cost: a few triangles per level (its children), whatever the level's size.
    assert found.steps[found.triangle >= 0].mean() < 4 * level + 2


@pytest.mark.parametrize("level", [1, 4])
def test_vertices_edges_and_the_border(stored, level):
    _, s = stored("alps")
    h = s.hierarchy
    lv = h.levels[level - 1]
    T = lv.triangles
    # Vertices, middles of edges, and the rectangle's border: points that lie on edges.
    rng = np.random.default_rng(7)
    vertices = rng.choice(lv.n_points, min(lv.n_points, 1000), replace=False)
    t, e = rng.integers(0, len(T), 1500), rng.integers(0, 3, 1500)
    a, b = T[t, e], T[t, (e + 1) % 3]
    rows, cols = h.shape
    edge = np.linspace(0, 1, 101)
    row = np.concatenate([h.point_row[vertices], (h.point_row[a] + h.point_row[b]) / 2.0,
                          edge * (rows - 1), np.zeros(101), np.full(101, rows - 1.0), edge * (rows - 1)])
    col = np.concatenate([h.point_col[vertices], (h.point_col[a] + h.point_col[b]) / 2.0,
                          np.zeros(101), edge * (cols - 1), edge * (cols - 1), np.full(101, cols - 1.0)])
    found = check_against_brute_force(h, level, row, col)
    assert (found.triangle >= 0).all(), "a point on a vertex, an edge or the border was not found"
    # At a vertex the height is the vertex's own.
    assert np.allclose(found.z[:len(vertices)], h.point_z[vertices], rtol=0, atol=1e-9)


@settings(max_examples=60)
@given(crop=st.sampled_from(["alps", "helens"]), level=st.integers(1, 4),
       points=st.lists(st.tuples(st.floats(-2, 262), st.floats(-2, 302)), min_size=1, max_size=50))
def test_any_points_match_brute_force(stored, crop, level, points):
    _, s = stored(crop)
    row, col = np.array(points, np.float64).T
    check_against_brute_force(s.hierarchy, level, row, col)
