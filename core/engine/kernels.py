# SPDX-License-Identifier: GPL-2.0-or-later
"""The engine's hot paths compiled by numba, giving exactly the numpy path's output.

Imported only through compiled.py, which chooses the cache folder first. Every float is
computed from the same operands by the same operations in the same order as the numpy path
(no fastmath: no fused multiply-adds, no reordering), so the output is bit-identical: the
tests compare both paths array by array and by the golden digests. No function here is
recursive: numba 0.56 segfaults loading a recursive function from its cache.

measure_posts, the measuring kernel the engine calls, is set by compiled.py once it knows
whether threads are safe here: measure_small_threads, else measure_small.
"""
import math

import numba
import numpy as np

from . import compiled
from .raster_stats import (EDGE0, EDGE1, EDGE2, F_REACH2, F_SCALE, F_Z, I_AREA, I_CORNER_COL, I_CORNER_ROW, I_DC,
                           I_DR, I_FLAT, I_FOREIGN, I_OBTUSE, I_W0, INTERIOR, NONE)

# error_model="numpy": no ZeroDivisionError checks (a division by zero gives inf, as in numpy).
jit = numba.njit(cache=compiled.caching(), error_model="numpy")

# numpy's pairwise summation (pairwise_sum in its loops): up to this many values, 8 accumulators.
_PW_BLOCK = 128


