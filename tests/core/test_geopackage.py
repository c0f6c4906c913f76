# SPDX-License-Identifier: GPL-2.0-or-later
import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time

import fiona
import numpy as np
import pytest
from osgeo import ogr

import core
import core.pipeline
from core import Cancelled, InputError, SPLIT_NAMES, build_hierarchy, read_dem, write_geopackage
from core import __main__ as cli
from core.geopackage import parts, schema, writer as gp
from core.geopackage import plugin_version, read_geopackage
from core.safe_output import check_output_path
from core import parse_tolerances
import data


DEM_DIR = str(data.DEM_DIR)
VALIDATE = "/usr/lib/python3/dist-packages/osgeo_utils/samples/validate_gpkg.py"
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
QML = "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'><qgis version=\"3.22\"><renderer-v2/></qgis>"


@pytest.fixture
def grid(make, tmp_path, monkeypatch):
    """A 3-level grid hierarchy written with a tiny chunk, so that rows cross many chunk borders."""
    monkeypatch.setattr(parts, "CHUNK", 7)
    h = make.grid()
    dem = make.dem(np.zeros(h.shape))
    path = tmp_path / "grid.gpkg"
    write_geopackage(path, h, dem, styles={"level_*": QML})
    return h, dem, str(path)


def assert_same(a, b):
    assert a.shape == b.shape and a.spacing == pytest.approx(b.spacing) and a.method == b.method
    assert a.options == b.options
    for name in ("point_row", "point_col", "point_z", "point_level", "point_filled"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert len(a.levels) == len(b.levels)
    for la, lb in zip(a.levels, b.levels):
        for name in ("triangles", "parent", "neighbours", "max_error", "split", "sliver"):
            assert np.array_equal(getattr(la, name), getattr(lb, name)), name
        for name in ("tolerance", "n_points", "error", "rmse", "met"):
            assert getattr(la, name) == getattr(lb, name), name
        assert la.mean_children == lb.mean_children or (np.isnan(la.mean_children) and np.isnan(lb.mean_children))


def table(path, sql, *args):
    con = sqlite3.connect(path)
    try:
        return con.execute(sql, args).fetchall()
    finally:
        con.close()


# -- the test data itself -------------------------------------------------------------

def test_grid_hierarchy_is_a_consistent_triangulation(make):
    h = make.grid()
    x, y = h.point_col.astype(float), -h.point_row.astype(float)
    for k, level in enumerate(h.levels):
        t = level.triangles
        assert (t < level.n_points).all()
        area = ((x[t[:, 1]] - x[t[:, 0]]) * (y[t[:, 2]] - y[t[:, 0]])
                - (x[t[:, 2]] - x[t[:, 0]]) * (y[t[:, 1]] - y[t[:, 0]]))
        assert (area > 0).all()  # counter-clockwise on the map
        for e in range(3):
            i = np.flatnonzero(level.neighbours[:, e] >= 0)
            mine = {frozenset(p) for p in zip(t[i, e], t[i, (e + 1) % 3])}
            theirs = [set(t[n]) for n in level.neighbours[i, e]]
            assert all(set(p) <= s for p, s in zip(zip(t[i, e], t[i, (e + 1) % 3]), theirs))
            assert len(mine) == len(i)
        if k:
            up = h.levels[k - 1].triangles[level.parent]
            cx, cy = x[t].mean(1), y[t].mean(1)
            for a, b in ((0, 1), (1, 2), (2, 0)):
                side = ((x[up[:, b]] - x[up[:, a]]) * (cy - y[up[:, a]])
                        - (y[up[:, b]] - y[up[:, a]]) * (cx - x[up[:, a]]))
                assert (side > 0).all()  # the child's centroid is inside its parent


# -- content --------------------------------------------------------------------------

def test_round_trip_equals_the_hierarchy(grid):
    h, _, path = grid
    assert_same(read_geopackage(path), h)


def test_round_trip_of_a_real_triangulation(tmp_path, helens_crop):
    dem = read_dem(helens_crop)
    assert not dem.valid.all()
    h = build_hierarchy(dem.z, dem.valid, dem.spacing, (40, 20, 10))
    write_geopackage(tmp_path / "h.gpkg", h, dem)
    back = read_geopackage(tmp_path / "h.gpkg")
    assert_same(back, h)
    assert back.point_filled.any()  # the crop's nodata corner: the file marks filled posts
    assert [r[0] for r in table(str(tmp_path / "h.gpkg"), "SELECT count(*) FROM points WHERE filled = 1")] \
        == [int(h.point_filled.sum())]


def every_row(path):
    """Each table's rows, the R*trees' shadow tables and the contents' counts and extents included."""
    con = sqlite3.connect(path)
    try:
        tables = [n for (n,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT IN "
                                            "('layer_styles', 'sqlite_sequence') AND name NOT LIKE 'rtree_%_geom'")]
        rows = {t: con.execute(f'SELECT * FROM "{t}" ORDER BY 1').fetchall() for t in tables}
        rows["gpkg_contents"] = [r[:4] + r[5:] for r in rows["gpkg_contents"]]  # last_change is a time
        return rows
    finally:
        con.close()


def test_workers_write_the_same_file_as_one_process(tmp_path, helens_crop, monkeypatch):
    monkeypatch.setattr(gp, "PART_ROWS", 100)  # many parts per level, so that their order counts
    dem = read_dem(helens_crop)
    h = build_hierarchy(dem.z, dem.valid, dem.spacing, (40, 20, 10, 5))
    assert h.levels[-1].n_triangles > 1000
    write_geopackage(tmp_path / "one.gpkg", h, dem, workers=1)
    write_geopackage(tmp_path / "two.gpkg", h, dem, workers=2)
    one, two = every_row(tmp_path / "one.gpkg"), every_row(tmp_path / "two.gpkg")
    assert one.keys() == two.keys() and "rtree_level_4_geom_node" in one
    for name in one:
        assert one[name] == two[name], name
    assert sorted(os.listdir(tmp_path)) == ["one.gpkg", "two.gpkg"]


@pytest.mark.parametrize("when", [2, 12])
def test_a_cancel_while_workers_write_leaves_the_old_file_and_nothing_else(tmp_path, helens_crop, monkeypatch, when):
    monkeypatch.setattr(gp, "PART_ROWS", 100)
    dem = read_dem(helens_crop)
    h = build_hierarchy(dem.z, dem.valid, dem.spacing, (40, 20, 10))
    target = old_file(tmp_path)
    before = target.read_bytes()
    calls = []

    def is_cancelled():
        calls.append(1)
        return len(calls) > when  # asked as each part is copied, and while waiting for one
    with pytest.raises(Cancelled):
        write_geopackage(target, h, dem, workers=2, is_cancelled=is_cancelled)
    assert target.read_bytes() == before
    assert os.listdir(tmp_path) == ["out.gpkg"]


def test_two_triangles_per_level(make, tmp_path):
    h, z = make.two_triangles()
    dem = make.dem(z)
    write_geopackage(tmp_path / "s.gpkg", h, dem)
    assert_same(read_geopackage(tmp_path / "s.gpkg"), h)
    rows = table(str(tmp_path / "s.gpkg"), "SELECT tri_id, parent_id, nbr1, nbr2, nbr3, v1, v2, v3 FROM level_2")
    assert rows == [(3, 1, None, None, 4, 1, 2, 3), (4, 2, 3, None, None, 1, 3, 4)]


def test_ids_in_the_file_map_to_the_right_triangles(grid):
    h, _, path = grid
    con = sqlite3.connect(path)
    ids, first = [], 1
    for k, level in enumerate(h.levels, 1):
        rows = con.execute(f"SELECT fid, tri_id, parent_id, nbr1, nbr2, nbr3, v1, v2, v3, split "
                           f"FROM level_{k} ORDER BY tri_id").fetchall()
        tri = np.array([r[1] for r in rows])
        assert np.array_equal(tri, np.arange(first, first + level.n_triangles))  # consecutive over levels
        assert [r[0] for r in rows] == list(tri)  # fid = tri_id
        vertices = {r[1]: set(r[6:9]) for r in rows}
        for r in rows:
            v = r[6:9]
            for e in range(3):
                nbr = r[3 + e]
                if nbr is None:
                    continue
                assert first <= nbr < first + level.n_triangles
                assert {v[e], v[(e + 1) % 3]} <= vertices[nbr]  # shares the edge v_e - v_e+1
            if k == 1:
                assert r[2] is None
            else:
                assert r[2] in ids[-1]
        assert sum(r[3:6].count(None) for r in rows) == int((level.neighbours < 0).sum())
        assert [r[9] for r in rows] == [SPLIT_NAMES[s] for s in level.split]
        ids.append(set(tri))
        first += level.n_triangles
    assert len(set().union(*ids)) == h.total_triangles
    # parent_id, through the file alone: the child's centroid lies in its parent.
    points = dict(con.execute("SELECT pt_id, col || ',' || row FROM points"))
    xy = {k: tuple(map(float, v.split(","))) for k, v in points.items()}
    for k in range(2, len(h.levels) + 1):
        parents = {r[0]: r[1:] for r in con.execute(f"SELECT tri_id, v1, v2, v3 FROM level_{k - 1}")}
        for child in con.execute(f"SELECT parent_id, v1, v2, v3 FROM level_{k}"):
            (cx, cy) = np.mean([(xy[v][0], -xy[v][1]) for v in child[1:]], axis=0)
            p = [(xy[v][0], -xy[v][1]) for v in parents[child[0]]]
            for (ax, ay), (bx, by) in zip(p, p[1:] + p[:1]):
                assert (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) > 0
    con.close()


def test_geometry_is_the_posts_pixel_centres_counter_clockwise(grid):
    h, dem, path = grid
    ds = ogr.Open(path)
    layer = ds.GetLayerByName("level_3")
    pts = {f.GetField("pt_id"): f for f in ds.GetLayerByName("points")}
    count = 0
    for feature in layer:
        ring = feature.GetGeometryRef().GetGeometryRef(0)
        assert ring.GetPointCount() == 4 and ring.GetPoint(0) == ring.GetPoint(3)
        for i, v in enumerate(("v1", "v2", "v3")):
            p = pts[feature.GetField(v)]
            x, y = dem.post_xy(p.GetField("row"), p.GetField("col"))
            assert ring.GetPoint(i) == pytest.approx((x, y, p.GetGeometryRef().GetZ()), abs=1e-12)
            assert p.GetGeometryRef().GetZ() == h.point_z[feature.GetField(v) - 1]
        (x0, y0, _), (x1, y1, _), (x2, y2, _) = (ring.GetPoint(i) for i in range(3))
        assert (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0) > 0
        count += 1
    assert count == h.levels[2].n_triangles
    assert ds.GetLayerByName("level_1").GetGeomType() == ogr.wkbPolygon25D
    assert ds.GetLayerByName("points").GetGeomType() == ogr.wkbPoint25D


def test_points_layer(grid):
    h, dem, path = grid
    rows = table(path, "SELECT pt_id, row, col, level, filled FROM points ORDER BY pt_id")
    assert [r[0] for r in rows] == list(range(1, h.n_points + 1))
    assert [r[1:3] for r in rows] == list(zip(h.point_row.tolist(), h.point_col.tolist()))
    assert [r[3] for r in rows] == h.point_level.tolist()
    assert [r[4] for r in rows] == h.point_filled.astype(int).tolist()
    # Level L uses exactly points 1..n_points of L.
    for k, level in enumerate(h.levels, 1):
        used = {v for r in table(path, f"SELECT v1, v2, v3 FROM level_{k}") for v in r}
        assert used == set(range(1, level.n_points + 1))


def test_levels_and_header_tables(grid):
    h, dem, path = grid
    levels = table(path, "SELECT level, tolerance, n_points, n_triangles, max_error, rmse, mean_sliver, "
                         "mean_children, met FROM levels ORDER BY level")
    # Level 1 has no parent level: its children-per-parent is NULL.
    assert levels == [(k, lv.tolerance, lv.n_points, lv.n_triangles, lv.error, lv.rmse,
                       pytest.approx(lv.mean_sliver), None if k == 1 else lv.mean_children, int(lv.met))
                      for k, lv in enumerate(h.levels, 1)]
    con = sqlite3.connect(path)
    con.row_factory = sqlite3.Row
    header = dict(con.execute("SELECT * FROM header").fetchone())
    assert con.execute("SELECT count(*) FROM header").fetchone()[0] == 1
    con.close()
    step = 3 / 3600
    assert header["origin_x"] == pytest.approx(-72.0) and header["origin_y"] == pytest.approx(45.0 - 8 * step)
    assert (header["spacing_x"], header["spacing_y"]) == dem.spacing
    assert (header["rows"], header["cols"], header["n_levels"]) == (9, 9, 3)
    assert (header["z_min"], header["z_max"]) == (h.point_z.min(), h.point_z.max())
    assert header["crs"] == dem.crs_wkt and header["method"] == "adaptive" and header["source"] == "grid"
    assert json.loads(header["options"]) == h.options
    assert header["version"] == plugin_version()
    assert header["band"] == dem.band
    # Every point carries its height as an attribute too, equal to its geometry's Z.
    assert table(path, "SELECT count(*) FROM points WHERE z IS NULL") == [(0,)]
    assert [z for (z,) in table(path, "SELECT z FROM points ORDER BY pt_id")] == h.point_z.tolist()


def test_version_comes_from_metadata_txt(monkeypatch, tmp_path):
    text = open(os.path.join(REPO, "metadata.txt"), encoding="utf-8").read()
    assert plugin_version() == re.search(r"^version\s*=\s*(\S+)", text, re.M).group(1)
    monkeypatch.setattr(schema, "_PACKAGE", str(tmp_path / "core"))
    assert plugin_version() == "0"


def test_contents_counts_and_extents(grid):
    h, dem, path = grid
    x, y = dem.post_xy(h.point_row, h.point_col)
    for name in ("level_1", "level_3", "points"):
        (minx, miny, maxx, maxy, srs), = table(path, "SELECT min_x, min_y, max_x, max_y, srs_id FROM gpkg_contents "
                                                     "WHERE table_name = ?", name)
        assert (minx, miny, maxx, maxy) == (x.min(), y.min(), x.max(), y.max()) and srs == 4326
        (count,), = table(path, "SELECT feature_count FROM gpkg_ogr_contents WHERE table_name = ?", name)
        assert count == table(path, f"SELECT count(*) FROM {name}")[0][0]
    assert table(path, "SELECT data_type FROM gpkg_contents WHERE table_name IN ('levels', 'header')") \
        == [("attributes",)] * 2


# -- the file is a proper GeoPackage ---------------------------------------------------

def test_validate_gpkg_passes(grid):
    result = subprocess.run([sys.executable, VALIDATE, grid[2]], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "error" not in (result.stdout + result.stderr).lower()


def test_fiona_reads_every_layer_with_the_crs(grid):
    h, _, path = grid
    names = fiona.listlayers(path)
    assert set(names) == {"level_1", "level_2", "level_3", "points", "levels", "header", "layer_styles"}
    for k, level in enumerate(h.levels, 1):
        with fiona.open(path, layer=f"level_{k}") as layer:
            assert layer.crs.to_epsg() == 4326
            assert layer.schema["geometry"] == "3D Polygon"
            features = list(layer)
            assert len(features) == level.n_triangles
            assert features[0]["properties"]["tri_id"] == int(gp_first_id(h, k))
    with fiona.open(path, layer="levels") as layer:
        assert [f["properties"]["n_triangles"] for f in layer] == [lv.n_triangles for lv in h.levels]


def gp_first_id(h, k):
    return 1 + sum(lv.n_triangles for lv in h.levels[:k - 1])


def test_ogrinfo_lists_and_summarises(grid):
    h, _, path = grid
    result = subprocess.run(["ogrinfo", "-so", "-al", path], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    counts = [int(n) for n in re.findall(r"Feature Count: (\d+)", result.stdout)]
    assert counts[:4] == [lv.n_triangles for lv in h.levels] + [h.n_points]
    assert "ERROR" not in result.stderr


def test_spatial_index_is_sound_and_used(grid):
    h, _, path = grid
    for name in ("level_1", "level_2", "level_3", "points"):
        assert table(path, f"SELECT rtreecheck('rtree_{name}_geom')") == [("ok",)]
        n = table(path, f"SELECT count(*) FROM rtree_{name}_geom")[0][0]
        assert n == table(path, f"SELECT count(*) FROM {name}")[0][0]
    ds = ogr.Open(path)
    layer = ds.GetLayerByName("level_3")
    assert layer.TestCapability(ogr.OLCFastSpatialFilter)
    # Each entry's float32 box holds its geometry (rounded outwards, as SQLite rounds).
    boxes = {r[0]: r[1:] for r in table(path, "SELECT id, minx, maxx, miny, maxy FROM rtree_level_3_geom")}
    for feature in layer:
        minx, maxx, miny, maxy = feature.GetGeometryRef().GetEnvelope()
        bminx, bmaxx, bminy, bmaxy = boxes[feature.GetFID()]
        assert bminx <= minx and maxx <= bmaxx and bminy <= miny and maxy <= bmaxy
        assert bmaxx - bminx < maxx - minx + 3e-5  # but by float32 ulps only (7.6e-6 near 72)
    step = 3 / 3600
    box = (-72.0 + 2.2 * step, 45.0 - 5.7 * step, -72.0 + 3.1 * step, 45.0 - 4.4 * step)
    layer.SetSpatialFilterRect(*box)
    found = sorted(f.GetFID() for f in layer)
    layer.SetSpatialFilter(None)
    rect = ogr.CreateGeometryFromWkt("POLYGON (({0} {1}, {2} {1}, {2} {3}, {0} {3}, {0} {1}))".format(*box))
    expected = sorted(f.GetFID() for f in layer if f.GetGeometryRef().Intersects(rect))  # every feature read
    assert found == expected and 0 < len(found) < h.levels[2].n_triangles


def test_file_stays_editable(grid):
    """The triggers are back: GDAL edits keep the index and the feature count right."""
    h, _, path = grid
    ds = ogr.Open(path, 1)
    layer = ds.GetLayerByName("level_1")
    feature = ogr.Feature(layer.GetLayerDefn())
    feature.SetGeometry(ogr.CreateGeometryFromWkt("POLYGON Z ((10 10 0, 11 10 0, 10 11 0, 10 10 0))"))
    for name in ("tri_id", "v1", "v2", "v3"):
        feature.SetField(name, 9999)
    assert layer.CreateFeature(feature) == 0
    assert layer.DeleteFeature(1) == 0
    ds = None
    assert table(path, "SELECT rtreecheck('rtree_level_1_geom')") == [("ok",)]
    assert table(path, "SELECT count(*) FROM rtree_level_1_geom WHERE minx >= 9.99") == [(1,)]
    assert table(path, "SELECT count(*) FROM rtree_level_1_geom WHERE id = 1") == [(0,)]
    assert table(path, "SELECT feature_count FROM gpkg_ogr_contents WHERE table_name = 'level_1'") \
        == [(h.levels[0].n_triangles,)]


def test_dem_without_crs_gives_undefined_cartesian(make, tmp_path):
    h, z = make.two_triangles()
    write_geopackage(tmp_path / "n.gpkg", h, make.dem(z, crs=False))
    path = str(tmp_path / "n.gpkg")
    assert table(path, "SELECT DISTINCT srs_id FROM gpkg_geometry_columns") == [(-1,)]
    assert table(path, "SELECT crs FROM header") == [("",)]
    result = subprocess.run([sys.executable, VALIDATE, path], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


# -- styles ---------------------------------------------------------------------------

def test_styles_table_follows_qgis_schema(grid):
    h, _, path = grid
    columns = [r[1] for r in table(path, "PRAGMA table_info(layer_styles)")]
    assert columns == ["id", "f_table_catalog", "f_table_schema", "f_table_name", "f_geometry_column", "styleName",
                       "styleQML", "styleSLD", "useAsDefault", "description", "owner", "ui", "update_time"]
    rows = table(path, "SELECT f_table_catalog, f_table_schema, f_table_name, f_geometry_column, styleQML, "
                       "useAsDefault FROM layer_styles ORDER BY id")
    assert rows == [("", "", f"level_{k}", "geom", QML, 1) for k in (1, 2, 3)]  # no style for points
    assert table(path, "SELECT data_type FROM gpkg_contents WHERE table_name = 'layer_styles'") == [("attributes",)]


def test_styles_exact_name_wins_and_empty_means_none(make, tmp_path):
    h, z = make.two_triangles()
    dem = make.dem(z)
    write_geopackage(tmp_path / "a.gpkg", h, dem, styles={"level_*": "A", "level_2": "B", "points": "P"})
    assert table(str(tmp_path / "a.gpkg"), "SELECT f_table_name, styleQML FROM layer_styles ORDER BY id") \
        == [("level_1", "A"), ("level_2", "B"), ("points", "P")]
    write_geopackage(tmp_path / "b.gpkg", h, dem, styles={})
    assert "layer_styles" not in fiona.listlayers(str(tmp_path / "b.gpkg"))


def test_default_styles_come_from_resources(make, tmp_path, monkeypatch):
    (tmp_path / "pkg" / "core").mkdir(parents=True)
    (tmp_path / "pkg" / "resources").mkdir()
    (tmp_path / "pkg" / "resources" / "level.qml").write_text("LEVEL", encoding="utf-8")
    monkeypatch.setattr(schema, "_PACKAGE", str(tmp_path / "pkg" / "core"))
    h, z = make.two_triangles()
    write_geopackage(tmp_path / "d.gpkg", h, make.dem(z))
    assert table(str(tmp_path / "d.gpkg"), "SELECT f_table_name, styleQML FROM layer_styles ORDER BY id") \
        == [("level_1", "LEVEL"), ("level_2", "LEVEL")]


# -- atomic writes, cancel, errors -----------------------------------------------------

def old_file(tmp_path):
    target = tmp_path / "out.gpkg"
    target.write_bytes(b"the previous result" * 100)
    return target


def test_failure_mid_write_leaves_the_old_file_and_no_temporary(make, tmp_path, monkeypatch):
    target = old_file(tmp_path)
    before = target.read_bytes()

    def fail(*args):
        raise OSError("disk full (injected)")
    monkeypatch.setattr(gp, "bulk_rtree", fail)
    with pytest.raises(OSError, match="injected"):
        write_geopackage(target, make.grid(), make.dem(np.zeros((9, 9))))
    assert target.read_bytes() == before
    assert os.listdir(tmp_path) == ["out.gpkg"]


def test_cancel_mid_write_leaves_the_old_file_and_no_temporary(make, tmp_path, monkeypatch):
    monkeypatch.setattr(parts, "CHUNK", 5)
    target = old_file(tmp_path)
    before = target.read_bytes()
    calls = []

    def is_cancelled():
        calls.append(1)
        return len(calls) > 6  # after some rows are in
    with pytest.raises(Cancelled):
        write_geopackage(target, make.grid(), make.dem(np.zeros((9, 9))), is_cancelled=is_cancelled)
    assert len(calls) == 7
    assert target.read_bytes() == before
    assert os.listdir(tmp_path) == ["out.gpkg"]


def test_cancel_before_any_work(make, tmp_path):
    with pytest.raises(Cancelled):
        write_geopackage(tmp_path / "x.gpkg", make.grid(), make.dem(np.zeros((9, 9))), is_cancelled=lambda: True)
    assert os.listdir(tmp_path) == []


def test_overwrite_is_logged_and_progress_runs_to_one(make, tmp_path):
    target = old_file(tmp_path)
    messages, fractions = [], []
    h = make.grid()
    write_geopackage(target, h, make.dem(np.zeros((9, 9))), log=messages.append, progress=fractions.append)
    assert len(messages) == 1 and "overwriting" in messages[0] and str(target) in messages[0]
    assert fractions[-1] == 1.0 and fractions == sorted(fractions) and len(fractions) > 3
    assert_same(read_geopackage(target), h)
    messages.clear()
    write_geopackage(tmp_path / "new.gpkg", h, make.dem(np.zeros((9, 9))), log=messages.append)
    assert messages == []


@pytest.mark.parametrize("name, message", [
    ("missing/out.gpkg", "does not exist"),
    ("folder", "is a folder"),
    ("out.shp", "ending in .gpkg"),
])
def test_bad_targets(make, tmp_path, name, message):
    (tmp_path / "folder").mkdir()
    with pytest.raises(InputError, match=message):
        write_geopackage(tmp_path / name, make.grid(), make.dem(np.zeros((9, 9))))
    with pytest.raises(InputError, match=message):
        check_output_path(tmp_path / name)


def test_unwritable_folder(make, tmp_path, monkeypatch):
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p) == str(tmp_path) else real(p, mode))
    with pytest.raises(InputError, match="cannot write in the folder"):
        write_geopackage(tmp_path / "x.gpkg", make.grid(), make.dem(np.zeros((9, 9))))


def test_hierarchy_must_fit_the_dem(make, tmp_path):
    with pytest.raises(InputError, match="9 x 9 grid, the DEM is 5 x 9"):
        write_geopackage(tmp_path / "x.gpkg", make.grid(), make.dem(np.zeros((5, 9))))
    h, z = make.two_triangles()
    bad = h.levels[1].__class__(**{**h.levels[1].__dict__, "parent": np.array([0, 5], np.int32)})
    h = h.__class__(**{**h.__dict__, "levels": (h.levels[0], bad)})
    with pytest.raises(InputError, match="level 2: expected parents in 0..1"):
        write_geopackage(tmp_path / "x.gpkg", h, make.dem(z))
    assert os.listdir(tmp_path) == []


def test_core_exports_the_writer():
    assert core.write_geopackage is write_geopackage


# -- options and the command line --------------------------------------------------------

def test_parse_tolerances():
    assert parse_tolerances("80,40,20,10") == (80.0, 40.0, 20.0, 10.0)
    assert parse_tolerances(" 80; 40  20.5 ") == (80.0, 40.0, 20.5)
    assert parse_tolerances([3, 2.5]) == (3.0, 2.5)


@pytest.mark.parametrize("text, message", [
    ("", "got nothing"), (" , ", "got nothing"), ("80,abc", "got 'abc'"), ("80,0", "positive"),
    ("80,-5", "positive"), ("80,nan", "positive"), ("80,40,40", "40 appears twice"),
    ("10,20", "decrease .* got 10 then 20"), (",".join(str(100 - i) for i in range(17)), "at most 16 levels, got 17"),
])
def test_parse_tolerances_rejects(text, message):
    with pytest.raises(InputError, match=message):
        parse_tolerances(text)


def run_cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "core", *args], capture_output=True, text=True, cwd=REPO, **kwargs)


