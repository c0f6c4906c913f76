# SPDX-License-Identifier: GPL-2.0-or-later
"""A Dask cluster that cannot do the work says so (issue 31): a scheduler address that is no address,
or where no scheduler answers, is refused before any work, in one line and fast; workers that cannot
import aht are told what they need; a DEM named relative to the client's folder reaches workers
started in another; a cluster whose last worker is killed says so at once and ends the run after a
bounded wait."""
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import data
from golden import content_digest
from lost_workers import OLD, assert_no_worker_left

distributed = pytest.importorskip("distributed")

from core.parallel.cluster import NO_WORKER_WAIT  # noqa: E402 - only with Dask

REPO = Path(__file__).resolve().parents[2]
SMALL_DEM = data.DEM_DIR / "SainteHelens.dem"  # 468 x 327 posts: 6 tiles of 201
BIG_DEM = data.DEM_DIR / "N44W072.hgt"
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
ENV["GDAL_PAM_ENABLED"] = "NO"


def cli(dem, output, *extra, cwd=REPO, timeout=300):
    return subprocess.run([sys.executable, "-m", "core", str(dem), str(output), "--tolerances", "40,20", "-q",
                           *extra], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=dict(ENV, PYTHONPATH=str(REPO)), stdin=subprocess.DEVNULL)


@pytest.fixture
def scheduler():
    """A LocalCluster's scheduler, without workers: each test starts its own (dask_worker)."""
    with distributed.LocalCluster(n_workers=0, dashboard_address=None, processes=True) as cluster:
        with distributed.Client(cluster, set_as_default=False) as client:
            yield cluster.scheduler_address, client


def dask_worker(address, folder, importable=True):
    """A worker process without a nanny (a killed worker stays dead), started in `folder`; aht's code
    importable or not."""
    env = dict(ENV, PYTHONPATH=str(REPO)) if importable else dict(ENV)
    return subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                             "--no-nanny", "--no-dashboard"], cwd=folder, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stop(process):
    if process.poll() is None:
        process.kill()
    process.wait(timeout=30)


@pytest.mark.parametrize("address, message", [
    ("garbage!!", r"'garbage!!' is not HOST:PORT"),
    ("garbage!!:8786", r"'garbage!!' is no host name or address"),
    ("foo://bar:12", r"has the protocol 'foo', which Dask does not speak \(it speaks .*tcp"),
    ("http://localhost:8787", r"has the protocol 'http', which Dask does not speak"),
    ("tcp://[::1", r"'tcp://\[::1' is not HOST:PORT \(an IPv6 address in brackets"),
    ("tcp://localhost:0", r"0 is no port"),
    ("tcp://127.0.0.1:1", r"cannot reach a Dask scheduler at tcp://127.0.0.1:1 \(OSError: Timed out"),
])
def test_a_bad_scheduler_is_refused_in_one_line_before_any_work(tmp_path, address, message):
    # Before: ValueError tracebacks, then Client.__del__'s traceback and a 20 s wait.
    start = time.monotonic()
    done = cli(SMALL_DEM if SMALL_DEM.is_file() else REPO / "resources" / "mount_washington_srtm3.tif",
               tmp_path / "tin.gpkg", "--tile-size", "201", "--scheduler", address)
    took = time.monotonic() - start
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert lines[-1].startswith("error: scheduler: ") and lines[-1].endswith(
        "expected the address of a running dask.distributed scheduler, e.g. tcp://host:8786"), done.stderr
    assert re.search(message, lines[-1]), lines[-1]
    assert "Traceback" not in done.stderr and "Tolerances read" not in done.stderr.split("error:")[-1]
    assert took < 15, took
    assert os.listdir(tmp_path) == []


