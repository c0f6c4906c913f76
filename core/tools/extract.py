# SPDX-License-Identifier: GPL-2.0-or-later
"""A crack-free TIN of mixed resolution, cut from the hierarchy (the paper's "mixed-resolution models").

Each area asks for a tolerance; it gets the coarsest level within it, and the rest of the DEM the
level of the outside tolerance. Going down the tree, a triangle is replaced by its children while
it touches an area that asks for a finer level. Then the levels must meet without cracks: where a
triangle's edge has no twin on the other side because that side was refined and the edge did not
survive into the finer level (it was split, or bent by a split point off its line), the triangle is
replaced by its children too, and so on until every inner edge has its twin. Refining only ever
makes the TIN finer, so every valid post stays within the tolerance its area asked for.
"""
from dataclasses import dataclass

import numpy as np

from ..errors import Cancelled, InputError
from ..hierarchy import children_of


@dataclass(frozen=True, eq=False)
class Extracted:
    """Triangles taken from the hierarchy's levels, one row each."""

    level: np.ndarray       # (n,) int: 1-based level each triangle comes from
    index: np.ndarray       # (n,) int: its index within that level
    triangles: np.ndarray   # (n, 3) int: point indices, counter-clockwise
    tri_id: np.ndarray      # (n,) int: its tri_id in the hierarchy's file
    max_error: np.ndarray   # (n,) float


def level_for(h, tolerance, what="tolerance"):
    """1-based index of the coarsest level whose tolerance is at or below `tolerance`."""
    tolerances = np.array([level.tolerance for level in h.levels])
    if not np.isfinite(tolerance):
        raise InputError(f"{what}: expected a number, got {tolerance}")
    fitting = np.flatnonzero(tolerances <= tolerance)
    if not len(fitting):
        raise InputError(f"{what} {tolerance:g} is finer than the finest level: level {len(tolerances)} has "
                         f"tolerance {tolerances[-1]:g}; ask for {tolerances[-1]:g} or more, or build a finer "
                         "hierarchy")
    return int(fitting[0]) + 1


def extract_tin(stored, level=None, areas=(), outside=None, is_cancelled=None):
    """Level `level` as it is, or by area: areas is a list of (shapely polygon in the map's
    coordinates, tolerance); outside, the tolerance elsewhere (default: the coarsest level's)."""
    h = stored.hierarchy
    check_cancel = _canceller(is_cancelled)
    if level:
        k = stored.check_level(level) - 1
        return _result(stored, [np.arange(h.levels[k].n_triangles) if i == k else np.zeros(0, np.int64)
                                for i in range(len(h.levels))])
    if not len(areas):
        raise InputError("areas: expected at least one polygon with its tolerance, got none")
    for i, (polygon, _) in enumerate(areas, 1):
        kind = getattr(polygon, "geom_type", type(polygon).__name__)
        if kind not in ("Polygon", "MultiPolygon"):
            raise InputError(f"area {i}: expected a polygon, got {kind}")
    outside_level = 1 if outside is None else level_for(h, outside, "the outside tolerance")
    wanted = [(polygon, level_for(h, tolerance, f"area {i}: its tolerance")) for i, (polygon, tolerance)
              in enumerate(areas, 1)]
    return _mixed(stored, wanted, outside_level, check_cancel)


def _mixed(stored, wanted, outside_level, check_cancel):
    h = stored.hierarchy
    n = len(h.levels)
    children = [children_of(h.levels[k + 1].parent, h.levels[k].n_triangles) for k in range(n - 1)]
    demand = _Demand(stored, wanted, outside_level)
    in_tin = [np.zeros(level.n_triangles, bool) for level in h.levels]
    split = [np.zeros(level.n_triangles, bool) for level in h.levels]
    in_tin[0][:] = True
    fresh = [np.arange(h.levels[0].n_triangles)] + [np.zeros(0, np.int64)] * (n - 1)
    ancestors = _Ancestors(h)

    def refine(k, idx):
        in_tin[k][idx], split[k][idx] = False, True
        starts, order = children[k]
        kids = order[_ranges(starts[idx], starts[idx + 1])]
        in_tin[k + 1][kids] = True
        fresh[k + 1] = np.concatenate([fresh[k + 1], kids])

    while True:
        # Down the tree: every triangle new to the TIN that touches an area asking for more is split.
        for k in range(n - 1):
            check_cancel()
            idx, fresh[k] = fresh[k], np.zeros(0, np.int64)
            idx = idx[in_tin[k][idx]]
            refine(k, idx[demand.level(k, idx) > k + 1])
        # Across: where the other side was split, a triangle stays only if its edge is still the wall
        # between the two sides there: the twin edge, on a descendant of the neighbour, whose own
        # neighbour across it descends from the triangle. (A split point bends the wall; a flip
        # among the neighbour's children can even keep the straight edge inside them.)
        edges = _Edges(h, in_tin)
        grew = False
        for k in range(n - 1):
            check_cancel()
            idx = np.flatnonzero(in_tin[k])
            T = h.levels[k].triangles[idx].astype(np.int64)
            nb = h.levels[k].neighbours[idx].astype(np.int64)
            other_split = (nb >= 0) & split[k][np.maximum(nb, 0)]
            t, e = np.nonzero(other_split)
            a, b = T[t, e], T[t, (e + 1) % 3]
            level, x, xe = edges.find(b * h.n_points + a)
            wall = np.zeros(len(t), bool)
            for j in np.unique(level[level > k]):
                on = np.flatnonzero(level == j)
                y = h.levels[j].neighbours[x[on], xe[on]].astype(np.int64)
                wall[on] = ((ancestors.at(j, x[on], k) == nb[t[on], e[on]])
                            & (y >= 0) & (ancestors.at(j, np.maximum(y, 0), k) == idx[t[on]]))
            crack = np.unique(t[~wall])
            if len(crack):
                refine(k, idx[crack])
                grew = True
        if not grew:
            break
    return _result(stored, [np.flatnonzero(mask) for mask in in_tin])