def test_cli_writes_the_file(tmp_path, helens_crop):
    out = tmp_path / "cli.gpkg"
    result = run_cli(helens_crop, str(out), "--tolerances", "40,20", "--significance", "percent")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    # A table with units: a header, then a row per level.
    assert lines[0].split() == ["level", "tolerance", "(m)", "triangles", "points", "largest", "error", "(m)",
                                "RMSE", "(m)", "tolerance", "met"]
    h = read_geopackage(out)
    for k, level in enumerate(h.levels, 1):
        assert lines[k].split()[:4] == [str(k), f"{level.tolerance:g}", f"{level.n_triangles:,}", f"{level.n_points:,}"]
    assert lines[-1] == f"wrote {out}"
    assert h.options["significance"] == "percent"


@pytest.mark.parametrize("args, message", [
    (("--tolerances", "20,40"), "error: tolerances: expected them to decrease"),
    (("--tolerances", "40", "--band", "3"), "error: helens_crop.tif: band 3 requested, the raster has 1"),
])
def test_cli_input_error_is_one_line(tmp_path, helens_crop, args, message):
    result = run_cli(helens_crop, str(tmp_path / "x.gpkg"), *args)
    assert result.returncode == 2
    assert result.stderr.strip() == message or result.stderr.strip().startswith(message)
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert os.listdir(tmp_path) == []


