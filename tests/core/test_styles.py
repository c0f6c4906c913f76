# SPDX-License-Identifier: GPL-2.0-or-later
"""The QGIS styles and field names stored in the GeoPackage (core/geopackage/styles.py): each level's
default draws the terrain, its error classes are a second, named style; aliases and the display
field; the class above the tolerance only on a capped level; the fields' descriptions in
gpkg_data_columns."""
import math
import sqlite3
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from core import write_geopackage
from core.geopackage import styles
from core.geopackage.styles import (ERRORS, LEVEL_FIELDS, POINT_FIELDS, TERRAIN, TERRAIN_OUTLINED, height_classes,
                                    level_style)

TEMPLATE = """<qgis styleCategories="Symbology"><renderer-v2 type="graduatedSymbol" attr="{attr}"><ranges>
<range lower="0" upper="1" symbol="0" label="x" render="true"/></ranges><symbols>
<symbol name="0" type="fill"><layer class="SimpleFill"><Option type="Map">
<Option name="color" type="QString" value="1,2,3,255"/>
<Option name="outline_width" type="QString" value="1"/>
<Option name="outline_width_unit" type="QString" value="RenderMetersInMapUnits"/></Option>
<prop k="color" v="1,2,3,255"/><prop k="outline_width" v="1"/></layer></symbol></symbols>
<colorramp type="gradient" name="[source]"><Option type="Map">
<Option name="color1" type="QString" value="0,0,0,255"/><Option name="color2" type="QString" value="200,100,0,255"/>
<Option name="stops" type="QString" value="0.5;100,100,100,255"/></Option></colorramp></renderer-v2></qgis>"""


def rows(path, sql):
    con = sqlite3.connect(path)
    try:
        return con.execute(sql).fetchall()
    finally:
        con.close()


@pytest.fixture
def written(make, tmp_path):
    """The 3-level grid (level 2 capped: `met` 0) written with the styles of resources/."""
    h = make.grid()
    path = tmp_path / "styled.gpkg"
    write_geopackage(path, h, make.dem(np.zeros(h.shape)))
    found = {}
    for table, name, qml, default in rows(str(path), "SELECT f_table_name, styleName, styleQML, useAsDefault "
                                                     "FROM layer_styles ORDER BY id"):
        found.setdefault(table, []).append((name, ET.fromstring(qml), default))
    return h, str(path), found


def renderer(root):
    return root.find("renderer-v2")


def test_each_level_has_the_terrain_as_default_and_the_error_classes_by_name(written):
    h, _, found = written
    for k in range(1, len(h.levels) + 1):
        assert [(name, default) for name, _, default in found[f"level_{k}"]] == [
            (f"level_{k} {TERRAIN}", 1), (f"level_{k} {TERRAIN_OUTLINED}", 0), (f"level_{k} {ERRORS}", 0)]
    assert [(name, default) for name, _, default in found["points"]] == [("points", 1)]


