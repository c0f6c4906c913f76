# SPDX-License-Identifier: GPL-2.0-or-later
"""aht:extracttin, aht:sampleheights, aht:exportmesh and aht:exportterrain through qgis_process (and the toolbox's way
for loading a mesh), on hierarchies the plugin built from real DEMs."""
import json
import subprocess

import fiona
import numpy as np
import pyproj
import pytest
from osgeo import ogr
from shapely.geometry import Point, box, mapping
from shapely.ops import transform
from shapely.vectorized import contains, touches

from core.tools.extract import extract_tin
from core.tools.locate import locate
from core.tools.stored import open_hierarchy
from invariants import check_tin
from plugin_env import SAMPLE_DEM, gpkg_tables, headless_env, query, real_dem
from test_toolbox import QGIS_PYTHON_PLUGINS, toolbox_run

TO_UTM_32 = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)


@pytest.fixture(scope="session")
def built(run_algorithm, srtm_crop, tmp_path_factory):
    """built(name) -> (DEM path, hierarchy GeoPackage) made by aht:hierarchicaltin through qgis_process."""
    folder = tmp_path_factory.mktemp("built")
    dems = {"alps": lambda: srtm_crop, "washington": lambda: SAMPLE_DEM,
            "helens": lambda: real_dem("SainteHelens.dem")}
    cache = {}

    def get(name):
        if name not in cache:
            output = folder / f"{name}.gpkg"
            done, _ = run_algorithm(INPUT=dems[name](), TOLERANCES="80,40,20,10", OUTPUT=output)
            assert done.returncode == 0, done.stdout + done.stderr
            cache[name] = dems[name](), output
        return cache[name]
    return get


def write_layer(path, geometry_type, features, crs="EPSG:4326", properties=None):
    schema = {"geometry": geometry_type, "properties": properties or {"tol": "float"}}
    with fiona.open(path, "w", driver="GPKG", schema=schema, crs=crs) as sink:
        sink.writerecords({"geometry": mapping(g), "properties": p} for g, p in features)
    return path


def map_box(stored, c0, r0, c1, r1):
    (x0, x1), (y0, y1) = (sorted(v) for v in zip(stored.to_map(r0, c0), stored.to_map(r1, c1)))
    return box(x0, y0, x1, y1)


def read_tin(path):
    """(tri_id, level, max_error, (n, 3, 3) corners) of an extracted TIN, read with OGR."""
    ds = ogr.Open(str(path))
    layer = ds.GetLayer(0)
    assert ogr.GT_Flatten(layer.GetGeomType()) == ogr.wkbPolygon and ogr.GT_HasZ(layer.GetGeomType())
    rows = [(f["tri_id"], f["level"], f["max_error"], f.GetGeometryRef().GetGeometryRef(0).GetPoints()[:3])
            for f in layer]
    return (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
            np.array([r[3] for r in rows]))


def test_the_provider_lists_the_algorithms_that_use_a_hierarchy(qgis_process):
    done = qgis_process("list")
    assert done.returncode == 0, done.stderr
    for line in ("aht:extracttin\tExtract TIN from hierarchy", "aht:sampleheights\tHeights from hierarchy at points",
                 "aht:exportmesh\tExport hierarchy level as mesh",
                 "aht:exportterrain\tExport hierarchy as Cesium terrain"):
        assert line in done.stdout


@pytest.mark.parametrize("algorithm, parameters", [
    ("extracttin", ("HIERARCHY", "LEVEL", "AREAS", "TOLERANCE_FIELD", "OUTSIDE_TOLERANCE", "OUTPUT")),
    ("sampleheights", ("HIERARCHY", "INPUT", "LEVEL", "OUTPUT")),
    ("exportmesh", ("HIERARCHY", "LEVEL", "FORMAT", "TARGET_CRS", "LOAD_MESH", "OUTPUT")),
    ("exportterrain", ("HIERARCHY", "WORKERS", "OUTPUT")),
])
def test_help_names_every_parameter(qgis_process, algorithm, parameters):
    done = qgis_process("help", f"aht:{algorithm}")
    assert done.returncode == 0, done.stderr
    for name in parameters:
        assert f"\n{name}: " in done.stdout, name


