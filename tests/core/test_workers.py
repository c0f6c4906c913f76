# SPDX-License-Identifier: GPL-2.0-or-later
"""Worker processes and their run: a run killed with SIGKILL (an out-of-memory kill, a closed
terminal) leaves no process working on for nobody; a worker killed so (issue 31) ends its run
within seconds with one line that says so, nothing written, the old output kept, no worker left;
and the pool's own failures (a worker lost while large tasks wait to be sent, its futures) end in
WorkerLost, never in a wait without end."""
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import data
from core.errors import InputError
from core.parallel import pool
from core.parallel.pool import check_workers, ordered_results, pool_size, run_tasks
from lost_workers import (BOUND, HAS_PROC, LOST, OLD, alive, assert_no_worker_left,
                          ended_after_killing_a_worker, reap, workers, workers_at_work)

REPO = Path(__file__).resolve().parents[2]
BIG_DEM = data.DEM_DIR / "N44W072.hgt"
needs_big_dem = pytest.mark.skipif(not HAS_PROC or not BIG_DEM.is_file(),
                                   reason="needs Linux /proc and the shared DEM N44W072.hgt")
ENV = dict(os.environ, GDAL_PAM_ENABLED="NO")


def start_cli(output, *extra, session=False):
    return subprocess.Popen([sys.executable, "-m", "core", str(BIG_DEM), str(output), "--tolerances", "40,20,10",
                             "--workers", "2", "-q", *extra], cwd=REPO, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=session)


@needs_big_dem
@pytest.mark.parametrize("extra", [["--tile-size", "301"], []], ids=["tiles", "writer"])
def test_workers_end_when_their_caller_is_killed(tmp_path, extra):
    run = subprocess.Popen([sys.executable, "-m", "core", str(BIG_DEM), str(tmp_path / "tin.gpkg"), "--tolerances",
                            "40,20,10", "--workers", "2", "-q", *extra], cwd=REPO, stdin=subprocess.DEVNULL,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        found = set()
        while len(found) < 2 and time.monotonic() < deadline and run.poll() is None:
            time.sleep(0.05)
            found = workers(run.pid) if Path(f"/proc/{run.pid}").exists() else set()
        assert len(found) >= 2, "the run ended before its workers started"
        time.sleep(1.0)  # at work
        os.kill(run.pid, signal.SIGKILL)
        run.wait(timeout=10)
        deadline = time.monotonic() + 10
        while any(alive(p) for p in found) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in found if alive(p)], "workers outlived their caller"
    finally:
        if run.poll() is None:
            run.kill()


@needs_big_dem
@pytest.mark.parametrize("stage, extra", [("tiles", ["--tile-size", "301"]), ("write", ["--tile-size", "301"]),
                                          ("write", [])], ids=["tiled-tiles", "tiled-write", "untiled-write"])
def test_a_worker_killed_ends_the_run_in_seconds_with_one_line(tmp_path, stage, extra):
    # Before: the untiled and tiled writes waited at 0 % CPU for ever (the pool's thread that sends
    # the tasks stuck on a pipe no worker read any more), the tile stage ended in a traceback.
    target = tmp_path / "tin.gpkg"
    target.write_bytes(OLD)
    run = start_cli(target, *extra)
    seen, out, err, took = ended_after_killing_a_worker(run, stage, tmp_path, target)
    print(f"\n{stage} {' '.join(extra) or 'untiled'}: the run ended {took:.1f} s after the kill")
    assert run.returncode == 1, err
    assert err.strip().splitlines()[-1] == f"error: {LOST}", err
    assert err.count(LOST) == 1 and "Traceback" not in err and "Broken" not in err, err
    assert os.listdir(tmp_path) == ["tin.gpkg"] and target.read_bytes() == OLD
    assert_no_worker_left(seen)


@needs_big_dem
@pytest.mark.parametrize("group", [False, True], ids=["the-run", "its-process-group"])
def test_sigterm_with_workers_during_the_write_cancels_in_seconds(tmp_path, group):
    # Sent to the whole group (a closed session, a service stopped), it also ends the workers: the
    # run was cancelled all the same, and says so.
    target = tmp_path / "tin.gpkg"
    target.write_bytes(OLD)
    run = start_cli(target, session=group)
    try:
        seen = workers_at_work(run)
        if group:
            os.killpg(run.pid, signal.SIGTERM)
        else:
            run.send_signal(signal.SIGTERM)
        out, err = run.communicate(timeout=BOUND)
    finally:
        reap(run)
    assert run.returncode == 128 + signal.SIGTERM, err
    assert err.strip().splitlines()[-1] == "cancelled: nothing was written", err
    assert os.listdir(tmp_path) == ["tin.gpkg"] and target.read_bytes() == OLD
    assert_no_worker_left(seen)


