# SPDX-License-Identifier: GPL-2.0-or-later
"""The adaptive hierarchical triangulation of Scarlatos & Pavlidis, and its baseline.

One level at a time, the triangles that are not yet within the level's tolerance
are split, pass after pass, until the whole level is; the triangles made on the
way are dropped (mesh.Mesh.refine). The levels are then put over one point list
ordered by level, leaving out triangles that hold no valid post.
"""
import math

import numpy as np

from .. import hierarchy as H
from ..errors import InputError
from ..options import Options, parse_tolerances
from .inputs import checked_grid, initial_triangulation
from .geometry import sliver
from .mesh import Mesh
from .raster_stats import Grid
from .start import automatic_cell, grid_start, lattice


def build_hierarchy(z, valid=None, spacing=(1.0, 1.0), tolerances=(10.0,), options=None, *, initial=None,
                    progress=None, is_cancelled=None, on_level=None, seams=None, fill_heights=None,
                    **option_values):
    """Triangulate an elevation grid into levels of detail, coarsest first.

    z: (rows, cols) heights; valid: same shape, False at nodata (NaN is always nodata).
    spacing: (x, y) post spacing in ground units. tolerances: one per level, strictly
    decreasing. options: how to refine (options.Options: the method, the significance rule,
    caps, the start, flips, guard, worst first), or its fields as keywords here
    (method="defloriani", flips=False...). initial, (points, triangles) with points an (n, 2)
    array of (row, col) posts, replaces the start.

    progress(fraction) and is_cancelled() are optional callables; a cancel raises Cancelled.
    on_level(number, summary), optional, is called as each level is done, with its number
    (1-based) and a dict of tolerance, triangles, error, met, passes (triangles: those
    holding a valid post; the tree may keep a few more).

    seams: for one tile of a tiled run (tiles.py), a seams.TileSeams whose border vertices the
    levels keep; it receives each level's error sums (seams.sums) for the merged RMSE.

    fill_heights(grid, posts): heights for start vertices on nodata posts (the engine reads no
    files and links no GDAL: core.build_hierarchy gives it GDAL's fill, dem.filled_heights).
    """
    z, valid, spacing = checked_grid(z, valid, spacing)
    options = Options.given(options, **option_values)
    tolerances = parse_tolerances(tolerances)
    caps = options.caps(len(tolerances))
    start, cell = options.start, options.cell
    grid = Grid(z, valid, spacing)
    if seams is not None:  # a tile: its start's lines come from the whole DEM's
        points, triangles = lattice(*seams.lines)
        start, cell = ("grid", seams.cell) if seams.cell else ("rectangle", 0)
    elif initial is not None:
        points, triangles = initial_triangulation(grid, initial)
        start, cell = "given", 0
    else:
        # cell 0: the rectangle (asked for, or the DEM is flat at every cell size)
        cell = 0 if start == "rectangle" else int(cell) or automatic_cell(grid, tolerances[0])
        points, triangles = grid_start(grid, cell) if cell else initial_triangulation(grid, None)
    start_triangles = len(triangles)
    if seams is not None and any(caps):
        raise InputError("max_triangles: a cap counts a whole level, expected 0 (no cap) with tiles")
    for cap in caps:
        if 0 < cap < start_triangles:
            raise InputError(
                f"max_triangles: the start has {start_triangles} triangles (level 1 cannot have fewer): expected "
                f"0 (no cap) or at least {start_triangles}, got {cap}" + (
                    f"; a larger grid cell (now {cell} posts) or the rectangle start has fewer" if cell else ""))
    mesh = Mesh(grid, options, is_cancelled, seams=seams, fill_heights=fill_heights)
    mesh.start(points, triangles)
    raw = []
    for i, tol in enumerate(tolerances):
        def level_progress(f, i=i):
            if progress is not None:
                progress(min(1.0, (i + f) / len(tolerances)))
        raw.append(mesh.refine(tol, caps[i], level_progress))
        if on_level is not None:
            r = raw[-1]
            on_level(i + 1, {"tolerance": tol, "triangles": int(r["valid"].sum()), "met": bool(r["met"]),
                             "error": float(r["max_error"].max(initial=0.0)), "passes": int(r["passes"])})
    mesh.release_triangles()  # the levels are in `raw` now
    hierarchy = _assemble(mesh, raw, options.method, options.recorded(caps, start, cell), mesh.check_cancel)
    if progress is not None:
        progress(1.0)
    return hierarchy


