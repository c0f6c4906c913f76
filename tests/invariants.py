# SPDX-License-Identifier: GPL-2.0-or-later
"""An independent checker of a Hierarchy against its DEM: the guarantees the core makes.

It shares no code with the engine: its own rasteriser (bounding boxes and edge
functions), its own adjacency, its own geometry. Each check raises AssertionError
with what it found.
"""
import math

import numpy as np


def orient(r0, c0, r1, c1, r2, c2):
    return (r1 - r0) * (c2 - c0) - (c1 - c0) * (r2 - r0)


def check_hierarchy(h, z, valid=None, *, overlap_with_shapely=None):
    """Check every level of `h` against heights `z` (NaN or ~valid = nodata)."""
    z = np.asarray(z, dtype=np.float64)
    ok = ~np.isnan(z) if valid is None else (np.asarray(valid, bool) & ~np.isnan(z))
    rows, cols = z.shape
    assert h.shape == (rows, cols), f"shape {h.shape} != DEM {z.shape}"
    check_points(h, z, ok)
    for i, level in enumerate(h.levels):
        where = f"level {i + 1}"
        R, C = check_triangles(h, level, where)
        check_adjacency(level, R, C, where)
        check_no_t_junction(h, level, where)
        check_errors(level, R, C, h.point_z[level.triangles], z, ok, h.spacing, where)
        if overlap_with_shapely or (overlap_with_shapely is None and level.n_triangles <= 20000):
            check_no_overlap_exact(R, C, where)
        if i:
            check_parents(h, h.levels[i - 1], level, where)
    check_point_order(h)


def check_points(h, z, ok):
    r, c = h.point_row.astype(np.int64), h.point_col.astype(np.int64)
    rows, cols = z.shape
    assert ((r >= 0) & (r < rows) & (c >= 0) & (c < cols)).all(), "a point is not a DEM post"
    assert len(np.unique(r * cols + c)) == len(r), "two points on the same post"
    posts_valid = ok[r, c]
    assert (h.point_filled == ~posts_valid).all(), "filled flags do not match the nodata posts"
    assert (h.point_z[posts_valid] == z[r, c][posts_valid]).all(), "a vertex z differs from its DEM post"
    assert np.isfinite(h.point_z).all(), "a vertex has no height"


def check_point_order(h):
    previous = 0
    for i, level in enumerate(h.levels):
        used = np.unique(level.triangles)
        assert level.n_points >= previous, f"level {i + 1} uses fewer points than the level above"
        assert len(used) == level.n_points and (used == np.arange(level.n_points)).all(), \
            f"level {i + 1} does not use exactly points 0..{level.n_points - 1}"
        first = h.point_level[used[previous:]]
        assert (first == i + 1).all(), f"points new in level {i + 1} have first level {np.unique(first)}"
        previous = level.n_points
    assert previous == h.n_points, "points no level uses"


def check_triangles(h, level, where):
    T = level.triangles.astype(np.int64)
    assert T.ndim == 2 and T.shape[1] == 3, f"{where}: triangles shape {T.shape}"
    assert (T >= 0).all() and (T < level.n_points).all(), f"{where}: vertex index outside the level's points"
    R = h.point_row[T].astype(np.int64)
    C = h.point_col[T].astype(np.int64)
    area2 = orient(R[:, 0], C[:, 0], R[:, 1], C[:, 1], R[:, 2], C[:, 2])
    bad = np.flatnonzero(area2 <= 0)
    assert not len(bad), f"{where}: {len(bad)} degenerate or clockwise triangles, e.g. {T[bad[0]]}"
    return R, C