@pytest.mark.skipif(not SMALL_DEM.is_file(), reason="needs the shared DEM SainteHelens.dem")
def test_workers_that_cannot_import_aht_are_told_what_they_need(scheduler, tmp_path):
    address, client = scheduler
    worker = dask_worker(address, tmp_path, importable=False)
    try:
        client.wait_for_workers(1, timeout=60)
        done = cli(SMALL_DEM, tmp_path / "tin.gpkg", "--tile-size", "201", "--scheduler", address)
    finally:
        stop(worker)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines()[-1] == (
        "error: scheduler: a Dask worker cannot import aht's code (No module named 'core'): every worker needs "
        "NumPy, GDAL and pyproj, and aht's 'core' package importable: start them with its folder on PYTHONPATH "
        f"(here: PYTHONPATH={REPO} dask worker ...)"), done.stderr
    assert not (tmp_path / "tin.gpkg").exists()


@pytest.mark.skipif(not SMALL_DEM.is_file(), reason="needs the shared DEM SainteHelens.dem")
def test_a_relative_dem_path_reaches_workers_started_in_another_folder(scheduler, tmp_path):
    # Before: every tile failed on the worker with "no such file".
    address, client = scheduler
    here, elsewhere = tmp_path / "client", tmp_path / "worker"
    here.mkdir()
    elsewhere.mkdir()
    shutil.copy(SMALL_DEM, here / SMALL_DEM.name)
    worker = dask_worker(address, elsewhere)
    try:
        client.wait_for_workers(1, timeout=60)
        done = cli(SMALL_DEM.name, "cluster.gpkg", "--tile-size", "201", "--scheduler", address, cwd=here)
    finally:
        stop(worker)
    assert done.returncode == 0, done.stderr
    local = cli(SMALL_DEM.name, "local.gpkg", "--tile-size", "201", cwd=here)
    assert local.returncode == 0, local.stderr
    assert content_digest(here / "cluster.gpkg") == content_digest(here / "local.gpkg")


@pytest.mark.skipif(not BIG_DEM.is_file(), reason="needs the shared DEM N44W072.hgt")
def test_a_cluster_whose_last_worker_is_killed_says_so_and_stops_after_a_bounded_wait(scheduler, tmp_path):
    # Before: no progress and no message for 75 s and more (the scheduler waits for a worker).
    address, client = scheduler
    worker = dask_worker(address, tmp_path)
    target = tmp_path / "tin.gpkg"
    target.write_bytes(OLD)
    try:
        client.wait_for_workers(1, timeout=60)
        run = subprocess.Popen([sys.executable, "-m", "core", str(BIG_DEM), str(target), "--tolerances", "40,20,10",
                                "-q", "--tile-size", "301", "--scheduler", address], cwd=REPO, text=True,
                               env=dict(ENV, PYTHONPATH=str(REPO)), stdin=subprocess.DEVNULL,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            deadline = time.monotonic() + 120
            while not client.processing().get(next(iter(client.nthreads()), None)) and time.monotonic() < deadline:
                assert run.poll() is None, run.communicate()
                time.sleep(0.1)
            time.sleep(1.0)  # at work on a tile
            os.kill(worker.pid, signal.SIGKILL)
            killed = time.monotonic()
            out, err = run.communicate(timeout=NO_WORKER_WAIT + 20)
            took = time.monotonic() - killed
        finally:
            stop(run)
    finally:
        stop(worker)
    print(f"\nthe run ended {took:.1f} s after its last Dask worker was killed")
    assert run.returncode == 1, err
    lines = err.strip().splitlines()
    assert any(line.startswith(f"no Dask worker is left at the scheduler {address} (lost: killed, out of memory?): "
                               f"waiting up to {NO_WORKER_WAIT:g} s for one to join") for line in lines), err
    assert lines[-1] == (f"error: no Dask worker is left at the scheduler {address} (lost: killed, out of memory?) "
                         f"and none joined in {NO_WORKER_WAIT:g} s: nothing was written"), err
    assert "Traceback" not in err
    assert NO_WORKER_WAIT <= took < NO_WORKER_WAIT + 15, took
    assert os.listdir(tmp_path) == ["tin.gpkg"] and target.read_bytes() == OLD
    assert_no_worker_left([worker.pid])