class _Demand:
    """The level each triangle's areas ask for: the finest of the areas it touches, else the outside's."""

    def __init__(self, stored, wanted, outside_level):
        from shapely.ops import transform

        self.stored, self.outside = stored, outside_level
        # In post units (row, col as y, x): the hierarchy's own coordinates.
        self.areas = [(transform(lambda x, y, z=None: stored.to_grid(x, y)[::-1], polygon), level)
                      for polygon, level in wanted]
        self.boxes = np.array([a.bounds for a, _ in self.areas]).reshape(-1, 4)  # minx (col), miny (row), ...

    def level(self, k, idx):
        from shapely.geometry import Polygon
        from shapely.prepared import prep
        from shapely.vectorized import contains

        h = self.stored.hierarchy
        out = np.full(len(idx), self.outside, np.int64)
        if not len(idx) or not self.areas:
            return out
        T = h.levels[k].triangles[idx]
        R, C = h.point_row[T].astype(np.float64), h.point_col[T].astype(np.float64)
        for (area, area_level), (x0, y0, x1, y1) in zip(self.areas, self.boxes):
            if area_level <= self.outside:
                continue
            near = np.flatnonzero((C.max(1) >= x0) & (C.min(1) <= x1) & (R.max(1) >= y0) & (R.min(1) <= y1))
            near = near[out[near] < area_level]
            if not len(near):
                continue
            # A corner inside the area is enough (one vectorised test); the others are asked exactly.
            corner_in = contains(area, C[near].ravel(), R[near].ravel()).reshape(-1, 3).any(axis=1)
            out[near[corner_in]] = area_level
            prepared = prep(area)
            hit = [i for i in near[~corner_in] if prepared.intersects(Polygon(np.column_stack([C[i], R[i]])))]
            out[hit] = area_level
        return out


def _ranges(starts, stops):
    """The concatenation of range(start, stop) for each pair."""
    counts = stops - starts
    at = np.repeat(starts - (np.cumsum(counts) - counts), counts)
    return at + np.arange(int(counts.sum()))


class _Edges:
    """Every directed edge (a, b) of the TIN's triangles, by key a * n_points + b, with its owner."""

    def __init__(self, h, in_tin):
        keys, level, index, edge = [], [], [], []
        for k, mask in enumerate(in_tin):
            idx = np.flatnonzero(mask)
            T = h.levels[k].triangles[idx].astype(np.int64)
            keys.append((T * h.n_points + np.roll(T, -1, axis=1)).ravel())
            level.append(np.full(3 * len(idx), k))
            index.append(np.repeat(idx, 3))
            edge.append(np.tile(np.arange(3), len(idx)))
        keys = np.concatenate(keys)
        order = np.argsort(keys, kind="stable")
        self.keys = keys[order]
        self.level, self.index, self.edge = (np.concatenate(a)[order] for a in (level, index, edge))

    def find(self, keys):
        """(level, index, edge) of the triangle holding each directed edge (level -1: none)."""
        at = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
        found = self.keys[at] == keys
        return np.where(found, self.level[at], -1), self.index[at], self.edge[at]


class _Ancestors:
    """at(j, idx, k): the level-k ancestors of triangles idx of level j (0-based levels, k <= j)."""

    def __init__(self, h):
        self.h, self.up = h, {}

    def at(self, j, idx, k):
        if (j, k) not in self.up:
            chain = np.arange(self.h.levels[j].n_triangles)
            for m in range(j, k, -1):
                chain = self.h.levels[m].parent[chain]
            self.up[j, k] = chain
        return self.up[j, k][idx]


def _result(stored, chosen):
    h = stored.hierarchy
    levels = np.concatenate([np.full(len(idx), k + 1) for k, idx in enumerate(chosen)]).astype(np.int64)
    index = np.concatenate(chosen).astype(np.int64)
    triangles = np.concatenate([h.levels[k].triangles[idx] for k, idx in enumerate(chosen)]).reshape(-1, 3)
    tri_id = np.concatenate([stored.first_id(k + 1) + idx for k, idx in enumerate(chosen)]).astype(np.int64)
    error = np.concatenate([h.levels[k].max_error[idx] for k, idx in enumerate(chosen)])
    return Extracted(level=levels, index=index, triangles=triangles.astype(np.int64), tri_id=tri_id,
                     max_error=error)


def _canceller(is_cancelled):
    def check():
        if is_cancelled is not None and is_cancelled():
            raise Cancelled()
    return check
