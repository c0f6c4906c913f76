# SPDX-License-Identifier: GPL-2.0-or-later
"""Seams between tiles: the vertices two neighbouring tiles share on their common border.

A TIN edge along a border interpolates linearly between its two ends, so a border's
vertices for a level follow from its own height profile: a 1-D refinement to the
level's tolerance, started from the level above's vertices (nested). Both tiles are
given them before they are refined; inside a tile a seam edge never splits, bends or
flips (its failing posts beside it are taken as centres instead), so both sides end
with exactly these vertices and the union of the tiles' levels is one conforming TIN.
"""
import numpy as np

from .. import hierarchy as H
from ..engine.geometry import orient

# The 1-D refinement stops a hair under the tolerance: the tile's engine interpolates a post
# on an edge with other roundings, and must find it within the tolerance too.
_MARGIN = 1e-9
SIDES = ("top", "bottom", "left", "right")


def refine_profile(z, valid, forced, heights, tolerances):
    """First level (1-based) at which each post of a border profile is a vertex, 0 for none.

    z, valid: (n,) the profile; forced: posts that are vertices from level 1 (both ends among
    them); heights: (n,) the vertices' heights (z, or a filled height at nodata)."""
    n = len(z)
    level = np.zeros(n, np.int16)
    level[forced] = 1
    at = np.arange(n)
    zz = np.where(valid, z, 0.0)
    for k, tol in enumerate(tolerances, 1):
        limit = tol - _MARGIN * max(1.0, abs(tol))
        while True:
            vertex = np.flatnonzero(level > 0)
            right = np.searchsorted(vertex, at, side="right").clip(1, len(vertex) - 1)
            a, b = vertex[right - 1], vertex[right]
            t = (at - a) / np.maximum(b - a, 1)
            surface = heights[a] + (heights[b] - heights[a]) * t
            error = np.where(valid & (level == 0), np.abs(zz - surface), -1.0)
            # The worst post of each segment between two vertices (the first of equals).
            segment = right - 1
            order = np.lexsort((at, -error, segment))
            first = order[np.r_[True, segment[order][1:] != segment[order][:-1]]]
            new = first[error[first] > limit]
            if not len(new):
                break
            level[new] = k
            heights[new] = z[new]
    return level