def check_adjacency(level, R, C, where):
    T = level.triangles.astype(np.int64)
    n = len(T)
    u, v = T, np.roll(T, -1, axis=1)
    key = np.minimum(u, v) * (T.max() + 1) + np.maximum(u, v)
    flat = key.ravel()
    order = np.argsort(flat, kind="stable")
    s = flat[order]
    run = np.r_[True, s[1:] != s[:-1]]
    counts = np.diff(np.r_[np.flatnonzero(run), len(s)])
    assert counts.max() <= 2, f"{where}: an edge shared by {counts.max()} triangles"
    # Two triangles sharing an edge run it in opposite directions (they lie on both sides).
    directed = (u * (T.max() + 1) + v).ravel()
    assert len(np.unique(directed)) == len(directed), f"{where}: two triangles run an edge the same way"
    expected = np.full(3 * n, -1, np.int64)
    first = order[np.flatnonzero(run)[counts == 2]]
    second = order[np.flatnonzero(run)[counts == 2] + 1]
    expected[first] = second // 3
    expected[second] = first // 3
    got = level.neighbours.astype(np.int64).ravel()
    wrong = np.flatnonzero(got != expected)
    assert not len(wrong), (f"{where}: {len(wrong)} wrong neighbours, e.g. triangle {wrong[0] // 3} "
                            f"edge {wrong[0] % 3}: {got[wrong[0]]} instead of {expected[wrong[0]]}")


def check_no_t_junction(h, level, where):
    """No vertex strictly inside an edge: the lattice points of each edge are not vertices."""
    T = level.triangles.astype(np.int64)
    R = h.point_row[T].astype(np.int64)
    C = h.point_col[T].astype(np.int64)
    dr = np.roll(R, -1, axis=1) - R
    dc = np.roll(C, -1, axis=1) - C
    g = np.gcd(np.abs(dr), np.abs(dc)).ravel()
    inner = g - 1
    if inner.sum() == 0:
        return
    edge = np.repeat(np.arange(len(g)), inner)
    step = np.arange(len(edge)) - np.repeat(np.cumsum(inner) - inner, inner) + 1
    pr = R.ravel()[edge] + dr.ravel()[edge] // g[edge] * step
    pc = C.ravel()[edge] + dc.ravel()[edge] // g[edge] * step
    cols = h.shape[1]
    vertex_posts = np.unique(h.point_row[:level.n_points].astype(np.int64) * cols + h.point_col[:level.n_points])
    hit = np.isin(pr * cols + pc, vertex_posts)
    assert not hit.any(), f"{where}: a vertex lies inside an edge (T-junction) at post {pr[hit][0]}, {pc[hit][0]}"


def _posts_of(R, C, chunk=1 << 21):
    """Yield (triangle, row, col, w0, w1, w2) for the posts of every closed triangle.

    Candidates per row come from floating-point edge crossings widened by one post; the
    exact integer edge functions then decide (bounding boxes would explode on slivers)."""
    rmin, rmax = R.min(1), R.max(1)
    cmin, cmax = C.min(1), C.max(1)
    heights = rmax - rmin + 1
    t_row = np.repeat(np.arange(len(R)), heights)
    row = rmin[t_row] + np.arange(len(t_row)) - np.repeat(np.cumsum(heights) - heights, heights)
    lo = np.full(len(row), np.inf)
    hi = np.full(len(row), -np.inf)
    for k in range(3):
        r0, c0, r1, c1 = R[t_row, k], C[t_row, k], R[t_row, (k + 1) % 3], C[t_row, (k + 1) % 3]
        spans = (np.minimum(r0, r1) <= row) & (row <= np.maximum(r0, r1)) & (r0 != r1)
        x = c0 + (row - r0) * (c1 - c0) / np.where(r0 != r1, r1 - r0, 1)
        lo = np.where(spans, np.minimum(lo, x), lo)
        hi = np.where(spans, np.maximum(hi, x), hi)
    left = np.maximum(np.floor(lo).astype(np.int64) - 1, cmin[t_row])
    right = np.minimum(np.ceil(hi).astype(np.int64) + 1, cmax[t_row])
    width = np.maximum(right - left + 1, 0)
    ends = np.cumsum(width)
    start = 0
    while start < len(width):
        base = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, base + chunk, side="right")), start + 1)
        wd = width[start:stop]
        span = np.repeat(np.arange(start, stop), wd)
        c = left[span] + np.arange(len(span)) - np.repeat(np.cumsum(wd) - wd, wd)
        t, r = t_row[span], row[span]
        w = [orient(R[t, i], C[t, i], R[t, (i + 1) % 3], C[t, (i + 1) % 3], r, c) for i in range(3)]
        inside = (w[0] >= 0) & (w[1] >= 0) & (w[2] >= 0)
        yield t[inside], r[inside], c[inside], w[0][inside], w[1][inside], w[2][inside]
        start = stop


