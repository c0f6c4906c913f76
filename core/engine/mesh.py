# SPDX-License-Identifier: GPL-2.0-or-later
"""The triangulation being refined, as flat arrays, and one level's split passes.

A pass handles its failing triangles at once: region errors -> significant split
points (shared across edges) and patterns of the paper's Figure 2 (planning) ->
children -> neighbours -> the children's region errors (raster_stats) -> flips
(flips). Under a cap, capped.Budget takes over the level's last passes.
"""
from dataclasses import dataclass

import numpy as np

from . import capped
from . import compiled
from . import guard
from .. import hierarchy as H
from . import planning
from . import schedule
from ..errors import Cancelled, InputError
from .flips import flip, flip_unmeasured
from .geometry import orient
from .patterns import CENTRE, EDGE_CENTRE, LINKS, N_CHILDREN, NONE, SPLIT_CODE, TEMPLATES, KERNEL_TABLES, row_max
from .raster_stats import triangle_stats


@dataclass(frozen=True)
class Regions:
    """The four region errors of the triangles of a pass, row by row (Mesh.region_errors)."""
    interior: np.ndarray  # (m,) the interior's error and its post (flat index, -1: none)
    IA: np.ndarray
    E: np.ndarray  # (m, 3) each edge's error over both its sides, and its post
    EA: np.ndarray
    emax: np.ndarray  # (m,) the largest of the four
    nb: np.ndarray  # (m, 3) the triangle across each edge (-1: the border) and its edge there
    ne: np.ndarray


