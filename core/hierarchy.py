# SPDX-License-Identifier: GPL-2.0-or-later
"""The result of a triangulation: plain numpy arrays, their consistency check and the tree's child lists.

Coordinates are grid indices: a point is the DEM post at (row, col), row 0 at
the top of the raster. Triangles are counter-clockwise on the map (x = col
to the east, y = -row to the north). Every index is 0-based; the GeoPackage
writer adds 1 where its schema is 1-based.
"""
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

# Codes of Level.split: the pattern of the paper's Figure 2 that created a
# triangle ("initial" for the triangles the run started from, "flipped" for one made by
# trading the diagonal of two triangles of the same parent).
SPLIT_NAMES = ("initial", "centre", "edge_centre", "edge", "two_edges", "three_edges", "flipped")
INITIAL, CENTRE, EDGE_CENTRE, EDGE, TWO_EDGES, THREE_EDGES, FLIPPED = range(len(SPLIT_NAMES))
# A Level's arrays with one entry per triangle.
LEVEL_ARRAYS = ("triangles", "parent", "neighbours", "max_error", "split", "sliver")


@dataclass(frozen=True, eq=False)
class Level:
    """One level of detail: a complete TIN within `tolerance` of the DEM."""

    tolerance: float
    triangles: np.ndarray   # (n, 3) int32: point indices
    parent: np.ndarray      # (n,) int32: index into the previous level's triangles, -1 on level 1
    neighbours: np.ndarray  # (n, 3) int32: triangle across edge v0-v1, v1-v2, v2-v0; -1 on the border
    max_error: np.ndarray   # (n,) float64: largest |DEM - TIN| over the valid posts the triangle holds
    split: np.ndarray       # (n,) int8: SPLIT_NAMES code of the pattern that created the triangle
    sliver: np.ndarray      # (n,) float64: perimeter^2 / area in ground units, 1 for an equilateral triangle
    n_points: int           # the level uses exactly points 0 .. n_points - 1
    error: float            # largest error over the level's valid posts
    rmse: float             # root mean square error over the level's valid posts
    met: bool               # False when the triangle cap stopped the level before its tolerance held
    mean_children: float    # triangles of this level per triangle of the level above (NaN on level 1)
    passes: int             # split passes the level took
    created: int            # triangles created by those passes, intermediate ones included

    @property
    def n_triangles(self):
        return len(self.triangles)

    @property
    def is_merged(self):
        """False: the arrays are here (a tiled run's merge.MergedLevel has them tile by tile)."""
        return False

    @property
    def mean_sliver(self):
        return float(self.sliver.mean()) if len(self.sliver) else 0.0


@dataclass(frozen=True, eq=False)
class Hierarchy:
    """Levels of detail, coarsest first, over one shared, level-ordered point list."""

    shape: tuple            # (rows, cols) of the DEM grid
    spacing: tuple          # (x, y) post spacing in ground units (metres for a geographic DEM)
    point_row: np.ndarray   # (m,) int32
    point_col: np.ndarray   # (m,) int32
    point_z: np.ndarray     # (m,) float64: DEM height, or the filled height where `point_filled`
    point_level: np.ndarray  # (m,) int16: first level (1-based) whose triangles use the point
    point_filled: np.ndarray  # (m,) bool: the post is nodata and its z was filled from valid neighbours
    levels: tuple           # of Level, level 1 (the coarsest) first
    method: str             # "adaptive" or "defloriani"
    options: dict = field(default_factory=dict)
    initial_triangles: int = 0  # triangles of the starting triangulation that hold valid posts

    @property
    def n_points(self):
        return len(self.point_row)

    @property
    def is_merged(self):
        """False: the levels are Level (a tiled run's merge.MergedHierarchy has MergedLevel)."""
        return False

    @property
    def total_triangles(self):
        """Triangles stored in the hierarchy: every level counted (the paper's Table 3)."""
        return sum(level.n_triangles for level in self.levels)

    @property
    def mean_children(self):
        """Average children per parent over the whole tree (the paper's Table 2)."""
        if len(self.levels) < 2:
            return float("nan")
        children = sum(level.n_triangles for level in self.levels[1:])
        parents = sum(level.n_triangles for level in self.levels[:-1])
        return children / parents


