# SPDX-License-Identifier: GPL-2.0-or-later
"""Tiled runs: the DEM cut into tiles of T x T posts that share their border rows and columns.

plan_tiles() works on the whole DEM without holding it: it chooses the start's cell from
strips, lays the start's lines over the whole DEM (every tile takes those inside it), and
fixes every seam's vertices for every level from that seam's profile (seams.py). Each
TileTask then holds all a worker needs: it reads its own window through GDAL (run_tile)
and returns its hierarchy as plain arrays (TileResult), which merge.py joins.
"""
import os
from dataclasses import dataclass, field

import numpy as np

from ..dem import filled_heights, read_dem
from ..engine.raster_stats import Grid
from ..engine.start import choose_cell, start_lines
from ..engine.triangulate import build_hierarchy
from ..errors import Cancelled, InputError
from ..hierarchy import LEVEL_ARRAYS
from ..options import Options, parse_tolerances
from .seams import TileSeams, refine_profile

# Nodata seam vertices take their height from a window this many posts around them (then 8x wider).
_FILL_REACH = 64
# The largest tile side: GDAL's largest raster side (a tile as large as the DEM is the DEM in one piece).
MAX_TILE_SIZE = 2**31 - 1
_STRIP_POSTS = 1 << 22  # posts read at a time while looking for a valid one


def bounds(n, size):
    """(first, last) post of each tile along an axis of n posts; neighbours share a post."""
    return [(s, min(s + size - 1, n - 1)) for s in range(0, n - 1, size - 1)]


@dataclass(frozen=True)
class TileTask:
    """One tile's work, small and picklable: what run_tile needs besides the DEM file."""

    index: int
    path: str
    band: int
    window: tuple       # (row, col, rows, cols) in the whole DEM
    spacing: tuple      # the whole DEM's, so that every tile measures alike
    tolerances: tuple
    options: object     # the engine's options.Options
    lines: tuple        # (rows, cols) of the start's cell corners, in the tile
    cell: int
    sides: dict         # seams.TileSeams sides
    fixed: dict = field(default_factory=dict)  # flat post in the tile -> height of a nodata seam vertex


@dataclass(frozen=True)
class TilePlan:
    dem: object         # the DEM's header (dem.read_dem(header_only=True))
    size: int
    tasks: tuple
    tolerances: tuple
    options: dict       # the header's options, as an untiled run records them
    shape: tuple        # tiles down, tiles across