@pytest.mark.parametrize("name", ["alps", "washington"])
@pytest.mark.parametrize("level", [1, 3, None])
def test_extract_a_level_unchanged(built, run, tmp_path, name, level):
    _, gpkg = built(name)
    output = tmp_path / "level.gpkg"
    parameters = dict(HIERARCHY=gpkg, OUTPUT=output, **({} if level is None else {"LEVEL": level}))
    done, _ = run("extracttin", **parameters)
    assert done.returncode == 0, done.stdout + done.stderr
    k = level or 4
    tri_id, levels, error, corners = read_tin(output)
    expected = query(gpkg, f"SELECT tri_id, max_error FROM level_{k} ORDER BY tri_id")
    order = np.argsort(tri_id)
    assert tri_id[order].tolist() == [row[0] for row in expected]
    assert error[order].tolist() == [row[1] for row in expected] and (levels == k).all()
    s = open_hierarchy(gpkg)
    T = s.hierarchy.levels[k - 1].triangles[tri_id[order] - s.first_id(k)]
    assert (corners[order][:, :, 2] == s.hierarchy.point_z[T]).all()


@pytest.mark.parametrize("name", ["alps", "helens"])
def test_extract_by_area_is_crack_free_and_within_each_area_tolerance(built, run, tmp_path, name):
    dem_path, gpkg = built(name)
    s = open_hierarchy(gpkg)
    from core import read_dem
    dem = read_dem(dem_path)
    areas = [(map_box(s, 30.3, 40.6, 120.2, 150.1), 10.0), (map_box(s, 100.4, 20.2, 170.7, 90.3), 20.0)]
    if name == "alps":  # the areas in another CRS: UTM 32 N
        layer = write_layer(tmp_path / "areas.gpkg", "Polygon",
                            [(transform(TO_UTM_32.transform, a), {"tol": t}) for a, t in areas], crs="EPSG:32632")
    else:
        layer = write_layer(tmp_path / "areas.gpkg", "Polygon", [(a, {"tol": t}) for a, t in areas],
                            crs=pyproj.CRS(s.crs_wkt).to_wkt())
    output = tmp_path / "mixed.gpkg"
    done, answer = run("extracttin", HIERARCHY=gpkg, LEVEL=0, AREAS=layer, TOLERANCE_FIELD="tol",
                       OUTSIDE_TOLERANCE=80, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    tri_id, levels, _, corners = read_tin(output)
    assert set(levels.tolist()) >= {1, 3, 4}
    assert any("triangles:" in line and "of level 4" in line for line in answer["log"]["info"])
    # The triangles the core picks for the same areas, in the hierarchy's CRS.
    assert sorted(tri_id.tolist()) == sorted(extract_tin(s, areas=areas, outside=80).tri_id.tolist())
    # Through the independent checker: no gap, overlap or T-junction; each area's tolerance at every post.
    h = s.hierarchy
    T = np.concatenate([h.levels[k - 1].triangles[tri_id[levels == k] - s.first_id(k)] for k in range(1, 5)])
    rows, cols = h.shape
    r, c = np.mgrid[0:rows, 0:cols]
    x, y = s.to_map(r, c)
    tolerance = np.full(h.shape, 80.0)
    for polygon, wanted in areas:
        held = contains(polygon, x, y) | touches(polygon, x, y)
        tolerance[held] = np.minimum(tolerance[held], wanted)
    check_tin(h.point_row, h.point_col, h.point_z, T, dem.z, dem.valid, tolerance, where=f"{name} extracted")


def test_sample_heights_of_points_in_another_crs(built, run, tmp_path):
    _, gpkg = built("alps")
    s = open_hierarchy(gpkg)
    rng = np.random.default_rng(5)
    row, col = rng.uniform(-10, 210, 500), rng.uniform(-10, 210, 500)
    x, y = s.to_map(row, col)
    ux, uy = TO_UTM_32.transform(x, y)
    points = write_layer(tmp_path / "points.gpkg", "Point",
                         [(Point(a, b), {"name": f"p{i}", "z_tin": -1.0, "rank": i})
                          for i, (a, b) in enumerate(zip(ux, uy))],
                         crs="EPSG:32632", properties={"name": "str", "z_tin": "float", "rank": "int"})
    output = tmp_path / "sampled.gpkg"
    done, answer = run("sampleheights", HIERARCHY=gpkg, INPUT=points, LEVEL=3, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    expected = locate(s.hierarchy, 3, row, col)
    outside = int((expected.triangle < 0).sum())
    assert 0 < outside < 500
    assert any(f"{500 - outside} points sampled on level 3; {outside} outside the TIN got NULL" in line
               for line in answer["log"]["info"])
    with fiona.open(output) as layer:
        assert list(layer.schema["properties"]) == ["name", "rank", "z_tin", "tri_id"]
        assert pyproj.CRS(layer.crs_wkt).to_epsg() == 32632
        got = sorted(layer, key=lambda f: f.properties["rank"])
    z = np.array([np.nan if f.properties["z_tin"] is None else f.properties["z_tin"] for f in got])
    assert np.allclose(z, expected.z, equal_nan=True, rtol=0, atol=1e-6)
    assert [f.properties["tri_id"] for f in got] == [None if t < 0 else s.first_id(3) + t
                                                     for t in expected.triangle.tolist()]
    # Against brute force: the height of the plane through the holding triangle's three corners.
    h = s.hierarchy
    lv = h.levels[2]
    for f, r, c in zip(got[:50], row, col):
        if f.properties["tri_id"] is None:
            continue
        V = lv.triangles[f.properties["tri_id"] - s.first_id(3)]
        A = np.column_stack([h.point_row[V], h.point_col[V], np.ones(3)])
        assert abs(np.linalg.solve(A, h.point_z[V]) @ [r, c, 1] - f.properties["z_tin"]) < 1e-6


def test_a_2dm_mesh_loads_in_qgis_with_its_counts_heights_and_3d_renderer(built, profile, tmp_path):
    _, gpkg = built("alps")
    output = tmp_path / "alps.2dm"
    report = toolbox_run(profile, algorithm="aht:exportmesh",
                         parameters={"HIERARCHY": str(gpkg), "LEVEL": 3, "FORMAT": 0, "TARGET_CRS": "EPSG:32632",
                                     "LOAD_MESH": True, "OUTPUT": str(output)})
    assert report["ok"], report["messages"]
    n_points, n_triangles = query(gpkg, "SELECT n_points, n_triangles FROM levels WHERE level = 3")[0]
    [mesh] = report["layers"]
    assert mesh["mesh"] and mesh["valid"]
    assert (mesh["vertices"], mesh["faces"]) == (n_points, n_triangles)
    assert mesh["dataset_groups"] == ["Bed Elevation"]
    assert mesh["crs"] == "EPSG:32632" and mesh["renderer_3d"] == "mesh"


@pytest.mark.parametrize("project_crs", ["EPSG:4326", "EPSG:32619"])
def test_a_loaded_mesh_says_how_to_reach_the_3d_view(built, profile, tmp_path, project_crs):
    # A project opened on a DEM tile stays in its EPSG:4326, which New 3D Map View refuses ("does not support
    # unprojected coordinate reference systems"): the log names the CRS to set, where, and the menu after it.
    _, gpkg = built("washington")
    report = toolbox_run(profile, algorithm="aht:exportmesh", project_crs=project_crs,
                         parameters={"HIERARCHY": str(gpkg), "TARGET_CRS": "EPSG:32619", "LOAD_MESH": True,
                                     "OUTPUT": str(tmp_path / "washington.2dm")})
    assert report["ok"], report["messages"]
    [mesh] = report["layers"]
    assert mesh["crs"] == "EPSG:32619" and mesh["renderer_3d"] == "mesh"
    assert report["project_crs"] == project_crs, "an algorithm must not change the project's CRS"
    lines = [line for kind in ("info", "warning") for line in report["messages"][kind] if "3D view" in line]
    menu = "View > 3D Map Views > New 3D Map View"
    if project_crs == "EPSG:4326":
        [line] = [line for line in report["messages"]["warning"] if menu in line]
        assert "set the project CRS to EPSG:32619" in line, line
        assert "Project > Properties > CRS" in line and "status bar" in line, line
        assert line.index("EPSG:32619") < line.index(menu), "first the CRS, then the menu"
    else:
        assert lines == [f"For a 3D view of the mesh: {menu}"], lines


def test_a_geographic_hierarchy_suggests_its_utm_zone_and_meshcontours_runs(built, run, profile, tmp_path):
    _, gpkg = built("washington")
    output = tmp_path / "washington.2dm"
    done, answer = run("exportmesh", HIERARCHY=gpkg, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    assert any("EPSG:32619" in line for line in answer["log"]["warning"])
    # qgis_process 3.22 cannot pass DATASET_TIME (a map) on its command line: processing.run does.
    contours = tmp_path / "contours.gpkg"
    report = toolbox_run(profile, algorithm="native:meshcontours", via="processing.run", parameters={
        "INPUT": str(output), "DATASET_GROUPS": [0], "DATASET_TIME": {"type": "static"}, "INCREMENT": 100,
        "MINIMUM": 300, "MAXIMUM": 1900, "CRS_OUTPUT": "EPSG:4326", "OUTPUT_LINES": str(contours),
        "OUTPUT_POLYGONS": str(tmp_path / "bands.gpkg")})
    assert report["ok"], report["messages"]
    levels = sorted({row[0] for row in query(contours, "SELECT value FROM contours")})
    assert len(levels) >= 10 and min(levels) >= 300 and max(levels) <= 1900


@pytest.mark.parametrize("fmt, extension", [(1, "obj"), (2, "ply")])
def test_obj_and_ply_hold_every_vertex_and_face(built, run, tmp_path, fmt, extension):
    _, gpkg = built("washington")
    output = tmp_path / f"washington.{extension}"
    done, _ = run("exportmesh", HIERARCHY=gpkg, LEVEL=2, FORMAT=fmt, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    n_points, n_triangles = query(gpkg, "SELECT n_points, n_triangles FROM levels WHERE level = 2")[0]
    data = output.read_bytes()
    if extension == "obj":
        lines = data.decode("ascii").splitlines()
        assert sum(line.startswith("v ") for line in lines) == n_points
        assert sum(line.startswith("f ") for line in lines) == n_triangles
    else:
        assert f"element vertex {n_points}\n".encode() in data and f"element face {n_triangles}\n".encode() in data


def test_a_temporary_mesh_output_takes_the_format_extension(built, run):
    _, gpkg = built("washington")
    done, answer = run("exportmesh", HIERARCHY=gpkg, FORMAT=1, OUTPUT="TEMPORARY_OUTPUT")
    assert done.returncode == 0, done.stdout + done.stderr
    assert answer["results"]["OUTPUT"].endswith(".obj")


def test_cesium_terrain_from_qgis_process_is_the_cores_byte_for_byte(built, run, tmp_path):
    """Two workers in QGIS, one in the core alone: the same files (tests/core/test_terrain.py decodes them)."""
    from core.tools.terrain import write_terrain

    _, gpkg = built("washington")
    output = tmp_path / "tiles"
    done, answer = run("exportterrain", HIERARCHY=gpkg, WORKERS=2, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    figures = write_terrain(gpkg, tmp_path / "core", workers=1)
    files = sorted(p.relative_to(output) for p in output.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "core") for p in (tmp_path / "core").rglob("*") if p.is_file())
    assert all((output / f).read_bytes() == (tmp_path / "core" / f).read_bytes() for f in files)
    assert answer["results"]["TILES"] == sum(figures["tiles"]) == len(files) - 1  # and layer.json
    info = "\n".join(answer["log"]["info"]) if isinstance(answer["log"]["info"], list) else answer["log"]["info"]
    assert "vertical datum" in info and "Zoom 12 (geometric error 18.82 m): level 4" in info
    done, _ = run("exportterrain", HIERARCHY=gpkg, OUTPUT=output)
    assert done.returncode != 0 and "expected a new or empty folder" in done.stdout + done.stderr


def test_the_hierarchy_indexes_parent_id_on_every_level(built):
    _, gpkg = built("washington")
    indexed = {row[0] for row in query(gpkg, "SELECT tbl_name FROM sqlite_master WHERE type = 'index' "
                                             "AND sql LIKE '%(parent_id)%'")}
    assert indexed == {f"level_{k}" for k in range(1, 5)}
    plan = " ".join(map(str, query(gpkg, "EXPLAIN QUERY PLAN SELECT tri_id FROM level_3 WHERE parent_id = 5")))
    assert "USING INDEX" in plan


@pytest.mark.parametrize("case, message", [
    ("not aht", "HIERARCHY: "),
    ("level", "LEVEL: expected a level from 1 (coarsest) to 4 (finest), got 9"),
    ("finer", "area 1: its tolerance 2 is finer than the finest level: level 4 has tolerance 10"),
    ("outside finer", "the outside tolerance 5 is finer than the finest level: level 4 has tolerance 10"),
    ("empty areas", "AREAS: expected polygons with a tolerance in tol, found none"),
    ("point areas", "AREAS: expected a polygon layer, got Point"),
    ("no areas", "AREAS: level 0 (by area) needs a polygon layer of areas"),
    ("points without crs", "INPUT: the hierarchy has a CRS and INPUT has none, so there is no transform"),
    ("sample level", "LEVEL: expected a level from 1 (coarsest) to 4 (finest), got 5"),
    ("mesh level", "LEVEL: expected a level from 1 (coarsest) to 4 (finest), got 6"),
    ("mesh extension", "expected a file name ending in .2dm"),
])
def test_bad_input_gets_one_clear_line(built, run, tmp_path, case, message):
    dem, gpkg = built("washington")
    s = open_hierarchy(gpkg)
    area = map_box(s, 10, 10, 50, 50)
    areas = write_layer(tmp_path / "areas.gpkg", "Polygon", [(area, {"tol": 2.0})])
    empty = write_layer(tmp_path / "empty.gpkg", "Polygon", [])
    points = write_layer(tmp_path / "points.gpkg", "Point", [(Point(-71.3, 44.27), {"tol": 20.0})])
    bare = tmp_path / "bare.shp"  # no .prj: no CRS
    with fiona.open(bare, "w", driver="ESRI Shapefile", schema={"geometry": "Point", "properties": {}}) as sink:
        sink.write({"geometry": mapping(Point(-71.3, 44.27)), "properties": {}})
    out = tmp_path / "out.gpkg"
    algorithm, parameters = {
        "not aht": ("extracttin", dict(HIERARCHY=areas, OUTPUT=out)),
        "level": ("extracttin", dict(HIERARCHY=gpkg, LEVEL=9, OUTPUT=out)),
        "finer": ("extracttin", dict(HIERARCHY=gpkg, LEVEL=0, AREAS=areas, TOLERANCE_FIELD="tol", OUTPUT=out)),
        "outside finer": ("extracttin", dict(HIERARCHY=gpkg, LEVEL=0, AREAS=areas, TOLERANCE_FIELD="tol",
                                             OUTSIDE_TOLERANCE=5, OUTPUT=out)),
        "empty areas": ("extracttin", dict(HIERARCHY=gpkg, LEVEL=0, AREAS=empty, TOLERANCE_FIELD="tol", OUTPUT=out)),
        "point areas": ("extracttin", dict(HIERARCHY=gpkg, LEVEL=0, AREAS=points, TOLERANCE_FIELD="tol",
                                           OUTPUT=out)),
        "no areas": ("extracttin", dict(HIERARCHY=gpkg, LEVEL=0, OUTPUT=out)),
        "points without crs": ("sampleheights", dict(HIERARCHY=gpkg, INPUT=bare, OUTPUT=out)),
        "sample level": ("sampleheights", dict(HIERARCHY=gpkg, INPUT=points, LEVEL=5, OUTPUT=out)),
        "mesh level": ("exportmesh", dict(HIERARCHY=gpkg, LEVEL=6, OUTPUT=tmp_path / "m.2dm")),
        "mesh extension": ("exportmesh", dict(HIERARCHY=gpkg, FORMAT=0, OUTPUT=tmp_path / "m.obj")),
    }[case]
    done, _ = run(algorithm, **parameters)
    assert done.returncode == 1, done.stdout + done.stderr
    assert message in done.stderr and "Traceback" not in done.stdout + done.stderr, done.stderr
    assert not out.exists() and not list(tmp_path.glob("m.*"))
    if case == "not aht":
        assert "expected a GeoPackage written by aht" in done.stderr
    del dem


LOADED_LAYER_RUN = """
import json, sys
from qgis.core import QgsApplication, QgsProject, QgsVectorLayer
app = QgsApplication([], False)
app.initQgis()
import processing
from processing.core.Processing import Processing
Processing.initialize()
import aht
plugin = aht.classFactory(None)
plugin.initProcessing()
hierarchy, out = sys.argv[1], sys.argv[2]
layer = QgsVectorLayer(hierarchy + "|layername=level_2", "loaded level 2", "ogr")
QgsProject.instance().addMapLayer(layer)
results = {}
for how, value in (("object", layer), ("id", layer.id()), ("name", layer.name())):
    target = out + how + ".gpkg"
    results[how] = processing.run("aht:extracttin", {"HIERARCHY": value, "LEVEL": 3, "OUTPUT": target})["OUTPUT"]
print(json.dumps(results))
"""


def test_a_loaded_level_layer_serves_as_the_hierarchy(built, profile, tmp_path):
    """HIERARCHY offers the loaded layers: a level_N layer of an aht GeoPackage, as the dialog passes
    it (the layer), by its id or by its name, stands for its file."""
    _, hierarchy = built("washington")
    plugins = profile / "profiles" / "default" / "python" / "plugins"
    done = subprocess.run(["/usr/bin/python3", "-c", LOADED_LAYER_RUN, str(hierarchy), str(tmp_path / "via_")],
                          capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
                          env=headless_env(profile, PYTHONPATH=f"{plugins}:{QGIS_PYTHON_PLUGINS}"))
    assert done.returncode == 0, done.stdout + done.stderr
    results = json.loads(done.stdout.strip().splitlines()[-1])
    level_3 = query(hierarchy, "SELECT count(*) FROM level_3")[0][0]
    for how in ("object", "id", "name"):
        assert query(results[how], "SELECT count(*) FROM " + gpkg_tables(results[how])[0]) == [(level_3,)], how