def _assemble(mesh, raw, method, options, check_cancel):
    """Levels over one level-ordered point list, leaving out triangles with no valid post."""
    g = mesh.grid
    n_levels = len(raw)
    kept = _kept(mesh, raw)
    first_level = np.full(mesh.n_points, n_levels + 1, np.int64)
    for i in range(n_levels - 1, -1, -1):
        first_level[raw[i]["V"][kept[i]]] = i + 1
    used = np.flatnonzero(first_level <= n_levels)
    used = used[np.argsort(first_level[used], kind="stable")]
    new_point = np.full(mesh.n_points, -1, np.int64)
    new_point[used] = np.arange(len(used))

    levels = []
    previous_position, previous_count = None, 0
    for i in range(n_levels):
        check_cancel()
        r = raw[i]
        raw[i] = None  # each level's working arrays go as its output is made
        idx = np.flatnonzero(kept[i])
        position = np.full(len(kept[i]), -1, np.int64)
        position[idx] = np.arange(len(idx))
        V, N = r["V"][idx].astype(np.int64), r["N"][idx]
        # Each valid post is counted once: by the triangle owning it, or as a vertex (error 0).
        vertex = np.zeros(mesh.n_points, bool)
        vertex[r["V"]] = True
        counted = r["cnt"] + int((vertex & ~mesh.pfilled[:mesh.n_points]).sum())
        if mesh.seams is not None:  # the merge counts the vertices once over all tiles
            mesh.seams.sums.append((float(r["sse"]), int(r["cnt"])))
        max_error = r["max_error"][idx]
        levels.append(H.Level(
            tolerance=float(r["tolerance"]),
            triangles=new_point[V].astype(np.int32),
            parent=(np.full(len(idx), -1) if i == 0 else previous_position[r["parent"][idx]]).astype(np.int32),
            neighbours=np.where(N >= 0, position[np.maximum(N, 0)], -1).astype(np.int32),
            max_error=max_error,
            split=r["code"][idx],
            sliver=np.concatenate([sliver(g, mesh.pr[V[lo:lo + 65536]], mesh.pc[V[lo:lo + 65536]])
                                   for lo in range(0, len(V), 65536)] or [np.zeros(0)]),
            n_points=int((first_level <= i + 1).sum()),
            error=float(max_error.max(initial=0.0)),
            rmse=math.sqrt(r["sse"] / counted) if counted else 0.0,
            met=bool(r["met"]),
            mean_children=len(idx) / previous_count if i and previous_count else float("nan"),
            passes=int(r["passes"]),
            created=int(r["created"]),
        ))
        previous_position, previous_count = position, len(idx)

    return H.Hierarchy(
        shape=(g.rows, g.cols), spacing=(g.dx, g.dy),
        point_row=mesh.pr[used].astype(np.int32), point_col=mesh.pc[used].astype(np.int32),
        point_z=mesh.pz[used].copy(), point_level=first_level[used].astype(np.int16),
        point_filled=mesh.pfilled[used].copy(), levels=tuple(levels), method=method,
        options=options, initial_triangles=mesh.initial_kept)


def _kept(mesh, raw):
    """Which triangles of each level go out: those holding a valid post, plus what the
    tree needs to stay whole (their parents, and a triangle at every point in use)."""
    kept = [r["valid"].copy() for r in raw]
    changed = True
    while changed:
        changed = False
        for i in range(len(raw) - 1, 0, -1):
            need = np.zeros(len(kept[i - 1]), bool)
            need[raw[i]["parent"][kept[i]]] = True
            if (need & ~kept[i - 1]).any():
                kept[i - 1] |= need
                changed = True
        for i in range(1, len(raw)):
            used = np.zeros(mesh.n_points, bool)
            used[raw[i - 1]["V"][kept[i - 1]]] = True
            used[raw[i]["V"][kept[i]]] = False
            if used.any():
                kept[i] |= used[raw[i]["V"]].any(axis=1)
                changed = True
    return kept
