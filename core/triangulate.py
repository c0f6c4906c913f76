# SPDX-License-Identifier: GPL-2.0-or-later
"""The adaptive hierarchical triangulation of Scarlatos & Pavlidis, and its baseline.

One level at a time, the triangles that are not yet within the level's tolerance
are split, pass after pass, until the whole level is; the triangles made on the
way are dropped (mesh.Mesh.refine). The levels are then put over one point list
ordered by level, leaving out triangles that hold no valid post.
"""
import math

import numpy as np

from . import hierarchy as H
from .errors import InputError
from .inputs import checked_grid, initial_triangulation, parse_caps, parse_tolerances
from .geometry import sliver
from .mesh import Mesh
from .raster_stats import Grid
from .start import automatic_cell, grid_start, lattice

METHODS = ("adaptive", "defloriani")
SIGNIFICANCE = ("tolerance", "percent")
CENTRE_RULES = ("edge", "usual")
STARTS = ("grid", "rectangle")


def build_hierarchy(z, valid=None, spacing=(1.0, 1.0), tolerances=(10.0,), *, method="adaptive",
                    significance="tolerance", percent=75.0, centre="edge", max_triangles=0,
                    start="grid", cell=0, flips=True, guard=True, worst_first=True, initial=None,
                    progress=None, is_cancelled=None, on_level=None, seams=None):
    """Triangulate an elevation grid into levels of detail, coarsest first.

    z: (rows, cols) heights; valid: same shape, False at nodata (NaN is always nodata).
    spacing: (x, y) post spacing in ground units. tolerances: one per level, strictly
    decreasing. method: "adaptive" (the paper) or "defloriani" (De Floriani et al. 1984).
    significance: "tolerance", or "percent" of the triangle's largest error; centre:
    "edge" (with one split edge, the centre splits only if its error is at least the
    edge point's) or "usual". The paper's options 1-4 are (tolerance, edge), (percent,
    edge), (tolerance, usual), (percent, usual). max_triangles caps the levels: one whole
    number for all of them or one per level (0: no cap; at least the start's triangles); a
    capped level stops where it is, but never worse than the level above.

    start: "grid" (cells of `cell` posts, each split in two; cell 0 chooses the size from
    the DEM, start.py) or "rectangle" (the DEM split in two, the paper's start); initial,
    (points, triangles) with points an (n, 2) array of (row, col) posts, replaces either.
    flips: Delaunay flips inside each parent that keep the tolerance (flips.py). For the
    adaptive method: guard, thin triangles that split are also bisected at their longest
    edge (guard.py); worst_first, a pass splits only the triangles whose error is the
    largest around them (schedule.py). The paper's own configuration is start="rectangle",
    flips=False, guard=False, worst_first=False.

    progress(fraction) and is_cancelled() are optional callables; a cancel raises Cancelled.
    on_level(number, summary), optional, is called as each level is done, with its number
    (1-based) and a dict of tolerance, triangles, error, met, passes (triangles: those
    holding a valid post; the tree may keep a few more).

    seams: for one tile of a tiled run (tiles.py), a seams.TileSeams whose border vertices the
    levels keep; it receives each level's error sums (seams.sums) for the merged RMSE.
    """
    z, valid, spacing = checked_grid(z, valid, spacing)
    tolerances, percent, caps = check_options(tolerances, method, significance, percent, centre, max_triangles,
                                              start, cell, flips, guard, worst_first)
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
                    f"; a larger cell (cell={cell}) or start='rectangle' starts with fewer" if cell else ""))
    options = {"max_triangles": caps[0] if len(set(caps)) == 1 else list(caps), "start": start, "cell": cell,
               "flips": bool(flips)}
    if method == "adaptive":
        options.update(significance=significance, percent=percent, centre=centre, guard=bool(guard),
                       worst_first=bool(worst_first))
    mesh = Mesh(grid, method, significance, percent / 100.0, centre, is_cancelled, flips=bool(flips),
                guard=bool(guard), worst_first=bool(worst_first), seams=seams)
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
    hierarchy = _assemble(mesh, raw, method, options, mesh.check_cancel)
    if progress is not None:
        progress(1.0)
    return hierarchy


def check_options(tolerances, method, significance, percent, centre, max_triangles, start, cell, flips, guard,
                  worst_first):
    """The options of build_hierarchy checked before any work: (tolerances, percent, caps)."""
    tolerances = parse_tolerances(tolerances)
    if method not in METHODS:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    if significance not in SIGNIFICANCE:
        raise InputError(f"significance: expected one of {SIGNIFICANCE}, got {significance!r}")
    if centre not in CENTRE_RULES:
        raise InputError(f"centre: expected one of {CENTRE_RULES}, got {centre!r}")
    if start not in STARTS:
        raise InputError(f"start: expected one of {STARTS}, got {start!r}")
    given = percent
    try:
        percent = float(percent)
    except (TypeError, ValueError):
        raise InputError(f"percent: expected a number in (0, 100], got {given!r}") from None
    if not 0 < percent <= 100:
        raise InputError(f"percent: expected a number in (0, 100], got {given}")
    caps = parse_caps(max_triangles, len(tolerances))
    if isinstance(cell, bool) or not isinstance(cell, (int, np.integer)) or cell < 0 or cell == 1:
        raise InputError(f"cell: expected 0 (chosen from the DEM) or a whole number of posts >= 2, got {cell!r}")
    for name, value in (("flips", flips), ("guard", guard), ("worst_first", worst_first)):
        if not isinstance(value, (bool, np.bool_)):
            raise InputError(f"{name}: expected True or False, got {value!r}")

    return tolerances, percent, caps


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
