# SPDX-License-Identifier: GPL-2.0-or-later
"""Edge flips that improve shape without breaking the tolerance, inside each parent.

Two triangles that share an edge and descend from the same triangle of the level
above (the same `anc`) may trade their diagonal: their union is the same
quadrilateral, so the level still nests exactly in the level above. An edge is
flipped when the other diagonal is the Delaunay one in ground units. The paper
warns that Delaunay triangles can raise the error, so the flip is kept only when
both new triangles are within the tolerance, or when the pair was not within it
before (it is split again in the next pass, so no broken tolerance stays). Flips
run in rounds; in a round each triangle takes part in at most one flip, its most
non-Delaunay edge, so that the flips of a round are applied at once.
"""
import numpy as np

from . import compiled
from .. import hierarchy as H
from .patterns import row_max
from .geometry import orient

MAX_ROUNDS = 16
# Cocircular posts (the corners of any grid rectangle) must not flip back and forth.
_EPS = 1e-12


def flip(mesh, ids, tol, same_parent=True, keep_failing=True):
    """Flip edges of the triangles `ids` and of those the flips reach, until none improves.

    same_parent: only between triangles of the same `anc`. keep_failing=False keeps a
    flip of a pair above the tolerance only if it does not raise the pair's error.
    Returns the triangles changed and their neighbours (whose edge errors changed)."""
    touched, later = [], []
    ids = np.unique(ids)
    for _ in range(MAX_ROUNDS):
        mesh.check_cancel()
        e = _candidates(mesh, ids, same_parent)
        if e is None:
            break
        V = _new_triangles(e)
        old = np.maximum(row_max(mesh.err[e["t"]]), row_max(mesh.err[e["u"]]))
        # A failing pair's flip stays whatever its error: it is measured once, after the rounds
        # (meanwhile its error is unknown, +inf, and so failing too).
        blind = (old > tol) if keep_failing else np.zeros(len(old), bool)
        look = np.flatnonzero(~blind)
        rows = np.repeat(~blind, 2)
        stats = mesh.stats(V[rows], _outer_border(mesh, _take(e, look)))
        new = np.maximum(row_max(stats[0][0::2]), row_max(stats[0][1::2]))
        keep = blind.copy()
        keep[look] = new <= (tol if keep_failing else np.maximum(tol, old[look]))
        if not keep.any():
            break
        full = [np.empty((2 * len(old),) + a.shape[1:], a.dtype) for a in stats]
        for a, b in zip(full, stats):
            a[rows] = b
        full[0][np.repeat(blind, 2)] = np.inf
        e = _take(e, keep)
        rows = np.repeat(keep, 2)
        _apply(mesh, e, V[rows], *_outer_links(mesh, e), [a[rows] for a in full])
        changed = np.concatenate([e["t"], e["u"]])
        later.append(changed[np.isinf(mesh.err[changed, 0])])
        ids = np.unique(np.concatenate([changed, mesh.N[changed].ravel()]))
        ids = ids[ids >= 0]
        touched.append(ids)
    if later:
        mesh.measure(np.unique(np.concatenate(later)))
    return np.unique(np.concatenate(touched)) if touched else np.zeros(0, np.int64)


def flip_unmeasured(mesh, ids, same_parent=True):
    """Delaunay flips between the triangles `ids` only, a contiguous range not measured yet
    (the children of a pass): their parents failed, so no tolerance is at stake. Measure
    them afterwards."""
    lo, hi = (int(ids[0]), int(ids[-1]) + 1) if len(ids) else (0, 0)
    src = np.arange(lo, hi)
    for _ in range(MAX_ROUNDS):
        e = _candidates(mesh, src, same_parent, among=(lo, hi))
        if e is None:
            break
        _apply(mesh, e, _new_triangles(e), *_outer_links(mesh, e), None)
        changed = np.concatenate([e["t"], e["u"]])
        src = np.concatenate([changed, mesh.N[changed].ravel()])
        src = np.unique(src[(src >= lo) & (src < hi)])


def _take(e, sel):
    return {name: a[sel] for name, a in e.items()}