@pytest.mark.parametrize("outlined", [False, True])
def test_the_terrain_is_classed_by_height_in_round_steps_with_plain_fills(written, outlined):
    h, _, found = written
    z_min, z_max = h.point_z.min(), h.point_z.max()
    for k, level in enumerate(h.levels, 1):
        _, root, _ = found[f"level_{k}"][1 if outlined else 0]
        r = renderer(root)
        assert r.get("type") == "graduatedSymbol" and r.get("attr") == "z_max($geometry)"
        bounds = [(float(x.get("lower")), float(x.get("upper"))) for x in r.iter("range")]
        assert bounds[0][0] <= z_min and bounds[-1][1] >= z_max
        assert all(a[1] == b[0] for a, b in zip(bounds, bounds[1:]))
        assert {round(hi - lo, 9) for lo, hi in bounds} == {5.0}  # 0.25 .. 88.25 m: 18 classes of 5 m
        assert [x.get("label") for x in r.iter("range")][:2] == ["0 - 5 m", "5 - 10 m"]
        colours = [o.get("value") for o in r.iter("Option") if o.get("name") == "color"]
        assert len(colours) == len(bounds) and len(set(colours)) > len(bounds) // 2
        # No data-defined property (it is evaluated per triangle at every scale).
        assert not any(p.get("name") == "expression" for p in r.iter("Option"))
        # The outline, in metres on the ground: a fortieth of the level's mean triangle side.
        widths = {o.get("value") for o in r.iter("Option") if o.get("name") == "outline_width"}
        side = styles.triangle_sides(h)[k - 1]
        assert widths == {f"{side / 40:.3g}"}
        units = {o.get("value") for o in r.iter("Option") if o.get("name") == "outline_width_unit"}
        assert units == {"RenderMetersInMapUnits"}
        # The default draws no outline (its strokes cost a quarter more time at full extent).
        assert {o.get("value") for o in r.iter("Option") if o.get("name") == "outline_style"} == {
            "solid" if outlined else "no"}
        assert {p.get("v") for p in r.iter("prop") if p.get("k") == "outline_style"} == {
            "solid" if outlined else "no"}


def test_the_error_classes_show_the_capped_class_only_on_a_capped_level(written):
    h, _, found = written
    for k, level in enumerate(h.levels, 1):
        _, root, _ = found[f"level_{k}"][2]
        r = renderer(root)
        assert r.get("type") == "graduatedSymbol" and r.get("attr") == "max_error"
        ranges = list(r.iter("range"))
        t = level.tolerance
        bounds = [(float(x.get("lower")), float(x.get("upper"))) for x in ranges]
        assert bounds[:4] == [(0, t / 4), (t / 4, t / 2), (t / 2, 3 * t / 4), (3 * t / 4, t)]
        if level.met:
            assert len(ranges) == 4 and not any("capped" in x.get("label") for x in ranges)
            assert len(r.find("symbols")) == 4
        else:
            assert len(ranges) == 5 and bounds[4][0] == t
            assert ranges[4].get("label") == f"above {t:g} m (capped level)"
        assert "expression" not in ET.tostring(root, encoding="unicode"), "plain fills draw fastest"
    assert [bool(level.met) for level in h.levels] == [True, False, True]  # the grid caps its level 2


def test_every_style_names_the_fields_and_shows_triangles_by_tri_id(written):
    _, _, found = written
    for table, styled in found.items():
        fields, display = (POINT_FIELDS, '"pt_id"') if table == "points" else (LEVEL_FIELDS, '"tri_id"')
        for _, root, _ in styled:
            aliases = {a.get("field"): a.get("name") for a in root.iter("alias")}
            assert aliases == {name: alias for name, (alias, _, _) in fields.items()}
            assert root.findtext("previewExpression") == display
            precision = {f.get("name"): int(o.get("value")) for f in root.iter("field") for o in f.iter("Option")
                         if o.get("name") == "Precision"}
            assert precision == {name: d for name, (_, _, d) in fields.items() if d is not None}
            assert {"Fields", "Forms", "LayerConfiguration"} <= set(root.get("styleCategories").split("|"))
    assert found["level_1"][0][1].find("aliases").find("alias[@field='max_error']").get("name") == "largest error (m)"
    assert {a.get("field"): a.get("name") for a in found["points"][0][1].iter("alias")}["z"] == "height (m)"


def test_the_fields_are_described_in_gpkg_data_columns(written):
    h, path, _ = written
    described = rows(path, "SELECT table_name, column_name, name, title, description FROM gpkg_data_columns")
    tables = {t for t, *_ in described}
    assert tables == {"level_1", "level_2", "level_3", "points"}
    level = {c: (title, text) for t, c, _, title, text in described if t == "level_2"}
    assert set(level) == set(LEVEL_FIELDS) - {"tile"}  # an untiled run has no tile column
    assert level["max_error"][0] == "largest error (m)" and "DEM - TIN" in level["max_error"][1]
    assert rows(path, "SELECT table_name, extension_name, scope FROM gpkg_extensions WHERE extension_name = "
                      "'gpkg_schema' ORDER BY 1") == [("gpkg_data_column_constraints", "gpkg_schema", "read-write"),
                                                      ("gpkg_data_columns", "gpkg_schema", "read-write")]


