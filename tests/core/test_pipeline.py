# SPDX-License-Identifier: GPL-2.0-or-later
"""The pipeline as its callers meet it: what it says before the work, in which order, and what it
warns about; automatic tolerances from the DEM's relief."""
import subprocess
import sys
from pathlib import Path

import pytest

from core import read_geopackage, run
from core.dem import relief
from core.options import automatic_tolerances
from core.tools.terrain import level_bound, zoom_error, zoom_levels
import data

REPO = Path(__file__).resolve().parents[2]
SAMPLE_DEM = str(REPO / "resources" / "mount_washington_srtm3.tif")
FLAT_DEM = data.DEM_DIR / "pysheds_dem.tif"


@pytest.mark.parametrize("height, step, series", [
    (1793, 1, (128, 64, 32, 16, 8, 4, 2)),   # N44W072
    (90, 1, (8, 4, 2)),                      # the 90 m of relief that made a 2-triangle level 1
    (4436, 1, (512, 256, 128, 64, 32, 16, 8, 4)),  # at most 8 levels
    (10, 1, (2,)),
    (0, 1, (2,)),                            # a lake: one level, at the data's precision
    (1000, 0.01, (64, 32, 16, 8, 4, 2, 1, 0.5)),
])
def test_automatic_tolerances_halve_from_the_relief_down_to_the_precision(height, step, series):
    assert automatic_tolerances(height, step) == series


@pytest.mark.parametrize("height, step, zooms", [
    (1793, 1, range(9, 16)),   # N44W072: 150.5 m (at most 1793 / 8) down to 2.35 m (at least 2)
    (90, 1, range(13, 16)),
    (1e9, 1, range(0, 8)),     # from zoom 0, 8 levels at most
    (0, 1, range(16, 17)),     # a lake: one level, the first zoom within twice the step
])
def test_automatic_terrain_tolerances_are_the_zooms_geometric_errors(height, step, zooms):
    assert automatic_tolerances(height, step, "auto-terrain") == tuple(zoom_error(z) for z in zooms)


def test_auto_terrain_gives_each_terrain_zoom_a_level_of_its_own(tmp_path):
    said = []
    made = run(SAMPLE_DEM, tmp_path / "terrain.gpkg", " Auto-Terrain ", on_info=said.append)
    assert said[0].startswith("Automatic terrain tolerances (the geometric errors of terrain zooms) from the "
                              "DEM's relief (1588 m, heights in steps of 1 m): 150.522, 75.2611, "), said[0]
    levels = made.hierarchy.levels
    chosen = zoom_levels([level_bound(level) for level in levels])
    first = chosen.index(2) - 1  # the zoom of level 1's own error; coarser zooms take level 1 too
    assert zoom_error(first) == levels[0].tolerance
    assert chosen == [1] * first + list(range(1, len(levels) + 1))


def test_relief_is_read_from_a_sample_of_valid_posts():
    r = relief(data.DEM_DIR / "N44W072.hgt")
    assert (r.z_min, r.z_max, r.step) == (115.0, 1908.0, 1.0)  # the whole tile's, per MANIFEST.md
    voids = relief(data.DEM_DIR / "N47E011.hgt")  # -32768 voids are not heights
    assert voids.z_min > 0


def test_auto_says_the_series_before_the_work_and_builds_it(tmp_path):
    said, stages = [], []
    made = run(SAMPLE_DEM, tmp_path / "auto.gpkg", "auto", on_info=said.append,
               on_stage=lambda stage, **details: stages.append(stage))
    expected = automatic_tolerances(relief(SAMPLE_DEM).height, 1.0)
    assert said[0].startswith("Automatic tolerances from the DEM's relief") and stages[0] == "read"
    assert tuple(level.tolerance for level in made.hierarchy.levels) == expected
    assert [level.tolerance for level in read_geopackage(tmp_path / "auto.gpkg").levels] == list(expected)


def test_the_next_level_is_announced_after_the_level_above_ended(tmp_path):
    events = []
    run(SAMPLE_DEM, tmp_path / "order.gpkg", [80, 40, 20],
        on_stage=lambda stage, **d: events.append((stage, d.get("number"))),
        on_level=lambda number, summary: events.append(("done", number, summary["count"])))
    assert events == [("read", None), ("level", 1), ("done", 1, 3), ("level", 2), ("done", 2, 3), ("level", 3),
                      ("done", 3, 3), ("write", None)]


@pytest.mark.skipif(not FLAT_DEM.is_file(), reason="needs the shared DEM pysheds_dem.tif")
def test_a_level_that_adds_nothing_is_warned_about(tmp_path):
    warnings = []
    made = run(FLAT_DEM, tmp_path / "flat.gpkg", [80, 40, 20, 19.99], on_warning=warnings.append)
    assert made.hierarchy.levels[0].n_triangles == 2  # 151 m of relief: the rectangle, unsplit at 80 m
    assert any(w.startswith("level 1 (80 m) has no more triangles than the start (2)") for w in warnings), warnings
    # 19.99 m splits nothing that 20 m left: the same triangles
    assert made.hierarchy.levels[3].n_triangles == made.hierarchy.levels[2].n_triangles
    assert warnings[1:] == ["level 4 (19.99 m) adds nothing to level 3 (20 m): "
                            f"{made.hierarchy.levels[3].n_triangles:,} triangles in both; choose tolerances further "
                            "apart"]


def cli(*arguments):
    return subprocess.run([sys.executable, "-m", "core", *map(str, arguments)], cwd=REPO, capture_output=True,
                          text=True, stdin=subprocess.DEVNULL)


def test_a_mistyped_command_is_named_as_such():
    done = cli("exprt", "tin.gpkg", "u.obj")
    assert done.returncode == 2
    assert done.stderr.startswith("error: unknown command 'exprt': did you mean 'export'?"), done.stderr


def test_a_dot_for_a_comma_shows_the_series_as_read_before_the_work(tmp_path):
    done = cli(SAMPLE_DEM, tmp_path / "one.gpkg", "--tolerances", "80.40", "-q")
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines()[0] == "Tolerances read as 80.4 m: 1 level"