def plan_tiles(path, size, tolerances, options=None, *, band=1, is_cancelled=None):
    """The tiles of the DEM at `path`, their starts and their seams, for the engine's options (an
    options.Options, None: the defaults)."""
    is_cancelled = is_cancelled or (lambda: False)
    size = check_tile_size(size)
    options = Options.given(options)
    tolerances = parse_tolerances(tolerances)
    if any(options.caps(len(tolerances))):
        raise InputError(f"max_triangles: a cap counts a whole level, expected 0 (no cap) with tiles, "
                         f"got {', '.join(map(str, options.max_triangles))}")
    start, cell = options.start, options.cell
    dem = read_dem(path, band, header_only=True)
    rows, cols = dem.shape
    _check_any_valid(path, band, dem)
    dx, dy = dem.spacing
    if start == "rectangle":
        cell = 0
    elif not cell:
        def strip(row, n):
            part = read_dem(path, band, window=(row, 0, n, cols))
            return part.z, part.valid
        cell = choose_cell(rows, cols, dx, dy, tolerances[0], strip)
    if cell:
        row_lines, col_lines = start_lines(rows, cols, dx, dy, cell)
        row_step, col_step = (cell * max(dx, dy) / s for s in (dy, dx))
    else:  # the rectangle: each tile starts as its own rectangle split in two
        row_lines, col_lines, row_step, col_step = np.array([0, rows - 1]), np.array([0, cols - 1]), 0, 0
    row_tiles, col_tiles = bounds(rows, size), bounds(cols, size)
    tile_rows = [_tile_lines(row_lines, lo, hi, row_step) for lo, hi in row_tiles]
    tile_cols = [_tile_lines(col_lines, lo, hi, col_step) for lo, hi in col_tiles]

    fills = {}

    def fill(r, c):
        if (r, c) not in fills:
            fills[r, c] = _filled_height(path, band, r, c, rows, cols)
        return fills[r, c]

    # Seams: the row between tile rows i-1 and i, in each tile column j (and columns alike).
    across = {}  # (i, j) -> levels along the top of tile (i, j)
    down = {}    # (i, j) -> levels along the left of tile (i, j)
    fixed = {}   # (row, col) in the DEM -> height of a nodata seam vertex
    for i, (lo, _) in enumerate(row_tiles[1:], 1):
        line = read_dem(path, band, window=(lo, 0, 1, cols))
        for j, (c0, c1) in enumerate(col_tiles):
            if is_cancelled():
                raise Cancelled()
            z, valid = line.z[0, c0:c1 + 1], line.valid[0, c0:c1 + 1]
            across[i, j] = _seam(z, valid, tile_cols[j], lambda p: (lo, c0 + p), fill, fixed, tolerances)
    for j, (lo, _) in enumerate(col_tiles[1:], 1):
        line = read_dem(path, band, window=(0, lo, rows, 1))
        for i, (r0, r1) in enumerate(row_tiles):
            if is_cancelled():
                raise Cancelled()
            z, valid = line.z[r0:r1 + 1, 0], line.valid[r0:r1 + 1, 0]
            down[i, j] = _seam(z, valid, tile_rows[i], lambda p: (r0 + p, lo), fill, fixed, tolerances)

    tasks = []
    for i, (r0, r1) in enumerate(row_tiles):
        for j, (c0, c1) in enumerate(col_tiles):
            h, w = r1 - r0 + 1, c1 - c0 + 1
            sides = {"top": across.get((i, j)), "bottom": across.get((i + 1, j)),
                     "left": down.get((i, j)), "right": down.get((i, j + 1))}
            mine = {(r - r0) * w + (c - c0): z for (r, c), z in fixed.items() if r0 <= r <= r1 and c0 <= c <= c1}
            tasks.append(TileTask(index=len(tasks), path=os.fspath(path), band=band, window=(r0, c0, h, w),
                                  spacing=tuple(dem.spacing), tolerances=tuple(tolerances), options=options,
                                  lines=(tile_rows[i], tile_cols[j]), cell=int(cell), sides=sides, fixed=mine))
    recorded = dict(options.recorded((0,), "grid" if cell else "rectangle", int(cell)), tile_size=int(size))
    return TilePlan(dem=dem, size=int(size), tasks=tuple(tasks), tolerances=tuple(tolerances), options=recorded,
                    shape=(len(row_tiles), len(col_tiles)))


def check_tile_size(size):
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 2:
        raise InputError(f"tile size: expected a whole number of posts >= 2, got {size!r}")
    if size > MAX_TILE_SIZE:
        raise InputError(f"tile size: expected at most {MAX_TILE_SIZE} posts, GDAL's largest raster side (a tile "
                         f"as large as the DEM is the DEM in one piece), got {size!r}")
    return int(size)