@pytest.mark.parametrize("z_min, z_max, step, count", [
    (115.0, 1908.0, 100.0, 19), (320.0, 1908.0, 100.0, 17), (0.25, 88.25, 5.0, 18), (-3.0, 2.0, 0.25, 20),
    (1000.0, 1000.0, 1.0, 1), (2.0, 3.0, 0.05, 20)])
def test_height_classes_take_a_round_step(z_min, z_max, step, count):
    classes = height_classes(z_min, z_max)
    assert len(classes) == count <= 24
    assert classes[0][0] <= z_min and classes[-1][1] >= z_max
    assert all(math.isclose(hi - lo, step) for lo, hi in classes)
    assert all(math.isclose(lo / step, round(lo / step)) for lo, _ in classes)


def test_level_style_scales_a_template_of_either_kind_and_leaves_others_alone():
    assert level_style("LEVEL", 10.0) == "LEVEL"
    assert level_style("<qgis><renderer-v2/></qgis>", 10.0, z_range=(0, 1)) == "<qgis><renderer-v2/></qgis>"
    terrain = ET.fromstring(level_style(TEMPLATE.format(attr="z_max($geometry)"), 10.0, z_range=(0.0, 10.0),
                                        triangle_side=400.0))
    ranges = list(terrain.iter("range"))
    assert [(r.get("lower"), r.get("upper"), r.get("symbol")) for r in ranges][:2] == [
        ("0.0", "0.5", "0"), ("0.5", "1.0", "1")]
    colours = [p.get("v") for p in terrain.iter("prop") if p.get("k") == "color"]
    assert colours[0] == "5,5,5,255" and colours[-1] == "195,100,5,255"  # the ramp at each class's middle
    assert [o.get("value") for o in terrain.iter("Option") if o.get("name") == "color"] == colours
    assert {p.get("v") for p in terrain.iter("prop") if p.get("k") == "outline_width"} == {"10"}
    # The error classes' template without a class above the tolerance, and the fallback the plugin uses
    # (no `met` given) which keeps it.
    errors = TEMPLATE.format(attr="max_error").replace(
        '</ranges>', '<range lower="1" upper="1000000000" symbol="1" label="x" render="true"/></ranges>')
    assert len(list(ET.fromstring(level_style(errors, 8.0, met=True)).iter("range"))) == 1
    assert len(list(ET.fromstring(level_style(errors, 8.0)).iter("range"))) == 2
    # Without heights, a terrain template cannot be classed: it comes back as it is.
    assert level_style(TEMPLATE.format(attr="z_max($geometry)"), 10.0) == TEMPLATE.format(attr="z_max($geometry)")


def test_an_extracted_tin_gets_a_category_per_level():
    from pathlib import Path

    template = (Path(__file__).resolve().parents[2] / "resources" / "extract.qml").read_text(encoding="utf-8")
    root = ET.fromstring(styles.extract_style(template, [80.0, 40.0, 20.0], [900.0, 500.0, 250.0]))
    r = renderer(root)
    assert r.get("type") == "categorizedSymbol" and r.get("attr") == "level"
    assert [(c.get("value"), c.get("label")) for c in r.iter("category")] == [
        ("1", "level 1 (80 m)"), ("2", "level 2 (40 m)"), ("3", "level 3 (20 m)")]
    widths = [o.get("value") for o in r.iter("Option") if o.get("name") == "outline_width"]
    assert widths == ["22.5", "12.5", "6.25"]
    assert root.findtext("previewExpression") == '"tri_id"'
