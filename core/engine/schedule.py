# SPDX-License-Identifier: GPL-2.0-or-later
"""Worst first: which failing triangles split in a pass.

The paper splits every failing triangle in each pass. Splitting only those whose
error is the largest around them, and letting the others wait for the next pass
(when a neighbour's split and flips may have fixed them), is greedy insertion done
in parallel: it needs about a quarter fewer triangles for the same tolerance, for
twice the passes (docs/benchmarks.md).
"""
import numpy as np

from .patterns import row_max


def worst_first(mesh, ids, regions):
    """Of the failing triangles `ids` (their mesh.Regions), those whose largest error is at least
    that of every neighbour in the pass (ties split together, so both sides of a worst edge go)."""
    mesh.slots(ids)
    pos = mesh.position_in(ids, regions.nb)
    around = np.where(pos >= 0, regions.emax[np.maximum(pos, 0)], -1.0)
    return regions.emax >= row_max(around)


def hold_back(sig, sig_c, interior, E, in_pass, pos_s, ne):
    """A triangle whose largest error is on an edge that does not split in this pass waits
    for it: it splits nowhere else meanwhile, which would only fan new edges towards it.
    Edits `sig` and `sig_c` in place (the edges of a waiting triangle stay whole on both sides)."""
    worst = np.argmax(np.column_stack([interior, E]), axis=1) - 1  # -1: the interior
    on_edge = np.flatnonzero(worst >= 0)
    waiting = np.zeros(len(sig), bool)
    while True:
        now = waiting.copy()
        now[on_edge] |= ~sig[on_edge, worst[on_edge]]
        if (now == waiting).all():
            break
        waiting = now
        t, k = np.nonzero(sig & waiting[:, None])
        sig[t, k] = False
        other = in_pass[t, k]
        sig[pos_s[t[other], k[other]], ne[t[other], k[other]]] = False
    sig_c &= ~waiting
