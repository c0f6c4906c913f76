# SPDX-License-Identifier: GPL-2.0-or-later
"""Rasterise triangles over the DEM posts and measure their four error regions.

All triangles of a batch are done at once: count the posts of every triangle
(Pick's theorem, for batches of bounded size), fill flat arrays of (triangle,
row, col), then reduce per triangle. Vertices are posts, so every inside/edge
test is exact integer arithmetic; only heights are floating point.

A large triangle's interior is searched branch-and-bound over 8 x 8 tiles of
posts: a tile whose height range cannot beat the error found so far is never
rasterised. Its squared-error sums are then left for later (count -1): only
the triangles that end a level need them.
"""
import numpy as np

from . import compiled
from ..errors import Cancelled

# Region codes of a post within its triangle.
INTERIOR, EDGE0, EDGE1, EDGE2, NONE = 0, 1, 2, 3, 4

# Rows of the per-triangle fields each post gathers (triangle_stats's `ints` and `floats`; per post,
# tri_i and tri_f). Integers: edge k's row step, column step and constant at I_DR + k, I_DC + k and
# I_W0 + k; twice the area; bit k set where the other side counts the posts on edge k; the obtuse
# corner (-1: none); 1 for a flat triangle; the obtuse corner's row and col.
I_DR, I_DC, I_W0, I_AREA, I_FOREIGN, I_OBTUSE, I_FLAT, I_CORNER_ROW, I_CORNER_COL = 0, 3, 6, 9, 10, 11, 12, 13, 14
# Floats: vertex k's height at F_Z + k, edge k's distance scale at F_SCALE + k, and the squared
# reach of the obtuse corner (-1: none).
F_Z, F_SCALE, F_REACH2 = 0, 3, 6

# Posts per batch: small enough that a batch's arrays stay in the CPU caches.
_CHUNK_POSTS = 1 << 16
# Triangles with more posts than this search their interior tile by tile.
_LARGE_POSTS = 1 << 12
_TILE = 8
# Posts per call of the compiled kernel: its only temporaries are one triangle's, so the batch
# is bounded only to check for a cancel now and then (0.05-0.1 s of work).
_KERNEL_POSTS = 1 << 20
_CHOSEN = object()


