# SPDX-License-Identifier: GPL-2.0-or-later
"""TILE_SIZE and WORKERS in QGIS: the packaged plugin's tiled runs equal the core's, progress
counts tiles, and a cancel stops every worker and leaves nothing."""
import sqlite3

from plugin_env import SAMPLE_DEM, query
from test_toolbox import parameters, toolbox_run

from core.pipeline import run


def rows(path):
    con = sqlite3.connect(path)
    try:
        return {t: con.execute(f'SELECT * FROM "{t}" ORDER BY fid').fetchall()
                for t in ("level_1", "level_2", "level_3", "points", "levels")}
    finally:
        con.close()


def test_qgis_process_with_tiles_and_two_workers_writes_what_the_core_writes(run_algorithm, tmp_path):
    output = tmp_path / "tiled.gpkg"
    done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40,20", TILE_SIZE=67, WORKERS=2, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    assert answer["results"]["LEVELS"] == 3
    assert query(output, "SELECT tile_size FROM header") == [(67,)]
    # 200 posts: tiles from posts 0, 66, 132 and 198, the last one 2 posts wide: 4 x 4 tiles
    assert query(output, "SELECT count(DISTINCT tile) FROM level_1") == [(16,)]
    core = tmp_path / "core.gpkg"
    run(str(SAMPLE_DEM), core, [80, 40, 20], tile_size=67, workers=1)
    assert rows(output) == rows(core)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["core.gpkg", "tiled.gpkg"]


def test_untiled_stays_the_default(run_algorithm, tmp_path):
    output = tmp_path / "whole.gpkg"
    done, _ = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40", OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    assert query(output, "SELECT tile_size FROM header") == [(0,)]
    assert "tile" not in [r[1] for r in query(output, "PRAGMA table_info(level_1)")]


def test_progress_counts_tiles_and_a_cancel_stops_the_workers(profile, tmp_path):
    output = tmp_path / "cancelled.gpkg"
    report = toolbox_run(profile, parameters=parameters(output, "80,40,20,10", TILE_SIZE=34, WORKERS=2),
                         via="processing.run", cancel_at=30)
    assert not report["ok"]
    assert any("Cancelled" in error for error in report["messages"]["error"]), report["messages"]
    assert list(tmp_path.iterdir()) == []
    # The bar moved tile by tile before the cancel (7 x 7 tiles of 34 posts).
    steps = sorted(set(round(p, 3) for p in report["progress"] if 5 < p < 75))
    assert len(steps) >= 3, report["progress"]


def test_a_bad_tile_size_is_refused_in_one_line(run_algorithm, tmp_path):
    done, _ = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40", TILE_SIZE=1, OUTPUT=tmp_path / "x.gpkg")
    assert done.returncode != 0
    assert "Tile size (TILE_SIZE): expected a whole number of posts >= 2, got 1" in done.stdout + done.stderr