def _surface(Zv, w0, w1, w2):
    """The TIN's height at posts of barycentric weights w (as the engine sums them); flat triangles exactly."""
    d = w0 + w1 + w2
    surface = ((w1 / d) * Zv[:, 0] + (w2 / d) * Zv[:, 1]) + (w0 / d) * Zv[:, 2]
    flat = (Zv[:, 0] == Zv[:, 1]) & (Zv[:, 1] == Zv[:, 2])
    surface[flat] = Zv[:, 0][flat]
    return surface


def check_errors(level, R, C, Zv, z, ok, spacing, where):
    """Every valid post lies in a triangle and is within the tolerance (when met); each
    triangle's max_error is its largest error; nothing strictly inside two triangles."""
    rows, cols = z.shape
    covered = np.zeros(rows * cols, bool)
    strict = np.zeros(rows * cols, np.int64)
    tri_max = np.zeros(len(R))
    sq = np.zeros(rows * cols)
    for t, r, c, w0, w1, w2 in _posts_of(R, C):
        surface = _surface(Zv[t], w0, w1, w2)
        post = r * cols + c
        good = ok.ravel()[post]
        err = np.where(good, np.abs(z.ravel()[post] - surface), 0.0)
        np.maximum.at(tri_max, t, err)
        covered[post] = True
        np.add.at(strict, post[(w0 > 0) & (w1 > 0) & (w2 > 0)], 1)
        sq[post[good]] = err[good] ** 2
    missing = np.flatnonzero(ok.ravel() & ~covered)
    assert not len(missing), (f"{where}: {len(missing)} valid posts in no triangle (a gap), e.g. "
                              f"row {missing[0] // cols}, col {missing[0] % cols}")
    twice = np.flatnonzero(strict > 1)
    assert not len(twice), f"{where}: post {twice[0] // cols}, {twice[0] % cols} inside two triangles (overlap)"
    worst = np.argmax(tri_max - level.max_error)
    assert (tri_max == level.max_error).all(), (f"{where}: triangle {worst} reports max_error "
                                                f"{level.max_error[worst]!r}, its posts reach {tri_max[worst]!r}")
    if level.met:
        assert tri_max.max(initial=0) <= level.tolerance, \
            f"{where}: error {tri_max.max()} above the tolerance {level.tolerance}"
    assert level.error == tri_max.max(initial=0), f"{where}: level error {level.error} != {tri_max.max()}"
    rmse = math.sqrt(sq[ok.ravel()].mean())
    assert math.isclose(level.rmse, rmse, rel_tol=1e-9, abs_tol=1e-12), f"{where}: rmse {level.rmse} != {rmse}"
    # Sliveriness, independently: perimeter^2 / area in ground units over 12 sqrt(3).
    x, y = C * spacing[0], R * spacing[1]
    per = sum(np.hypot(x[:, (i + 1) % 3] - x[:, i], y[:, (i + 1) % 3] - y[:, i]) for i in range(3))
    area = orient(R[:, 0], C[:, 0], R[:, 1], C[:, 1], R[:, 2], C[:, 2]) * spacing[0] * spacing[1] / 2
    assert np.allclose(level.sliver, per ** 2 / area / (12 * math.sqrt(3)), rtol=1e-9), f"{where}: sliver values"


def check_no_overlap_exact(R, C, where):
    """Union area equals the sum of the areas (shapely): no two triangles overlap."""
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    polygons = [Polygon(np.column_stack([c, -r])) for r, c in zip(R, C)]
    total = sum(p.area for p in polygons)
    union = unary_union(polygons).area
    assert abs(union - total) <= 1e-9 * total, f"{where}: triangles overlap (union {union} < sum {total})"


