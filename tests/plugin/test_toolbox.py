# SPDX-License-Identifier: GPL-2.0-or-later
"""The algorithm as the Processing toolbox, the batch interface, models and processing.run() drive it:
layers added only when asked, styled with a legend; stage texts and levels as they are done; cancel."""
import json
import subprocess
from pathlib import Path
from urllib.parse import urlparse

import pytest

from plugin_env import SAMPLE_DEM, headless_env, query

QGIS_PYTHON_PLUGINS = "/usr/share/qgis/python/plugins"  # where Debian's QGIS keeps `processing`
TOOLBOX_RUN = Path(__file__).with_name("toolbox_run.py")


def toolbox_run(profile, **spec):
    plugins = profile / "profiles" / "default" / "python" / "plugins"
    done = subprocess.run(["/usr/bin/python3", str(TOOLBOX_RUN), json.dumps(spec)],
                          capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL,
                          env=headless_env(profile, PYTHONPATH=f"{plugins}:{QGIS_PYTHON_PLUGINS}"))
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def parameters(output, tolerances="80,40,20", **more):
    return dict({"INPUT": str(SAMPLE_DEM), "TOLERANCES": tolerances, "OUTPUT": str(output)}, **more)


def test_layers_load_when_the_destination_asks_styled_with_a_legend(profile, tmp_path):
    output = tmp_path / "washington.gpkg"
    report = toolbox_run(profile, parameters=parameters(output), load=True)
    assert report["ok"], report["messages"]
    assert report["results"] == {"OUTPUT": str(output), "LEVELS": 3, "FINEST": f"{output}|layername=level_3"}
    layers = {layer["source"].split("layername=")[1]: layer for layer in report["layers"]}
    assert sorted(layers) == ["level_1", "level_2", "level_3", "levels", "points"]
    for k, tolerance in enumerate((80, 40, 20), 1):
        level = layers[f"level_{k}"]
        assert level["name"] == f"washington level {k} ({tolerance} m)"
        # A legend of classes in metres, from a quarter of the tolerance to above it (capped).
        assert level["renderer"] == "graduatedSymbol" and level["attribute"] == "max_error"
        bounds = [(low, high) for low, high, _ in level["ranges"]]
        assert bounds[:4] == [(0, tolerance / 4), (tolerance / 4, tolerance / 2), (tolerance / 2, 3 * tolerance / 4),
                              (3 * tolerance / 4, tolerance)], bounds
        assert "capped" in level["ranges"][4][2]
        assert level["expressions"] == [], "data-defined colours draw three times slower"
        assert level["features"] >= 2
    # The post-processors ran (they would silently not, were their Python objects collected):
    # the points got their rule-based style, and only the finest level starts visible.
    assert layers["points"]["renderer"] == "RuleRenderer"
    assert [layers[f"level_{k}"]["visible"] for k in (1, 2, 3)] == [False, False, True]
    assert not layers["points"]["visible"]
    assert layers["levels"]["features"] == 3
    assert report["provider_after_unload"] is False


def test_nothing_loads_when_the_destination_does_not_ask(profile, tmp_path):
    # A project in the context, but a plain path: batch runs with "Load layers on completion"
    # unticked, and models whose TIN is an intermediate step, pass the output like this.
    output = tmp_path / "quiet.gpkg"
    report = toolbox_run(profile, parameters=parameters(output), load=False)
    assert report["ok"], report["messages"]
    assert report["layers"] == []
    assert output.is_file()


def test_a_temporary_output_names_its_layers_after_the_dem(profile):
    report = toolbox_run(profile, parameters=parameters("TEMPORARY_OUTPUT", "80,40"), load=True)
    assert report["ok"], report["messages"]
    names = sorted(layer["name"] for layer in report["layers"])
    assert names == ["mount_washington_srtm3 level 1 (80 m)", "mount_washington_srtm3 level 2 (40 m)",
                     "mount_washington_srtm3 levels", "mount_washington_srtm3 points"], names


def test_stage_texts_levels_as_they_finish_and_a_bar_that_moves_while_writing(profile, tmp_path):
    report = toolbox_run(profile, parameters=parameters(tmp_path / "stages.gpkg"))
    texts = report["messages"]["progress_text"]
    assert texts[0] == "Reading the DEM"
    assert [t for t in texts if t.startswith("Level ")] == ["Level 1 of 3 (80 m)", "Level 2 of 3 (40 m)",
                                                            "Level 3 of 3 (20 m)"]
    assert texts[texts.index("Level 3 of 3 (20 m)") + 1] == "Writing the GeoPackage"
    info = report["messages"]["info"]
    done = [i for i, line in enumerate(info) if " done: " in line]
    assert len(done) == 3 and done == sorted(done)
    progress = report["progress"]
    assert progress == sorted(progress) and progress[-1] == 100
    assert len([p for p in progress if 60 < p < 100]) >= 3, "the bar stood still while writing"


def test_discoverable_help_tags_and_the_finest_output(profile, tmp_path):
    report = toolbox_run(profile, parameters=parameters(tmp_path / "t.gpkg", "80"))
    for word in ("terrain", "elevation", "mesh", "srtm", "lod", "level of detail"):
        assert word in report["tags"], word
    assert report["group"] and report["short_description"]
    help_file = Path(urlparse(report["help_url"]).path)
    assert help_file.is_file() and "aht" in help_file.read_text(encoding="utf-8")
    assert report["outputs"] == ["OUTPUT", "LEVELS", "FINEST"]


@pytest.mark.parametrize("tolerances, levels", [([40, 20], 2), ([40.0, 20.5, 10], 3), ("40; 20", 2), ("40 20 10", 3),
                                                ("40,20", 2)])
def test_processing_run_takes_tolerances_as_numbers_or_text(profile, tmp_path, tolerances, levels):
    output = tmp_path / "forms.gpkg"
    report = toolbox_run(profile, parameters=parameters(output, tolerances), via="processing.run")
    assert report["ok"], report["messages"]
    assert query(output, "SELECT count(*) FROM levels") == [(levels,)]


def test_a_series_that_does_not_decrease_is_refused_showing_how_it_was_read(profile, tmp_path):
    report = toolbox_run(profile, parameters=parameters(tmp_path / "bad.gpkg", "12,5,6"), via="processing.run")
    assert not report["ok"]
    said = " ".join(report["messages"]["error"])
    assert "12, 5, 6" in said and "decrease" in said, said


def test_cancel_writes_nothing_and_says_so(profile, tmp_path):
    output = tmp_path / "cancelled.gpkg"
    report = toolbox_run(profile, parameters=parameters(output), load=True, cancel=True)
    assert not report["ok"]
    assert any(error.startswith("Cancelled") for error in report["messages"]["error"]), report["messages"]
    assert report["layers"] == []
    assert list(tmp_path.iterdir()) == []
