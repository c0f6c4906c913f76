# SPDX-License-Identifier: GPL-2.0-or-later
"""Random terrain cannot break the core's guarantees (hypothesis; profiles in tests/conftest.py)."""
import numpy as np
from hypothesis import assume, given, strategies as st

from core import InputError, build_hierarchy
from invariants import check_hierarchy

KINDS = ("smooth", "noisy", "integer", "terraced", "cliff", "constant", "spikes")
MASKS = ("none", "sparse", "blob", "border", "most")


def terrain(kind, rows, cols, rng):
    r, c = np.mgrid[0:rows, 0:cols].astype(np.float64)
    smooth = sum(rng.uniform(5, 80) * np.sin(rng.uniform(0.02, 0.5) * r + rng.uniform(0.02, 0.5) * c
                                             + rng.uniform(0, 6)) for _ in range(3))
    if kind == "smooth":
        return smooth + 500
    if kind == "noisy":
        return smooth + rng.normal(0, rng.uniform(1, 40), (rows, cols))
    if kind == "integer":
        return np.round(smooth + rng.normal(0, 5, (rows, cols)))
    if kind == "terraced":  # many equal values: ties everywhere
        return np.floor(smooth / rng.uniform(5, 30)) * 10
    if kind == "cliff":
        a, b = rng.uniform(-1, 1, 2)
        return smooth + np.where(a * (r - rows / 2) + b * (c - cols / 2) > 0, rng.uniform(50, 500), 0)
    if kind == "constant":
        return np.full((rows, cols), rng.uniform(-100, 4000))
    z = np.zeros((rows, cols))  # spikes: isolated peaks and pits on a plane
    n = max(1, rows * cols // 20)
    z[rng.integers(0, rows, n), rng.integers(0, cols, n)] = rng.choice([-300.0, 300.0], n)
    return z + 0.5 * r - 0.25 * c


def nodata(kind, rows, cols, rng):
    valid = np.ones((rows, cols), bool)
    if kind == "sparse":
        valid = rng.random((rows, cols)) > 0.1
    elif kind == "blob":
        r, c = np.mgrid[0:rows, 0:cols]
        cr, cc, radius = rng.uniform(0, rows), rng.uniform(0, cols), rng.uniform(1, max(rows, cols) / 2)
        valid = (r - cr) ** 2 + (c - cc) ** 2 > radius ** 2
    elif kind == "border":  # skewed nodata edges, like a USGS quad
        r, c = np.mgrid[0:rows, 0:cols]
        valid = (r + 0.3 * c > rng.uniform(0, rows / 2)) & (c - 0.2 * r < cols - rng.uniform(0, cols / 3))
    elif kind == "most":
        valid = rng.random((rows, cols)) > 0.85
    if not valid.any():
        valid[rng.integers(rows), rng.integers(cols)] = True
    return valid


@st.composite
def cases(draw):
    rows = draw(st.integers(2, 60))
    cols = draw(st.integers(2, 60))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    kind = draw(st.sampled_from(KINDS))
    mask = draw(st.sampled_from(MASKS))
    rng = np.random.default_rng(seed)
    z = terrain(kind, rows, cols, rng)
    valid = nodata(mask, rows, cols, rng)
    dx = draw(st.sampled_from([1.0, 30.0, 65.6, 92.6]))
    dy = draw(st.sampled_from([1.0, 30.0, 92.6]))
    n_levels = draw(st.integers(1, 4))
    tolerances = sorted(draw(st.lists(st.floats(0.05, 300), min_size=n_levels, max_size=n_levels, unique=True)),
                        reverse=True)
    options = draw(st.fixed_dictionaries({
        "method": st.sampled_from(["adaptive", "defloriani"]),
        "significance": st.sampled_from(["tolerance", "percent"]),
        "percent": st.sampled_from([75.0, 50.0, 100.0, 10.0]),
        "centre": st.sampled_from(["edge", "usual"]),
        "max_triangles": st.sampled_from([0, 0, 0, 8, 50]),
        "start": st.sampled_from(["grid", "rectangle"]),
        "cell": st.sampled_from([0, 0, 2, 3, 5, 8, 13]),
        "flips": st.booleans(),
        "guard": st.booleans(),
        "worst_first": st.booleans(),
    }))
    return z, valid, (dx, dy), tolerances, options


@given(cases())
def test_random_terrain_keeps_every_guarantee(case):
    z, valid, spacing, tolerances, options = case
    try:
        h = build_hierarchy(z, valid, spacing, tolerances, **options)
    except InputError as e:  # a cap below the start's triangle count is refused, rightly
        assume("the start has" not in str(e))
        raise
    check_hierarchy(h, z, valid, overlap_with_shapely=True)
    again = build_hierarchy(z, valid, spacing, tolerances, **options)
    for a, b in zip(h.levels, again.levels):
        assert a.triangles.tobytes() == b.triangles.tobytes() and a.max_error.tobytes() == b.max_error.tobytes()
    if not options["max_triangles"]:
        assert all(level.met for level in h.levels)
    errors = [level.error for level in h.levels]
    assert errors == sorted(errors, reverse=True), "a capped level worse than the level above"