class Grid:
    """The DEM as the engine sees it: flat heights, validity, post spacing."""

    def __init__(self, z, valid, spacing):
        self.rows, self.cols = z.shape
        self.z = np.ascontiguousarray(z, dtype=np.float64).ravel()
        self.valid = np.ascontiguousarray(valid, dtype=bool).ravel()
        self.dx, self.dy = (float(s) for s in spacing)
        # "Near an edge" means closer than one post spacing (the smaller one).
        self.near = min(self.dx, self.dy)
        # Edge functions reach twice the grid's area: int32 holds them on grids up to ~1e9 posts.
        self.int = np.int32 if 2 * self.rows * self.cols < 2 ** 31 else np.int64
        self.post = np.int32 if self.rows * self.cols < 2 ** 31 else np.int64  # flat post indices
        self._tiles = None

    def tiles(self):
        """Per 8 x 8 tile: highest and lowest valid height (-inf/+inf: none valid), and
        per row the running count of valid posts."""
        if self._tiles is None:
            t = _TILE
            tr, tc = -(-self.rows // t), -(-self.cols // t)
            z = np.full((tr * t, tc * t), np.nan)
            z[:self.rows, :self.cols] = np.where(self.valid, self.z, np.nan).reshape(self.rows, self.cols)
            blocks = z.reshape(tr, t, tc, t).transpose(0, 2, 1, 3).reshape(tr, tc, t * t)
            with np.errstate(all="ignore"):
                top = np.fmax.reduce(blocks, axis=2)
                bottom = np.fmin.reduce(blocks, axis=2)
            top[np.isnan(top)] = -np.inf
            bottom[np.isnan(bottom)] = np.inf
            prefix = np.zeros((self.rows, self.cols + 1), np.int32)
            np.cumsum(self.valid.reshape(self.rows, self.cols), axis=1, out=prefix[:, 1:])
            self._tiles = (top.ravel(), bottom.ravel(), tc, prefix.ravel())
        return self._tiles


def runs(counts):
    """Index of the run each element belongs to, for runs of the given (positive) lengths."""
    mark = np.zeros(int(counts.sum()), np.int32)
    mark[np.cumsum(counts[:-1])] = 1
    return np.cumsum(mark, dtype=np.int32)


def spans(R, C, vertices=True):
    """The row spans of every closed triangle: (triangle, row, first col, width), in
    raster order per triangle. R, C: (m, 3) integers, counter-clockwise, non-degenerate.
    vertices=False leaves the three vertices out (in its row, a vertex ends the span)."""
    order = np.argsort(R, axis=1, kind="stable")
    ra, rb, rc = (np.take_along_axis(R, order[:, i:i + 1], 1)[:, 0] for i in range(3))
    ca, cb, cc = (np.take_along_axis(C, order[:, i:i + 1], 1)[:, 0] for i in range(3))
    n_rows = rc - ra + 1
    to_b = rb - ra
    with np.errstate(divide="ignore", invalid="ignore"):  # horizontal edges: slopes never used
        slope_ab, slope_bc, slope_ac = (cb - ca) / to_b, (cc - cb) / (rc - rb), (cc - ca) / (rc - ra)
    tri = runs(n_rows)
    k = np.arange(len(tri), dtype=R.dtype) - (np.cumsum(n_rows) - n_rows)[tri]  # rows below a
    row = ra[tri] + k
    # Each row meets the long edge a-c and one short edge (a-b above b, b-c below). The
    # crossings are rationals whose denominators are below the batch's height: nudged by a
    # quarter of its inverse, float ceil/floor give them exactly.
    kb = to_b[tri]
    use_ab = (k < kb) | ((k == kb) & (kb > 0))
    with np.errstate(invalid="ignore"):
        short = np.where(use_ab, ca[tri] + k * slope_ab[tri], cb[tri] + (k - kb) * slope_bc[tri])
    long = ca[tri] + k * slope_ac[tri]
    nudge = 0.25 / max(int(n_rows.max()), 1)
    left = np.ceil(np.minimum(short, long) - nudge).astype(R.dtype)
    width = np.floor(np.maximum(short, long) + nudge).astype(R.dtype) - left + 1
    if not vertices:
        for on_row, col in ((k == 0, ca), (k == kb, cb), (row == rc[tri], cc)):
            c = col[tri]
            at_left = on_row & (left == c)
            left += at_left
            width -= at_left | (on_row & (left + width - 1 == c))
    filled = np.flatnonzero(width > 0)
    return tri[filled], row[filled], left[filled], width[filled]


def rasterise(R, C, vertices=True):
    """Every post of every closed triangle, grouped by triangle in raster order: (triangle, row, col)."""
    tri, row, left, width = spans(R, C, vertices)
    span = runs(width)
    col = left[span] + (np.arange(len(span), dtype=R.dtype) - (np.cumsum(width) - width)[span])
    return tri[span], row[span], col


def triangle_stats(grid, R, C, Z, exact_edge, own_edge, is_cancelled=None, full=False, kernels=_CHOSEN):
    """Measure a batch of triangles.

    R, C: (m, 3) int vertices (counter-clockwise); Z: (m, 3) float64 vertex heights.
    exact_edge: (m, 3) bool, edge k (v_k to v_k+1) takes only posts exactly on it
        (the domain's border, and every edge in the De Floriani method).
    own_edge: (m, 3) bool, posts exactly on edge k are counted by this triangle
        for the RMSE (each shared edge is owned by one of its two triangles).
    full: rasterise large triangles too, so that every sum is known.

    Returns region_error (m, 4) float64 [interior, edge0, edge1, edge2] (-1 where the
    region holds no valid post), region_post (m, 4) int64 flat post index of the
    maximum (-1 where none), sse (m,) float64 and count (m,) int64 of the squared
    errors over the valid posts the triangle owns, vertices excluded (count -1: not
    measured, a large triangle), n_valid (m,) int64 valid posts in the closed triangle.

    kernels: the compiled kernels (compiled.py) or None (numpy); by default the chosen path.
    """
    m = len(R)
    out = (np.full((m, 4), -1.0), np.full((m, 4), -1, np.int64), np.zeros(m), np.zeros(m, np.int64),
           np.zeros(m, np.int64))
    if m == 0:
        return out
    R, C = R.astype(grid.int), C.astype(grid.int)
    if kernels is _CHOSEN:
        kernels = compiled.kernels()
    if kernels is None:
        ints, floats, corner, valid_vertices, counts = _setup(grid, R, C, Z, exact_edge, own_edge)
    else:
        ints, floats = np.empty((I_CORNER_COL + 1, m), grid.int), np.empty((F_REACH2 + 1, m))
        corner, valid_vertices, counts = np.empty((m, 6)), np.empty(m, np.int8), np.empty(m, np.int64)
        kernels.triangle_setup(R, C, np.ascontiguousarray(Z, np.float64), np.ascontiguousarray(exact_edge, bool),
                               np.ascontiguousarray(own_edge, bool), grid.valid, grid.cols, grid.dx, grid.dy,
                               grid.near, ints, floats, corner, valid_vertices, counts)
    large = np.zeros(m, bool) if full else counts > _LARGE_POSTS
    # measure None: the compiled kernel, which writes into `out` itself.
    small = (_measure_small, _CHUNK_POSTS) if kernels is None else (None, _KERNEL_POSTS)
    for index, size, (measure, chunk) in ((np.flatnonzero(~large), counts, small),
                                          (np.flatnonzero(large), counts // 4, (_measure_large, _CHUNK_POSTS))):
        ends = np.cumsum(size[index])
        lo = 0
        while lo < len(index):
            if is_cancelled is not None and is_cancelled():
                raise Cancelled()
            base = ends[lo - 1] if lo else 0
            hi = max(int(np.searchsorted(ends, base + chunk, side="right")), lo + 1)
            part = index[lo:hi]
            lo = hi
            if measure is None:
                kernels.measure_posts(part, R, C, ints, floats, corner, valid_vertices, counts, grid.z, grid.valid,
                                      grid.cols, grid.dx, grid.dy, *out)
                continue
            if part[-1] - part[0] == len(part) - 1:
                part = slice(int(part[0]), int(part[-1]) + 1)  # a view, not a copy
            batch = dict(R=R[part], C=C[part], corner=corner[part], ints=ints[:, part], floats=floats[:, part],
                         valid_vertices=valid_vertices[part])
            for o_, new in zip(out, measure(grid, batch)):
                o_[part] = new
    return out


def _setup(grid, R, C, Z, exact_edge, own_edge):
    """What every post needs of its triangle: (ints, floats) one row per field (I_ and F_ above),
    the obtuse corner (m, 6): its row, col and its two edges in ground units squared; the valid
    vertices and the posts of each closed triangle."""
    m = len(R)
    # Per-triangle work on rows of (3, m) arrays: numpy is slow along a short axis.
    Rt, Ct, Zt = (np.ascontiguousarray(a.T) for a in (R, C, Z))
    nxt, prv = [1, 2, 0], [2, 0, 1]
    dr, dc = Rt[nxt] - Rt, Ct[nxt] - Ct
    # Ground-unit geometry: the distance to edge k in near-thresholds is |w_k| * scale_k;
    # an exact edge (scale 2) is near only where w_k == 0.
    ex, ey = dc * grid.dx, dr * grid.dy
    scale = np.where(exact_edge.T, 2.0, grid.dx * grid.dy / (np.sqrt(ex * ex + ey * ey) * grid.near))
    # Only at an obtuse corner can a post inside the triangle be near an edge's line
    # but past the edge's end; those posts need the projection test.
    dot = ex * ex[prv] + ey * ey[prv]  # at v_k, between edges k-1 and k
    obtuse = np.where(dot[0] > 0, 0, np.where(dot[1] > 0, 1, np.where(dot[2] > 0, 2, -1)))
    o = np.maximum(obtuse, 0)
    end = (o + 2) % 3
    at = np.arange(m)
    corner = np.column_stack([Rt[o, at], Ct[o, at], ex[o, at] * grid.dx, ey[o, at] * grid.dy,
                              ex[end, at] * grid.dx, ey[end, at] * grid.dy])
    # Such a post lies within near / sin(corner angle) of the corner (squared here; -1: no obtuse corner).
    e1, e2 = np.hypot(corner[:, 2], corner[:, 3]), np.hypot(corner[:, 4], corner[:, 5])
    sine = np.abs(corner[:, 2] * corner[:, 5] - corner[:, 3] * corner[:, 4]) / (e1 * e2)
    reach2 = np.where(obtuse >= 0, (grid.near / sine) ** 2, -1.0)
    # Bit k set: posts exactly on edge k are counted by the other triangle.
    foreign = (~own_edge[:, 0]).view(np.int8) | ((~own_edge[:, 1]).view(np.int8) << 1) \
        | ((~own_edge[:, 2]).view(np.int8) << 2)
    area = dr[0] * (Ct[2] - Ct[0]) - dc[0] * (Rt[2] - Rt[0])
    flat = (Zt[0] == Zt[1]) & (Zt[1] == Zt[2])
    # What every post needs of its triangle, one row per field (I_ and F_ above): one np.take gathers them all.
    ints = np.concatenate([dr, dc, dc * Rt - dr * Ct, area[None], foreign[None], obtuse[None], flat[None],
                           corner[:, :2].T]).astype(grid.int)
    floats = np.concatenate([Zt, scale, reach2[None]])
    vv = grid.valid[Rt.astype(np.int64) * grid.cols + Ct].view(np.int8)
    valid_vertices = vv[0] + vv[1] + vv[2]
    twice_area = area.astype(np.int64)
    boundary = sum(np.gcd(np.abs(dr[k]), np.abs(dc[k])).astype(np.int64) for k in range(3))
    counts = (twice_area + boundary) // 2 + 1  # posts per closed triangle, by Pick's theorem
    return ints, floats, corner, valid_vertices, counts


def _per_post(tri, t):
    """(tri_i, tri_f): the integer and float fields of each post's triangle (t), as rows."""
    return np.take(tri["ints"], t, axis=1), np.take(tri["floats"], t, axis=1)


def _edge_function(tri_i, k, row, col):
    """Twice the signed area of edge k and the post: > 0 inside, 0 on the edge's line."""
    return tri_i[I_DR + k] * col - tri_i[I_DC + k] * row + tri_i[I_W0 + k]


def _surface(tri_i, tri_f, row, col):
    """Edge functions and the TIN's height at posts; tri_i, tri_f from _per_post."""
    w = [_edge_function(tri_i, k, row, col) for k in range(3)]
    area = tri_i[I_AREA]
    # Barycentric weights w/D are correctly rounded rationals, so a post on a shared
    # edge interpolates to the same bits from both triangles.
    surface = (w[1] / area) * tri_f[F_Z]
    surface += (w[2] / area) * tri_f[F_Z + 1]
    surface += (w[0] / area) * tri_f[F_Z + 2]
    # A flat triangle is exactly its height (the weights' rounding would leave ~1e-13).
    flat = tri_i[I_FLAT].astype(bool)
    surface[flat] = tri_f[F_Z][flat]
    return w, surface


def _errors(grid, surface, row, col):
    post = row.astype(np.int64) * grid.cols + col
    valid = grid.valid[post]
    error = np.abs(grid.z[post] - surface)
    error[~valid] = -1.0
    return post, valid, error


def _regions(grid, tri, t, tri_i, tri_f, row, col, w):
    """Region of each post: the nearest edge closer than one spacing, else the interior;
    NONE for vertices. Also the on-edge bits (bit k: exactly on edge k)."""
    d = [np.abs(w[k]) * tri_f[F_SCALE + k] for k in range(3)]
    _drop_past_ends(grid, tri, t, tri_i, tri_f, row, col, d)
    d0, d1, d2 = d
    region = np.where(d0 <= d1, np.where(d0 <= d2, EDGE0, EDGE2), np.where(d1 <= d2, EDGE1, EDGE2)).astype(np.int8)
    region[np.minimum(np.minimum(d0, d1), d2) >= 1.0] = INTERIOR
    bits = (w[0] == 0).view(np.int8) | ((w[1] == 0).view(np.int8) << 1) | ((w[2] == 0).view(np.int8) << 2)
    region[_TWO_OR_MORE[bits]] = NONE
    return region, bits


_TWO_OR_MORE = np.array([False, False, False, True, False, True, True, True])


def _drop_past_ends(grid, tri, t, tri_i, tri_f, row, col, d):
    """A post near the line of an edge but past its end (at an obtuse corner) is not near it."""
    dy, dx = (row - tri_i[I_CORNER_ROW]) * grid.dy, (col - tri_i[I_CORNER_COL]) * grid.dx
    i = np.flatnonzero(dx * dx + dy * dy < tri_f[F_REACH2])
    if not len(i):
        return
    o = tri_i[I_OBTUSE][i]
    corner = tri["corner"][t[i]]
    px, py = dx[i], dy[i]
    # Edge o starts at the corner, edge o-1 ends there: past them means projecting outside.
    past_start = px * corner[:, 2] + py * corner[:, 3] <= 0
    past_end = px * corner[:, 4] + py * corner[:, 5] >= 0
    end = (o + 2) % 3
    for k in range(3):
        d[k][i[((o == k) & past_start) | ((end == k) & past_end)]] = np.inf


def _region_maxima(t, region, error, post, m, raster_order):
    """Largest error of each (triangle, region) and the smallest post index reaching it.
    raster_order: each triangle's posts come in increasing post index."""
    starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1]])
    present = t[starts]
    top = np.full((m, 4), -1.0)
    found = np.full((m, 4), -1, np.int64)
    for g in range(4):
        top[present, g] = np.maximum.reduceat(np.where(region == g, error, -1.0), starts)
    at_top = top.ravel()[t.astype(np.int64) * 4 + np.minimum(region, 3)]
    hit = np.flatnonzero((region < NONE) & (error >= 0) & (error == at_top))
    th, gh, ph = t[hit], region[hit], post[hit]
    for g in range(4):
        i = np.flatnonzero(gh == g)
        if not raster_order:
            i = i[np.lexsort((ph[i], th[i]))]
        first = i[np.r_[True, th[i][1:] != th[i][:-1]]] if len(i) else i
        found[th[first], g] = ph[first]
    return top, found, starts


