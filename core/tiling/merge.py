# SPDX-License-Identifier: GPL-2.0-or-later
"""The tiles' hierarchies joined into one, without holding all of it at once.

A first scan (TileScan) takes each tile's result once, as the tile ends, and keeps only
what is small: its points, its triangle counts and its border edges. Points shared by two
tiles (their seams) are one point, at the first level either tile uses it; points are
ordered by level over the whole DEM. Triangles are numbered tile after tile within each level, and border
edges with the same two ends in two tiles are linked as neighbours. The writer then
takes each level tile by tile (MergedLevel.pieces), so that one tile's level is in memory
at a time; or its workers do, each loading its own tile (MergedLevel.sources).
"""
import math
from dataclasses import dataclass, field

import numpy as np

from ..dem import post_xy
from ..errors import Cancelled
from ..hierarchy import LEVEL_ARRAYS, Hierarchy, Level


@dataclass(frozen=True, eq=False)
class MergedLevel:
    """A level's figures, as Level has them; its arrays come from pieces()."""

    tolerance: float
    n_triangles: int
    n_points: int
    error: float
    rmse: float
    met: bool
    mean_children: float
    mean_sliver: float
    passes: int
    created: int
    source: object = field(repr=False, default=None)
    k: int = 0

    @property
    def is_merged(self):
        """True: its arrays come tile by tile, from pieces() or sources(), not as a Level's."""
        return True

    def pieces(self):
        """Per tile: dict of triangles (point ids), parent (index in the level above), neighbours
        (index in this level, -1: none), max_error, split, sliver and tile (the tile's number)."""
        return self.source.pieces(self.k)

    def sources(self, geotransform):
        """The pieces as merge.TilePiece, loaded where they are used: the coordinates from geotransform."""
        return self.source.sources(self.k, geotransform)


@dataclass(frozen=True, eq=False)
class MergedHierarchy:
    """Hierarchy's fields, the levels being MergedLevel."""

    shape: tuple
    spacing: tuple
    point_row: np.ndarray
    point_col: np.ndarray
    point_z: np.ndarray
    point_level: np.ndarray
    point_filled: np.ndarray
    levels: tuple
    method: str
    options: dict
    tile_size: int
    initial_triangles: int = 0

    @property
    def n_points(self):
        return len(self.point_row)

    @property
    def is_merged(self):
        """True: the levels are MergedLevel, their arrays loaded tile by tile."""
        return True

    def to_hierarchy(self):
        """The whole merged Hierarchy in memory (for checks and small DEMs)."""
        levels = []
        for lv in self.levels:
            parts = list(lv.pieces())
            cat = {name: np.concatenate([p[name] for p in parts]) if parts else None for name in LEVEL_ARRAYS}
            levels.append(Level(tolerance=lv.tolerance, **cat, n_points=lv.n_points, error=lv.error, rmse=lv.rmse,
                                met=lv.met, mean_children=lv.mean_children, passes=lv.passes, created=lv.created))
        return Hierarchy(shape=self.shape, spacing=self.spacing, point_row=self.point_row, point_col=self.point_col,
                         point_z=self.point_z, point_level=self.point_level, point_filled=self.point_filled,
                         levels=tuple(levels), method=self.method, options=dict(self.options))


class _Tiles:
    """The scan's results and the tile loader: load(i) gives tile i's result arrays."""

    def __init__(self, load, n_tiles, n_levels):
        self.load, self.n_tiles = load, n_tiles
        self.maps = [None] * n_tiles       # tile point -> merged point id
        self.counts = np.zeros((n_levels, n_tiles), np.int64)
        self.links = [dict() for _ in range(n_levels)]  # level -> tile -> (triangle, edge, merged neighbour)

    def offsets(self, k):
        return np.concatenate([[0], np.cumsum(self.counts[k - 1])])

    def pieces(self, k):
        for piece in self.sources(k, None):
            yield piece.arrays(piece.load(piece.tile))

    def sources(self, k, geotransform):
        """A TilePiece per tile with triangles in level k, in tile order."""
        here, above = self.offsets(k), self.offsets(k - 1) if k > 1 else None
        return [TilePiece(self.load, i, k, self.maps[i], int(here[i]), None if above is None else int(above[i]),
                          self.links[k - 1].get(i), geotransform)
                for i in range(self.n_tiles) if self.counts[k - 1, i]]


