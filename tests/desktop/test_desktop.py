# SPDX-License-Identifier: GPL-2.0-or-later
"""The packaged plugin in the real QGIS desktop, driven through its real dialogs (desktop_driver.py): what a
run puts in the project. A dialog run loads the levels (file or temporary output) into a group named after
the DEM, finest level visible; so do the batch interface with "Load layers on completion" ticked and
processing.runAndLoadResults(); nothing loads with the box unticked, nor from a model whose TIN is an
intermediate step. The terrain export's dialog writes the tiles of a loaded level's hierarchy. The Help
button opens the algorithm's page; the finest level of a whole SRTM tile is drawn and its drawing time
printed."""
import re
import sqlite3
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

import data

DEM = "mount_washington_srtm3"
BIG_DEM = data.DEM_DIR / "N44W072.hgt"


def only_group(tree, name):
    """The one node at the top of the layer tree: a group called `name`; its layers."""
    assert [node.get("group") for node in tree] == [name], tree
    children = tree[0]["children"]
    assert all("layer" in child for child in children), children
    return children


def default_renderers(path):
    """{table: (renderer type, attribute)} of the default styles the GeoPackage holds."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        rows = con.execute("SELECT f_table_name, styleQML FROM layer_styles WHERE useAsDefault").fetchall()
    finally:
        con.close()
    found = {}
    for table, qml in rows:
        renderer = re.search(r"<renderer-v2 [^>]*>", qml).group(0)
        kind, attribute = re.search(r'type="([^"]*)"', renderer), re.search(r'attr="([^"]*)"', renderer)
        found[table] = (kind.group(1), attribute.group(1).replace("&quot;", '"') if attribute else None)
    return found


def check_run_layers(layers, stem, source, tolerances):
    """One run's layers, in their order: points, the levels coarse to fine, the levels table; styled with
    the GeoPackage's default styles; only the finest level visible (and its legend open)."""
    names = [layer["layer"] for layer in layers]
    assert names == ([f"{stem} points"] + [f"{stem} level {k} ({t} m)" for k, t in enumerate(tolerances, 1)]
                     + [f"{stem} levels"])
    tables = ["points"] + [f"level_{k}" for k in range(1, len(tolerances) + 1)] + ["levels"]
    assert [layer["source"] for layer in layers] == [f"{source}|layername={table}" for table in tables]
    assert all(layer["valid"] and layer["features"] > 0 for layer in layers), layers
    if Path(source).is_file():  # QGIS deletes a temporary output as it quits
        stored = default_renderers(source)
        assert {table: (layer["renderer"], layer.get("attribute")) for table, layer in zip(tables, layers)
                if table in stored} == stored
        assert all(f"level_{k}" in stored for k in range(1, len(tolerances) + 1)), stored
    assert all(layer["renderer"] not in (None, "singleSymbol") for layer in layers[:-1]), "QGIS's default style"
    assert [layer["visible"] for layer in layers[:-1]] == [False] * len(tolerances) + [True]
    assert [layer["expanded"] for layer in layers[:-1]] == [False] * len(tolerances) + [True]
    assert layers[-1]["features"] == len(tolerances)


def test_the_dialog_offers_open_output_ticked_by_default(desktop):
    run = desktop.scenario("dialog_file")
    assert run["parameter_types"] == {"OUTPUT": "vectorDestination"}
    assert run["open_checkbox"] == {"present": True, "checked": True, "in_output_widget": True}
    # A GeoPackage file, or a temporary one: no memory layer, no database table, no other format.
    assert [entry for entry in run["menu"] if "Temporary" in entry or "File" in entry] == run["menu"], run["menu"]
    assert "GeoPackage" in run["file_filter"] and "SHP" not in run["file_filter"], run["file_filter"]


def test_a_dialog_run_to_a_file_loads_its_levels_in_a_group_named_after_the_dem(desktop):
    run = desktop.scenario("dialog_file")
    output = str(desktop.work / "dialog.gpkg")
    assert run["finished"] and run["ok"]
    assert run["results"] == {"OUTPUT": output, "LEVELS": "3", "FINEST": f"{output}|layername=level_3"}
    check_run_layers(only_group(run["tree"], DEM), "dialog", output, (80, 40, 20))


def test_a_dialog_run_to_a_temporary_file_loads_its_levels_named_after_the_dem(desktop):
    run = desktop.scenario("dialog_temporary")
    assert "temporary" in run["output_chosen"].lower()
    output = run["results"]["OUTPUT"]
    assert output.endswith(".gpkg") and run["written"], output
    assert not output.startswith(str(desktop.work))
    check_run_layers(only_group(run["tree"], DEM), DEM, output, (80, 40))


def test_the_dialog_with_open_output_unticked_loads_nothing(desktop):
    run = desktop.scenario("dialog_unticked")
    assert run["ok"] and (desktop.work / "unticked.gpkg").is_file()
    assert run["tree"] == []


