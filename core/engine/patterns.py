# SPDX-License-Identifier: GPL-2.0-or-later
"""The five split patterns of the paper's Figure 2, as rotation templates, and their links."""
import numpy as np

from .. import hierarchy as H

# Pattern kinds. Children are triples of columns of [v0, v1, v2, p0, p1, p2, c]:
# v the corners, p_k the split point of edge v_k-v_k+1, c the centre point; the
# triangle is first rotated so that its split edges come first.
NONE, CENTRE, EDGE_CENTRE, EDGE, TWO_A, TWO_B, THREE = range(7)
TEMPLATES = {
    CENTRE: ((0, 1, 6), (1, 2, 6), (2, 0, 6)),
    EDGE_CENTRE: ((0, 3, 6), (3, 1, 6), (1, 2, 6), (2, 0, 6)),
    EDGE: ((0, 3, 2), (3, 1, 2)),
    TWO_A: ((3, 1, 4), (0, 3, 4), (0, 4, 2)),  # the quadrilateral cut along v0-p1
    TWO_B: ((3, 1, 4), (3, 4, 2), (0, 3, 2)),  # ... or along p0-v2
    THREE: ((0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5)),
}
SPLIT_CODE = np.array([H.INITIAL, H.CENTRE, H.EDGE_CENTRE, H.EDGE, H.TWO_EDGES, H.TWO_EDGES, H.THREE_EDGES], np.int8)
N_CHILDREN = np.array([0] + [len(TEMPLATES[k]) for k in range(1, 7)])


def _link_tables():
    """For each template, what lies across each child edge: a sibling's edge, or a
    piece of the parent's edge j (half 0: from v_j, or all of it; half 1: to v_j+1)."""
    outer = {(0, 1): (0, 0), (0, 3): (0, 0), (3, 1): (0, 1), (1, 2): (1, 0), (1, 4): (1, 0), (4, 2): (1, 1),
             (2, 0): (2, 0), (2, 5): (2, 0), (5, 0): (2, 1)}
    tables = {}
    for kind, tpl in TEMPLATES.items():
        edges = [((a, b), (b, d), (d, a)) for a, b, d in tpl]
        sib = np.full((len(tpl), 3, 2), -1)
        out = np.full((len(tpl), 3, 2), -1)
        for c, child in enumerate(edges):
            for e, (u, v) in enumerate(child):
                if (u, v) in outer:
                    out[c, e] = outer[(u, v)]
                else:
                    sib[c, e] = next((c2, e2) for c2, other in enumerate(edges) for e2, uv in enumerate(other)
                                     if uv == (v, u))
        tables[kind] = (sib, out)
    return tables


LINKS = _link_tables()


def row_max(a):
    """a.max(axis=1) for a few columns, column by column (numpy's short-axis max is ~5x slower)."""
    out = a[:, 0].copy()
    for j in range(1, a.shape[1]):
        np.maximum(out, a[:, j], out=out)
    return out


def row_count(flags):
    """flags.sum(axis=1) for an (n, 3) bool array, column by column."""
    return flags[:, 0].view(np.int8) + flags[:, 1].view(np.int8) + flags[:, 2].view(np.int8)


def kinds(sig, use_c):
    """Pattern of each triangle from its split edges and centre, and its rotation."""
    n_edges = row_count(sig)
    kind = np.select([n_edges == 3, n_edges == 2, (n_edges == 1) & use_c, n_edges == 1, use_c],
                     [THREE, TWO_A, EDGE_CENTRE, EDGE, CENTRE], NONE).astype(np.int8)
    # One edge: it comes first; two edges: the unsplit one comes last.
    rot = np.where(n_edges == 1, np.argmax(sig, axis=1),
                   np.where(n_edges == 2, (np.argmin(sig, axis=1) + 1) % 3, 0))
    return kind, rot


def children(XR, XC, kind):
    tpl = np.array(TEMPLATES[kind])
    return XR[:, tpl], XC[:, tpl]


def _padded_tables():
    """TEMPLATES and LINKS as arrays indexed by kind (rows beyond a kind's children -1), for the
    compiled kernels: (templates (7, 4, 3), siblings (7, 4, 3, 2), parent edges (7, 4, 3, 2))."""
    templates = np.full((7, 4, 3), -1, np.int64)
    sib = np.full((7, 4, 3, 2), -1, np.int64)
    out = np.full((7, 4, 3, 2), -1, np.int64)
    for kind, tpl in TEMPLATES.items():
        templates[kind, :len(tpl)] = tpl
        sib[kind, :len(tpl)], out[kind, :len(tpl)] = LINKS[kind]
    return templates, sib, out


KERNEL_TABLES = _padded_tables()