@dataclass(frozen=True, eq=False)
class TilePiece:
    """Tile `tile`'s triangles of level k, numbered as in the merged level; small and picklable,
    so that a worker can load and write them itself (geopackage.parts.write_part)."""

    load: object         # load(tile) -> the tile's result arrays
    tile: int
    k: int
    ids: np.ndarray      # tile point -> merged point id
    start: int           # the index of the tile's first triangle in the merged level
    above: object        # the same in the level above (None for level 1)
    link: object         # (triangle, edge, merged neighbour) across the seams, or None
    geotransform: tuple  # the whole DEM's, for load()'s coordinates

    def arrays(self, a):
        """The merged level's arrays for this tile, from its result arrays a."""
        k = self.k
        n = a[f"neighbours_{k}"].astype(np.int64)
        nb = np.where(n >= 0, n + self.start, -1)
        if self.link is not None:
            t, e, other = self.link
            nb[t, e] = other
        parent = a[f"parent_{k}"].astype(np.int64)
        return {"triangles": self.ids[a[f"triangles_{k}"]],
                "parent": parent + self.above if self.above is not None else parent,
                "neighbours": nb, "max_error": a[f"max_error_{k}"], "split": a[f"split_{k}"],
                "sliver": a[f"sliver_{k}"], "tile": np.full(len(parent), self.tile, np.int32)}

    def corner_xy(self):
        """(corners, x, y): the triangles as indices of the tile's own points, and those points'
        coordinates; all that their boxes need (rtree.TileBoxes), loaded alone."""
        a = self.load(self.tile)
        x, y = post_xy(self.geotransform, a["point_row"], a["point_col"])
        return a[f"triangles_{self.k}"], x, y

    def __call__(self):
        """(arrays, x, y, z) for geopackage.parts.level_rows, the corners indexing the tile's own points."""
        a = self.load(self.tile)
        piece = self.arrays(a)
        piece["corners"] = a[f"triangles_{self.k}"]
        x, y = post_xy(self.geotransform, a["point_row"], a["point_col"])
        return piece, x, y, np.asarray(a["point_z"], np.float64)


def merge_tiles(load, n_tiles, shape, spacing, tolerances, method, options, tile_size, is_cancelled=None):
    """One MergedHierarchy from the results of tiles 0..n_tiles-1; load(i) returns tile i's arrays
    (tiles.TileResult.arrays), and is called again for each level the writer takes."""
    check = is_cancelled or (lambda: False)
    scan = TileScan(n_tiles, shape, len(tolerances))
    for i in range(n_tiles):
        if check():
            raise Cancelled()
        scan.add(i, load(i))
    return scan.merge(load, spacing, tolerances, method, options, tile_size, check)


class TileScan:
    """The merge's first scan, one tile at a time in any order (a tiled run adds each as it ends):
    of each tile, only what is small is kept; merge() then joins them in tile order."""

    def __init__(self, n_tiles, shape, n_levels):
        self.n_tiles, self.shape, self.n_levels = n_tiles, tuple(shape), n_levels
        self.counts = np.zeros((n_levels, n_tiles), np.int64)
        self.points = {}   # tile -> (post, level, z, filled) of its points
        self.border = {}   # tile -> per level: (triangle, edge, key of its two ends) of edges without a neighbour
        self.figures = {}  # tile -> its levels' figures, summed in tile order by merge(): the same floats every run

    def add(self, i, a):
        """Tile i's result arrays (tiles.TileResult.arrays)."""
        rows, cols = self.shape
        post = a["point_row"].astype(np.int64) * cols + a["point_col"]
        self.points[i] = (post, a["point_level"], a["point_z"], a["point_filled"])
        self.counts[:, i] = a["n_triangles"]
        figures = {name: np.array(a[name]) for name in ("error", "met", "passes", "sse", "cnt", "created")}
        figures["sliver"] = np.array([float(a[f"sliver_{k}"].sum()) for k in range(1, self.n_levels + 1)])
        self.figures[i] = figures
        border = []
        for k in range(1, self.n_levels + 1):
            t, e = np.nonzero(a[f"neighbours_{k}"] < 0)
            tri = a[f"triangles_{k}"]
            u, v = post[tri[t, e]], post[tri[t, (e + 1) % 3]]
            border.append((t, e, np.minimum(u, v) * (rows * cols) + np.maximum(u, v)))
        self.border[i] = border

    def merge(self, load, spacing, tolerances, method, options, tile_size, is_cancelled=None):
        """The MergedHierarchy of the tiles added, all of them; load(i): as merge_tiles's."""
        check = is_cancelled or (lambda: False)
        if len(self.points) != self.n_tiles:
            raise ValueError(f"merge: expected the {self.n_tiles} tiles' results, got {len(self.points)}")
        if check():
            raise Cancelled()
        return _merged(self, load, spacing, tolerances, method, options, tile_size)


