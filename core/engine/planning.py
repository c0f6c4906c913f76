# SPDX-License-Identifier: GPL-2.0-or-later
"""Planning a pass: the significant split points of the failing triangles (shared across edges)
and the pattern of the paper's Figure 2 each triangle splits by, all at once (Mesh.apply makes them)."""
from dataclasses import dataclass

import numpy as np

from . import compiled
from . import guard
from . import schedule
from .geometry import EQUILATERAL, distance_to_triangles, orient, sliver
from .patterns import CENTRE, KERNEL_TABLES, NONE, TEMPLATES, TWO_A, TWO_B, children, kinds, row_count, row_max


@dataclass
class Plan:
    """How each triangle of a pass splits, row by row of `ids`. The pattern's arrays (centre_post,
    kind, rot) are edited in place while planning."""
    ids: np.ndarray  # the triangles of the pass
    Rv: np.ndarray  # (m, 3) rows and cols of their corners
    Cv: np.ndarray
    EA: np.ndarray  # (m, 3) the post each edge would split at (flat index, -1: none)
    centre_post: np.ndarray  # (m,) the post a centre split takes
    sig: np.ndarray  # (m, 3) the edges that split
    kind: np.ndarray  # (m,) the pattern (patterns.py) and its rotation
    rot: np.ndarray


