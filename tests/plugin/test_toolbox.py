# SPDX-License-Identifier: GPL-2.0-or-later
"""The algorithm as Python and the Processing framework drive it (processing.run(), runAndLoadResults(),
algorithm.run()): layers added only when asked, styled with a legend; stage texts and levels as they are
done; cancel. The desktop's own dialogs, batch interface and models are tests/desktop's."""
import json
import re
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


def default_renderers(path):
    """{table: (renderer type, attribute)} of the default styles the GeoPackage holds."""
    found = {}
    for table, qml in query(path, "SELECT f_table_name, styleQML FROM layer_styles WHERE useAsDefault"):
        renderer = re.search(r"<renderer-v2 [^>]*>", qml).group(0)
        kind, attribute = re.search(r'type="([^"]*)"', renderer), re.search(r'attr="([^"]*)"', renderer)
        found[table] = (kind.group(1), attribute.group(1).replace("&quot;", '"') if attribute else None)
    return found


def parameters(output, tolerances="80,40,20", **more):
    return dict({"INPUT": str(SAMPLE_DEM), "TOLERANCES": tolerances, "OUTPUT": str(output)}, **more)


def test_run_and_load_results_loads_the_layers_styled_with_a_legend(profile, tmp_path):
    # processing.runAndLoadResults() asks for loading itself, through the vector destination OUTPUT
    # (as it does for QGIS's own algorithms): nothing here builds that request by hand.
    output = tmp_path / "washington.gpkg"
    report = toolbox_run(profile, parameters=parameters(output), via="processing.runAndLoadResults")
    assert report["ok"], report["messages"]
    assert report["results"] == {"OUTPUT": str(output), "LEVELS": 3, "FINEST": f"{output}|layername=level_3"}
    layers = {layer["source"].split("layername=")[1]: layer for layer in report["layers"]}
    assert sorted(layers) == ["level_1", "level_2", "level_3", "levels", "points"]
    stored = default_renderers(output)
    for k, tolerance in enumerate((80, 40, 20), 1):
        level = layers[f"level_{k}"]
        assert level["name"] == f"washington level {k} ({tolerance} m)"
        # The style the GeoPackage holds as the level's default (what the core wrote), with a legend.
        assert (level["renderer"], level.get("attribute")) == stored[f"level_{k}"]
        assert level["renderer"] == "graduatedSymbol" and len(level["ranges"]) >= 4
        assert all(label for _, _, label in level["ranges"]), level["ranges"]
        assert level["expressions"] == [], "data-defined colours draw three times slower"
        assert level["features"] >= 2
    # The post-processors ran (they would silently not, were their Python objects collected):
    # the points got their style, and only the finest level starts visible.
    assert (layers["points"]["renderer"], layers["points"].get("attribute")) == stored["points"]
    assert [layers[f"level_{k}"]["visible"] for k in (1, 2, 3)] == [False, False, True]
    assert not layers["points"]["visible"]
    assert layers["levels"]["features"] == 3
    assert report["provider_after_unload"] is False


def test_nothing_loads_when_the_destination_does_not_ask(profile, tmp_path):
    # A project in the context, but a plain path, as processing.run() and a model's intermediate
    # output give it: QGIS's post-processing then has nothing to load.
    output = tmp_path / "quiet.gpkg"
    report = toolbox_run(profile, parameters=parameters(output))
    assert report["ok"], report["messages"]
    assert report["layers"] == []
    assert output.is_file()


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
    report = toolbox_run(profile, parameters=parameters(output), via="processing.runAndLoadResults", cancel=True)
    assert not report["ok"]
    assert any(error.startswith("Cancelled") for error in report["messages"]["error"]), report["messages"]
    assert report["layers"] == []
    assert list(tmp_path.iterdir()) == []
