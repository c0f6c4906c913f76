# SPDX-License-Identifier: GPL-2.0-or-later
"""python3 -m core extract | sample | export: the files they write, read back with fiona, and their refusals."""
import fiona
import numpy as np
import pyproj
import pytest
from shapely.geometry import box, mapping, shape

from core import __main__ as cli
from core.tools.extract import extract_tin
from core.tools.locate import locate

from test_export import read_2dm


def write_layer(path, geometry_type, features, crs="EPSG:4326", properties=None):
    schema = {"geometry": geometry_type, "properties": properties or {"tol": "float"}}
    with fiona.open(path, "w", driver="GPKG", schema=schema, crs=crs) as sink:
        sink.writerecords({"geometry": mapping(g), "properties": p} for g, p in features)
    return str(path)


def map_box(s, c0, r0, c1, r1):
    (x0, x1), (y0, y1) = (sorted(v) for v in zip(s.to_map(r0, c0), s.to_map(r1, c1)))
    return box(x0, y0, x1, y1)


def test_extract_a_level(stored, tmp_path, capsys):
    _, s = stored("alps")
    out = tmp_path / "level2.gpkg"
    assert cli.main(["extract", s.path, str(out), "--level", "2"]) == 0
    assert f"{s.hierarchy.levels[1].n_triangles} triangles" in capsys.readouterr().out
    with fiona.open(out) as layer:
        assert layer.schema == {"geometry": "3D Polygon",
                                "properties": {"tri_id": "int", "level": "int", "max_error": "float"}}
        assert pyproj.CRS(layer.crs_wkt).equals(pyproj.CRS(s.crs_wkt))
        features = list(layer)
    level = s.hierarchy.levels[1]
    assert [f.properties["tri_id"] for f in features] == list(s.first_id(2) + np.arange(level.n_triangles))
    ring = np.array(features[0].geometry.coordinates[0])
    corners = level.triangles[0]
    assert (ring[:3, 2] == s.hierarchy.point_z[corners]).all() and (ring[0] == ring[3]).all()
    assert (ring[:3, 0] == s.point_x[corners]).all()


def test_extract_by_area_from_a_layer_in_another_crs(stored, tmp_path):
    _, s = stored("alps")
    area = map_box(s, 60.3, 50.4, 160.2, 140.7)  # off the posts' lines, where rounding could not matter
    to_utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    from shapely.ops import transform
    areas = write_layer(tmp_path / "areas.gpkg", "Polygon", [(transform(to_utm.transform, area), {"tol": 10.0})],
                        crs="EPSG:32632")
    out = tmp_path / "mixed.gpkg"
    assert cli.main(["extract", s.path, str(out), "--areas", areas, "--tolerance-field", "tol",
                     "--outside-tolerance", "40"]) == 0
    expected = extract_tin(s, areas=[(area, 10.0)], outside=40.0)
    with fiona.open(out) as layer:
        tri_id = sorted(f.properties["tri_id"] for f in layer)
    # The same triangles as from the area in the hierarchy's own CRS.
    assert tri_id == sorted(expected.tri_id.tolist())
    assert set(expected.level.tolist()) == {2, 3, 4}


def test_sample_points_in_another_crs(stored, tmp_path, capsys):
    _, s = stored("alps")
    h = s.hierarchy
    rng = np.random.default_rng(3)
    row, col = rng.uniform(-20, 280, 400), rng.uniform(-20, 320, 400)
    x, y = s.to_map(row, col)
    ux, uy = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(x, y)
    from shapely.geometry import Point
    points = write_layer(tmp_path / "points.gpkg", "Point",
                         [(Point(a, b), {"name": f"p{i}", "z_tin": -1.0}) for i, (a, b) in enumerate(zip(ux, uy))],
                         crs="EPSG:32632", properties={"name": "str", "z_tin": "float"})
    out = tmp_path / "sampled.gpkg"
    assert cli.main(["sample", s.path, points, str(out), "--level", "3"]) == 0
    expected = locate(h, 3, *s.to_grid(x, y))
    outside = int((expected.triangle < 0).sum())
    assert 0 < outside < 400
    assert f"{400 - outside} points sampled on level 3; {outside} outside the TIN" in capsys.readouterr().out
    with fiona.open(out) as layer:
        assert list(layer.schema["properties"]) == ["name", "z_tin", "tri_id"]
        assert pyproj.CRS(layer.crs_wkt).to_epsg() == 32632  # the points keep their own CRS
        features = list(layer)
    assert [f.properties["name"] for f in features] == [f"p{i}" for i in range(400)]
    z = np.array([np.nan if f.properties["z_tin"] is None else f.properties["z_tin"] for f in features])
    assert np.allclose(z, expected.z, equal_nan=True, rtol=0, atol=1e-6)
    tri = [f.properties["tri_id"] for f in features]
    assert tri == [None if t < 0 else s.first_id(3) + t for t in expected.triangle.tolist()]
    assert shape(features[0].geometry).equals_exact(Point(ux[0], uy[0]), 1e-9)