def plan(mesh, ids, regions, tol, allowed=None):
    """Split points and pattern of every failing triangle `ids` (their mesh.Regions), all at
    once. allowed: the triangles that may split in this pass (None: all); an edge splits
    only if both sides may."""
    g = mesh.grid
    m = len(ids)
    interior, E, EA, emax = regions.interior, regions.E, regions.EA, regions.emax
    mesh.slots(ids)
    pos = mesh.position_in(ids, regions.nb)
    ne = regions.ne
    in_pass = pos >= 0
    pos_s = np.maximum(pos, 0)
    border = regions.nb < 0
    if mesh.seams is not None:  # seam edges never split; their worst posts become centres
        frozen = border & mesh.seams.on_seam(mesh.pr[mesh.V[ids]], mesh.pc[mesh.V[ids]])
        border = border & ~frozen
    if mesh.defloriani:
        sig, sig_c = _one_point(regions, tol, allowed, in_pass, pos_s, border)
    else:
        floor = np.maximum(tol, mesh.fraction * emax)[:, None] if mesh.percent else tol
        # Significant above the floor, and never at or below the tolerance.
        sig_own = (E > tol) & (E >= floor) & (EA >= 0)
        sig_c = (interior > tol) & (interior >= (floor[:, 0] if mesh.percent else tol))
        # A split point on an edge splits the triangles on both sides; an edge whose
        # other side is not failing (or may not split) stays whole.
        sig = sig_own | (in_pass & sig_own[pos_s, ne])
        sig &= in_pass | border
        if allowed is not None:
            sig &= allowed[:, None] & (allowed[pos_s] | ~in_pass)
            sig_c = sig_c & allowed
        if mesh.worst_first:
            schedule.hold_back(sig, sig_c, interior, E, in_pass, pos_s, ne)
        if mesh.guard:
            EA = EA.copy()  # the guard's points are not the regions' maxima
            guard.bisect_longest(mesh, ids, sig, sig_c, EA, in_pass, pos_s, ne, border)

    V = mesh.V[ids]
    Rv, Cv = mesh.pr[V], mesh.pc[V]
    w = orient(Rv, Cv, np.roll(Rv, -1, 1), np.roll(Cv, -1, 1), EA // g.cols, EA % g.cols)
    # A split point off the edge line bends the edge (the paper's "minor bend"); the
    # bend may leave the level's parent by less than one post spacing, no more.
    bent = sig & (w != 0)
    rejected = np.zeros_like(sig) if mesh.seams is None else frozen & (E > tol)
    if bent.any() and not mesh.free:
        t, k = np.nonzero(bent & (w < 0))
        anc = mesh.anc[ids[t]]
        far = distance_to_triangles(g, EA[t, k] // g.cols, EA[t, k] % g.cols,
                                    mesh.start_R[anc], mesh.start_C[anc]) >= g.near
        _reject(sig, rejected, t[far], k[far], pos_s, ne)

    use_c = _use_centre(sig, sig_c, interior, E, mesh.centre_edge_rule)
    kind, rot = kinds(sig, use_c)
    p = Plan(ids=ids, Rv=Rv, Cv=Cv, EA=EA, centre_post=regions.IA.copy(), sig=sig, kind=kind, rot=rot)
    rows = np.arange(m)
    while True:
        # Only a bent edge can turn a child over; check those rows (and choose diagonals).
        bad = _choose_and_check(g, p, rows, bent & sig)
        if not bad.any():
            break
        t, k = np.nonzero(bent & sig & bad[:, None])
        if not np.isin(np.flatnonzero(bad), t).all():
            raise RuntimeError("internal error: a split with no bent edge turned a triangle over")
        _reject(sig, rejected, t, k, pos_s, ne)
        rows = np.unique(np.concatenate([t, pos_s[t, k][in_pass[t, k]]]))
        use_c = _use_centre(sig, sig_c, interior, E, mesh.centre_edge_rule)
        kind[rows], rot[rows] = kinds(sig[rows], use_c[rows])

    if rejected.any():
        # A triangle left with nothing to split takes a rejected point inside it as its centre.
        idle = kind == NONE
        t, k = np.nonzero(rejected & (w > 0) & idle[:, None])
        if len(t):
            order = np.lexsort((k, -E[t, k], t))
            t, k = t[order], k[order]
            first = np.r_[True, t[1:] != t[:-1]]
            t, k = t[first], k[first]
            p.centre_post[t] = EA[t, k]
            kind[t], rot[t] = CENTRE, 0
    return p


def _one_point(regions, tol, allowed, in_pass, pos_s, border):
    """De Floriani et al. 1984: one point per triangle and pass, the interior post of largest
    error (three children), or once the interior is within the tolerance the worst edge's
    post, when the triangle across chose the same edge (two children on each side)."""
    interior, E, EA, ne = regions.interior, regions.E, regions.EA, regions.ne
    sig_c = interior > tol
    # The worst edge by (error, smaller post): the same choice seen from either side.
    key = np.where(EA >= 0, E, -np.inf)
    worst = np.zeros(len(key), np.int64)
    at = np.arange(len(key))
    for j in (1, 2):
        k0, p0 = key[at, worst], EA[at, worst]
        worst = np.where((key[:, j] > k0) | ((key[:, j] == k0) & (EA[:, j] < p0)), j, worst)
    want = (worst[:, None] == np.arange(3)) & ~sig_c[:, None] & (key > tol)
    if allowed is not None:
        want &= allowed[:, None]
        sig_c = sig_c & allowed
    sig = want & ((in_pass & want[pos_s, ne]) | border)
    if allowed is None and not sig.any() and not sig_c.any():
        # Ties can leave every worst edge unmatched: let the edges go, two points at most.
        sig = (want | (in_pass & want[pos_s, ne])) & (in_pass | border)
    return sig, sig_c


def _reject(sig, rejected, t, k, pos_s, ne):
    for a, b in ((t, k), (pos_s[t, k], ne[t, k])):
        sig[a, b] = False
        rejected[a, b] = True


def _use_centre(sig, sig_c, interior, E, centre_edge_rule):
    n_edges = row_count(sig)
    if centre_edge_rule:
        # Option 1: with one split edge, the centre must be at least as significant.
        with_one = sig_c & (interior >= row_max(np.where(sig, E, -np.inf)))
    else:
        with_one = sig_c
    return np.where(n_edges == 0, sig_c, (n_edges == 1) & with_one)


def _choose_and_check(grid, p, rows, bent):
    """Pick the diagonal of two-edge splits and flag rows whose children turn over."""
    kernels = compiled.kernels()
    if kernels is not None:
        return kernels.choose_and_check(np.asarray(rows, np.int64), p.kind, p.rot, p.Rv, p.Cv, p.EA, p.centre_post,
                                        bent, grid.cols, grid.dx, grid.dy, EQUILATERAL, KERNEL_TABLES[0], TWO_A,
                                        TWO_B, NONE)
    kind = p.kind
    bad = np.zeros(len(kind), bool)
    two = rows[(kind[rows] == TWO_A) | (kind[rows] == TWO_B)]
    if len(two):
        # Cut the quadrilateral along the diagonal that leaves the less slivery pair.
        XR, XC = _columns(grid, p, two)
        score = []
        for k in (TWO_A, TWO_B):
            r, c = children(XR, XC, k)
            ok = (orient(r[..., 0], c[..., 0], r[..., 1], c[..., 1], r[..., 2], c[..., 2]) > 0).all(axis=1)
            score.append(np.where(ok, sliver(grid, r, c).max(axis=1), np.inf))
        kind[two] = np.where(score[1] < score[0], TWO_B, TWO_A)
        bad[two[np.isinf(score[0]) & np.isinf(score[1])]] = True
    check = rows[bent[rows].any(axis=1) & (kind[rows] != NONE)]
    if len(check):
        XR, XC = _columns(grid, p, check)
        for k in TEMPLATES:
            sel = np.flatnonzero(kind[check] == k)
            if len(sel):
                r, c = children(XR[sel], XC[sel], k)
                area = orient(r[..., 0], c[..., 0], r[..., 1], c[..., 1], r[..., 2], c[..., 2])
                bad[check[sel[(area <= 0).any(axis=1)]]] = True
    return bad


def _columns(grid, p, rows):
    """Post rows and cols of [v0, v1, v2, p0, p1, p2, c] of `rows`, rotated."""
    cols = (p.rot[rows, None] + np.arange(3)) % 3
    ar = rows[:, None]
    EA = p.EA[ar, cols]
    c = p.centre_post[rows, None]
    XR = np.concatenate([p.Rv[ar, cols], EA // grid.cols, c // grid.cols], axis=1)
    XC = np.concatenate([p.Cv[ar, cols], EA % grid.cols, c % grid.cols], axis=1)
    return XR, XC