def _measure_small(grid, tri):
    # Vertices are left out: their error is 0 (or they are nodata); they count only as valid posts.
    m = len(tri["R"])
    t, row, col = rasterise(tri["R"], tri["C"], vertices=False)
    sse, count, n_valid = np.zeros(m), np.zeros(m, np.int64), tri["valid_vertices"].astype(np.int64)
    if not len(t):
        return np.full((m, 4), -1.0), np.full((m, 4), -1, np.int64), sse, count, n_valid
    tri_i, tri_f = _per_post(tri, t)
    w, surface = _surface(tri_i, tri_f, row, col)
    post, valid, error = _errors(grid, surface, row, col)
    region, bits = _regions(grid, tri, t, tri_i, tri_f, row, col, w)
    top, found, starts = _region_maxima(t, region, error, post, m, raster_order=True)
    present = t[starts]
    counted = valid & ((bits & tri_i[I_FOREIGN]) == 0)
    sse[present] = np.add.reduceat(np.where(counted, error * error, 0.0), starts)
    count[present] = np.add.reduceat(counted, starts)
    n_valid[present] += np.add.reduceat(valid, starts)
    return top, found, sse, count, n_valid


def _measure_large(grid, tri):
    """Edge regions and the rim from the tiles the edges cross; the interior's maximum
    by branch and bound over the tiles wholly inside."""
    T = _TILE
    top_z, bottom_z, tile_cols, prefix = grid.tiles()
    R, C = tri["R"], tri["C"]
    m = len(R)
    tr0, tr1 = R.min(1) // T, R.max(1) // T
    tc0, tc1 = C.min(1) // T, C.max(1) // T
    per = (tr1 - tr0 + 1) * (tc1 - tc0 + 1)
    tt = runs(per)
    local = np.arange(len(tt)) - (np.cumsum(per) - per)[tt]
    width = (tc1 - tc0 + 1)[tt]
    ti = tr0[tt] + local // width
    tj = tc0[tt] + local % width
    r0, c0 = ti * T, tj * T
    r1, c1 = np.minimum(r0 + T - 1, grid.rows - 1), np.minimum(c0 + T - 1, grid.cols - 1)
    corners = [(r0, c0), (r0, c1), (r1, c0), (r1, c1)]
    w_lo = [None] * 3
    w_hi = [None] * 3
    It, Ft = _per_post(tri, tt)
    for k in range(3):
        vals = [_edge_function(It, k, r, c) for r, c in corners]
        w_lo[k] = np.minimum(np.minimum(vals[0], vals[1]), np.minimum(vals[2], vals[3]))
        w_hi[k] = np.maximum(np.maximum(vals[0], vals[1]), np.maximum(vals[2], vals[3]))
    outside = (w_hi[0] < 0) | (w_hi[1] < 0) | (w_hi[2] < 0)
    # Wholly inside and at least one spacing from every edge line: interior posts only.
    inner = np.ones(len(tt), bool)
    for k in range(3):
        inner &= w_lo[k] * Ft[F_SCALE + k] >= 1.0

    # The rim: every post of the other tiles, inside the triangle.
    rim = np.flatnonzero(~outside & ~inner)
    h, wd = (r1 - r0 + 1)[rim], (c1 - c0 + 1)[rim]
    tile = runs(h * wd)
    k_in = np.arange(len(tile)) - (np.cumsum(h * wd) - h * wd)[tile]
    row = r0[rim][tile] + k_in // wd[tile]
    col = c0[rim][tile] + k_in % wd[tile]
    t = tt[rim][tile]
    tri_i, tri_f = _per_post(tri, t)
    w, surface = _surface(tri_i, tri_f, row, col)
    inside = (w[0] >= 0) & (w[1] >= 0) & (w[2] >= 0)
    t, row, col, surface = t[inside], row[inside], col[inside], surface[inside]
    tri_i, tri_f = tri_i[:, inside], tri_f[:, inside]
    w = [wk[inside] for wk in w]
    post, valid, error = _errors(grid, surface, row, col)
    region, _ = _regions(grid, tri, t, tri_i, tri_f, row, col, w)
    top, found, _ = _region_maxima(t, region, error, post, m, raster_order=False)

    # The interior: tiles in decreasing order of the largest error they could hold,
    # until no tile left could reach the best error found (ties: smaller post wins).
    inner = np.flatnonzero(inner)
    tile_id = ti[inner] * tile_cols + tj[inner]
    t_in = tt[inner]
    plane = []
    tri_i, tri_f = _per_post(tri, t_in)
    for r, c in corners:
        _, s = _surface(tri_i, tri_f, r[inner], c[inner])
        plane.append(s)
    lo = np.minimum(np.minimum(plane[0], plane[1]), np.minimum(plane[2], plane[3]))
    hi = np.maximum(np.maximum(plane[0], plane[1]), np.maximum(plane[2], plane[3]))
    zt, zb = top_z[tile_id], bottom_z[tile_id]
    with np.errstate(invalid="ignore"):  # tiles with no valid post give -inf and NaN: dropped
        bound = np.maximum(zt - lo, hi - zb)
        bound += 1e-9 * (np.abs(zt) + np.abs(lo) + np.abs(hi) + 1.0)  # rounding of the plane
    has = np.isfinite(bound)
    inner, t_in, bound = inner[has], t_in[has], bound[has]
    order = np.lexsort((-bound, t_in))
    inner, t_in, bound = inner[order], t_in[order], bound[order]
    first = np.searchsorted(t_in, np.arange(m))
    rank = np.arange(len(t_in)) - first[t_in]
    best, best_post = top[:, 0].copy(), found[:, 0].copy()
    done = np.zeros(m, np.int64)
    take = 1
    while True:
        sel = np.flatnonzero((rank >= done[t_in]) & (rank < done[t_in] + take) & (bound >= best[t_in]))
        if not len(sel):
            break
        done += take
        take *= 2
        s = inner[sel]
        n = (r1 - r0 + 1)[s] * (c1 - c0 + 1)[s]
        tile = runs(n)
        k_in = np.arange(len(tile)) - (np.cumsum(n) - n)[tile]
        wd = (c1 - c0 + 1)[s][tile]
        row = r0[s][tile] + k_in // wd
        col = c0[s][tile] + k_in % wd
        t = tt[s][tile]
        _, surface = _surface(*_per_post(tri, t), row, col)
        post, _, error = _errors(grid, surface, row, col)
        order = np.lexsort((post, -error, t))
        t, post, error = t[order], post[order], error[order]
        head = np.r_[True, t[1:] != t[:-1]]
        t, post, error = t[head], post[head], error[head]
        better = (error > best[t]) | ((error == best[t]) & (error >= 0) & ((best_post[t] < 0) | (post < best_post[t])))
        best[t[better]], best_post[t[better]] = error[better], post[better]
    top[:, 0], found[:, 0] = best, best_post

    # Valid posts by running row counts over the spans; the squared errors wait (count -1).
    st, srow, sleft, swidth = spans(R, C)
    base = srow.astype(np.int64) * (grid.cols + 1)
    n_valid = np.bincount(st, weights=prefix[base + sleft + swidth] - prefix[base + sleft], minlength=m)
    return top, found, np.zeros(m), np.full(m, -1), n_valid.astype(np.int64)