def _check_any_valid(path, band, dem):
    """Refuse a DEM whose every post is nodata, as an untiled run does (dem.read_dem): read strip by
    strip, up to the first that holds a valid post (usually the first)."""
    rows, cols = dem.shape
    step = max(1, _STRIP_POSTS // cols)
    for row in range(0, rows, step):
        if read_dem(path, band, window=(row, 0, min(step, rows - row), cols)).valid.any():
            return
    raise InputError(f"{dem.name}: every post of band {band} is nodata"
                     + (f" ({dem.nodata:g})" if dem.nodata is not None else "") + ": nothing to triangulate")


def roughness(task):
    """How much a tile will take, guessed before it runs: the vertices its seams have at the finest level."""
    return sum(int((side > 0).sum()) for side in task.sides.values() if side is not None)


def _tile_lines(lines, lo, hi, step):
    """A tile's start lines, from its first post: its two borders and the DEM's lines inside it,
    but for those within half a cell of a border (they would make cells of a few posts)."""
    inside = lines[(lines >= lo + step / 2) & (lines <= hi - step / 2)]
    return np.unique(np.concatenate([[lo, hi], inside])) - lo


def _seam(z, valid, forced, where, fill, fixed, tolerances):
    """Levels of a seam's posts (refine_profile), its nodata start vertices filled alike for both tiles."""
    heights = np.where(valid, z, 0.0)
    for p in forced[~valid[forced]]:
        r, c = where(int(p))
        heights[p] = fixed[r, c] = fill(r, c)
    return refine_profile(z, valid, forced, heights, tolerances)


def _filled_height(path, band, r, c, rows, cols):
    """The height a nodata seam vertex takes: GDAL's fill over a window around it (the same
    window whichever tile asks, unlike each tile's own fill)."""
    for reach in (_FILL_REACH, 8 * _FILL_REACH):
        r0, c0 = max(0, r - reach), max(0, c - reach)
        r1, c1 = min(rows - 1, r + reach), min(cols - 1, c + reach)
        part = read_dem(path, band, window=(r0, c0, r1 - r0 + 1, c1 - c0 + 1))
        if part.valid.any():
            grid = Grid(part.z, part.valid, (1.0, 1.0))
            return float(filled_heights(grid, np.array([(r - r0) * grid.cols + (c - c0)]))[0])
    return 0.0  # no valid post anywhere near: the vertex's triangles hold none either


@dataclass(frozen=True, eq=False)
class TileResult:
    """A tile's hierarchy as arrays: points in DEM rows and columns, levels over them."""

    index: int
    window: tuple
    arrays: dict        # point_row, point_col, point_z, point_level, point_filled; per level k (1-based):
    # triangles_k, parent_k, neighbours_k, max_error_k, split_k, sliver_k; and per level: n_triangles,
    # error, met, passes, created, sse, cnt (cnt: posts counted for the RMSE, vertices left out)
    warnings: tuple = ()


def run_tile(task, is_cancelled=None):
    """Triangulate one tile (in a worker): read its window, refine it with its seams fixed."""
    r0, c0, h, w = task.window
    dem = read_dem(task.path, task.band, window=task.window)
    n = len(task.tolerances)
    a = {}
    if not dem.valid.any():  # all nodata: no triangle would hold a valid post
        for name, dtype in (("point_row", np.int32), ("point_col", np.int32), ("point_z", np.float64),
                            ("point_level", np.int16), ("point_filled", bool)):
            a[name] = np.zeros(0, dtype)
        for k in range(1, n + 1):
            a[f"triangles_{k}"], a[f"neighbours_{k}"] = np.zeros((0, 3), np.int32), np.zeros((0, 3), np.int32)
            a[f"parent_{k}"], a[f"split_{k}"] = np.zeros(0, np.int32), np.zeros(0, np.int8)
            a[f"max_error_{k}"], a[f"sliver_{k}"] = np.zeros(0), np.zeros(0)
        for name, dtype in (("n_triangles", np.int64), ("error", np.float64), ("met", bool), ("passes", np.int64),
                            ("created", np.int64), ("sse", np.float64), ("cnt", np.int64)):
            a[name] = np.zeros(n, dtype) if name != "met" else np.ones(n, bool)
        return TileResult(task.index, task.window, a, dem.warnings)
    seams = TileSeams(h, w, task.sides, task.fixed, task.lines, task.cell)
    hierarchy = build_hierarchy(dem.z, dem.valid, task.spacing, task.tolerances, task.options, seams=seams,
                                is_cancelled=is_cancelled, fill_heights=filled_heights)
    a["point_row"] = (hierarchy.point_row + r0).astype(np.int32)
    a["point_col"] = (hierarchy.point_col + c0).astype(np.int32)
    a["point_z"], a["point_level"] = hierarchy.point_z, hierarchy.point_level
    a["point_filled"] = hierarchy.point_filled
    for k, level in enumerate(hierarchy.levels, 1):
        for name in LEVEL_ARRAYS:
            a[f"{name}_{k}"] = getattr(level, name)
    levels = hierarchy.levels
    a["n_triangles"] = np.array([lv.n_triangles for lv in levels], np.int64)
    a["error"] = np.array([lv.error for lv in levels])
    a["met"] = np.array([lv.met for lv in levels])
    a["passes"] = np.array([lv.passes for lv in levels], np.int64)
    a["created"] = np.array([lv.created for lv in levels], np.int64)
    a["sse"] = np.array([s for s, _ in seams.sums])
    a["cnt"] = np.array([c for _, c in seams.sums], np.int64)
    return TileResult(task.index, task.window, a, dem.warnings)
