# SPDX-License-Identifier: GPL-2.0-or-later
"""The algorithm as the Processing toolbox runs it: layers added to the project, styled; cancel."""
import json
import subprocess
from pathlib import Path

from plugin_env import SAMPLE_DEM, headless_env

QGIS_PYTHON_PLUGINS = "/usr/share/qgis/python/plugins"  # where Debian's QGIS keeps `processing`
TOOLBOX_RUN = Path(__file__).with_name("toolbox_run.py")


def toolbox_run(profile, output, tolerances, *flags):
    plugins = profile / "profiles" / "default" / "python" / "plugins"
    done = subprocess.run(["/usr/bin/python3", str(TOOLBOX_RUN), str(SAMPLE_DEM), str(output), tolerances, *flags],
                          capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL,
                          env=headless_env(profile, PYTHONPATH=f"{plugins}:{QGIS_PYTHON_PLUGINS}"))
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_toolbox_adds_every_level_and_the_points_styled(profile, tmp_path):
    output = tmp_path / "washington.gpkg"
    report = toolbox_run(profile, output, "80,40,20")
    assert report["ok"], report["messages"]
    assert report["results"] == {"OUTPUT": str(output), "LEVELS": 3}
    layers = {layer["source"].split("layername=")[1]: layer for layer in report["layers"]}
    assert sorted(layers) == ["level_1", "level_2", "level_3", "points"]
    for k in (1, 2, 3):
        level = layers[f"level_{k}"]
        assert level["name"] == f"washington level {k} ({(80, 40, 20)[k - 1]} m)"
        assert level["renderer"] == "singleSymbol"
        assert any("max_error" in expression for expression in level["expressions"]), level
        assert level["features"] >= 2
    # The post-processors ran (they would silently not, were their Python objects collected):
    # the points got their rule-based style, and only the finest level starts visible.
    assert layers["points"]["renderer"] == "RuleRenderer"
    assert [layers[f"level_{k}"]["visible"] for k in (1, 2, 3)] == [False, False, True]
    assert not layers["points"]["visible"]
    assert report["provider_after_unload"] is False


def test_cancel_writes_nothing_and_says_so(profile, tmp_path):
    output = tmp_path / "cancelled.gpkg"
    report = toolbox_run(profile, output, "80,40,20", "--cancel")
    assert not report["ok"]
    assert any(error.startswith("Cancelled") for error in report["messages"]["error"]), report["messages"]
    assert report["layers"] == []
    assert list(tmp_path.iterdir()) == []
