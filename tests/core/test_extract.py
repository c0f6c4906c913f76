# SPDX-License-Identifier: GPL-2.0-or-later
"""Extracted TINs on real DEMs: a level as it is, and mixed resolution by area, crack-free and within
each area's tolerance at every valid post (the independent checker of tests/invariants.py)."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from shapely.affinity import rotate
from shapely.geometry import MultiPolygon, Point, Polygon, box
from shapely.vectorized import contains, touches

from core import Cancelled, InputError
from core.tools.extract import extract_tin, level_for

from invariants import check_tin


def in_map(stored, geometry):
    """A geometry drawn in post units (x = col, y = row) moved onto the map."""
    from shapely.ops import transform

    return transform(lambda c, r, z=None: stored.to_map(r, c), geometry)


def tolerance_at_posts(stored, areas, outside):
    """The tolerance each post must meet: the smallest of the areas holding it (its border included)."""
    rows, cols = stored.hierarchy.shape
    r, c = np.mgrid[0:rows, 0:cols]
    x, y = stored.to_map(r, c)
    tolerance = np.full((rows, cols), float(outside))
    for polygon, wanted in areas:
        held = contains(polygon, x, y) | touches(polygon, x, y)
        tolerance[held] = np.minimum(tolerance[held], wanted)
    return tolerance


def checked(stored, dem, areas, outside=None):
    tin = extract_tin(stored, areas=areas, outside=outside)
    h = stored.hierarchy
    outside_tolerance = h.levels[0].tolerance if outside is None else outside
    check_tin(h.point_row, h.point_col, h.point_z, tin.triangles, dem.z, dem.valid,
              tolerance_at_posts(stored, areas, outside_tolerance))
    # Every triangle is the hierarchy's own, as it is there.
    for k in range(1, stored.n_levels + 1):
        mine = tin.level == k
        index = tin.tri_id[mine] - stored.first_id(k)
        assert (tin.index[mine] == index).all()
        assert (tin.triangles[mine] == h.levels[k - 1].triangles[index]).all()
        assert (tin.max_error[mine] == h.levels[k - 1].max_error[index]).all()
    return tin


AREAS = {  # in post units: (geometry, tolerance)
    "box": [(box(60, 50, 160, 140), 10.0)],
    "nested and overlapping": [(box(20, 20, 200, 180), 40.0), (box(70, 60, 140, 130), 20.0),
                               (Point(110, 100).buffer(25), 10.0)],
    "thin diagonal strip": [(rotate(box(0, 95, 300, 105), 30, origin=(150, 100)), 10.0)],
    "concave, across the border": [(Polygon([(-20, -20), (120, -20), (120, 40), (40, 40), (40, 150), (-20, 150)]),
                                    20.0)],
    "two parts, between the levels' tolerances": [(MultiPolygon([box(10, 10, 50, 60), box(150, 120, 190, 190)]),
                                                   15.0)],
}


@pytest.mark.parametrize("crop", ["alps", "titicaca", "helens"])
@pytest.mark.parametrize("shape", AREAS)
def test_by_area_is_crack_free_and_within_each_area_tolerance(stored, crop, shape):
    dem, s = stored(crop)
    areas = [(in_map(s, polygon), tolerance) for polygon, tolerance in AREAS[shape]]
    tin = checked(s, dem, areas)
    # The areas did ask for more: the TIN mixes levels, and it is coarser than the finest level.
    assert len(np.unique(tin.level)) > 1
    assert len(tin.level) < s.hierarchy.levels[-1].n_triangles


@pytest.mark.parametrize("crop", ["alps", "helens"])
def test_the_outside_tolerance_sets_the_level_elsewhere(stored, crop):
    dem, s = stored(crop)
    areas = [(in_map(s, box(60, 50, 160, 140)), 10.0)]
    tin = checked(s, dem, areas, outside=40.0)
    assert tin.level.min() == 2  # the 40 m level outside, nothing coarser
    assert (tin.level == 4).any()


@pytest.mark.parametrize("tolerance, level", [(20.0, 3), (35.0, 3), (40.0, 2), (10.0, 4)])
def test_each_area_gets_the_coarsest_level_within_its_tolerance(stored, tolerance, level):
    dem, s = stored("alps")
    h = s.hierarchy
    # Refining for the cracks only goes outwards, into coarser areas: inside the area the level is its own.
    tin = checked(s, dem, [(in_map(s, box(60, 50, 200, 180)), tolerance)])
    R, C = (h.point_row[tin.triangles].mean(axis=1), h.point_col[tin.triangles].mean(axis=1))
    assert set(tin.level[(C > 60) & (C < 200) & (R > 50) & (R < 180)].tolist()) == {level}
    assert tin.level.max() == level and tin.level.min() == 1
    # The same tolerance everywhere gives that level exactly.
    everywhere = [(in_map(s, box(-1, -1, 400, 400)), tolerance)]
    assert (extract_tin(s, areas=everywhere).tri_id == extract_tin(s, level=level).tri_id).all()


def test_the_level_for_a_tolerance(stored):
    h = stored("alps")[1].hierarchy
    assert [level_for(h, t) for t in (10, 19.9, 20, 79.9, 80, 1e9)] == [4, 4, 3, 2, 1, 1]


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_a_level_comes_out_unchanged(stored, k):
    _, s = stored("alps")
    level = s.hierarchy.levels[k - 1]
    tin = extract_tin(s, level=k)
    assert (tin.level == k).all()
    assert (tin.tri_id == s.first_id(k) + np.arange(level.n_triangles)).all()
    assert (tin.triangles == level.triangles).all() and (tin.max_error == level.max_error).all()


@settings(max_examples=25)
@given(crop=st.sampled_from(["alps", "titicaca"]),
       boxes=st.lists(st.tuples(st.integers(-30, 280), st.integers(-30, 280), st.integers(2, 160),
                                st.integers(2, 160), st.integers(0, 90), st.sampled_from([10, 12.5, 20, 30, 40, 80])),
                      min_size=1, max_size=4),
       outside=st.sampled_from([None, 40.0, 80.0, 500.0]))
def test_random_areas_are_crack_free(stored, crop, boxes, outside):
    dem, s = stored(crop)
    areas = [(in_map(s, rotate(box(c, r, c + w, r + h), angle, origin="centroid")), tolerance)
             for c, r, w, h, angle, tolerance in boxes]
    checked(s, dem, areas, outside)


@pytest.mark.parametrize("areas, outside, message", [
    ([("square", 5.0)], None, "area 1: its tolerance 5 is finer than the finest level: level 4 has tolerance 10"),
    ([("square", 20.0)], 9.0, "the outside tolerance 9 is finer than the finest level: level 4 has tolerance 10"),
    ([("square", float("nan"))], None, "area 1: its tolerance: expected a number, got nan"),
    ([("point", 20.0)], None, "area 1: expected a polygon, got Point"),
    ([], None, "areas: expected at least one polygon with its tolerance, got none"),
])
def test_bad_areas_are_named(stored, areas, outside, message):
    _, s = stored("alps")
    shapes = {"square": in_map(s, box(10, 10, 50, 50)), "point": in_map(s, Point(5, 5))}
    with pytest.raises(InputError) as error:
        extract_tin(s, areas=[(shapes[name], t) for name, t in areas], outside=outside)
    assert message in str(error.value)


@pytest.mark.parametrize("level", [0.5, 5, -1, True])
def test_a_level_out_of_range_is_named(stored, level):
    _, s = stored("alps")
    with pytest.raises(InputError, match=r"level: expected a level from 1 \(coarsest\) to 4 \(finest\)"):
        extract_tin(s, level=level)


def test_cancel_stops_the_extraction(stored):
    _, s = stored("alps")
    with pytest.raises(Cancelled):
        extract_tin(s, areas=[(in_map(s, box(60, 50, 160, 140)), 10.0)], is_cancelled=lambda: True)