def _candidates(mesh, ids, same_parent, among=None):
    """The edges of the sorted `ids` to flip in this round (None: none), once each, each
    triangle in one at most: interior edges (to triangles numbered in the range `among`
    only, if given) that are not Delaunay. An edge k = a-b of t = (a, b, c) with
    u = (b, a, d) across it (its edge j) becomes c-d."""
    kernels = compiled.kernels()
    if kernels is not None:
        lo, hi = among if among is not None else (-1, -1)
        found, gain = kernels.flip_candidates(ids.astype(np.int64), mesh.N, mesh.NE, mesh.anc, mesh.V, mesh.pr, mesh.pc,
                                              mesh.slots(ids), lo, hi, same_parent, mesh.grid.dx, mesh.grid.dy, _EPS)
        if not len(gain):
            return None
        e = dict(zip(("t", "u", "k", "j", "a", "b", "c", "d"), found))
        return _take(e, kernels.independent(e["t"], e["u"], gain))
    t = np.repeat(ids, 3)
    k = np.tile(np.arange(3), len(ids))
    flat = t * 3 + k
    u = mesh.N.ravel()[flat].astype(np.int64)
    ok = u >= 0
    if among is not None:
        ok &= (u >= among[0]) & (u < among[1])
    if same_parent:
        ok &= mesh.anc[t] == mesh.anc[np.maximum(u, 0)]
    # Each edge once: from its smaller id, or from its only side in `ids`.
    slot = mesh.slots(ids)
    at = slot[np.maximum(u, 0)]
    ok &= (t < u) | (ids[np.clip(at, 0, len(ids) - 1)] != u)
    t, k, u, flat = t[ok], k[ok], u[ok], flat[ok]
    j = mesh.NE.ravel()[flat].astype(np.int64)
    V = mesh.V
    e = {"t": t, "u": u, "k": k, "j": j, "a": V[t, k].astype(np.int64), "b": V[t, (k + 1) % 3].astype(np.int64),
         "c": V[t, (k + 2) % 3].astype(np.int64), "d": V[u, (j + 2) % 3].astype(np.int64)}
    gain = _delaunay_gain(mesh, e)
    better = gain > _EPS
    e, gain = _take(e, better), gain[better]
    # Not Delaunay implies convex, but for rounding: both new triangles must be counter-clockwise.
    r, q, a, b, c, d = mesh.pr, mesh.pc, e["a"], e["b"], e["c"], e["d"]
    convex = (orient(r[c], q[c], r[a], q[a], r[d], q[d]) > 0) & (orient(r[d], q[d], r[b], q[b], r[c], q[c]) > 0)
    e, gain = _take(e, convex), gain[convex]
    if not len(gain):
        return None
    return _take(e, _independent(e["t"], e["u"], gain))


def _new_triangles(e):
    """Corners of t' = (c, a, d) and u' = (d, b, c) of each flip, interleaved."""
    V = np.empty((2 * len(e["t"]), 3), np.int64)
    V[0::2] = np.stack([e["c"], e["a"], e["d"]], 1)
    V[1::2] = np.stack([e["d"], e["b"], e["c"]], 1)
    return V


def _outer_border(mesh, e):
    """-1 where an edge of the new triangles is on the border, 0 elsewhere (the new diagonal too)."""
    t, u, k, j = e["t"], e["u"], e["k"], e["j"]
    N = np.zeros((2 * len(t), 3), np.int64)
    N[0::2, 0], N[0::2, 1] = mesh.N[t, (k + 2) % 3], mesh.N[u, (j + 1) % 3]
    N[1::2, 0], N[1::2, 1] = mesh.N[u, (j + 2) % 3], mesh.N[t, (k + 1) % 3]
    return np.minimum(N, 0)


def _delaunay_gain(mesh, e):
    """How far d lies inside the circumcircle of (a, b, c), in ground units: > 0 when c-d is
    the Delaunay diagonal. The in-circle determinant over the squared size of the quad."""
    g = mesh.grid
    xd, yd = mesh.pc[e["d"]] * g.dx, mesh.pr[e["d"]] * g.dy
    rows = []
    for p in (e["a"], e["b"], e["c"]):
        x, y = mesh.pc[p] * g.dx - xd, mesh.pr[p] * g.dy - yd
        rows.append((x, y, x * x + y * y))
    (ax, ay, al), (bx, by, bl), (cx, cy, cl) = rows
    det = ax * (by * cl - bl * cy) - ay * (bx * cl - bl * cx) + al * (bx * cy - by * cx)
    # (a, b, c) is counter-clockwise on the map, so clockwise in (x, y = row) axes: flip the sign.
    return -det / (al + bl + cl) ** 2


