# SPDX-License-Identifier: GPL-2.0-or-later
"""The last passes of a level under a triangle cap (the paper: "terminate a level when the limit
is approached"): only the worst triangles split, as many as fit under the cap. Budget keeps the
level's state of least error to fall back on."""
import numpy as np

from . import planning
from .flips import flip
from .patterns import N_CHILDREN, NONE


class Budget:
    """A capped level's bookkeeping. Under a cap the level may stop anywhere on the way, and a split
    can raise the error nearby: the state of least error so far (the latest of equals), never worse
    than the level above, is kept to fall back on. Counts are the level's (passes, created)."""

    def __init__(self, mesh, cap):
        self.mesh = mesh
        self.cap = cap
        self.met = True  # no pass capped yet
        self.free = False  # capped passes may raise the error for a while
        self.best = mesh.error()
        self.kept = None  # (checkpoint, counts) of the state of error `best`

    def keep(self, counts):
        """At the start of each pass: remember the state if it has the least error so far."""
        error = self.mesh.error()
        if error <= self.best:
            self.best, self.kept = error, (self.mesh.checkpoint(), counts)

    def caps(self, plan):
        """Whether the pass planned as `plan` is capped: from the first that exceeds the cap on,
        every pass of the level is."""
        if self.met and count_after(self.mesh, plan) <= self.cap:
            return False
        self.met = False
        return True

    def capped_pass(self, ids, regions, tol, allowed, counts):
        """A capped pass over the failing `ids` (their mesh.Regions). Returns the counts after it,
        or None when not one more split fits under the cap."""
        mesh = self.mesh
        if not self.free and mesh.error() > self.best:  # the passes so far raised the error: the kept
            state, counts = self.kept  # state takes the capped passes instead
            mesh.restore(state)
            return counts
        made = _split_worst(mesh, ids, regions, tol, self.cap, allowed, None if self.free else self.best)
        if made is None:
            return None
        if not made:
            # Every split that fits raises the error past the level above for now: later
            # passes may bring it down; the last state no worse is kept to fall back on.
            self.free = True
            return counts
        passes, created = counts
        return passes + 1, created + made

    def fall_back(self, counts):
        """At the end of the level: back to the state of least error. Returns the counts then."""
        if not self.met and self.mesh.error() > self.best:
            state, counts = self.kept
            self.mesh.restore(state)
        return counts


def count_after(mesh, plan):
    """Live triangles once `plan` is applied."""
    kind = plan.kind
    return len(mesh.live) - int((kind != NONE).sum()) + int(N_CHILDREN[kind].sum())


def _split_worst(mesh, ids, regions, tol, cap, within, bound):
    """A pass of a capped level: the worst triangles whose splits fit under `cap`, and fewer of
    them while that raises the level's error above `bound` (None: no bound). Returns the
    triangles made: 0 when each raised it, None when not one split fits."""
    before = None if bound is None else mesh.checkpoint()
    most = len(ids)
    while most:
        plan, worst = _worst_that_fit(mesh, ids, regions, tol, cap, within, most)
        if plan is None:
            return None if most == len(ids) else 0
        _, children = mesh.apply(plan)
        if mesh.flips:
            flip(mesh, children, tol, same_parent=not mesh.free, keep_failing=False)
        if bound is None or mesh.error() <= bound:
            return int(N_CHILDREN[plan.kind].sum())
        mesh.restore(before)
        most = worst // 2
    return 0


def _worst_that_fit(mesh, ids, regions, tol, cap, within, most):
    """The plan splitting only the worst triangles (of those `within` may split; `most` of them at
    most), as many as keep the level within `cap`, and how many (None, 0: not one)."""
    order = np.argsort(-regions.emax, kind="stable")
    # Splitting the `lo` worst fits, the `hi` worst does not.
    lo, hi, best = 0, min(most + 1, len(ids)), None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        # The `mid` worst, and those as bad: both sides of a worst edge have its error.
        allowed = regions.emax >= regions.emax[order[mid - 1]]
        plan = planning.plan(mesh, ids, regions, tol, allowed if within is None else allowed & within)
        if (plan.kind != NONE).any() and count_after(mesh, plan) <= cap:
            lo, best = mid, plan
        else:
            hi = mid
    return best, lo