@jit
def _block_sum(a, lo, n):
    """numpy's pairwise_sum of a[lo:lo + n] for n <= 128."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@jit
def pairwise_sum(a, lo, n):
    """numpy's pairwise_sum of a[lo:lo + n]: halves (the first a multiple of 8) summed apart,
    down to blocks of 128. Its recursion is unrolled on a stack (see the module's note)."""
    if n <= _PW_BLOCK:
        return _block_sum(a, lo, n)
    # Frames (start, length, stage: 0 new, 1 first half summed, 2 both summed) and their sums.
    starts = np.empty(64, np.int64)
    lengths = np.empty(64, np.int64)
    stages = np.zeros(64, np.int64)
    sums = np.empty(65)
    top, n_sums = 0, 0
    starts[0], lengths[0] = lo, n
    while top >= 0:
        s, m = starts[top], lengths[top]
        if m <= _PW_BLOCK:
            sums[n_sums] = _block_sum(a, s, m)
            n_sums += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if stages[top] == 0:
            stages[top] = 1
            top += 1
            starts[top], lengths[top], stages[top] = s, half, 0
        elif stages[top] == 1:
            stages[top] = 2
            top += 1
            starts[top], lengths[top], stages[top] = s + half, m - half, 0
        else:
            n_sums -= 1
            sums[n_sums - 1] = sums[n_sums - 1] + sums[n_sums]
            top -= 1
    return sums[0]


@jit
def reduceat_sum(a, n):
    """np.add.reduceat's sum of a[:n] as one segment: the first value, plus the pairwise sum of the
    rest (not np.add.reduce's, which sums in buffers of 8192 above that size)."""
    return a[0] + pairwise_sum(a, 1, n - 1)


@jit
def _gcd(a, b):
    a, b = abs(a), abs(b)
    while b:
        a, b = b, a % b
    return a


@jit
def triangle_setup(R, C, Z, exact, own, valid, cols, dx, dy, near, ints, floats, corner, valid_vertices, counts):
    """raster_stats._setup, written into ints, floats, corner, valid_vertices and counts."""
    for i in range(len(R)):
        for k in range(3):
            n = (k + 1) % 3
            dr, dc = np.int64(R[i, n]) - R[i, k], np.int64(C[i, n]) - C[i, k]
            ints[I_DR + k, i], ints[I_DC + k, i] = dr, dc
            ints[I_W0 + k, i] = dc * R[i, k] - dr * C[i, k]
            ex, ey = dc * dx, dr * dy
            floats[F_SCALE + k, i] = 2.0 if exact[i, k] else dx * dy / (math.sqrt(ex * ex + ey * ey) * near)
            floats[F_Z + k, i] = Z[i, k]
        # The first corner k where edges k - 1 and k make an obtuse angle (-1: none).
        obtuse = -1
        for k in range(3):
            p = (k + 2) % 3
            ex, ey, ex_p, ey_p = ints[I_DC + k, i] * dx, ints[I_DR + k, i] * dy, ints[I_DC + p, i] * dx, \
                ints[I_DR + p, i] * dy
            dot = ex * ex_p + ey * ey_p
            if dot > 0:
                obtuse = k
                break
        o = max(obtuse, 0)
        end = (o + 2) % 3
        corner[i, 0], corner[i, 1] = R[i, o], C[i, o]
        corner[i, 2], corner[i, 3] = (ints[I_DC + o, i] * dx) * dx, (ints[I_DR + o, i] * dy) * dy
        corner[i, 4], corner[i, 5] = (ints[I_DC + end, i] * dx) * dx, (ints[I_DR + end, i] * dy) * dy
        e1, e2 = math.hypot(corner[i, 2], corner[i, 3]), math.hypot(corner[i, 4], corner[i, 5])
        sine = abs(corner[i, 2] * corner[i, 5] - corner[i, 3] * corner[i, 4]) / (e1 * e2)
        reach = near / sine
        floats[F_REACH2, i] = reach * reach if obtuse >= 0 else -1.0
        ints[I_FOREIGN, i] = (0 if own[i, 0] else 1) | (0 if own[i, 1] else 2) | (0 if own[i, 2] else 4)
        area = np.int64(ints[I_DR, i]) * (np.int64(C[i, 2]) - C[i, 0]) \
            - np.int64(ints[I_DC, i]) * (np.int64(R[i, 2]) - R[i, 0])
        ints[I_AREA, i] = area
        ints[I_OBTUSE, i] = obtuse
        ints[I_FLAT, i] = 1 if Z[i, 0] == Z[i, 1] and Z[i, 1] == Z[i, 2] else 0
        ints[I_CORNER_ROW, i], ints[I_CORNER_COL, i] = R[i, o], C[i, o]
        valid_vertices[i] = valid[np.int64(R[i, 0]) * cols + C[i, 0]] + valid[np.int64(R[i, 1]) * cols + C[i, 1]] \
            + valid[np.int64(R[i, 2]) * cols + C[i, 2]]
        boundary = _gcd(np.int64(ints[I_DR, i]), np.int64(ints[I_DC, i])) \
            + _gcd(np.int64(ints[I_DR + 1, i]), np.int64(ints[I_DC + 1, i])) \
            + _gcd(np.int64(ints[I_DR + 2, i]), np.int64(ints[I_DC + 2, i]))
        counts[i] = (area + boundary) // 2 + 1  # posts per closed triangle, by Pick's theorem


@jit
def measure_small(index, R, C, ints, floats, corner, valid_vertices, counts, z, valid, cols, dx, dy,
                  top, found, sse, count, n_valid):
    """raster_stats._measure_small of the triangles `index`, written into top, found, sse, count
    and n_valid at their rows (top and found come filled with -1). The posts are visited in the
    same raster order, so ties go to the smaller post index as there."""
    most = 1
    for i in index:
        most = max(most, counts[i])
    squares = np.empty(most)  # one triangle's squared errors, summed as np.add.reduceat does
    for i in index:
        r_lo = min(R[i, 0], R[i, 1], R[i, 2])
        r_hi = max(R[i, 0], R[i, 1], R[i, 2])
        c_lo = min(C[i, 0], C[i, 1], C[i, 2])
        c_hi = max(C[i, 0], C[i, 1], C[i, 2])
        dr0, dr1, dr2 = np.int64(ints[I_DR, i]), np.int64(ints[I_DR + 1, i]), np.int64(ints[I_DR + 2, i])
        dc0, dc1, dc2 = np.int64(ints[I_DC, i]), np.int64(ints[I_DC + 1, i]), np.int64(ints[I_DC + 2, i])
        e0, e1, e2 = np.int64(ints[I_W0, i]), np.int64(ints[I_W0 + 1, i]), np.int64(ints[I_W0 + 2, i])
        area = np.int64(ints[I_AREA, i])
        foreign, obtuse, flat = ints[I_FOREIGN, i], ints[I_OBTUSE, i], ints[I_FLAT, i] != 0
        corner_row, corner_col = ints[I_CORNER_ROW, i], ints[I_CORNER_COL, i]
        z0, z1, z2 = floats[F_Z, i], floats[F_Z + 1, i], floats[F_Z + 2, i]
        s0, s1, s2 = floats[F_SCALE, i], floats[F_SCALE + 1, i], floats[F_SCALE + 2, i]
        reach2 = floats[F_REACH2, i]
        end = (obtuse + 2) % 3
        n = n_counted = n_valid_posts = 0
        for r in range(r_lo, r_hi + 1):
            # The closed triangle's columns in this row, exactly: w_k = dr_k c + (e_k - dc_k r) >= 0.
            lo, hi = c_lo, c_hi
            for a, b in ((dr0, e0 - dc0 * r), (dr1, e1 - dc1 * r), (dr2, e2 - dc2 * r)):
                if a > 0:
                    lo = max(lo, -(b // a))
                elif a < 0:
                    hi = min(hi, b // -a)
                elif b < 0:
                    hi = lo - 1
            for c in range(lo, hi + 1):
                if (c == lo or c == hi) and ((r == R[i, 0] and c == C[i, 0]) or (r == R[i, 1] and c == C[i, 1])
                                             or (r == R[i, 2] and c == C[i, 2])):
                    continue  # vertices are left out, as in _measure_small
                w0 = dr0 * c - dc0 * r + e0
                w1 = dr1 * c - dc1 * r + e1
                w2 = dr2 * c - dc2 * r + e2
                if flat:
                    surface = z0
                else:
                    surface = (w1 / area) * z0
                    surface += (w2 / area) * z1
                    surface += (w0 / area) * z2
                post = r * cols + c
                is_valid = valid[post]
                error = abs(z[post] - surface) if is_valid else -1.0
                d0, d1, d2 = abs(w0) * s0, abs(w1) * s1, abs(w2) * s2
                # _drop_past_ends
                py, px = (r - corner_row) * dy, (c - corner_col) * dx
                if px * px + py * py < reach2:
                    o = corner[i]
                    past_start = px * o[2] + py * o[3] <= 0
                    past_end = px * o[4] + py * o[5] >= 0
                    if (obtuse == 0 and past_start) or (end == 0 and past_end):
                        d0 = np.inf
                    if (obtuse == 1 and past_start) or (end == 1 and past_end):
                        d1 = np.inf
                    if (obtuse == 2 and past_start) or (end == 2 and past_end):
                        d2 = np.inf
                # _regions
                if d0 <= d1:
                    region = EDGE0 if d0 <= d2 else EDGE2
                else:
                    region = EDGE1 if d1 <= d2 else EDGE2
                if min(min(d0, d1), d2) >= 1.0:
                    region = INTERIOR
                bits = (1 if w0 == 0 else 0) | (2 if w1 == 0 else 0) | (4 if w2 == 0 else 0)
                if bits == 3 or bits >= 5:
                    region = NONE
                # _region_maxima: the first post (raster order) reaching the largest error
                if region != NONE and error > top[i, region]:
                    top[i, region] = error
                    found[i, region] = post
                counted = is_valid and (bits & foreign) == 0
                squares[n] = error * error if counted else 0.0
                n += 1
                n_counted += counted
                n_valid_posts += is_valid
        if n:
            sse[i] = reduceat_sum(squares, n)
            count[i] = n_counted
        n_valid[i] = valid_vertices[i] + n_valid_posts


@numba.njit(cache=compiled.caching(), error_model="numpy", parallel=True)
def measure_small_threads(index, R, C, ints, floats, corner, valid_vertices, counts, z, valid, cols, dx, dy,
                          top, found, sse, count, n_valid, threads):
    """measure_small on `threads` threads: `index` cut in one run of about equal posts per thread,
    each triangle measured whole by one of them into its own rows, so the output is the same."""
    n = len(index)
    blocks = max(min(n, threads), 1)
    ends = np.cumsum(counts[index])
    bounds = np.searchsorted(ends, ends[-1] * np.arange(blocks + 1) / blocks)
    bounds[0], bounds[blocks] = 0, n
    for b in numba.prange(blocks):
        measure_small(index[bounds[b]:bounds[b + 1]], R, C, ints, floats, corner, valid_vertices, counts, z, valid,
                      cols, dx, dy, top, found, sse, count, n_valid)


@jit
def flip_candidates(ids, N, NE, anc, V, pr, pc, slot, among_lo, among_hi, same_parent, dx, dy, eps):
    """flips._candidates up to _independent: the interior edges of the sorted `ids` (once each,
    to triangles in [among_lo, among_hi) if among_lo >= 0) that are not Delaunay and whose new
    triangles are counter-clockwise, in the same order. Returns (t, u, k, j, a, b, c, d) as
    one (8, n) array, and the gains."""
    n = len(ids)
    e = np.empty((8, 3 * n), np.int64)
    gains = np.empty(3 * n)
    m = 0
    for x in range(n):
        t = ids[x]
        for k in range(3):
            u = np.int64(N[t, k])
            if u < 0 or (among_lo >= 0 and (u < among_lo or u >= among_hi)):
                continue
            if same_parent and anc[t] != anc[u]:
                continue
            at = min(max(np.int64(slot[u]), 0), n - 1)
            if not (t < u or ids[at] != u):  # each edge once: from its smaller id, or its only side in ids
                continue
            j = np.int64(NE[t, k])
            a, b, c, d = np.int64(V[t, k]), np.int64(V[t, (k + 1) % 3]), np.int64(V[t, (k + 2) % 3]), \
                np.int64(V[u, (j + 2) % 3])
            # _delaunay_gain
            xd, yd = pc[d] * dx, pr[d] * dy
            ax, ay = pc[a] * dx - xd, pr[a] * dy - yd
            bx, by = pc[b] * dx - xd, pr[b] * dy - yd
            cx, cy = pc[c] * dx - xd, pr[c] * dy - yd
            al, bl, cl = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
            det = ax * (by * cl - bl * cy) - ay * (bx * cl - bl * cx) + al * (bx * cy - by * cx)
            size = al + bl + cl
            gain = -det / (size * size)
            if not gain > eps:
                continue
            # geometry.orient of (c, a, d) and (d, b, c)
            if not ((pr[a] - pr[c]) * (pc[d] - pc[c]) - (pc[a] - pc[c]) * (pr[d] - pr[c]) > 0):
                continue
            if not ((pr[b] - pr[d]) * (pc[c] - pc[d]) - (pc[b] - pc[d]) * (pr[c] - pr[d]) > 0):
                continue
            e[0, m], e[1, m], e[2, m], e[3, m] = t, u, k, j
            e[4, m], e[5, m], e[6, m], e[7, m] = a, b, c, d
            gains[m] = gain
            m += 1
    return e[:, :m], gains[:m]


@jit
def independent(t, u, score):
    """flips._independent: the edges ranked first (highest score, then first listed) by both
    their triangles. In rank order, an edge is first for a triangle that no earlier edge touched."""
    m = len(t)
    top = 0
    for i in range(m):
        top = max(top, t[i], u[i])
    seen = np.zeros(top + 1, np.bool_)
    best = np.zeros(m, np.bool_)
    for i in np.argsort(-score, kind="mergesort"):
        best[i] = not seen[t[i]] and not seen[u[i]]
        seen[t[i]] = seen[u[i]] = True
    return best


@jit
def _maximum(a, b):
    """np.maximum of two floats: NaN if either is, else the larger (the first when equal)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@jit
def failing(ids, err, N, NE, tol):
    """Mesh.failing's test: whether each triangle `ids` has an error above `tol` in one of its
    regions, its edges' errors seen from across included."""
    out = np.empty(len(ids), np.bool_)
    for x in range(len(ids)):
        t = ids[x]
        own = _maximum(_maximum(_maximum(err[t, 0], err[t, 1]), err[t, 2]), err[t, 3])
        across = -1.0
        for k in range(3):
            n = N[t, k]
            value = err[n, 1 + NE[t, k]] if n >= 0 else -1.0
            across = value if k == 0 else _maximum(across, value)
        out[x] = _maximum(own, across) > tol
    return out


@jit
def region_errors(ids, err, arg, N, NE):
    """Mesh.region_errors: (interior, IA, E, EA, emax, nb, ne) of the triangles `ids`; an edge's
    error over both its sides: the larger, then the smaller post index, as seen from either."""
    m = len(ids)
    interior, IA, emax = np.empty(m), np.empty(m, np.int64), np.empty(m)
    E, EA = np.empty((m, 3)), np.empty((m, 3), np.int64)
    nb, ne = np.empty((m, 3), np.int64), np.empty((m, 3), np.int64)
    for x in range(m):
        t = ids[x]
        interior[x], IA[x] = err[t, 0], arg[t, 0]
        for k in range(3):
            n, e = np.int64(N[t, k]), np.int64(NE[t, k])
            nb[x, k], ne[x, k] = n, e
            e_own, a_own = err[t, 1 + k], np.int64(arg[t, 1 + k])
            e_nb, a_nb = (err[n, 1 + e], np.int64(arg[n, 1 + e])) if n >= 0 else (-1.0, np.int64(-1))
            take = e_nb > e_own or (e_nb == e_own and a_nb >= 0 and (a_own < 0 or a_nb < a_own))
            E[x, k], EA[x, k] = (e_nb, a_nb) if take else (e_own, a_own)
        emax[x] = _maximum(err[t, 0], _maximum(_maximum(E[x, 0], E[x, 1]), E[x, 2]))
    return interior, IA, E, EA, emax, nb, ne


@jit
def link_children(ids, kind, rot, sig, EP, CP, V, N, NE, anc, code, slot, base, n_children, split_code, templates,
                  sib, out):
    """Mesh.apply's children of the parents `ids` (numbered parent by parent from `base`): their
    corners, ancestor, code and neighbours, within the parent and across its edges (a split
    neighbour's children, an unsplit neighbour, whose entry is updated, or the border). Returns the
    unsplit neighbours updated, in the numpy path's order."""
    m = len(ids)
    out_child = np.full((m, 3, 2), -1, np.int64)
    out_edge = np.zeros((m, 3, 2), np.int64)
    X = np.empty(7, np.int64)
    cid = base
    for i in range(m):
        k = kind[i]
        n = n_children[k]
        if n == 0:
            continue
        t, r = ids[i], rot[i]
        for q in range(3):
            col = (r + q) % 3
            X[q], X[3 + q] = V[t, col], EP[i, col]
        X[6] = CP[i]
        for c in range(n):
            child = cid + c
            for q in range(3):
                V[child, q] = X[templates[k, c, q]]
            anc[child] = anc[t]
            code[child] = split_code[k]
            for e in range(3):
                if sib[k, c, e, 0] >= 0:
                    N[child, e] = cid + sib[k, c, e, 0]
                    NE[child, e] = sib[k, c, e, 1]
                else:
                    edge = (r + out[k, c, e, 0]) % 3
                    out_child[i, edge, out[k, c, e, 1]] = child
                    out_edge[i, edge, out[k, c, e, 1]] = e
        cid += n
    plain = np.empty(3 * m, np.int64)
    n_plain = 0
    for i in range(m):
        if n_children[kind[i]] == 0:
            continue
        t = ids[i]
        for k in range(3):
            nb, ne = np.int64(N[t, k]), np.int64(NE[t, k])
            j = -1  # Mesh.position_in
            if nb >= 0:
                at = min(max(np.int64(slot[nb]), 0), m - 1)
                if ids[at] == nb:
                    j = at
            split_nb = j >= 0 and n_children[kind[j]] > 0
            for h in range(2):
                child = out_child[i, k, h]
                if child < 0:
                    continue
                # Seen from the other side the edge runs backwards: its halves swap.
                oh = 1 - h if sig[i, k] else 0
                if split_nb:
                    N[child, out_edge[i, k, h]] = out_child[j, ne, oh]
                    NE[child, out_edge[i, k, h]] = out_edge[j, ne, oh]
                else:
                    N[child, out_edge[i, k, h]] = nb
                    NE[child, out_edge[i, k, h]] = ne
            if nb >= 0 and not split_nb:
                N[nb, ne] = out_child[i, k, 0]
                NE[nb, ne] = out_edge[i, k, 0]
                plain[n_plain] = nb
                n_plain += 1
    return plain[:n_plain]


@jit
def compact(live, new_id, V, N, NE, err, arg, sse, cnt, nvalid, anc, code):
    """Mesh.compact's move of the live triangles to the front, in place, their neighbours renumbered
    by new_id: one pass over all the fields (numpy gathers each field apart). live must be strictly
    increasing (it is: children are numbered after every triangle alive), so that a row is read
    before a row moved earlier overwrites it."""
    for i in range(len(live)):
        s = live[i]
        if s < i or (i > 0 and s <= live[i - 1]):
            raise ValueError("compact: expected live triangles in increasing order")
        for k in range(3):
            V[i, k] = V[s, k]
            n = N[s, k]
            N[i, k] = new_id[n] if n >= 0 else -1
            NE[i, k] = NE[s, k]
        for k in range(4):
            err[i, k] = err[s, k]
            arg[i, k] = arg[s, k]
        sse[i], cnt[i], nvalid[i], anc[i], code[i] = sse[s], cnt[s], nvalid[s], anc[s], code[s]


@jit
def _sliver(r0, c0, r1, c1, r2, c2, dx, dy, equilateral):
    """geometry.sliver of one triangle: the same operations in the same order."""
    unit = dx * dy / 2
    perimeter = 0.0
    for ra, ca, rb, cb in ((r0, c0, r1, c1), (r1, c1, r2, c2), (r2, c2, r0, c0)):
        ex, ey = cb * dx - ca * dx, rb * dy - ra * dy
        perimeter = perimeter + math.sqrt(ex * ex + ey * ey)
    twice = (r1 - r0) * (c2 - c0) - (c1 - c0) * (r2 - r0)
    return perimeter * perimeter / abs(twice * unit) / equilateral


@jit
def sliver(r, c, dx, dy, equilateral):
    """geometry.sliver of the (n, 3) corners: perimeter^2 / area in ground units over an equilateral
    triangle's."""
    out = np.empty(len(r))
    for t in range(len(r)):
        out[t] = _sliver(r[t, 0], c[t, 0], r[t, 1], c[t, 1], r[t, 2], c[t, 2], dx, dy, equilateral)
    return out


@jit
def _triangle(t, V, pr, pc):
    """Triangle t's corners: r0, c0, r1, c1, r2, c2."""
    return pr[V[t, 0]], pc[V[t, 0]], pr[V[t, 1]], pc[V[t, 1]], pr[V[t, 2]], pc[V[t, 2]]


@jit
def thin_longest(ids, V, pr, pc, dx, dy, equilateral, thin):
    """guard's thin triangles among `ids` (sliver above `thin`) and their longest edges (edge k from
    corner k to k + 1, the first of equal ones)."""
    is_thin, longest = np.empty(len(ids), np.bool_), np.empty(len(ids), np.int64)
    for x in range(len(ids)):
        t = ids[x]
        r0, c0, r1, c1, r2, c2 = _triangle(t, V, pr, pc)
        is_thin[x] = _sliver(r0, c0, r1, c1, r2, c2, dx, dy, equilateral) > thin
        best, edge = -1.0, 0
        for k, (ra, ca, rb, cb) in enumerate(((r0, c0, r1, c1), (r1, c1, r2, c2), (r2, c2, r0, c0))):
            ex, ey = (cb - ca) * dx, (rb - ra) * dy
            if ex * ex + ey * ey > best:
                best, edge = ex * ex + ey * ey, k
        longest[x] = edge
    return is_thin, longest


@jit
def twice_area(ids, V, pr, pc):
    """Mesh.twice_area: twice the area of the triangles `ids`, summed."""
    total = 0
    for t in ids:
        r0, c0, r1, c1, r2, c2 = _triangle(t, V, pr, pc)
        total += (r1 - r0) * (c2 - c0) - (c1 - c0) * (r2 - r0)
    return total


@jit
def _corners(x, rot, Rv, Cv, EA, centre_post, cols, XR, XC):
    """planning._columns of row x: rows and cols of [v0, v1, v2, p0, p1, p2, c], rotated."""
    for q in range(3):
        col = (rot[x] + q) % 3
        XR[q], XC[q] = Rv[x, col], Cv[x, col]
        XR[3 + q], XC[3 + q] = EA[x, col] // cols, EA[x, col] % cols
    XR[6], XC[6] = centre_post[x] // cols, centre_post[x] % cols


@jit
def _turns_over(tpl, XR, XC):
    """Whether a child of the template (its rows of -1 past its children) is not counter-clockwise."""
    for child in range(tpl.shape[0]):
        a, b, d = tpl[child, 0], tpl[child, 1], tpl[child, 2]
        if a < 0:
            break
        if (XR[b] - XR[a]) * (XC[d] - XC[a]) - (XC[b] - XC[a]) * (XR[d] - XR[a]) <= 0:
            return True
    return False


@jit
def _diagonal_score(tpl, XR, XC, dx, dy, equilateral):
    """The largest sliver of a two-edge template's three children; inf if one turns over."""
    if _turns_over(tpl, XR, XC):
        return np.inf
    worst = -np.inf
    for child in range(3):
        a, b, d = tpl[child, 0], tpl[child, 1], tpl[child, 2]
        worst = max(worst, _sliver(XR[a], XC[a], XR[b], XC[b], XR[d], XC[d], dx, dy, equilateral))
    return worst


@jit
def choose_and_check(rows, kind, rot, Rv, Cv, EA, centre_post, bent, cols, dx, dy, equilateral, templates, two_a,
                     two_b, none):
    """planning._choose_and_check, row by row: the diagonal of each two-edge split of `rows` (the pair
    of children of the smaller largest sliver, TWO_A on a tie; edits `kind`), and which rows have a
    child turned over (neither diagonal works, or a bent edge turns one over)."""
    bad = np.zeros(len(kind), np.bool_)
    XR, XC = np.empty(7, np.int64), np.empty(7, np.int64)
    for x in rows:
        _corners(x, rot, Rv, Cv, EA, centre_post, cols, XR, XC)
        if kind[x] == two_a or kind[x] == two_b:
            score_a = _diagonal_score(templates[two_a], XR, XC, dx, dy, equilateral)
            score_b = _diagonal_score(templates[two_b], XR, XC, dx, dy, equilateral)
            kind[x] = two_b if score_b < score_a else two_a
            if score_a == np.inf and score_b == np.inf:
                bad[x] = True
        if (bent[x, 0] or bent[x, 1] or bent[x, 2]) and kind[x] != none and _turns_over(templates[kind[x]], XR, XC):
            bad[x] = True
    return bad
