# SPDX-License-Identifier: GPL-2.0-or-later
"""The rasteriser against brute force: every post of a closed triangle, once, and no other."""
import numpy as np
from hypothesis import given, strategies as st

from core.engine.geometry import orient
from core.engine.raster_stats import rasterise

coordinate = st.integers(0, 3000)


@given(st.lists(st.tuples(coordinate, coordinate, coordinate, coordinate, coordinate, coordinate),
                min_size=1, max_size=6), st.integers(0, 40), st.booleans())
def test_rasterise_finds_exactly_the_posts_of_each_closed_triangle(corners, reach, vertices):
    R, C = [], []
    for r0, c0, dr1, dc1, dr2, dc2 in corners:
        # Small offsets keep the brute force cheap; the large origin exercises the float crossings.
        r = np.array([r0, r0 + dr1 % (reach + 1), r0 + dr2 % (reach + 1) - reach // 2])
        c = np.array([c0, c0 + dc1 % (reach + 1) - reach // 2, c0 + dc2 % (reach + 1)])
        area = orient(r[0], c[0], r[1], c[1], r[2], c[2])
        if area == 0:
            continue
        if area < 0:
            r, c = r[[0, 2, 1]], c[[0, 2, 1]]
        R.append(r)
        C.append(c)
    if not R:
        return
    R, C = np.array(R, np.int64), np.array(C, np.int64)
    t, row, col = rasterise(R, C, vertices=vertices)
    assert (np.diff(t) >= 0).all(), "posts not grouped by triangle"
    for i in range(len(R)):
        mine = t == i
        got = list(zip(row[mine].tolist(), col[mine].tolist()))
        assert got == sorted(got), "posts of a triangle not in raster order"
        rr, cc = np.mgrid[R[i].min():R[i].max() + 1, C[i].min():C[i].max() + 1]
        inside = np.ones(rr.shape, bool)
        for k in range(3):
            j = (k + 1) % 3
            inside &= orient(R[i, k], C[i, k], R[i, j], C[i, j], rr, cc) >= 0
        expected = set(zip(rr[inside].tolist(), cc[inside].tolist()))
        if not vertices:
            expected -= set(zip(R[i].tolist(), C[i].tolist()))
        assert len(got) == len(set(got)) and set(got) == expected