def _merged(scan, load, spacing, tolerances, method, options, tile_size):
    shape, n_tiles, n_levels = scan.shape, scan.n_tiles, scan.n_levels
    rows, cols = shape
    tiles = _Tiles(load, n_tiles, n_levels)
    tiles.counts = scan.counts
    posts, levels, zs, filled = (list(x) for x in zip(*(scan.points[i] for i in range(n_tiles))))
    figures = [scan.figures[i] for i in range(n_tiles)]
    error = np.maximum.reduce([np.zeros(n_levels)] + [f["error"] for f in figures])
    met = np.logical_and.reduce([np.ones(n_levels, bool)] + [f["met"] for f in figures])
    passes = np.maximum.reduce([np.zeros(n_levels, np.int64)] + [f["passes"] for f in figures])
    sums = {name: np.zeros(n_levels) for name in ("sse", "cnt", "sliver", "created")}
    for f in figures:
        for name in sums:
            sums[name] += f[name]
    border = [[(np.full(len(scan.border[i][k][0]), i), *scan.border[i][k]) for i in range(n_tiles)]
              for k in range(n_levels)]  # per level: (tile, triangle, edge, key) of each tile

    # Points: a seam's points are in both tiles; each is one point, at its first level.
    post, level = np.concatenate(posts), np.concatenate(levels)
    z, fill = np.concatenate(zs), np.concatenate(filled)
    # By post, then level (one stable sort of one key): a point's first copy holds its first level.
    low, span = (int(level.min()), int(level.max()) - int(level.min()) + 1) if len(level) else (0, 1)
    order = np.argsort(post * span + (level - low), kind="stable")
    sorted_post = post[order]
    new = np.ones(len(order), bool)
    np.not_equal(sorted_post[1:], sorted_post[:-1], out=new[1:])
    first = order[new]
    # By level, then post (the posts being sorted, a stable sort by level): the same for any tiling run.
    final = np.argsort(level[first], kind="stable")
    merged_id = np.empty(len(first), np.int32)
    merged_id[final] = np.arange(len(first), dtype=np.int32)
    ids = np.empty(len(order), np.int32)
    ids[order] = merged_id[np.cumsum(new) - 1]  # each copy: its point's id
    ends = np.cumsum([len(p) for p in posts])
    for i, (a, b) in enumerate(zip(np.r_[0, ends[:-1]], ends)):
        tiles.maps[i] = ids[a:b]
    unique_post = sorted_post[new]
    take = first[final]
    point_level = level[take].astype(np.int16)
    point_filled = fill[take].astype(bool)

    # Neighbours across seams: border edges with the same ends in two tiles.
    for k in range(1, n_levels + 1):
        if not border[k - 1]:
            continue
        tile, t, e, key = (np.concatenate(x) for x in zip(*border[k - 1]))
        off = tiles.offsets(k)
        order = np.argsort(key, kind="stable")
        pair = np.flatnonzero(key[order][1:] == key[order][:-1])
        # Each pair both ways (here: a tile's edge, there: the same edge in its neighbour), grouped by
        # tile with one sort: a scan per tile would cost tiles x edges.
        here = np.concatenate([order[pair], order[pair + 1]])
        there = np.concatenate([order[pair + 1], order[pair]])
        by_tile = np.argsort(tile[here], kind="stable")
        here, there = here[by_tile], there[by_tile]
        cuts = np.flatnonzero(np.diff(tile[here])) + 1
        tiles.links[k - 1] = {int(tile[h[0]]): (t[h], e[h], off[tile[o]] + t[o])
                              for h, o in zip(np.split(here, cuts), np.split(there, cuts)) if len(h)}

    counts = tiles.counts.sum(axis=1)
    merged_levels = []
    valid_points = ~point_filled
    for k in range(1, n_levels + 1):
        n = int(counts[k - 1])
        counted = sums["cnt"][k - 1] + int((valid_points & (point_level <= k)).sum())
        merged_levels.append(MergedLevel(
            tolerance=float(tolerances[k - 1]), n_triangles=n, n_points=int((point_level <= k).sum()),
            error=float(error[k - 1]), rmse=math.sqrt(sums["sse"][k - 1] / counted) if counted else 0.0,
            met=bool(met[k - 1]),
            mean_children=n / int(counts[k - 2]) if k > 1 and counts[k - 2] else float("nan"),
            mean_sliver=float(sums["sliver"][k - 1] / n) if n else 0.0, passes=int(passes[k - 1]),
            created=int(sums["created"][k - 1]), source=tiles, k=k))
    return MergedHierarchy(shape=tuple(shape), spacing=tuple(spacing), point_row=(unique_post[final] // cols)
                           .astype(np.int32), point_col=(unique_post[final] % cols).astype(np.int32),
                           point_z=z[take].astype(np.float64), point_level=point_level, point_filled=point_filled,
                           levels=tuple(merged_levels), method=method, options=dict(options), tile_size=tile_size)