def check_parents(h, upper, level, where):
    """Each child lies in its parent, but for a bend of at most one post spacing."""
    p = level.parent.astype(np.int64)
    assert ((p >= 0) & (p < upper.n_triangles)).all(), f"{where}: parent index out of range"
    sx, sy = h.spacing
    near = min(sx, sy)
    P = upper.triangles[p].astype(np.int64)
    PR, PC = h.point_row[P].astype(np.float64) * sy, h.point_col[P].astype(np.float64) * sx
    PRi, PCi = h.point_row[P].astype(np.int64), h.point_col[P].astype(np.int64)
    children = level.triangles.astype(np.int64)
    worst = 0.0
    for j in range(3):
        vr = h.point_row[children[:, j]].astype(np.int64)
        vc = h.point_col[children[:, j]].astype(np.int64)
        inside = np.ones(len(p), bool)
        best = np.full(len(p), np.inf)
        for k in range(3):
            i = (k + 1) % 3
            inside &= orient(PRi[:, k], PCi[:, k], PRi[:, i], PCi[:, i], vr, vc) >= 0
            ex, ey = PC[:, i] - PC[:, k], PR[:, i] - PR[:, k]
            x, y = vc * sx - PC[:, k], vr * sy - PR[:, k]
            t = np.clip((x * ex + y * ey) / (ex * ex + ey * ey), 0, 1)
            best = np.minimum(best, np.hypot(x - t * ex, y - t * ey))
        d = np.where(inside, 0.0, best)
        worst = max(worst, d.max(initial=0))
    # Exactly one spacing is allowed; hypot may round it a few ulps above.
    assert worst <= near * (1 + 1e-12), \
        f"{where}: a child vertex lies {worst:.3f} outside its parent (> one spacing {near})"


def check_tin(point_row, point_col, point_z, triangles, z, valid, tolerance, where="tin"):
    """A TIN cut from the hierarchy (any mix of levels): a triangulation of the valid posts with no
    gap, no overlap, no T-junction and every edge shared the right way round, and every valid post
    within `tolerance` of it (a number, or a (rows, cols) array of the tolerance at each post)."""
    z = np.asarray(z, np.float64)
    ok = np.asarray(valid, bool) & ~np.isnan(z)
    rows, cols = z.shape
    T = np.asarray(triangles, np.int64)
    R, C = point_row[T].astype(np.int64), point_col[T].astype(np.int64)
    area2 = orient(R[:, 0], C[:, 0], R[:, 1], C[:, 1], R[:, 2], C[:, 2])
    assert (area2 > 0).all(), f"{where}: {int((area2 <= 0).sum())} degenerate or clockwise triangles"
    # Edges: each directed edge once, each undirected edge at most twice.
    u, v = T, np.roll(T, -1, axis=1)
    directed = (u * (T.max() + 1) + v).ravel()
    assert len(np.unique(directed)) == len(directed), f"{where}: two triangles run an edge the same way"
    undirected = (np.minimum(u, v) * (T.max() + 1) + np.maximum(u, v)).ravel()
    _, uses = np.unique(undirected, return_counts=True)
    assert uses.max() <= 2, f"{where}: an edge shared by {uses.max()} triangles"
    # No vertex of the TIN strictly inside one of its edges.
    used = np.unique(T)
    renumber = np.full(int(T.max()) + 1, -1, np.int64)
    renumber[used] = np.arange(len(used))
    fake = type("L", (), {"triangles": renumber[T], "n_points": len(used)})()
    holder = type("H", (), {"point_row": point_row[used], "point_col": point_col[used], "shape": z.shape})()
    check_no_t_junction(holder, fake, where)
    tolerance = np.broadcast_to(np.asarray(tolerance, np.float64), z.shape).ravel()
    covered = np.zeros(rows * cols, bool)
    strict = np.zeros(rows * cols, np.int64)
    Zv = point_z[T]
    worst = 0.0
    for t, r, c, w0, w1, w2 in _posts_of(R, C):
        surface = _surface(Zv[t], w0, w1, w2)
        post = r * cols + c
        good = ok.ravel()[post]
        error = np.abs(z.ravel()[post] - surface)
        over = good & (error > tolerance[post])
        assert not over.any(), (f"{where}: post {r[over][0]}, {c[over][0]} is {error[over][0]:.3f} from the TIN, "
                                f"above its tolerance {tolerance[post][over][0]:g}")
        worst = max(worst, float(error[good].max(initial=0.0)))
        covered[post] = True
        np.add.at(strict, post[(w0 > 0) & (w1 > 0) & (w2 > 0)], 1)
    missing = np.flatnonzero(ok.ravel() & ~covered)
    assert not len(missing), (f"{where}: {len(missing)} valid posts in no triangle (a gap), e.g. "
                              f"row {missing[0] // cols}, col {missing[0] % cols}")
    twice = np.flatnonzero(strict > 1)
    assert not len(twice), f"{where}: post {twice[0] // cols}, {twice[0] % cols} inside two triangles (overlap)"
    return worst
