# SPDX-License-Identifier: GPL-2.0-or-later
"""The last passes of a level under a triangle cap (the paper: "terminate a level when the limit
is approached"): only the worst triangles split, as many as fit under the cap."""
import numpy as np

from .flips import flip
from .patterns import N_CHILDREN, NONE


def count_after(mesh, plan):
    """Live triangles once `plan` is applied."""
    kind = plan["kind"]
    return len(mesh.live) - int((kind != NONE).sum()) + int(N_CHILDREN[kind].sum())


def capped_pass(mesh, ids, s, tol, cap, within, bound):
    """A pass of a capped level: the worst triangles whose splits fit under `cap`, and fewer of
    them while that raises the level's error above `bound` (None: no bound). Returns the
    triangles made: 0 when each raised it, None when not one split fits."""
    before = None if bound is None else mesh.checkpoint()
    most = len(ids)
    while most:
        plan = _worst_that_fit(mesh, ids, s, tol, cap, within, most)
        if plan is None:
            return None if most == len(ids) else 0
        _, children = mesh.apply(ids, plan)
        if mesh.flips:
            flip(mesh, children, tol, same_parent=not mesh.free, keep_failing=False)
        if bound is None or mesh.error() <= bound:
            return int(N_CHILDREN[plan["kind"]].sum())
        mesh.restore(before)
        most = plan["worst"] // 2
    return 0


def _worst_that_fit(mesh, ids, s, tol, cap, within, most):
    """The plan splitting only the worst triangles (of those `within` may split; `most` of them at
    most), as many as keep the level within `cap` (None: not one)."""
    order = np.argsort(-s["emax"], kind="stable")
    # Splitting the `lo` worst fits, the `hi` worst does not.
    lo, hi, best = 0, min(most + 1, len(ids)), None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        # The `mid` worst, and those as bad: both sides of a worst edge have its error.
        allowed = s["emax"] >= s["emax"][order[mid - 1]]
        plan = mesh.plan(ids, s, tol, allowed if within is None else allowed & within)
        if (plan["kind"] != NONE).any() and count_after(mesh, plan) <= cap:
            lo, best = mid, plan
            best["worst"] = mid
        else:
            hi = mid
    return best
