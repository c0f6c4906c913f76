# SPDX-License-Identifier: GPL-2.0-or-later
"""The triangulation being refined, as flat arrays, and one level's split passes.

A pass handles its failing triangles at once: region errors -> significant split
points (shared across edges) -> the patterns of the paper's Figure 2 -> children
-> neighbours -> the children's region errors (raster_stats) -> flips (flips).
"""
import numpy as np

from . import capped, guard, hierarchy as H, schedule
from .errors import Cancelled
from .flips import flip, flip_unmeasured
from .geometry import distance_to_triangles, sliver
from .inputs import filled_heights
from .patterns import (CENTRE, EDGE_CENTRE, LINKS, N_CHILDREN, NONE, SPLIT_CODE, TEMPLATES, TWO_A, TWO_B,
                       children, kinds, row_count, row_max)
from .raster_stats import orient, triangle_stats


class Mesh:
    """Triangles as flat arrays; `live` lists the ids of the current triangulation.

    flips: Delaunay flips inside each parent after every pass (flips.py). The
    adaptive method also takes guard (thin triangles bisected, guard.py) and
    worst_first (schedule.py). seams: a tile's seams.TileSeams, whose edges stay whole."""

    def __init__(self, grid, method, significance, fraction, centre, is_cancelled, flips=False, guard=False,
                 worst_first=False, seams=None):
        self.grid = grid
        self.seams = seams
        self.defloriani = method == "defloriani"
        self.flips = flips
        self.guard = guard and not self.defloriani
        self.worst_first = worst_first and not self.defloriani
        self.levels_done = 0
        self.percent = significance == "percent"
        self.fraction = fraction
        self.centre_edge_rule = centre == "edge" and not self.defloriani
        self.is_cancelled = is_cancelled or (lambda: False)
        self.n_points = self.n_tri = 0
        self.pr = np.zeros(0, np.int64)
        self.V = np.zeros((0, 3), np.int32)
        self._grow_points(64)
        self._grow_triangles(64)
        self.slot = np.zeros(0, np.int32)

    # -- storage ---------------------------------------------------------------
    def _grow_points(self, need):
        cap = max(need, 2 * len(self.pr))
        for name, dtype in (("pr", np.int64), ("pc", np.int64), ("pz", np.float64), ("pfilled", bool)):
            a = np.zeros(cap, dtype)
            if self.n_points:
                a[:self.n_points] = getattr(self, name)[:self.n_points]
            setattr(self, name, a)

    def _fields(self):
        return (("V", (3,), np.int32), ("N", (3,), np.int32), ("NE", (3,), np.int8), ("err", (4,), np.float64),
                ("arg", (4,), self.grid.post), ("sse", (), np.float64), ("cnt", (), np.int32),
                ("nvalid", (), np.int32), ("anc", (), np.int32), ("code", (), np.int8))

    def _grow_triangles(self, need):
        # Uninitialised: every field of a new triangle is set when it is made.
        cap = max(need, len(self.V) * 3 // 2)
        for name, shape, dtype in self._fields():
            a = np.empty((cap,) + shape, dtype)
            if self.n_tri:
                a[:self.n_tri] = getattr(self, name)[:self.n_tri]
            setattr(self, name, a)

    def check_cancel(self):
        if self.is_cancelled():
            raise Cancelled()

    def release_triangles(self):
        for name, *_ in self._fields():
            setattr(self, name, None)
        self.slot = None

    def add_points(self, rows, cols, z, filled):
        n = len(rows)
        if self.n_points + n > len(self.pr):
            self._grow_points(self.n_points + n)
        sl = slice(self.n_points, self.n_points + n)
        self.pr[sl], self.pc[sl], self.pz[sl], self.pfilled[sl] = rows, cols, z, filled
        self.n_points += n
        return np.arange(sl.start, sl.stop)

    def add_triangles(self, n):
        if self.n_tri + n > len(self.V):
            self._grow_triangles(self.n_tri + n)
        self.n_tri += n
        return np.arange(self.n_tri - n, self.n_tri)

    def compact(self):
        """Forget dead (intermediate) triangles, renumbering the live ones 0..n-1 in order."""
        live = self.live
        new_id = np.full(self.n_tri, -1, np.int32)
        new_id[live] = np.arange(len(live))
        for name, *_ in self._fields():
            a = getattr(self, name)
            a[:len(live)] = a[live]
        n = self.N[:len(live)]
        n[...] = np.where(n >= 0, new_id[np.maximum(n, 0)], -1)
        self.n_tri = len(live)
        self.live = np.arange(len(live))
        return new_id

    def slots(self, ids):
        """Scratch map from triangle id to position in `ids` (stale entries elsewhere)."""
        if len(self.slot) < self.n_tri:
            self.slot = np.zeros(max(self.n_tri, 2 * len(self.slot)), np.int32)
        self.slot[ids] = np.arange(len(ids))
        return self.slot

    def position_in(self, ids, tri):
        """Position of each triangle `tri` in `ids` (-1: not there); `slots(ids)` must be current."""
        pos = np.clip(self.slot[np.maximum(tri, 0)], 0, max(len(ids) - 1, 0))
        return np.where((tri >= 0) & (len(ids) > 0) & (ids[pos] == tri), pos, -1)

    # -- set-up ----------------------------------------------------------------
    def start(self, points, triangles):
        g = self.grid
        post = points[:, 0] * g.cols + points[:, 1]
        filled = ~g.valid[post]
        z = g.z[post].copy()
        if filled.any():
            z[filled] = filled_heights(g, post[filled])
            if self.seams is not None:
                self.seams.fix_heights(post, z)
        self.add_points(points[:, 0], points[:, 1], z, filled)
        ids = self.add_triangles(len(triangles))
        self.V[ids] = triangles
        self.code[ids] = H.INITIAL
        self.live = ids
        self._link_by_sorting(ids)
        self.measure(ids)
        self.initial_kept = int((self.nvalid[ids] > 0).sum())
        self.begin_level()

    def _link_by_sorting(self, ids):
        """Neighbours of a whole triangulation, by matching the vertex pairs of its edges."""
        tri, edge = np.repeat(ids, 3), np.tile(np.arange(3), len(ids))
        u, v = self.V[tri, edge].astype(np.int64), self.V[tri, (edge + 1) % 3].astype(np.int64)
        key = np.minimum(u, v) * self.n_points + np.maximum(u, v)
        order = np.argsort(key, kind="stable")
        key, tri, edge = key[order], tri[order], edge[order]
        pair = np.flatnonzero(key[1:] == key[:-1])
        self.N[tri, edge], self.NE[tri, edge] = -1, 0  # the border, unless matched below
        for a, b in ((pair, pair + 1), (pair + 1, pair)):
            self.N[tri[a], edge[a]] = tri[b]
            self.NE[tri[a], edge[a]] = edge[b]

    def begin_level(self):
        live = self.live
        self.anc[live] = np.arange(len(live))
        # int32: a level's corners are kept through the level, and rows and columns fit.
        self.start_R = self.pr[self.V[live]].astype(np.int32)
        self.start_C = self.pc[self.V[live]].astype(np.int32)

    def measure(self, ids, full=False):
        for lo in range(0, len(ids), 1 << 16):  # bounds the per-triangle temporaries
            part = ids[lo:lo + (1 << 16)]
            stats = self.stats(self.V[part], self.N[part], full)
            self.err[part], self.arg[part], self.sse[part], self.cnt[part], self.nvalid[part] = stats

    def stats(self, V, N, full=False):
        """triangle_stats of triangles with corners V and neighbours N (-1: the border)."""
        R, C, Z = self.pr[V], self.pc[V], self.pz[V]
        border = N < 0
        exact = border | self.defloriani
        # Each shared edge is owned, for the RMSE, by the side that runs it "forward".
        R1, C1 = R[:, [1, 2, 0]], C[:, [1, 2, 0]]
        if self.seams is not None:  # the tile across owns the other half of a seam
            border = border & ~self.seams.on_seam(R, C)
        own = border | (R < R1) | ((R == R1) & (C < C1))
        return triangle_stats(self.grid, R, C, Z, exact, own, self.is_cancelled, full)

    def error(self):
        """The largest error of the current triangulation."""
        return float(row_max(self.err[self.live]).max(initial=0.0))

    def checkpoint(self):
        n = self.n_tri
        return {"n_tri": n, "n_points": self.n_points, "live": self.live.copy(),
                "fields": {name: getattr(self, name)[:n].copy() for name, *_ in self._fields()}}

    def restore(self, state):
        for name, values in state["fields"].items():
            getattr(self, name)[:state["n_tri"]] = values
        self.n_tri, self.n_points, self.live = state["n_tri"], state["n_points"], state["live"]

    def twice_area(self, ids):
        V = self.V[ids]
        R, C = self.pr[V], self.pc[V]
        return orient(R[:, 0], C[:, 0], R[:, 1], C[:, 1], R[:, 2], C[:, 2])

    # -- one level -------------------------------------------------------------
    def refine(self, tol, cap, progress):
        """Split until every triangle is within `tol`, or until the cap stops the level.

        Returns the level as arrays over the live triangles, in order."""
        if self.levels_done:  # here, not at the end of the level above: the last level needs neither
            self.compact()
            self.begin_level()
        if self.seams is not None:  # the level's seam vertices, as both tiles have them
            fans = self.seams.insert(self, self.levels_done + 1)
            if self.flips and len(fans):
                flip(self, fans, tol, same_parent=not self.free, keep_failing=not cap)
        passes = created = 0
        candidates = self.live
        failing0 = None
        done = 0.0
        met = True
        # Under a cap the level may stop anywhere on the way, and a split can raise the error nearby:
        # the state of least error so far (the latest of equals), never worse than the level above,
        # is kept to fall back on.
        best = self.error() if cap else None
        kept = None
        free = False  # capped passes may raise the error for a while
        while True:
            self.check_cancel()
            if cap and self.error() <= best:
                best, kept = self.error(), (self.checkpoint(), passes, created)
            candidates = self.failing(candidates, tol)
            area = int(self.twice_area(candidates).sum())
            failing0 = failing0 or max(area, 1)
            done = max(done, 1.0 - area / failing0)
            progress(done)
            if len(candidates) == 0:
                break
            waiting = candidates[:0]
            if self.worst_first:  # the others wait, and need no plan
                state = self.region_errors(candidates)
                first = schedule.worst_first(self, candidates, state)
                candidates, waiting = candidates[first], candidates[~first]
            allowed = None
            if self.guard:  # a thin triangle's longest edge may split the triangle across it
                extra = np.setdiff1d(guard.neighbours(self, candidates), candidates)
                if self.worst_first:  # they split only there
                    allowed = ~np.isin(np.union1d(candidates, extra), extra)
                candidates = np.union1d(candidates, extra)
                waiting = np.setdiff1d(waiting, extra)  # in the pass now: apply() returns them
            state = self.region_errors(candidates)
            plan = self.plan(candidates, state, tol, allowed)
            self.check_cancel()
            if cap and (not met or capped.count_after(self, plan) > cap):
                met = False
                if not free and self.error() > best:  # the passes so far raised the error: the kept
                    state, passes, created = kept  # state takes the capped passes instead
                    self.restore(state)
                    candidates = self.live
                    continue
                made = capped.capped_pass(self, candidates, state, tol, cap, allowed, None if free else best)
                if made is None:  # not one more split fits under the cap
                    break
                if not made:
                    # Every split that fits raises the error past the level above for now: later
                    # passes may bring it down; the last state no worse is kept to fall back on.
                    free = True
                    candidates = self.live
                    continue
                passes, created = passes + 1, created + made
                candidates = self.live  # capped passes go on while the cap leaves room
                continue
            candidates, children = self.apply(candidates, plan)
            candidates = np.union1d(candidates, waiting)
            if self.flips:
                # Once capped the level stops while failing: then no flip may raise an error.
                changed = flip(self, children, tol, same_parent=not self.free, keep_failing=not cap)
                candidates = np.union1d(candidates, changed)
            passes += 1
            created += int(N_CHILDREN[plan["kind"]].sum())
            if self.n_tri > len(self.live) * 5 // 4 + 4096:  # intermediate triangles pile up
                new_id = self.compact()
                candidates = new_id[candidates]
        if cap and not met and self.error() > best:  # back to the state of least error
            state, passes, created = kept
            self.restore(state)
        snapshot = self.snapshot(tol, met, passes, created)
        self.check_cancel()
        self.levels_done += 1
        return snapshot

    @property
    def free(self):
        """Level 1 has no level above to nest in: with flips on, its triangles flip across the
        start's triangles, and its bends need not stay near them."""
        return self.flips and self.levels_done == 0

    def failing(self, ids, tol):
        """Those of `ids` with an error above `tol` in one of their four regions."""
        err = self.err[ids]
        nb, ne = self.N[ids], self.NE[ids]
        e_nb = np.where(nb >= 0, self.err.ravel()[np.maximum(nb, 0).astype(np.int64) * 4 + 1 + ne], -1.0)
        return ids[np.maximum(row_max(err), row_max(e_nb)) > tol]

    def region_errors(self, ids):
        """The four region errors of each triangle; an edge's error is over both its sides."""
        err, arg = self.err[ids], self.arg[ids]
        nb, ne = self.N[ids].astype(np.int64), self.NE[ids].astype(np.int64)
        has = nb >= 0
        across = np.maximum(nb, 0) * 4 + 1 + ne
        e_nb = np.where(has, self.err.ravel()[across], -1.0)
        a_nb = np.where(has, self.arg.ravel()[across], -1)
        e_own, a_own = err[:, 1:], arg[:, 1:]
        # The same choice seen from either side: larger error, then smaller post index.
        take = (e_nb > e_own) | ((e_nb == e_own) & (a_nb >= 0) & ((a_own < 0) | (a_nb < a_own)))
        E = np.where(take, e_nb, e_own)
        EA = np.where(take, a_nb, a_own).astype(np.int64)
        emax = np.maximum(err[:, 0], row_max(E))
        return {"interior": err[:, 0], "IA": arg[:, 0].astype(np.int64), "E": E, "EA": EA, "emax": emax,
                "nb": nb, "ne": ne}

    # -- planning a pass ---------------------------------------------------------
    def plan(self, ids, s, tol, allowed=None):
        """Split points and pattern of every failing triangle `ids`, all at once. allowed: the
        triangles that may split in this pass (None: all); an edge splits only if both sides may."""
        g = self.grid
        m = len(ids)
        interior, E, EA, emax = s["interior"], s["E"], s["EA"], s["emax"]
        self.slots(ids)
        pos = self.position_in(ids, s["nb"])
        ne = s["ne"]
        in_pass = pos >= 0
        pos_s = np.maximum(pos, 0)
        border = s["nb"] < 0
        if self.seams is not None:  # seam edges never split; their worst posts become centres
            frozen = border & self.seams.on_seam(self.pr[self.V[ids]], self.pc[self.V[ids]])
            border = border & ~frozen
        if self.defloriani:
            sig, sig_c = self._one_point(s, tol, allowed, in_pass, pos_s, border)
        else:
            floor = np.maximum(tol, self.fraction * emax)[:, None] if self.percent else tol
            # Significant above the floor, and never at or below the tolerance.
            sig_own = (E > tol) & (E >= floor) & (EA >= 0)
            sig_c = (interior > tol) & (interior >= (floor[:, 0] if self.percent else tol))
            # A split point on an edge splits the triangles on both sides; an edge whose
            # other side is not failing (or may not split) stays whole.
            sig = sig_own | (in_pass & sig_own[pos_s, ne])
            sig &= in_pass | border
            if allowed is not None:
                sig &= allowed[:, None] & (allowed[pos_s] | ~in_pass)
                sig_c = sig_c & allowed
            if self.worst_first:
                schedule.hold_back(sig, sig_c, interior, E, in_pass, pos_s, ne)
            if self.guard:
                EA = EA.copy()  # the guard's points are not the regions' maxima
                guard.bisect_longest(self, ids, sig, sig_c, EA, in_pass, pos_s, ne, border)

        V = self.V[ids]
        Rv, Cv = self.pr[V], self.pc[V]
        w = orient(Rv, Cv, np.roll(Rv, -1, 1), np.roll(Cv, -1, 1), EA // g.cols, EA % g.cols)
        # A split point off the edge line bends the edge (the paper's "minor bend"); the
        # bend may leave the level's parent by less than one post spacing, no more.
        bent = sig & (w != 0)
        rejected = np.zeros_like(sig) if self.seams is None else frozen & (E > tol)
        if bent.any() and not self.free:
            t, k = np.nonzero(bent & (w < 0))
            anc = self.anc[ids[t]]
            far = distance_to_triangles(g, EA[t, k] // g.cols, EA[t, k] % g.cols,
                                        self.start_R[anc], self.start_C[anc]) >= g.near
            self._reject(sig, rejected, t[far], k[far], pos_s, ne)

        use_c = self._use_centre(sig, sig_c, interior, E)
        kind, rot = kinds(sig, use_c)
        p = {"ids": ids, "Rv": Rv, "Cv": Cv, "EA": EA, "centre_post": s["IA"].copy(), "sig": sig,
             "kind": kind, "rot": rot}
        rows = np.arange(m)
        while True:
            # Only a bent edge can turn a child over; check those rows (and choose diagonals).
            bad = self._choose_and_check(p, rows, bent & sig)
            if not bad.any():
                break
            t, k = np.nonzero(bent & sig & bad[:, None])
            if not np.isin(np.flatnonzero(bad), t).all():
                raise RuntimeError("internal error: a split with no bent edge turned a triangle over")
            self._reject(sig, rejected, t, k, pos_s, ne)
            rows = np.unique(np.concatenate([t, pos_s[t, k][in_pass[t, k]]]))
            use_c = self._use_centre(sig, sig_c, interior, E)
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
                p["centre_post"][t] = EA[t, k]
                kind[t], rot[t] = CENTRE, 0
        return p

    def _one_point(self, s, tol, allowed, in_pass, pos_s, border):
        """De Floriani et al. 1984: one point per triangle and pass, the interior post of largest
        error (three children), or once the interior is within the tolerance the worst edge's
        post, when the triangle across chose the same edge (two children on each side)."""
        interior, E, EA, ne = s["interior"], s["E"], s["EA"], s["ne"]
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

    def _reject(self, sig, rejected, t, k, pos_s, ne):
        for a, b in ((t, k), (pos_s[t, k], ne[t, k])):
            sig[a, b] = False
            rejected[a, b] = True

    def _use_centre(self, sig, sig_c, interior, E):
        n_edges = row_count(sig)
        if self.centre_edge_rule:
            # Option 1: with one split edge, the centre must be at least as significant.
            with_one = sig_c & (interior >= row_max(np.where(sig, E, -np.inf)))
        else:
            with_one = sig_c
        return np.where(n_edges == 0, sig_c, (n_edges == 1) & with_one)

    def _choose_and_check(self, p, rows, bent):
        """Pick the diagonal of two-edge splits and flag rows whose children turn over."""
        kind = p["kind"]
        bad = np.zeros(len(kind), bool)
        two = rows[(kind[rows] == TWO_A) | (kind[rows] == TWO_B)]
        if len(two):
            # Cut the quadrilateral along the diagonal that leaves the less slivery pair.
            XR, XC = self._columns(p, two)
            score = []
            for k in (TWO_A, TWO_B):
                r, c = children(XR, XC, k)
                ok = (orient(r[..., 0], c[..., 0], r[..., 1], c[..., 1], r[..., 2], c[..., 2]) > 0).all(axis=1)
                score.append(np.where(ok, sliver(self.grid, r, c).max(axis=1), np.inf))
            kind[two] = np.where(score[1] < score[0], TWO_B, TWO_A)
            bad[two[np.isinf(score[0]) & np.isinf(score[1])]] = True
        check = rows[bent[rows].any(axis=1) & (kind[rows] != NONE)]
        if len(check):
            XR, XC = self._columns(p, check)
            for k in TEMPLATES:
                sel = np.flatnonzero(kind[check] == k)
                if len(sel):
                    r, c = children(XR[sel], XC[sel], k)
                    area = orient(r[..., 0], c[..., 0], r[..., 1], c[..., 1], r[..., 2], c[..., 2])
                    bad[check[sel[(area <= 0).any(axis=1)]]] = True
        return bad

    def _columns(self, p, rows):
        """Post rows and cols of [v0, v1, v2, p0, p1, p2, c] of `rows`, rotated."""
        g = self.grid
        cols = (p["rot"][rows, None] + np.arange(3)) % 3
        ar = rows[:, None]
        EA = p["EA"][ar, cols]
        c = p["centre_post"][rows, None]
        XR = np.concatenate([p["Rv"][ar, cols], EA // g.cols, c // g.cols], axis=1)
        XC = np.concatenate([p["Cv"][ar, cols], EA % g.cols, c % g.cols], axis=1)
        return XR, XC

    # -- applying a pass ---------------------------------------------------------
    def apply(self, ids, p):
        """Make the planned children, link and measure them; returns next pass's candidates."""
        g = self.grid
        kind, rot, sig = p["kind"], p["rot"], p["sig"]
        splitting = kind != NONE
        self.slots(ids)
        m = len(ids)
        # New points: the split points of the split edges (one per edge) and the centres.
        et, ek = np.nonzero(sig & splitting[:, None])
        with_centre = (kind == CENTRE) | (kind == EDGE_CENTRE)
        posts = np.concatenate([p["EA"][et, ek], p["centre_post"][with_centre]])
        unique, inverse = np.unique(posts, return_inverse=True)
        if not g.valid[unique].all():
            raise RuntimeError("internal error: a split point on a nodata post")
        new = self.add_points(unique // g.cols, unique % g.cols, g.z[unique], False)
        EP = np.full((m, 3), -1, np.int32)
        EP[et, ek] = new[inverse[:len(et)]]
        CP = np.full(m, -1, np.int32)
        CP[with_centre] = new[inverse[len(et):]]

        self.check_cancel()
        # Children, numbered parent by parent.
        n_children = N_CHILDREN[kind]
        offset = np.cumsum(n_children) - n_children
        child_ids = self.add_triangles(int(n_children.sum()))
        base = child_ids[0] if len(child_ids) else 0
        cols = (rot[:, None] + np.arange(3)) % 3
        ar = np.arange(m)[:, None]
        X = np.concatenate([self.V[ids][ar, cols], EP[ar, cols], CP[:, None]], axis=1)
        # What each parent edge k (in its own numbering) became: child and child edge, per half.
        out_child = np.full((m, 3, 2), -1, np.int32)
        out_edge = np.zeros((m, 3, 2), np.int8)
        for k, tpl in TEMPLATES.items():
            sel = np.flatnonzero(kind == k)
            if not len(sel):
                continue
            sib, out = LINKS[k]
            tpl = np.array(tpl)
            cid = base + offset[sel, None] + np.arange(len(tpl))  # (s, children)
            self.V[cid] = X[sel][:, tpl]
            self.anc[cid] = self.anc[ids[sel]][:, None]
            self.code[cid] = SPLIT_CODE[k]
            inner = sib[..., 0] >= 0
            c, e = np.nonzero(inner)
            self.N[cid[:, c], e] = cid[:, sib[c, e, 0]]
            self.NE[cid[:, c], e] = sib[c, e, 1]
            c, e = np.nonzero(~inner)
            parent_edge = (rot[sel, None] + out[c, e, 0]) % 3
            half = np.broadcast_to(out[c, e, 1], parent_edge.shape)
            rows = np.broadcast_to(sel[:, None], parent_edge.shape)
            out_child[rows, parent_edge, half] = cid[:, c]
            out_edge[rows, parent_edge, half] = e

        # Across each parent edge: the border, a split neighbour's children, or an unsplit
        # neighbour (whose own neighbour entry is updated).
        t, k = np.nonzero(splitting[:, None] & np.ones((1, 3), bool))
        nb = self.N[ids[t], k].astype(np.int64)
        ne = self.NE[ids[t], k].astype(np.int64)
        j = self.position_in(ids, nb)
        split_nb = (j >= 0) & splitting[np.maximum(j, 0)]
        j = np.maximum(j, 0)
        halves = sig[t, k]
        for h in (0, 1):
            here = (out_child[t, k, h] >= 0)
            ch, ce = out_child[t, k, h], out_edge[t, k, h]
            # Seen from the other side the edge runs backwards: its halves swap.
            oh = np.where(halves, 1 - h, 0)
            across = np.where(split_nb, out_child[j, ne, oh], np.where(nb >= 0, nb, -1))
            across_e = np.where(split_nb, out_edge[j, ne, oh], ne)
            self.N[ch[here], ce[here]] = across[here]
            self.NE[ch[here], ce[here]] = across_e[here]
        plain = (nb >= 0) & ~split_nb
        self.N[nb[plain], ne[plain]] = out_child[t[plain], k[plain], 0]
        self.NE[nb[plain], ne[plain]] = out_edge[t[plain], k[plain], 0]

        self.check_cancel()
        if self.flips:
            flip_unmeasured(self, child_ids, same_parent=not self.free)
        self.measure(child_ids)
        dead = np.zeros(self.n_tri, bool)
        dead[ids[splitting]] = True
        self.live = np.concatenate([self.live[~dead[self.live]], child_ids])
        return np.unique(np.concatenate([ids[~splitting], nb[plain], child_ids])), child_ids

    def snapshot(self, tol, met, passes, created):
        live = self.live
        unsummed = live[self.cnt[live] < 0]  # large triangles ending the level need their sums
        if len(unsummed):
            self.measure(unsummed, full=True)
        self.slots(live)
        N = self.N[live]
        return {
            "tolerance": tol, "met": met, "passes": passes, "created": created,
            "V": self.V[live], "parent": self.anc[live], "code": self.code[live],
            "N": np.where(N >= 0, self.slot[np.maximum(N, 0)], -1).astype(np.int32),
            "max_error": np.maximum(row_max(self.err[live]), 0.0),
            # Sums and a flag, not per-triangle values: levels wait here until the last one is done.
            "sse": float(self.sse[live].sum()), "cnt": int(self.cnt[live].sum()), "valid": self.nvalid[live] > 0,
        }