def test_export_a_level_as_2dm_with_the_utm_zone(stored, tmp_path, capsys):
    _, s = stored("alps")
    out = tmp_path / "level.2dm"
    assert cli.main(["export", s.path, str(out)]) == 0
    assert "--target-crs EPSG:32632 is its UTM zone" in capsys.readouterr().out
    assert cli.main(["export", s.path, str(out), "--target-crs", "utm", "--level", "1"]) == 0
    vertices, faces = read_2dm(out)
    assert len(faces) == s.hierarchy.levels[0].n_triangles and vertices[:, 0].min() > 1e5


@pytest.mark.parametrize("case, message", [
    ("not aht", "expected a GeoPackage written by aht"),
    ("foreign gpkg", "expected a GeoPackage written by aht, cannot read it (no such table: header)"),
    ("level", "--level: expected a level from 1 (coarsest) to 4 (finest), got 7"),
    ("finer", "area 1: its tolerance 2 is finer than the finest level: level 4 has tolerance 10"),
    ("points as areas", "expected a polygon layer, got Point"),
    ("empty areas", "expected polygons with a tolerance in tol, found none"),
    ("text field", "--tolerance-field name: expected a numeric field, got str"),
    ("no such field", "has no field 'height'; its fields: tol"),
    ("no crs", "points.gpkg: the hierarchy has a CRS and points.gpkg has none, so there is no transform"),
    ("no prj", "bare.shp: the hierarchy has a CRS and bare.shp has none, so there is no transform"),
    ("areas as points", "expected a layer of single points, got Polygon"),
    ("extension", "expected a .2dm, .obj or .ply file, or --format"),
    ("utm of projected", "--target-crs utm: the hierarchy is not in geographic coordinates"),
])
def test_bad_input_gets_one_line(stored, tmp_path, capsys, case, message):
    _, s = stored("alps")
    _, projected = stored("helens")
    from shapely.geometry import Point
    area = map_box(s, 10, 10, 50, 50)
    areas = write_layer(tmp_path / "areas.gpkg", "Polygon", [(area, {"tol": 2.0})])
    empty = write_layer(tmp_path / "empty.gpkg", "Polygon", [])
    named = write_layer(tmp_path / "named.gpkg", "Polygon", [(area, {"name": "a"})], properties={"name": "str"})
    points = write_layer(tmp_path / "points.gpkg", "Point", [(Point(6.1, 45.1), {"tol": 1.0})], crs=None)
    bare = tmp_path / "bare.shp"  # a shapefile without .prj: no CRS at all
    with fiona.open(bare, "w", driver="ESRI Shapefile", schema={"geometry": "Point", "properties": {}}) as sink:
        sink.write({"geometry": mapping(Point(6.1, 45.1)), "properties": {}})
    foreign = write_layer(tmp_path / "foreign.gpkg", "Point", [(Point(6.1, 45.1), {"tol": 1.0})])
    out = str(tmp_path / "out.gpkg")
    argv = {
        "not aht": ["extract", str(tmp_path / "areas.gpkg") + "-missing", out],
        "foreign gpkg": ["extract", foreign, out],
        "level": ["extract", s.path, out, "--level", "7"],
        "finer": ["extract", s.path, out, "--areas", areas, "--tolerance-field", "tol"],
        "points as areas": ["extract", s.path, out, "--areas", foreign, "--tolerance-field", "tol"],
        "empty areas": ["extract", s.path, out, "--areas", empty, "--tolerance-field", "tol"],
        "text field": ["extract", s.path, out, "--areas", named, "--tolerance-field", "name"],
        "no such field": ["extract", s.path, out, "--areas", areas, "--tolerance-field", "height"],
        "no crs": ["sample", s.path, points, out],
        "no prj": ["sample", s.path, str(bare), out],
        "areas as points": ["sample", s.path, areas, out],
        "extension": ["export", s.path, str(tmp_path / "mesh.stl")],
        "utm of projected": ["export", projected.path, str(tmp_path / "m.2dm"), "--target-crs", "utm"],
    }[case]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out.gpkg").exists() and not list(tmp_path.glob(".*part*"))


@pytest.mark.parametrize("odd, message", [
    ("MULTIPOINT ((6.2 45.3))", "feature 2 is a Multi Point, expected a point (the layer is declared Point)"),
    ("POLYGON ((6.2 45.3, 6.21 45.3, 6.21 45.31, 6.2 45.3))",
     "feature 2 is a Polygon, expected a point (the layer is declared Point)"),
])
def test_sample_refuses_a_point_layer_holding_another_geometry(stored, tmp_path, capsys, odd, message):
    """Issue 31: GeoPackage lets a layer declared Point hold a MULTIPOINT or a POLYGON row (GDAL warns);
    GetX() of one gave 0 or its first vertex. Refused in one line, naming the feature."""
    from osgeo import ogr, osr

    _, s = stored("alps")
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(4326)
    path = tmp_path / "points.gpkg"
    ds = ogr.GetDriverByName("GPKG").CreateDataSource(str(path))
    layer = ds.CreateLayer("points", srs, ogr.wkbPoint)
    for wkt in ("POINT (6.2 45.3)", odd):
        feature = ogr.Feature(layer.GetLayerDefn())
        feature.SetGeometry(ogr.CreateGeometryFromWkt(wkt))
        layer.CreateFeature(feature)
    ds = None
    out = tmp_path / "out.gpkg"
    assert cli.main(["sample", s.path, str(path), str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "ogr2ogr -explodecollections" in err, err
    assert not out.exists()