def check_hierarchy(h, dem):
    """Raise InputError unless the Hierarchy h is whole and consistent, and built on a grid of the
    shape of `dem` (what the GeoPackage writer stores must be read back as it was)."""
    if tuple(h.shape) != tuple(dem.shape):
        raise InputError(f"the hierarchy is for a {h.shape[0]} x {h.shape[1]} grid, "
                         f"the DEM is {dem.shape[0]} x {dem.shape[1]}: expected the DEM it was built on")
    check_structure(h)


def check_structure(h):
    """Raise InputError unless h's arrays have their shapes and every index points inside what it
    indexes (a hierarchy read from a file has no DEM to compare with)."""
    if not h.levels:
        raise InputError("the hierarchy has no level: expected at least one")
    m = h.n_points
    for name in ("point_col", "point_z", "point_level", "point_filled"):
        if len(getattr(h, name)) != m:
            raise InputError(f"Hierarchy.{name}: expected {m} values (one per point), got {len(getattr(h, name))}")
    rows, cols = h.shape
    if m and (h.point_row.min() < 0 or h.point_row.max() >= rows or h.point_col.min() < 0
              or h.point_col.max() >= cols):
        raise InputError(f"Hierarchy points: expected rows 0..{rows - 1} and columns 0..{cols - 1}")
    above = 0
    for k, level in enumerate(h.levels, 1):
        n = level.n_triangles
        t = np.asarray(level.triangles)
        if t.ndim != 2 or t.shape[1] != 3:
            raise InputError(f"level {k}: expected (n, 3) triangles, got shape {t.shape}")
        if not 0 < level.n_points <= m:
            raise InputError(f"level {k}: expected n_points in 1..{m}, got {level.n_points}")
        if n and (t.min() < 0 or t.max() >= level.n_points):
            raise InputError(f"level {k}: expected vertex indices in 0..{level.n_points - 1}, "
                             f"got {t.min()}..{t.max()}")
        for name, shape in (("parent", (n,)), ("neighbours", (n, 3)), ("max_error", (n,)),
                            ("split", (n,)), ("sliver", (n,))):
            got = np.shape(getattr(level, name))
            if got != shape:
                raise InputError(f"level {k}: expected {name} of shape {shape}, got {got}")
        if n and (level.neighbours.min() < -1 or level.neighbours.max() >= n):
            raise InputError(f"level {k}: expected neighbours in -1..{n - 1}")
        if n and k > 1 and (level.parent.min() < 0 or level.parent.max() >= above):
            raise InputError(f"level {k}: expected parents in 0..{above - 1}, "
                             f"got {level.parent.min()}..{level.parent.max()}")
        if n and (level.split.min() < 0 or level.split.max() >= len(SPLIT_NAMES)):
            raise InputError(f"level {k}: expected split codes in 0..{len(SPLIT_NAMES) - 1}")
        above = n