def test_cli_checks_the_output_before_working(tmp_path):
    result = run_cli(f"{DEM_DIR}/N44W072.hgt", str(tmp_path / "no" / "x.gpkg"), "--tolerances", "10")
    assert result.returncode == 2 and "does not exist" in result.stderr


def test_cli_cancel_in_process(tmp_path, helens_crop, monkeypatch, capsys):
    def cancelled(*args, **kwargs):
        raise Cancelled()
    monkeypatch.setattr(core.pipeline, "build_hierarchy", cancelled)
    assert cli.main([helens_crop, str(tmp_path / "x.gpkg"), "--tolerances", "10"]) == 130
    assert "cancelled" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


def test_cli_ctrl_c_leaves_no_file(tmp_path):
    out = tmp_path / "big.gpkg"
    process = subprocess.Popen([sys.executable, "-m", "core", f"{DEM_DIR}/N44W072.hgt", str(out),
                                "--tolerances", "80,40,20,10,5"], cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    time.sleep(2.5)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "nothing was written" in err
    assert os.listdir(tmp_path) == []


def test_cli_ctrl_c_while_its_workers_write_leaves_no_file_and_no_process(tmp_path):
    """Ctrl-C as a terminal sends it, to the whole process group, once the workers are binding the rows
    into their part files."""
    out = tmp_path / "big.gpkg"
    process = subprocess.Popen([sys.executable, "-m", "core", f"{DEM_DIR}/N44W072.hgt", str(out),
                                "--tolerances", "80,40,20,10", "--workers", "2"], cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        end = time.monotonic() + 120
        while not any(name.endswith(".sqlite") for _, _, names in os.walk(tmp_path) for name in names):
            assert process.poll() is None and time.monotonic() < end, "no worker's part file appeared"
            time.sleep(0.05)
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "nothing was written" in err
    assert os.listdir(tmp_path) == []
    assert _running_in_session(process.pid, wait=10) == [], "worker processes left behind"


def _running_in_session(session, wait):
    """The processes of `session` still running (not the exited ones their reaper has not reaped yet)
    after at most `wait` seconds."""
    end = time.monotonic() + wait
    while True:
        listed = subprocess.run(["ps", "-o", "pid=,stat=,args=", "-s", str(session)], capture_output=True,
                                text=True).stdout.splitlines()
        running = [line for line in listed if line.split()[1][0] != "Z"]
        if not running or time.monotonic() > end:
            return running
        time.sleep(0.2)


def test_writes_the_same_when_the_host_turned_gdal_exceptions_on(make, tmp_path):
    from osgeo import gdal, osr
    modules = (gdal, ogr, osr)
    before = [m.GetUseExceptions() for m in modules]
    for m in modules:
        m.UseExceptions()
    try:
        h = make.grid()
        write_geopackage(tmp_path / "e.gpkg", h, make.dem(np.zeros(h.shape)))
        assert_same(read_geopackage(tmp_path / "e.gpkg"), h)
        assert [m.GetUseExceptions() for m in modules] == [1, 1, 1]
    finally:
        for m, was in reversed(list(zip(modules, before))):  # GDAL wants the reverse order
            if not was:
                m.DontUseExceptions()


@pytest.mark.parametrize("large", [False, True])
def test_page_size_by_the_rows_and_the_hosts_own_pragmas_kept(make, tmp_path, monkeypatch, large):
    from osgeo import gdal
    h = make.grid()
    rows = h.levels[-1].n_triangles
    monkeypatch.setattr(schema, "_LARGE_PAGES_FROM", rows if large else 10 ** 9)
    gdal.SetConfigOption("OGR_SQLITE_PRAGMA", "auto_vacuum=FULL")  # a pragma the file keeps, set by the host
    try:
        write_geopackage(tmp_path / "p.gpkg", h, make.dem(np.zeros(h.shape)))
        assert gdal.GetConfigOption("OGR_SQLITE_PRAGMA") == "auto_vacuum=FULL"
        assert gdal.GetThreadLocalConfigOption("OGR_SQLITE_PRAGMA", None) is None
    finally:
        gdal.SetConfigOption("OGR_SQLITE_PRAGMA", None)
    path = str(tmp_path / "p.gpkg")
    assert table(path, "PRAGMA page_size") == [(parts.PAGE_SIZE if large else 4096,)]
    assert table(path, "PRAGMA auto_vacuum") == [(1,)]
    assert_same(read_geopackage(path), h)


def test_each_level_gets_the_default_styles_of_resources(tmp_path, make):
    # What they hold (terrain by height, error classes by name, aliases) is tests/core/test_styles.py's.
    h = make.grid()
    path = tmp_path / "styled.gpkg"
    write_geopackage(path, h, make.dem(np.zeros(h.shape)))  # the styles from resources/
    assert table(str(path), "SELECT f_table_name, styleName, useAsDefault FROM layer_styles ORDER BY id") == [
        row for k in (1, 2, 3) for row in ((f"level_{k}", f"level_{k} terrain", 1),
                                           (f"level_{k}", f"level_{k} terrain, outlined", 0),
                                           (f"level_{k}", f"level_{k} error classes", 0))] + [("points", "points", 1)]