class TileSeams:
    """What a tile's engine keeps on its seams: per side (top, bottom, left, right) the level
    at which each post along it becomes a vertex (0: never), or None for a side on the DEM's
    own border, which stays free; the heights of seam vertices on nodata posts (flat post ->
    height); and the start: its cell corners' rows and columns (lines) and the cell size."""

    def __init__(self, rows, cols, sides, fixed_heights=None, lines=None, cell=0):
        self.rows, self.cols = rows, cols
        self.lines = lines or (np.array([0, rows - 1]), np.array([0, cols - 1]))
        self.cell = cell
        self.sides = {name: None if sides.get(name) is None else np.asarray(sides[name], np.int16)
                      for name in SIDES}
        for name, n in zip(SIDES, (cols, cols, rows, rows)):
            if self.sides[name] is not None and len(self.sides[name]) != n:
                raise ValueError(f"seam {name}: expected {n} posts, got {len(self.sides[name])}")
        self.fixed = dict(fixed_heights or {})  # flat post -> height
        self.sums = []  # per level: squared errors and posts counted, the seams owned once

    # -- which edges are seams -----------------------------------------------------------
    def on_seam(self, R, C):
        """(m, 3) bool: edge k (v_k -> v_k+1) of each triangle lies along a seam."""
        seam = np.zeros(R.shape, bool)
        for name, line, _, across in self._lines(R, C):
            if self.sides[name] is not None:
                seam |= (across == line) & (np.roll(across, -1, 1) == line)
        return seam

    def _lines(self, R, C):
        """Per side: its name, its line, the corners' coordinate along it and across it."""
        return (("top", 0, C, R), ("bottom", self.rows - 1, C, R),
                ("left", 0, R, C), ("right", self.cols - 1, R, C))

    def fix_heights(self, posts, z):
        """The shared heights of seam vertices on nodata posts (both tiles fill them alike)."""
        for i, post in enumerate(posts.tolist()):
            if post in self.fixed:
                z[i] = self.fixed[post]

    # -- a level's seam vertices -----------------------------------------------------------
    def insert(self, mesh, level):
        """Give the live triangulation the seam vertices of `level` (1-based): each triangle
        with seam posts inside a border edge becomes a fan over them. Returns the new triangles."""
        made = []
        for _ in range(3):  # a triangle has at most two border edges: one per round
            ids = self._insert_round(mesh, level)
            if not len(ids):
                break
            made.append(ids)
        if not made:
            return np.zeros(0, np.int64)
        made = np.concatenate(made)
        made = made[np.isin(made, mesh.live)]
        mesh.measure(made)
        return made

    def _pending(self, level):
        """Per side: running count of the posts that are vertices by `level`."""
        return {name: None if s is None else np.r_[0, np.cumsum((s > 0) & (s <= level))]
                for name, s in self.sides.items()}

    def _insert_round(self, mesh, level):
        live = mesh.live
        on_border = live[(mesh.N[live] < 0).any(axis=1)]
        V = mesh.V[on_border]
        R, C = mesh.pr[V], mesh.pc[V]
        border = mesh.N[on_border] < 0
        count = np.zeros(border.shape, np.int64)
        prefix = self._pending(level)
        for name, line, along, across in self._lines(R, C):
            if prefix[name] is None:
                continue
            a1 = np.roll(along, -1, 1)
            here = border & (across == line) & (np.roll(across, -1, 1) == line)
            lo, hi = np.minimum(along, a1), np.maximum(along, a1)
            count = np.where(here, prefix[name][np.maximum(hi, 1)] - prefix[name][lo + 1], count)
        t_all, k_all = np.nonzero(count > 0)
        if not len(t_all):
            return np.zeros(0, np.int64)
        first = np.r_[True, t_all[1:] != t_all[:-1]]  # one edge per triangle and round
        t, k = t_all[first], k_all[first]
        tri = on_border[t]
        n_new = count[t, k]
        # The posts strictly inside each edge, from its start to its end.
        rows, cols = [], []
        for i in range(len(t)):
            r0, c0, r1, c1 = R[t[i], k[i]], C[t[i], k[i]], R[t[i], (k[i] + 1) % 3], C[t[i], (k[i] + 1) % 3]
            horizontal = r0 == r1
            side = self.sides[("top" if r0 == 0 else "bottom") if horizontal else ("left" if c0 == 0 else "right")]
            start, end = (c0, c1) if horizontal else (r0, r1)
            step = 1 if end > start else -1
            along = np.arange(start + step, end, step)
            along = along[(side[along] > 0) & (side[along] <= level)]
            rows.append(np.full(len(along), r0) if horizontal else along)
            cols.append(along if horizontal else np.full(len(along), c0))
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        g = mesh.grid
        post = rows * g.cols + cols
        z = g.z[post].copy()
        filled = ~g.valid[post]
        if filled.any():  # only the start's vertices can be nodata; the refinement picks valid posts
            self.fix_heights(post, z)
        new_points = mesh.add_points(rows, cols, z, filled)

        # Fan i of an edge a -> b with inner posts s_1..s_m and opposite corner c: (s_i, s_i+1, c).
        n_fan = n_new + 1
        ids = mesh.add_triangles(int(n_fan.sum()))
        start = np.cumsum(n_fan) - n_fan
        fan = np.arange(len(ids)) - np.repeat(start, n_fan)
        which = np.repeat(np.arange(len(t)), n_fan)
        a = mesh.V[tri, k].astype(np.int64)
        b = mesh.V[tri, (k + 1) % 3].astype(np.int64)
        c = mesh.V[tri, (k + 2) % 3].astype(np.int64)
        point_start = np.cumsum(n_new) - n_new
        chain_at = lambda j: np.where(j == 0, a[which], np.where(  # noqa: E731
            j == n_fan[which], b[which], new_points[np.minimum(point_start[which] + j - 1, len(new_points) - 1)]))
        mesh.V[ids, 0] = chain_at(fan)
        mesh.V[ids, 1] = chain_at(fan + 1)
        mesh.V[ids, 2] = c[which]
        mesh.anc[ids] = mesh.anc[tri][which]
        mesh.code[ids] = H.EDGE
        last = fan == n_fan[which] - 1
        mesh.N[ids, 0], mesh.NE[ids, 0] = -1, 0
        mesh.N[ids[~last], 1], mesh.NE[ids[~last], 1] = ids[~last] + 1, 2
        mesh.N[ids[fan > 0], 2], mesh.NE[ids[fan > 0], 2] = ids[fan > 0] - 1, 1
        # What each replaced triangle's two other edges became (a neighbour replaced in the same
        # round is linked to its own fan, not to the triangle it was).
        became = np.full((len(t), 3, 2), -1, np.int64)
        outer = [(1, (k + 1) % 3, last), (2, (k + 2) % 3, fan == 0)]
        for edge_here, edge_old, sel in outer:
            became[which[sel], edge_old[which[sel]]] = np.stack([ids[sel], np.full(sel.sum(), edge_here)], 1)
        mesh.slots(tri)
        for edge_here, edge_old, sel in outer:
            old_t, old_k = tri[which[sel]], edge_old[which[sel]]
            nb, ne = mesh.N[old_t, old_k].astype(np.int64), mesh.NE[old_t, old_k].astype(np.int64)
            j = mesh.position_in(tri, nb)
            again = j >= 0
            nb_new = np.where(again, became[np.maximum(j, 0), ne, 0], nb)
            ne_new = np.where(again, became[np.maximum(j, 0), ne, 1], ne)
            mesh.N[ids[sel], edge_here], mesh.NE[ids[sel], edge_here] = nb_new, ne_new
            keep = (nb >= 0) & ~again
            mesh.N[nb[keep], ne[keep]] = ids[sel][keep]
            mesh.NE[nb[keep], ne[keep]] = edge_here
        R3, C3 = mesh.pr[mesh.V[ids]], mesh.pc[mesh.V[ids]]
        if (orient(R3[:, 0], C3[:, 0], R3[:, 1], C3[:, 1], R3[:, 2], C3[:, 2]) <= 0).any():
            raise RuntimeError("internal error: a seam fan turned a triangle over")
        dead = np.zeros(mesh.n_tri, bool)
        dead[tri] = True
        mesh.live = np.concatenate([live[~dead[live]], ids])
        return ids
