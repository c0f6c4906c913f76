# SPDX-License-Identifier: GPL-2.0-or-later
"""One Options record for the engine: its defaults, its checks, and the command line made from it."""
import dataclasses

import pytest

from core import InputError, Options
from core.__main__ import parser
from core.options import PAPER, option_fields

# The command line's flags before Options existed (issue 29): they keep working.
CLI_FLAGS = {"-h", "--help", "--tolerances", "--band", "--method", "--significance", "--percent", "--centre",
             "--max-triangles", "--start", "--cell", "--no-flips", "--no-guard", "--no-worst-first", "--paper",
             "--tile-size", "--workers", "--scheduler", "-q", "--quiet"}
# The plugin's parameter names for them (aht_qgis/hierarchicaltin.py).
QGIS_NAMES = {"method": "METHOD", "significance": "SIGNIFICANCE", "percent": "PERCENT", "centre": "CENTER",
              "max_triangles": "MAX_TRIANGLES", "start": "START", "cell": "CELL", "flips": "FLIPS", "guard": "GUARD",
              "worst_first": "WORST_FIRST"}


def test_the_command_line_keeps_its_flags():
    assert {s for action in parser()._actions for s in action.option_strings} == CLI_FLAGS


def test_every_option_has_its_names_and_the_plugin_keeps_its_parameter_names():
    assert {f.name: f.metadata["qgis"] for f in option_fields()} == QGIS_NAMES
    for f in option_fields():
        assert f.metadata["cli"].startswith("--") and f.metadata["label"] and f.metadata["help"]
        assert len(f.metadata["labels"]) == len(f.metadata["choices"])


def test_defaults_are_the_engines_and_the_record_is_frozen():
    o = Options()
    assert (o.method, o.significance, o.percent, o.centre, o.max_triangles, o.start, o.cell, o.flips, o.guard,
            o.worst_first) == ("adaptive", "tolerance", 75.0, "edge", (0,), "grid", 0, True, True, True)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.flips = False
    assert Options(**PAPER) == Options(start="rectangle", flips=False, guard=False, worst_first=False)


def test_values_are_normalised_once():
    o = Options(percent=60, max_triangles="300, 1000,3000")
    assert o.percent == 60.0 and isinstance(o.percent, float)
    assert o.max_triangles == (300, 1000, 3000) and o.caps(3) == (300, 1000, 3000)
    assert Options(max_triangles=500).caps(4) == (500,) * 4


@pytest.mark.parametrize("values, message", [
    (dict(method="delaunay"), r"method: expected one of \('adaptive', 'defloriani'\), got 'delaunay'"),
    (dict(significance="always"), "significance: expected one of"),
    (dict(centre="middle"), "centre: expected one of"),
    (dict(start="hexagons"), "start: expected one of"),
    (dict(percent=0), r"percent: expected a number in \(0, 100\], got 0"),
    (dict(percent="abc"), r"percent: expected a number in \(0, 100\], got 'abc'"),
    (dict(percent=100.5), "percent: expected a number"),
    (dict(cell=1), "cell: expected 0"),
    (dict(cell=2.5), "cell: expected 0"),
    (dict(cell=True), "cell: expected 0"),
    (dict(flips="yes"), "flips: expected True or False, got 'yes'"),
    (dict(guard=1), "guard: expected True or False"),
    (dict(max_triangles="300,200"), "max_triangles: expected caps that do not decrease"),
    (dict(max_triangles=-1), "max_triangles: expected whole numbers"),
    (dict(max_triangles=2 ** 31), "max_triangles: expected whole numbers"),
])
def test_bad_values_are_refused_naming_the_option(values, message):
    with pytest.raises(InputError, match=message):
        Options(**values)


def test_caps_must_fit_the_levels():
    with pytest.raises(InputError, match=r"one per level \(4\), got 3"):
        Options(max_triangles="300,1000,3000").caps(4)
