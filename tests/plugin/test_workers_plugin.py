# SPDX-License-Identifier: GPL-2.0-or-later
"""Issue 31 through qgis_process: a worker killed with SIGKILL (what the out-of-memory killer does)
during the tiles or the write ends the run within seconds with one line that says so, nothing
written, the old output kept, no worker left; SIGTERM with workers cancels as fast; whole-number
parameters that QGIS would round or turn into 0, worker counts that are no count and an all-nodata
DEM in tiles are refused before any work; more workers than tiles start no more processes than
tiles, and the log says so. The command line's side: tests/core/test_workers.py."""
import signal
import subprocess

import numpy as np
import pytest
from osgeo import gdal

from lost_workers import (BOUND, HAS_PROC, LOST, OLD, assert_no_worker_left, ended_after_killing_a_worker,
                          reap, workers_at_work)
from plugin_env import ALGORITHM, DEM_DIR, QGIS_PROCESS, SAMPLE_DEM, headless_env

BIG_DEM = DEM_DIR / "N44W072.hgt"
needs_big_dem = pytest.mark.skipif(not HAS_PROC or not BIG_DEM.is_file(),
                                   reason="needs Linux /proc and the shared DEM N44W072.hgt")


def start(profile, **parameters):
    return subprocess.Popen([QGIS_PROCESS, "--json", "run", ALGORITHM, "--",
                             *(f"{name}={value}" for name, value in parameters.items())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
                            env=headless_env(profile))


@needs_big_dem
@pytest.mark.parametrize("stage, tile_size", [("tiles", 301), ("write", 301), ("write", 0)],
                         ids=["tiled-tiles", "tiled-write", "untiled-write"])
def test_a_worker_killed_ends_the_run_in_seconds_with_one_line(profile, tmp_path, stage, tile_size):
    # Before: qgis_process waited for ever, ignored two SIGTERMs, and its SIGKILL left 8 part files.
    target = tmp_path / "tin.gpkg"
    target.write_bytes(OLD)
    run = start(profile, INPUT=BIG_DEM, TOLERANCES="40,20,10", TILE_SIZE=tile_size, WORKERS=2, OUTPUT=target)
    seen, out, err, took = ended_after_killing_a_worker(run, stage, tmp_path, target)
    print(f"\nqgis_process {stage}, TILE_SIZE={tile_size}: the run ended {took:.1f} s after the kill")
    said = out + err
    assert run.returncode != 0, said
    # qgis_process prints an algorithm's error twice (as reported, then as the result): that line only
    others = [line for line in said.splitlines() if LOST not in line and any(
        word in line for word in ("rror", "xception", "Traceback", "Broken", "lost"))]
    assert LOST in said and not others, said
    assert [p.name for p in tmp_path.iterdir()] == ["tin.gpkg"] and target.read_bytes() == OLD
    assert_no_worker_left(seen)


@needs_big_dem
def test_sigterm_with_workers_during_the_write_cancels_in_seconds(profile, tmp_path):
    target = tmp_path / "tin.gpkg"
    target.write_bytes(OLD)
    run = start(profile, INPUT=BIG_DEM, TOLERANCES="40,20,10", WORKERS=2, OUTPUT=target)
    try:
        seen = workers_at_work(run)
        run.send_signal(signal.SIGTERM)
        out, err = run.communicate(timeout=BOUND)
    finally:
        reap(run)
    assert len(seen) >= 2, "the run ended before its workers started"
    assert run.returncode != 0, out + err
    assert "Cancelled: nothing was written" in out + err and "Traceback" not in out + err
    assert [p.name for p in tmp_path.iterdir()] == ["tin.gpkg"] and target.read_bytes() == OLD
    assert_no_worker_left(seen)


@pytest.mark.parametrize("parameters, message", [
    ({"TILE_SIZE": "1.5"}, "Tile size (TILE_SIZE): expected a whole number of posts >= 2, got '1.5'"),
    ({"TILE_SIZE": "9223372036854775808"},
     "Tile size (TILE_SIZE): expected at most 2147483647 posts, GDAL's largest raster side (a tile as large as the "
     "DEM is the DEM in one piece), got 9223372036854775808"),
    ({"WORKERS": "1.5"}, "Worker processes (WORKERS): expected 0 (one per core) or a whole number of processes up "
                         "to 1024, got '1.5'"),
    ({"WORKERS": "2147483647"}, "Worker processes (WORKERS): expected 0 (one per core) or a whole number of "
                                "processes up to 1024, got 2147483647"),
    ({"WORKERS": "1e20", "TILE_SIZE": "67"}, "Worker processes (WORKERS): expected 0 (one per core) or a whole "
                                             "number of processes up to 1024, got 100000000000000000000"),
    ({"CELL": "1.5"}, "(CELL): expected 0 (chosen from the DEM) or a whole number of posts >= 2, got '1.5'"),
    ({"CELL": "9223372036854775808"}, "(CELL): expected 0 (chosen from the DEM) or a whole number of posts >= 2, "
                                      "at most 2147483647, got '9223372036854775808'"),
], ids=["tile-1.5", "tile-2^63", "workers-1.5", "workers-2^31-1", "workers-1e20", "cell-1.5", "cell-2^63"])
def test_whole_numbers_qgis_would_round_or_zero_are_refused_before_any_work(run_algorithm, tmp_path, parameters,
                                                                            message):
    # Before: TILE_SIZE=1.5 ran with tiles of 2, WORKERS=1.5 with 2, WORKERS=2147483647 an OverflowError
    # (untiled, after the whole triangulation); beyond 2147483647 QGIS makes 0 of a number.
    target = tmp_path / "tin.gpkg"
    target.write_bytes(OLD)
    done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40", OUTPUT=target, **parameters)
    said = done.stdout + done.stderr
    assert done.returncode != 0 and answer is None, said
    assert message in said and "Traceback" not in said and "Tolerances read" not in said, said
    assert [p.name for p in tmp_path.iterdir()] == ["tin.gpkg"] and target.read_bytes() == OLD


def test_an_all_nodata_dem_in_tiles_is_refused_as_without(run_algorithm, tmp_path):
    # Before: with tiles, an empty GeoPackage and success.
    dem = tmp_path / "nodata.tif"
    ds = gdal.GetDriverByName("GTiff").Create(str(dem), 200, 150, 1, gdal.GDT_Float32)
    ds.SetGeoTransform((500000, 30, 0, 5000000, 0, -30))
    ds.GetRasterBand(1).SetNoDataValue(-9999)
    ds.GetRasterBand(1).WriteArray(np.full((150, 200), -9999, np.float32))
    ds = None
    message = "nodata.tif: every post of band 1 is nodata (-9999): nothing to triangulate"
    for extra in ({}, {"TILE_SIZE": 51, "WORKERS": 2}):
        done, answer = run_algorithm(INPUT=dem, TOLERANCES="10", OUTPUT=tmp_path / "tin.gpkg", **extra)
        said = done.stdout + done.stderr
        assert done.returncode != 0 and answer is None, said
        assert message in said and "Traceback" not in said, said
    assert [p.name for p in tmp_path.iterdir()] == ["nodata.tif"]


def test_more_workers_than_tiles_start_one_per_tile_and_say_so(run_algorithm, tmp_path):
    # Before: WORKERS=64 started 64 processes on any DEM (5.1 GB, 35 s against 4.7 s with 2).
    done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40", TILE_SIZE=101, WORKERS=64,
                                 OUTPUT=tmp_path / "tin.gpkg")
    assert done.returncode == 0, done.stdout + done.stderr
    # 200 x 200 posts in tiles of 101: 2 x 2 tiles
    assert "Worker processes: 64 asked for, 4 started (4 tiles to share out)" in answer["log"]["info"], answer["log"]
