# SPDX-License-Identifier: GPL-2.0-or-later
"""The thin-triangle guard (the paper's "special cases" of thin triangles).

Under nesting, a triangle's children inherit its shape: a thin triangle split at
its error points gives thin children, level after level (fans). A thin triangle
that splits is therefore also cut at the middle of its longest edge, the
longest-edge bisection of Rivara, which keeps shapes bounded. The neighbour across
that edge takes the same point, even when it is within the tolerance. It costs a
few per cent more triangles for a much lower mean sliveriness (docs/benchmarks.md).
"""
import numpy as np

from . import compiled
from .geometry import EQUILATERAL, sliver

# Sliveriness (1: equilateral) above which a splitting triangle is also bisected.
THIN = 2.0


def neighbours(mesh, ids):
    """The triangles across the longest edge of the thin ones among `ids` (to join the pass)."""
    thin, longest = _thin_longest(mesh, ids)
    across = mesh.N[ids[thin], longest[thin]].astype(np.int64)
    return across[across >= 0]


def bisect_longest(mesh, ids, sig, sig_c, EA, in_pass, pos_s, ne, border):
    """Add the longest edge of every thin, splitting triangle of `ids` to its split edges, at
    the post on it nearest its middle (both sides alike). Edits `sig` and `EA` in place."""
    thin, longest = _thin_longest(mesh, ids)
    t = np.flatnonzero(thin & (sig.any(axis=1) | sig_c))
    k = longest[t]
    # An edge already splitting keeps its point; one whose other side is not in the pass stays whole.
    ok = ~sig[t, k] & (in_pass[t, k] | border[t, k])
    t, k = t[ok], k[ok]
    post = _middle_post(mesh, ids[t], k, EA[t, k])
    ok = post >= 0
    t, k, post = t[ok], k[ok], post[ok]
    sig[t, k], EA[t, k] = True, post
    other = in_pass[t, k]
    sig[pos_s[t[other], k[other]], ne[t[other], k[other]]] = True
    EA[pos_s[t[other], k[other]], ne[t[other], k[other]]] = post[other]


def _thin_longest(mesh, ids):
    g = mesh.grid
    kernels = compiled.kernels()
    if kernels is not None:
        return kernels.thin_longest(np.asarray(ids, np.int64), mesh.V, mesh.pr, mesh.pc, g.dx, g.dy, EQUILATERAL, THIN)
    V = mesh.V[ids]
    R, C = mesh.pr[V], mesh.pc[V]
    dx, dy = (np.roll(C, -1, 1) - C) * g.dx, (np.roll(R, -1, 1) - R) * g.dy
    return sliver(g, R, C) > THIN, np.argmax(dx * dx + dy * dy, axis=1)


def _middle_post(mesh, tri, k, fallback):
    """The post on edge k of each triangle nearest its middle: a post on the edge is never a
    vertex nor another edge's point. Edges with no valid post on them take `fallback`, the
    worst post near the edge (-1: none). Counted from the edge's smaller end, so that both
    sides find the same post."""
    g = mesh.grid
    a, b = mesh.V[tri, k].astype(np.int64), mesh.V[tri, (k + 1) % 3].astype(np.int64)
    ra, ca, rb, cb = mesh.pr[a], mesh.pc[a], mesh.pr[b], mesh.pc[b]
    swap = ra * g.cols + ca > rb * g.cols + cb
    ra, rb = np.where(swap, rb, ra), np.where(swap, ra, rb)
    ca, cb = np.where(swap, cb, ca), np.where(swap, ca, cb)
    steps = np.gcd(np.abs(rb - ra), np.abs(cb - ca))
    half = steps // 2
    post = (ra + (rb - ra) // np.maximum(steps, 1) * half) * g.cols + ca + (cb - ca) // np.maximum(steps, 1) * half
    on_edge = (steps >= 2) & g.valid[post]
    return np.where(on_edge, post, fallback)