# -- the pool itself, in a process of its own (a wait without end must fail the test, not hang it) --

def _in_a_process(code, timeout=60):
    script = "import os, signal, sys, time\n" + textwrap.dedent(code)
    path = os.pathsep.join(str(REPO / folder) for folder in ("", "tests", "tests/core"))
    return subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=timeout,
                          env=dict(ENV, PYTHONPATH=path))


@pytest.mark.skipif(not HAS_PROC, reason="SIGKILL of a worker: Linux")
@pytest.mark.parametrize("how", ["ordered_results", "run_tasks"])
def test_a_worker_killed_while_large_tasks_wait_raises_worker_lost(how):
    # Tasks of 32 MB fill the pipe to the workers: the pool's feeding thread is then blocked on it
    # when the worker dies (CPython gh-94777, unfixed in 3.11.2), which used to hang the pool's shutdown.
    done = _in_a_process(f"""
        from core.parallel.pool import WorkerLost, ordered_results, run_tasks
        from test_workers import _dies_first
        tasks = [(i, bytes(32 << 20)) for i in range(8)]
        start = time.monotonic()
        try:
            if {how!r} == "ordered_results":
                list(ordered_results(_dies_first, tasks, 2))
            else:
                run_tasks(_dies_first, tasks, workers=2)
        except WorkerLost as e:
            print(f"lost after {{time.monotonic() - start:.1f}} s: {{e}}")
    """)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("lost after") and done.stdout.strip().endswith(LOST), done.stdout + done.stderr
    assert float(done.stdout.split()[2]) < BOUND, done.stdout


def _dies_first(task, is_cancelled):
    index, payload = task
    if index == 0:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.5)
    return len(payload)


def test_a_cancelled_run_stops_workers_that_do_not_listen_within_a_bound(monkeypatch):
    monkeypatch.setattr(pool, "_GRACE", 1.0)
    asked = []

    def cancel():
        asked.append(1)
        return len(asked) > 5
    start = time.monotonic()
    with pytest.raises(Exception) as raised:
        run_tasks(_deaf, list(range(4)), workers=2, is_cancelled=cancel)
    assert raised.type.__name__ == "Cancelled"
    assert time.monotonic() - start < 30


def _deaf(task, is_cancelled):
    time.sleep(60)  # never asks is_cancelled: only a kill stops it


def _square(task, is_cancelled):
    return task * task


def test_the_pool_still_gives_every_result_in_order():
    assert list(ordered_results(_square, range(7), 2)) == [i * i for i in range(7)]
    got = []
    run_tasks(_square, list(range(5)), workers=2, on_result=got.append)
    assert sorted(got) == [0, 1, 4, 9, 16]


@pytest.mark.parametrize("workers", [-1, 1.5, True, "2", 1025, 2**31 - 1, 10**12])
def test_worker_counts_that_are_no_count_are_refused(workers):
    with pytest.raises(InputError, match=r"workers: expected 0 \(one per core\) or a whole number of processes up "
                                         r"to 1024, got"):
        check_workers(workers)


def test_the_pool_is_capped_at_the_jobs_and_at_memory_and_says_so(monkeypatch):
    said, have = [], 8 << 30
    assert pool_size(64, 6, 100 << 20, "tiles", said.append, have) == 6
    assert said == ["Worker processes: 64 asked for, 6 started (6 tiles to share out)"]
    said.clear()
    assert pool_size(64, 1000, 1 << 30, "tiles", said.append, have) == 6  # 3/4 of 8 GB at 1 GB each
    assert said == ["Worker processes: 64 asked for, 6 started (what memory holds: about 1,024 MB each, 8.6 GB "
                    "available)"]
    said.clear()
    assert pool_size(2, 1000, 1 << 20, "tiles", said.append, have) == 2 and said == []
    assert pool_size(0, 1, 1 << 20, "tiles", said.append, have) == 1 and said == []  # one per core: not asked for
    monkeypatch.setattr(os, "cpu_count", lambda: 16)
    assert pool_size(0, 100, 1 << 30, "tiles", said.append, have) == 6  # but memory lowers it: said
    assert said == ["Worker processes: one per core (16) asked for, 6 started (what memory holds: about 1,024 MB "
                    "each, 8.6 GB available)"]
    assert pool_size(5, 1000, 1 << 40, "tiles", said.append, None) == 5  # memory unknown


