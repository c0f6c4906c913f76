# SPDX-License-Identifier: GPL-2.0-or-later
"""Issue 31 through qgis_process: a few of the hostile hierarchies of tests/hostile.py (the core's
suite runs them all), a tolerance field that is not there, a target CRS QGIS does not know, and
point layers holding other geometries. Each is refused in one line with no traceback and no output;
the one valid oddity is accepted and its mesh checked independently. Each call costs about 3 s."""

import pytest
from osgeo import ogr, osr

import hostile


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hostile")
    path = hostile.build(folder)
    return path, hostile.sample_points(path, folder / "asked.gpkg")


def refused(done, message, folder):
    assert done.returncode == 1, done.stdout + done.stderr
    assert message in done.stderr, done.stderr
    assert "Traceback" not in done.stdout + done.stderr and "unexpected" not in done.stderr, done.stderr
    assert not [p for p in folder.iterdir() if p.name.startswith(("out", "mesh"))], list(folder.iterdir())


@pytest.mark.parametrize("case, algorithm, message", [
    ("header crs not WKT", "extracttin", "header.crs: expected the WKT of a CRS"),
    ("points a view of 3e9 rows", "extracttin", "points: expected a table, got a view"),
    ("points.row text", "sampleheights", "points.row: expected an integer, got 'garbage'"),
    ("points row changed by one", "sampleheights",
     "points: the points' positions do not fit one grid"),
    ("level_1 v1 99999", "exportmesh",
     "level_1.v1..v3: expected references to the points of the level, 1..105, got 99999"),
    ("levels n_points 0 (level 2)", "exportmesh", "levels.n_points of level 2: expected 3..2147483647, got 0"),
])
def test_a_tampered_hierarchy_is_refused_in_one_line(original, run, tmp_path, case, algorithm, message):
    path, asked = original
    tampered = hostile.tamper(path, case, tmp_path)
    parameters = {"extracttin": dict(LEVEL=2, OUTPUT=tmp_path / "out.gpkg"),
                  "sampleheights": dict(INPUT=asked, OUTPUT=tmp_path / "out.gpkg"),
                  "exportmesh": dict(LEVEL=2, FORMAT=1, OUTPUT=tmp_path / "mesh.obj")}[algorithm]
    done, _ = run(algorithm, HIERARCHY=tampered, **parameters)
    refused(done, f"HIERARCHY: {tampered}: {message}", tmp_path)


def test_a_valid_oddity_is_accepted_and_its_mesh_checked(original, run, tmp_path):
    path, _ = original
    tampered = hostile.tamper(path, "points geom big-endian (valid)", tmp_path)
    done, _ = run("exportmesh", HIERARCHY=tampered, LEVEL=2, FORMAT=1, OUTPUT=tmp_path / "mesh.obj")
    assert done.returncode == 0, done.stdout + done.stderr
    hostile.check_export(tampered, tmp_path / "mesh.obj", 2)


def point_layer(path, wkts):
    """A GeoPackage layer declared Point holding these geometries (GDAL writes other types with a
    warning, as the specification does not forbid a reader to meet them)."""
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(4326)
    ds = ogr.GetDriverByName("GPKG").CreateDataSource(str(path))
    layer = ds.CreateLayer("points", srs, ogr.wkbPoint)
    for wkt in wkts:
        feature = ogr.Feature(layer.GetLayerDefn())
        feature.SetGeometry(ogr.CreateGeometryFromWkt(wkt))
        layer.CreateFeature(feature)
    ds = None
    return path


@pytest.mark.parametrize("odd, message", [
    ("MULTIPOINT ((-71.29 44.27))", "INPUT: feature 2 is a MultiPoint, expected a point (the layer is declared Point)"),
    ("POLYGON ((-71.29 44.27, -71.28 44.27, -71.28 44.28, -71.29 44.27))",
     "INPUT: feature 2 is a Polygon, expected a point (the layer is declared Point)"),
])
def test_a_point_layer_holding_another_geometry_is_refused(original, run, tmp_path, odd, message):
    path, _ = original
    points = point_layer(tmp_path / "points.gpkg", ["POINT (-71.3 44.27)", odd])
    done, _ = run("sampleheights", HIERARCHY=path, INPUT=points, OUTPUT=tmp_path / "out.gpkg")
    refused(done, message, tmp_path)


def test_a_tolerance_field_that_is_not_there_is_named(original, run, tmp_path):
    path, _ = original
    areas = tmp_path / "areas.geojson"
    areas.write_text(hostile.area_of_interest(path))
    done, _ = run("extracttin", HIERARCHY=path, LEVEL=0, AREAS=areas, TOLERANCE_FIELD="nosuch",
                  OUTPUT=tmp_path / "out.gpkg")
    refused(done, "TOLERANCE_FIELD: expected a field of AREAS, got 'nosuch'; its fields: tol", tmp_path)


@pytest.mark.parametrize("target", ["EPSG:999999", "garbage!!"])
def test_a_target_crs_qgis_does_not_know_is_refused(original, run, tmp_path, target):
    path, _ = original
    done, _ = run("exportmesh", HIERARCHY=path, TARGET_CRS=target, FORMAT=1, OUTPUT=tmp_path / "mesh.obj")
    refused(done, f"TARGET_CRS: expected a CRS QGIS knows (e.g. EPSG:32619), got '{target}'", tmp_path)
