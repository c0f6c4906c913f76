# SPDX-License-Identifier: GPL-2.0-or-later
"""The styles the packaged plugin stores, as QGIS itself reads them from the GeoPackage: a level
opens drawing the terrain, with its fields' aliases and tri_id as its display field, the terrain
outlined and the error classes further styles by name; how long QGIS takes to draw it at full extent
(printed); the names and style of what aht:extracttin and aht:sampleheights load."""
import json
import subprocess

import fiona
import pytest
from shapely.geometry import Point, mapping

from plugin_env import SAMPLE_DEM, headless_env, real_dem
from test_toolbox import toolbox_run

# Opens LAYER of GPKG as QGIS does (its default style from layer_styles), says what it got, and draws it
# at full extent, 1000 x 1000 pixels, RUNS times with a QgsMapRendererSequentialJob.
OPEN_AND_DRAW = r"""
import json, sys, time
from qgis.core import (QgsApplication, QgsMapRendererSequentialJob, QgsMapSettings, QgsVectorLayer)
from qgis.PyQt.QtCore import QSize
from qgis.PyQt.QtGui import QColor
from qgis.PyQt.QtXml import QDomDocument

gpkg, name, runs = sys.argv[1], sys.argv[2], int(sys.argv[3])
app = QgsApplication([], False)
app.initQgis()
layer = QgsVectorLayer(f"{gpkg}|layername={name}", name, "ogr")
renderer = layer.renderer()
feature = next(layer.getFeatures())
index = layer.fields().indexOf("max_error")
setup = layer.editorWidgetSetup(index)
formatter = QgsApplication.fieldFormatterRegistry().fieldFormatter(setup.type())
report = {"valid": layer.isValid(), "features": layer.featureCount(), "renderer": renderer.type(),
          "attribute": renderer.classAttribute(), "labels": [r.label() for r in renderer.ranges()],
          "display": layer.displayExpression(),
          "aliases": {field.name(): field.alias() for field in layer.fields()},
          "max_error": [feature["max_error"], formatter.representValue(layer, index, setup.config(), None,
                                                                         feature["max_error"])]}
related, ids, names, _, _ = layer.listStylesInDatabase()
report["styles"] = names[:related]
qml, _ = layer.getStyleFromDatabase(ids[names.index(f"{name} error classes")])
errors = QgsVectorLayer(f"{gpkg}|layername={name}", name, "ogr")
document = QDomDocument()
document.setContent(qml)
ok, message = errors.importNamedStyle(document)
report["errors"] = {"ok": ok, "attribute": errors.renderer().classAttribute(),
                    "labels": [r.label() for r in errors.renderer().ranges()]}
settings = QgsMapSettings()
settings.setLayers([layer])
settings.setDestinationCrs(layer.crs())
settings.setBackgroundColor(QColor("white"))
settings.setOutputSize(QSize(1000, 1000))
settings.setExtent(layer.extent())
report["wall"], report["cpu"] = [], []
for _ in range(runs):
    job = QgsMapRendererSequentialJob(settings)
    wall, cpu = time.perf_counter(), time.process_time()
    job.start()
    job.waitForFinished()
    report["wall"].append(round(time.perf_counter() - wall, 3))
    report["cpu"].append(round(time.process_time() - cpu, 3))
print(json.dumps(report))
del layer, errors
app.exitQgis()
"""


def open_and_draw(profile, gpkg, layer, runs=3):
    done = subprocess.run(["/usr/bin/python3", "-c", OPEN_AND_DRAW, str(gpkg), layer, str(runs)],
                          capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL,
                          env=headless_env(profile))
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def sample(run_algorithm, tmp_path_factory):
    """The sample DEM at 80, 40, 20, 10 m (no level capped), built by the packaged plugin."""
    output = tmp_path_factory.mktemp("styles") / "washington.gpkg"
    done, _ = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40,20,10", OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    return output


def test_a_level_opens_as_terrain_with_named_fields_and_its_error_classes_by_name(profile, sample, capsys):
    got = open_and_draw(profile, sample, "level_4")
    assert got["valid"] and got["features"] > 1000
    assert got["renderer"] == "graduatedSymbol" and got["attribute"] == "z_max($geometry)"
    assert got["labels"][0].endswith(" m") and len(got["labels"]) >= 10  # 300 - 400 m ... 1900 - 2000 m
    assert got["display"] == '"tri_id"'  # Identify lists a triangle by its tri_id, not its split
    assert got["aliases"]["max_error"] == "largest error (m)" and got["aliases"]["tri_id"] == "triangle"
    value, shown = got["max_error"]
    assert shown == f"{value:.2f}"
    assert got["styles"] == ["level_4 terrain", "level_4 terrain, outlined", "level_4 error classes"]
    assert got["errors"]["ok"] and got["errors"]["attribute"] == "max_error"
    assert len(got["errors"]["labels"]) == 4  # every level holds its tolerance: no "capped" class
    with capsys.disabled():
        print(f"\nsample level 4 ({got['features']} triangles) at full extent, 1000 x 1000 px: "
              f"wall {got['wall']} s, CPU {got['cpu']} s")


def test_draw_time_of_a_whole_srtm_tile_printed(profile, run_algorithm, tmp_path, capsys):
    """N44W072 at 80, 40, 20, 10 m: its 10 m level, 269,013 triangles, as a run loads it."""
    output = tmp_path / "N44W072.gpkg"
    done, _ = run_algorithm(INPUT=real_dem("N44W072.hgt"), TOLERANCES="80,40,20,10", OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    got = open_and_draw(profile, output, "level_4", runs=3)
    assert got["features"] == 269013 and got["attribute"] == "z_max($geometry)"
    with capsys.disabled():
        print(f"\nN44W072 level 4 ({got['features']} triangles) at full extent, 1000 x 1000 px: "
              f"wall {got['wall']} s, CPU {got['cpu']} s")


def test_an_extracted_tin_is_named_after_its_hierarchy_and_drawn_by_level(profile, sample):
    report = toolbox_run(profile, algorithm="aht:extracttin", via="processing.runAndLoadResults",
                         parameters={"HIERARCHY": str(sample), "LEVEL": 2, "OUTPUT": "TEMPORARY_OUTPUT"})
    assert report["ok"], report["messages"]
    [tin] = report["layers"]
    assert tin["name"] == "washington TIN, level 2"
    assert tin["renderer"] == "categorizedSymbol" and tin["expressions"] == []


def test_sampled_points_are_named_after_their_input_layer(profile, sample, tmp_path):
    points = tmp_path / "huts.gpkg"
    schema = {"geometry": "Point", "properties": {"name": "str"}}
    with fiona.open(points, "w", driver="GPKG", schema=schema, crs="EPSG:4326", layer="huts") as sink:
        sink.write({"geometry": mapping(Point(-71.30, 44.27)), "properties": {"name": "summit"}})
    report = toolbox_run(profile, algorithm="aht:sampleheights", via="processing.runAndLoadResults",
                         parameters={"HIERARCHY": str(sample), "INPUT": str(points), "OUTPUT": "TEMPORARY_OUTPUT"})
    assert report["ok"], report["messages"]
    assert [layer["name"] for layer in report["layers"]] == ["huts with heights (level 4)"]