def check_consistent(h):
    """Raise InputError unless h is a triangulation the way the core makes one (check_structure's
    first): each level uses exactly its points 0 .. n_points - 1, the points new in it have it as
    their first level, no two points share a post, every triangle is counter-clockwise, each neighbour
    link is returned across the same edge, and each triangle lies in its parent within a post (its
    centroid) with every parent refined. What a file read back must be before the tools use it."""
    rows, cols = h.shape
    posts = h.point_row.astype(np.int64) * cols + h.point_col
    if len(np.unique(posts)) != h.n_points:
        raise InputError("points: expected each on its own post, got two on the same row and col")
    previous = 0
    for k, level in enumerate(h.levels, 1):
        t = level.triangles.astype(np.int64)
        if level.n_points < previous:
            raise InputError(f"level {k}: expected n_points of at least the level above's {previous}, "
                             f"got {level.n_points}")
        if not (np.bincount(t.ravel(), minlength=level.n_points) > 0).all():
            raise InputError(f"level {k}: expected its triangles to use every point 1..{level.n_points}")
        new = h.point_level[previous:level.n_points]
        if len(new) and (new != k).any() or (k == len(h.levels) and level.n_points != h.n_points):
            raise InputError(f"level {k}: expected the points {previous + 1}..{level.n_points} to be new in it "
                             "(points.level) and the finest level to use them all")
        r, c = h.point_row[t].astype(np.float64), h.point_col[t].astype(np.float64)
        if not (_orient(r, c, 0, 1, 2) > 0).all():
            bad = int(np.flatnonzero(_orient(r, c, 0, 1, 2) <= 0)[0])
            raise InputError(f"level {k}: expected counter-clockwise triangles, got triangle {bad + 1} of the "
                             f"level with corners {(t[bad] + 1).tolist()} flat or clockwise")
        tri, edge = np.nonzero(level.neighbours >= 0)
        other = level.neighbours[tri, edge]
        a, b = t[tri, edge], t[tri, (edge + 1) % 3]
        back = (t[other] == b[:, None]) & (np.roll(t[other], -1, axis=1) == a[:, None])
        back_edge = np.argmax(back, axis=1)
        if not (back.any(axis=1) & (level.neighbours[other, back_edge] == tri)).all():
            bad = int(np.flatnonzero(~(back.any(axis=1) & (level.neighbours[other, back_edge] == tri)))[0])
            raise InputError(f"level {k}: expected neighbours that share the edge and link back, got triangle "
                             f"{tri[bad] + 1} of the level and its neighbour {other[bad] + 1}")
        if k > 1:
            _check_parents(h, h.levels[k - 2], level, k)
        previous = level.n_points


def _orient(r, c, i, j, m):
    """Twice the signed area of corners i, j, m (columns of r, c), positive counter-clockwise on the map."""
    return (r[:, j] - r[:, i]) * (c[:, m] - c[:, i]) - (c[:, j] - c[:, i]) * (r[:, m] - r[:, i])


def _check_parents(h, upper, level, k):
    if not (np.bincount(level.parent, minlength=upper.n_triangles) > 0).all():
        raise InputError(f"level {k}: expected children for every triangle of level {k - 1} (parent_id)")
    t = upper.triangles[level.parent].astype(np.int64)
    pr, pc = h.point_row[t].astype(np.float64), h.point_col[t].astype(np.float64)
    v = level.triangles.astype(np.int64)
    cr, cc = h.point_row[v].mean(axis=1), h.point_col[v].mean(axis=1)
    for e in range(3):
        # The centroid's distance beyond the edge's line, in posts (a child bends a post at most).
        dr, dc = pr[:, (e + 1) % 3] - pr[:, e], pc[:, (e + 1) % 3] - pc[:, e]
        beyond = -(dr * (cc - pc[:, e]) - dc * (cr - pr[:, e])) / np.hypot(dr, dc)
        if (beyond > 1.0).any():
            bad = int(np.flatnonzero(beyond > 1.0)[0])
            raise InputError(f"level {k}: expected each triangle within a post of its parent, got triangle "
                             f"{bad + 1} of the level more than a post outside its parent_id's")


def children_of(parent, n_parents):
    """A level's triangles grouped by their parent, as CSR: (starts, order), the children of triangle p
    of the level above being order[starts[p]:starts[p + 1]], in their order within the level.

    parent: the level's Level.parent (indices in the level above); n_parents: that level's triangles."""
    order = np.argsort(parent, kind="stable")
    return np.searchsorted(parent[order], np.arange(n_parents + 1)), order
