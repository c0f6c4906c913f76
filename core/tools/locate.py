# SPDX-License-Identifier: GPL-2.0-or-later
"""Heights at points by descending the tree (the paper's "fast spatial search").

A point is found among level 1's triangles through a bucket grid, then among the children of the
triangle holding it, level after level. A child can lie up to a post spacing outside its parent
(the minor bends), so a point near a parent's edge may sit in a child of the neighbour: from the
nearest child the search walks across the edges the point lies beyond, by the level's neighbour
links, until a triangle holds it. The cost is the number of levels times the children examined.
"""
from dataclasses import dataclass

import numpy as np

from ..engine.geometry import orient
from ..hierarchy import children_of

_WALK = 64  # steps at most: a walk that goes further has left the TIN
# A point on an edge is in both triangles: twice the signed area of (edge, point) may round below 0.
_ON = -1e-7


@dataclass(frozen=True, eq=False)
class Located:
    triangle: np.ndarray   # (n,) index in the level of the triangle holding each point, -1: outside
    z: np.ndarray          # (n,) the TIN's height there (linear in that triangle), NaN outside
    steps: np.ndarray      # (n,) triangles examined to find it


def locate(h, level, row, col):
    """Triangles of `level` (1-based) holding the points (row, col) in post units, and the heights."""
    row, col = np.asarray(row, np.float64), np.asarray(col, np.float64)
    found, steps = _in_level_1(h, row, col)
    for k in range(level - 1):
        found, more = _descend(h, k, found, row, col)
        steps += more
    return Located(triangle=found, z=heights_in(h, h.levels[level - 1], found, row, col), steps=steps)


def _in_level_1(h, row, col):
    """Level 1 through a bucket grid of about one triangle per cell."""
    level = h.levels[0]
    T = level.triangles
    R, C = h.point_row[T].astype(np.float64), h.point_col[T].astype(np.float64)
    rows, cols = h.shape
    side = max(1.0, np.sqrt(rows * cols / max(level.n_triangles, 1)))
    nr, nc = int(np.ceil(rows / side)) + 1, int(np.ceil(cols / side)) + 1
    r0, r1 = (np.floor(R.min(1) / side).astype(int), np.floor(R.max(1) / side).astype(int))
    c0, c1 = (np.floor(C.min(1) / side).astype(int), np.floor(C.max(1) / side).astype(int))
    per = (r1 - r0 + 1) * (c1 - c0 + 1)
    tri = np.repeat(np.arange(len(T)), per)
    local = np.arange(len(tri)) - np.repeat(np.cumsum(per) - per, per)
    width = np.repeat(c1 - c0 + 1, per)
    cell = (np.repeat(r0, per) + local // width) * nc + np.repeat(c0, per) + local % width
    order = np.argsort(cell, kind="stable")
    starts = np.searchsorted(cell[order], np.arange(nr * nc + 1))
    members = tri[order]
    inside = (row >= -0.5) & (row <= rows - 0.5) & (col >= -0.5) & (col <= cols - 0.5)
    pc = np.where(inside, np.clip((row / side).astype(int), 0, nr - 1) * nc
                  + np.clip((col / side).astype(int), 0, nc - 1), 0)
    found = np.full(len(row), -1, np.int64)
    steps = np.zeros(len(row), np.int64)
    count = starts[pc + 1] - starts[pc]
    for i in range(int(count.max(initial=0))):
        todo = np.flatnonzero(inside & (found < 0) & (count > i))
        if not len(todo):
            break
        t = members[starts[pc[todo]] + i]
        steps[todo] += 1
        hit = _holds(h, level, t, row[todo], col[todo])
        found[todo[hit]] = t[hit]
    return found, steps


def _descend(h, k, parents, row, col):
    """From triangles of level k (0-based) holding the points to those of level k + 1."""
    level = h.levels[k + 1]
    starts, order = children_of(level.parent, h.levels[k].n_triangles)
    found = np.full(len(row), -1, np.int64)
    steps = np.zeros(len(row), np.int64)
    todo = np.flatnonzero(parents >= 0)
    count = np.zeros(len(row), np.int64)
    count[todo] = starts[parents[todo] + 1] - starts[parents[todo]]
    # The children, one after the other; the nearest one (by its centroid) starts a walk if none holds it.
    best = np.full(len(row), -1, np.int64)
    best_d = np.full(len(row), np.inf)
    for i in range(int(count.max(initial=0))):
        todo = np.flatnonzero((parents >= 0) & (found < 0) & (count > i))
        if not len(todo):
            break
        t = order[starts[parents[todo]] + i]
        steps[todo] += 1
        hit = _holds(h, level, t, row[todo], col[todo])
        found[todo[hit]] = t[hit]
        V = level.triangles[t]
        d = (h.point_row[V].mean(1) - row[todo]) ** 2 + (h.point_col[V].mean(1) - col[todo]) ** 2
        closer = ~hit & (d < best_d[todo])
        best[todo[closer]], best_d[todo[closer]] = t[closer], d[closer]
    lost = np.flatnonzero((parents >= 0) & (found < 0) & (best >= 0))
    if len(lost):
        found[lost], walked = _walk(h, level, best[lost], row[lost], col[lost])
        steps[lost] += walked
    return found, steps


def _walk(h, level, start, row, col):
    """From `start`, across the edge each point lies beyond, until a triangle holds it (-1: none)."""
    at = start.copy()
    steps = np.zeros(len(at), np.int64)
    done = np.zeros(len(at), bool)
    for _ in range(_WALK):
        todo = np.flatnonzero(~done & (at >= 0))
        if not len(todo):
            break
        V = level.triangles[at[todo]]
        R, C = h.point_row[V].astype(np.float64), h.point_col[V].astype(np.float64)
        w = np.stack([orient(R[:, e], C[:, e], R[:, (e + 1) % 3], C[:, (e + 1) % 3], row[todo], col[todo])
                      for e in range(3)], 1)
        holds = (w >= _ON).all(axis=1)
        done[todo[holds]] = True
        go = todo[~holds]
        edge = np.argmin(w[~holds], axis=1)  # the edge it lies furthest beyond
        at[go] = level.neighbours[at[go], edge]
        steps[todo] += 1
    at[~done] = -1
    return at, steps


def _holds(h, level, t, row, col):
    """Whether triangle t of `level` holds (row, col), its edges included."""
    V = level.triangles[t]
    R, C = h.point_row[V].astype(np.float64), h.point_col[V].astype(np.float64)
    return np.all([orient(R[:, e], C[:, e], R[:, (e + 1) % 3], C[:, (e + 1) % 3], row, col) >= _ON
                   for e in range(3)], axis=0)


def heights_in(h, level, t, row, col):
    """Linear interpolation in triangle t at each point (NaN where t is -1)."""
    z = np.full(len(t), np.nan)
    ok = np.flatnonzero(t >= 0)
    V = level.triangles[t[ok]]
    R, C, Z = h.point_row[V].astype(np.float64), h.point_col[V].astype(np.float64), h.point_z[V]
    r, c = row[ok], col[ok]
    w = [orient(R[:, (e + 1) % 3], C[:, (e + 1) % 3], R[:, (e + 2) % 3], C[:, (e + 2) % 3], r, c) for e in range(3)]
    area = w[0] + w[1] + w[2]
    z[ok] = (w[0] * Z[:, 0] + w[1] * Z[:, 1] + w[2] * Z[:, 2]) / area
    return z