def test_the_batch_interface_loads_each_run_when_asked_the_last_on_top(desktop):
    run = desktop.scenario("batch_loading")
    assert run["load_checkbox_text"] == "Load layers on completion"
    assert run["written"] == [True, True]
    layers = only_group(run["tree"], DEM)  # both runs are of the same DEM: one group
    check_run_layers(layers[:3], "batch_b", str(desktop.work / "batch_b.gpkg"), (60,))
    check_run_layers(layers[3:], "batch_a", str(desktop.work / "batch_a.gpkg"), (80, 40))


def test_the_batch_interface_loads_nothing_when_not_asked(desktop):
    run = desktop.scenario("batch_not_loading")
    assert run["written"] == [True]
    assert run["tree"] == []


def test_run_and_load_results_loads_the_levels(desktop):
    run = desktop.scenario("run_and_load_results")
    output = str(desktop.work / "runandload.gpkg")
    assert run["results"]["OUTPUT"] == output
    check_run_layers(only_group(run["tree"], DEM), "runandload", output, (80, 40))


def test_a_model_with_the_tin_as_an_intermediate_step_loads_only_its_own_output(desktop):
    run = desktop.scenario("model_intermediate")
    assert run["finished"] and run["ok"], run
    [centroids] = run["tree"]
    assert centroids["layer"] == "Centroids" and centroids["valid"]
    # FINEST chained: one centroid per triangle of the finest level (the same DEM and tolerances as
    # the processing.runAndLoadResults() run)
    finest = only_group(desktop.scenario("run_and_load_results")["tree"], DEM)[2]
    assert centroids["features"] == finest["features"]


def test_a_model_with_the_tin_as_an_output_loads_it_in_its_group(desktop):
    run = desktop.scenario("model_final")
    assert run["finished"] and run["ok"], run
    assert run["parameter_types"]["tin:Hierarchy"] == "vectorDestination"
    output = str(desktop.work / "model_hierarchy.gpkg")
    assert run["results"]["tin:Hierarchy"] == output
    # The centroids, loaded after the hierarchy, go above its group (not into it).
    centroids, group = run["tree"]
    assert centroids["layer"] == "Centroids"
    check_run_layers(only_group([group], DEM), "model_hierarchy", output, (80, 40))


def test_the_terrain_dialog_writes_the_pyramid_of_a_loaded_level_and_loads_nothing(desktop):
    run = desktop.scenario("terrain_dialog")
    folder = str(desktop.work / "terrain_tiles")
    (picked,) = run["picked"]
    assert picked["chosen"].startswith("terrain level 2") and picked["value"] == run["level_id"], run["picked"]
    assert run["parameter_types"] == {"OUTPUT": "folderDestination"}
    assert run["finished"] and run["ok"], run
    assert run["results"]["OUTPUT"] == folder
    assert run["layer_json"] and int(run["results"]["TILES"]) == run["terrain_files"] > 2, run
    assert [layer["layer"] for layer in run["tree"]] == ["terrain level 2"]  # a folder of tiles is no layer


def test_the_help_button_opens_the_algorithms_page(desktop):
    run = desktop.scenario("help_button")
    assert run["button"]
    assert run["opened"] == [run["help_url"]]
    url = urlparse(run["help_url"])
    assert url.scheme == "file", run["help_url"]
    page = Path(unquote(url.path))
    assert page.is_file(), page
    assert "TIN" in page.read_text(encoding="utf-8", errors="replace")


def test_the_finest_level_of_a_whole_tile_is_drawn(desktop):
    if not BIG_DEM.is_file():
        pytest.skip(f"{BIG_DEM} is not here: set AHT_DEM_DIR to the folder of the project's real DEMs")
    run = desktop.scenario("drawing_time")
    assert run["finished"] and run["ok"]
    layers = only_group(run["tree"], "N44W072")
    check_run_layers(layers, "N44W072_tin", str(desktop.work / "N44W072_tin.gpkg"), (80, 40, 20, 10))
    assert run["visible_layers"] == ["N44W072_tin level 4 (10 m)"]
    assert len(run["render_seconds"]) == 3  # the times themselves are printed at the end, not asserted
    assert (desktop.shots / "desktop_levels.png").stat().st_size > 10_000


def test_screenshots_were_taken(desktop):
    desktop.scenario("sample_screenshot")
    for name in ("dialog.png", "desktop_sample.png"):
        assert (desktop.shots / name).stat().st_size > 10_000, name


def test_qgis_ran_without_blocking_dialogs_or_errors_and_ended_cleanly(desktop):
    assert desktop.report is not None, "QGIS wrote no report:\n" + desktop.log[-5000:]
    assert desktop.report["current"] is None, f"stalled in {desktop.report['current']}:\n{desktop.log[-5000:]}"
    assert desktop.report["unexpected_dialogs"] == []
    assert desktop.report["critical_log"] == []
    assert desktop.returncode == 0, desktop.log[-5000:]
    assert desktop.leftovers == [], "processes left behind"