def _independent(t, u, score):
    """The edges that both their triangles rank first (highest score, then first listed)."""
    m = len(t)
    rank = np.empty(m, np.int64)
    rank[np.lexsort((np.arange(m), -score))] = np.arange(m)
    tri = np.concatenate([t, u])
    ranks = np.concatenate([rank, rank])
    order = np.lexsort((ranks, tri))
    first = np.r_[True, tri[order][1:] != tri[order][:-1]]
    best = np.zeros(2 * m, bool)
    best[order[first]] = True  # the best-ranked edge of each triangle
    return best[:m] & best[m:]


def _outer_links(mesh, e):
    """(neighbour, its edge) across the two outer edges of each new triangle, in the order of
    the new triangles: t' = (c, a, d) has outer edges c-a and a-d, u' = (d, b, c) d-b and b-c.
    A neighbour flipped in the same round is named by its new triangle and edge."""
    t, u, k, j = e["t"], e["u"], e["k"], e["j"]
    m = len(t)
    tri = np.empty((2 * m, 2), np.int64)
    edge = np.empty((2 * m, 2), np.int64)
    for row, side, (owner, kk) in ((0, 0, (t, (k + 2) % 3)), (0, 1, (u, (j + 1) % 3)),
                                   (1, 0, (u, (j + 2) % 3)), (1, 1, (t, (k + 1) % 3))):
        tri[row::2, side], edge[row::2, side] = owner, kk
    nb = mesh.N[tri, edge].astype(np.int64)
    ne = mesh.NE[tri, edge].astype(np.int64)
    # Old edge (nb, ne) of a triangle flipped in this round, by the table above: from t at
    # k + 1 (b-c) -> u' edge 1, at k + 2 (c-a) -> t' edge 0; from u at j + 1 (a-d) -> t'
    # edge 1, at j + 2 (d-b) -> u' edge 0.
    flipped = np.concatenate([t, u])
    order = np.argsort(flipped)
    at = np.searchsorted(flipped[order], nb)
    at = np.minimum(at, 2 * m - 1)
    moved = (nb >= 0) & (flipped[order][at] == nb)
    f = order[at[moved]] % m
    from_t = nb[moved] == t[f]
    offset = np.where(from_t, ne[moved] - k[f], ne[moved] - j[f]) % 3
    nb[moved] = np.where(from_t == (offset == 1), u[f], t[f])
    ne[moved] = np.where(offset == 1, 1, 0)
    return nb, ne


def _apply(mesh, e, V, nb, ne, stats):
    """Write the flipped pairs in place: t becomes t' = (c, a, d), u becomes u' = (d, b, c)."""
    t, u = e["t"], e["u"]
    ids = np.empty(2 * len(t), np.int64)
    ids[0::2], ids[1::2] = t, u
    other = np.empty_like(ids)
    other[0::2], other[1::2] = u, t
    mesh.V[ids] = V
    if stats is not None:
        mesh.err[ids], mesh.arg[ids], mesh.sse[ids], mesh.cnt[ids], mesh.nvalid[ids] = stats
    mesh.code[ids] = H.FLIPPED
    mesh.N[ids, :2], mesh.NE[ids, :2] = nb, ne
    mesh.N[ids, 2], mesh.NE[ids, 2] = other, 2
    # Neighbours not flipped in this round point back at the new triangles.
    flipped = np.sort(ids)
    for side in range(2):
        x, xe = nb[:, side], ne[:, side]
        at = np.minimum(np.searchsorted(flipped, x), len(flipped) - 1)
        back = (x >= 0) & (flipped[at] != x)
        mesh.N[x[back], xe[back]] = ids[back]
        mesh.NE[x[back], xe[back]] = side