class Mesh:
    """Triangles as flat arrays; `live` lists the ids of the current triangulation.

    options: the run's options.Options; flips: Delaunay flips inside each parent after every
    pass (flips.py). The adaptive method also takes guard (thin triangles bisected, guard.py)
    and worst_first (schedule.py). seams: a tile's seams.TileSeams, whose edges stay whole.
    fill_heights(grid, posts): heights for start vertices on nodata posts."""

    def __init__(self, grid, options, is_cancelled=None, seams=None, fill_heights=None):
        self.grid = grid
        self.seams = seams
        self.fill_heights = fill_heights
        self.defloriani = options.method == "defloriani"
        self.flips = options.flips
        self.guard = options.guard and not self.defloriani
        self.worst_first = options.worst_first and not self.defloriani
        self.levels_done = 0
        self.percent = options.significance == "percent"
        self.fraction = options.percent / 100.0
        self.centre_edge_rule = options.centre == "edge" and not self.defloriani
        self.is_cancelled = is_cancelled or (lambda: False)
        self.n_points = self.n_tri = 0
        # The per-point and per-triangle arrays (_grow_points, _fields), over-allocated.
        self.pr = np.zeros(0, np.int64)
        self.V = np.zeros((0, 3), np.int32)
        self._grow_points(64)
        self._grow_triangles(64)
        self.slot = np.zeros(0, np.int32)
        self.live = np.zeros(0, np.int64)
        self.initial_kept = 0  # the start's triangles holding a valid post
        # Corners of the level's parents (begin_level): planning keeps bent edges within one spacing of them.
        self.start_R = np.zeros((0, 3), np.int32)
        self.start_C = np.zeros((0, 3), np.int32)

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
        kernels = compiled.kernels()
        if kernels is not None:  # every field, in _fields()'s order: one more would not match its arguments
            kernels.compact(live.astype(np.int64), new_id, *(getattr(self, name) for name, *_ in self._fields()))
        else:
            for name, *_ in self._fields():
                a = getattr(self, name)
                a[:len(live)] = a[live]
            n = self.N[:len(live)]
            n[...] = np.where(n >= 0, new_id[np.maximum(n, 0)], -1)
        self.n_tri = len(live)
        self.live = np.arange(len(live))
        return new_id

    def union(self, *ids):
        """np.unique of the triangle ids in the arrays `ids` (each below n_tri): from a mask over the
        slots where the ids are many, which costs less than sorting them (half as much at 25,000 in 1 M)."""
        if sum(len(a) for a in ids) * 64 < self.n_tri:
            return np.unique(np.concatenate(ids))
        mask = np.zeros(self.n_tri, bool)
        for a in ids:
            mask[a] = True
        return np.flatnonzero(mask)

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
            if self.fill_heights is None:
                raise InputError("the start has vertices on nodata posts: expected fill_heights, a callable "
                                 "giving them heights (core.dem.filled_heights)")
            z[filled] = self.fill_heights(g, post[filled])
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
        """Twice the area of the triangles `ids`, summed: the progress bar's measure of the work left."""
        kernels = compiled.kernels()
        if kernels is not None:
            return kernels.twice_area(np.asarray(ids, np.int64), self.V, self.pr, self.pc)
        V = self.V[ids]
        R, C = self.pr[V], self.pc[V]
        return int(orient(R[:, 0], C[:, 0], R[:, 1], C[:, 1], R[:, 2], C[:, 2]).sum())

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
        budget = capped.Budget(self, cap) if cap else None  # takes over the level's last passes
        passes = created = 0
        candidates = self.live
        failing0 = None
        done = 0.0
        while True:
            self.check_cancel()
            if budget is not None:
                budget.keep((passes, created))
            candidates = self.failing(candidates, tol)
            area = self.twice_area(candidates)
            failing0 = failing0 or max(area, 1)
            done = max(done, 1.0 - area / failing0)
            progress(done)
            if len(candidates) == 0:
                break
            waiting = candidates[:0]
            if self.worst_first:  # the others wait, and need no plan
                first = schedule.worst_first(self, candidates, self.region_errors(candidates))
                candidates, waiting = candidates[first], candidates[~first]
            allowed = None
            if self.guard:  # a thin triangle's longest edge may split the triangle across it
                extra = np.setdiff1d(guard.neighbours(self, candidates), candidates)
                if self.worst_first:  # they split only there
                    allowed = ~np.isin(np.union1d(candidates, extra), extra)
                candidates = np.union1d(candidates, extra)
                waiting = np.setdiff1d(waiting, extra)  # in the pass now: apply() returns them
            regions = self.region_errors(candidates)
            plan = planning.plan(self, candidates, regions, tol, allowed)
            self.check_cancel()
            if budget is not None and budget.caps(plan):
                counts = budget.capped_pass(candidates, regions, tol, allowed, (passes, created))
                if counts is None:  # not one more split fits under the cap
                    break
                passes, created = counts
                candidates = self.live  # capped passes go on while the cap leaves room
                continue
            candidates, children = self.apply(plan)
            candidates = self.union(candidates, waiting)
            if self.flips:
                # Once capped the level stops while failing: then no flip may raise an error.
                changed = flip(self, children, tol, same_parent=not self.free, keep_failing=not cap)
                candidates = self.union(candidates, changed)
            passes += 1
            created += int(N_CHILDREN[plan.kind].sum())
            if self.n_tri > len(self.live) * 5 // 4 + 4096:  # intermediate triangles pile up
                new_id = self.compact()
                candidates = new_id[candidates]
        met = True
        if budget is not None:
            passes, created = budget.fall_back((passes, created))
            met = budget.met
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
        kernels = compiled.kernels()
        if kernels is not None:
            return ids[kernels.failing(ids.astype(np.int64), self.err, self.N, self.NE, tol)]
        err = self.err[ids]
        nb, ne = self.N[ids], self.NE[ids]
        e_nb = np.where(nb >= 0, self.err.ravel()[np.maximum(nb, 0).astype(np.int64) * 4 + 1 + ne], -1.0)
        return ids[np.maximum(row_max(err), row_max(e_nb)) > tol]

    def region_errors(self, ids):
        """The four region errors of each triangle; an edge's error is over both its sides."""
        kernels = compiled.kernels()
        if kernels is not None:
            return Regions(*kernels.region_errors(ids.astype(np.int64), self.err, self.arg, self.N, self.NE))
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
        return Regions(interior=err[:, 0], IA=arg[:, 0].astype(np.int64), E=E, EA=EA, emax=emax, nb=nb, ne=ne)

    # -- applying a pass ---------------------------------------------------------
    def apply(self, p):
        """Make the children planned (a planning.Plan), link and measure them; returns the next
        pass's candidates, and the children."""
        g = self.grid
        ids, kind, rot, sig = p.ids, p.kind, p.rot, p.sig
        splitting = kind != NONE
        self.slots(ids)
        m = len(ids)
        # New points: the split points of the split edges (one per edge) and the centres.
        et, ek = np.nonzero(sig & splitting[:, None])
        with_centre = (kind == CENTRE) | (kind == EDGE_CENTRE)
        posts = np.concatenate([p.EA[et, ek], p.centre_post[with_centre]])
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
        child_ids = self.add_triangles(int(n_children.sum()))
        base = child_ids[0] if len(child_ids) else 0
        kernels = compiled.kernels()
        if kernels is not None:
            plain_nb = kernels.link_children(ids.astype(np.int64), kind, rot, sig, EP, CP, self.V, self.N, self.NE,
                                             self.anc, self.code, self.slot, base, N_CHILDREN, SPLIT_CODE,
                                             *KERNEL_TABLES)
        else:
            plain_nb = self._link_children(ids, kind, rot, sig, EP, CP, base)

        self.check_cancel()
        if self.flips:
            flip_unmeasured(self, child_ids, same_parent=not self.free)
        self.measure(child_ids)
        dead = np.zeros(self.n_tri, bool)
        dead[ids[splitting]] = True
        self.live = np.concatenate([self.live[~dead[self.live]], child_ids])
        return self.union(ids[~splitting], plain_nb, child_ids), child_ids

    def _link_children(self, ids, kind, rot, sig, EP, CP, base):
        """The numpy path of kernels.link_children: the children's corners, ancestor, code and
        neighbours; returns the unsplit neighbours whose entries were updated."""
        splitting = kind != NONE
        m = len(ids)
        n_children = N_CHILDREN[kind]
        offset = np.cumsum(n_children) - n_children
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
        return nb[plain]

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