@pytest.mark.skipif(not HAS_PROC, reason="counts processes in /proc")
def test_64_workers_on_a_small_dem_start_no_more_processes_than_tiles(tmp_path):
    dem = data.DEM_DIR / "SainteHelens.dem"
    if not dem.is_file():
        pytest.skip("needs the shared DEM SainteHelens.dem")
    run = subprocess.Popen([sys.executable, "-m", "core", str(dem), str(tmp_path / "tin.gpkg"), "--tolerances",
                            "40,20", "--tile-size", "201", "--workers", "64", "-q"], cwd=REPO, env=ENV,
                           stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    most = 0
    while run.poll() is None:
        most = max(most, len(workers(run.pid)))
        time.sleep(0.05)
    out, err = run.communicate()
    assert run.returncode == 0, err
    # 468 x 327 posts in tiles of 201: 3 x 2 tiles
    assert "Worker processes: 64 asked for, 6 started (6 tiles to share out)" in err, err
    assert most <= 6, most


NODATA_MESSAGE = "nodata.tif: every post of band 1 is nodata (-9999): nothing to triangulate"


@pytest.fixture(scope="module")
def all_nodata(tmp_path_factory):
    import numpy as np
    from osgeo import gdal
    path = tmp_path_factory.mktemp("nodata") / "nodata.tif"
    ds = gdal.GetDriverByName("GTiff").Create(str(path), 200, 150, 1, gdal.GDT_Float32)
    ds.SetGeoTransform((500000, 30, 0, 5000000, 0, -30))
    ds.GetRasterBand(1).SetNoDataValue(-9999)
    ds.GetRasterBand(1).WriteArray(np.full((150, 200), -9999, np.float32))
    ds = None
    return path


@pytest.mark.parametrize("extra, message", [
    (["--tile-size", "9223372036854775808"], "error: tile size: expected at most 2147483647 posts, GDAL's largest "
                                             "raster side (a tile as large as the DEM is the DEM in one piece), got "
                                             "9223372036854775808"),
    (["--workers", "1000000000000"], "error: workers: expected 0 (one per core) or a whole number of processes up "
                                     "to 1024, got 1000000000000"),
    (["--workers", "2147483647"], "error: workers: expected 0 (one per core) or a whole number of processes up to "
                                  "1024, got 2147483647"),
    (["--tile-size", "51", "--workers", "2147483647"], "error: workers: expected 0 (one per core) or a whole "
                                                       "number of processes up to 1024, got 2147483647"),
    (["--workers", "1e20"], "python3 -m core: error: argument --workers: invalid int value: '1e20'"),
    (["--tile-size", "51", "--workers", "2"], f"error: {NODATA_MESSAGE}"),
    ([], f"error: {NODATA_MESSAGE}"),
], ids=["tile-2^63", "workers-10^12", "workers-2^31-1", "tiled-workers-2^31-1", "workers-1e20", "tiled-nodata",
        "untiled-nodata"])
def test_crashes_are_clean_refusals_before_any_work(tmp_path, all_nodata, extra, message):
    # Before: SystemError (2^63, after the tiles), OverflowError (untiled: after the whole
    # triangulation), and an empty GeoPackage with success for an all-nodata DEM in tiles.
    dem = all_nodata if "nodata" in message else REPO / "resources" / "mount_washington_srtm3.tif"
    target = tmp_path / "tin.gpkg"
    target.write_bytes(OLD)
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "core", str(dem), str(target), "--tolerances", "40,20", "-q",
                           *extra], cwd=REPO, capture_output=True, text=True, env=ENV, stdin=subprocess.DEVNULL,
                          timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines()[-1] == message, done.stderr
    assert "Traceback" not in done.stderr and "unexpected" not in done.stderr
    assert time.monotonic() - start < 15
    assert os.listdir(tmp_path) == ["tin.gpkg"] and target.read_bytes() == OLD
