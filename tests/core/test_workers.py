# SPDX-License-Identifier: GPL-2.0-or-later
"""Worker processes end with their caller: a run killed with SIGKILL (an out-of-memory kill, a
closed terminal) leaves no process working on for nobody."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import data

REPO = Path(__file__).resolve().parents[2]
BIG_DEM = data.DEM_DIR / "N44W072.hgt"


def children(pid):
    """The pids of the processes `pid` started (Linux /proc)."""
    found = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found |= {int(p) for p in (task / "children").read_text().split()}
        except OSError:
            pass
    return found


def alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir() or not BIG_DEM.is_file(),
                    reason="needs Linux /proc and the shared DEM N44W072.hgt")
@pytest.mark.parametrize("extra", [["--tile-size", "301"], []], ids=["tiles", "writer"])
def test_workers_end_when_their_caller_is_killed(tmp_path, extra):
    run = subprocess.Popen([sys.executable, "-m", "core", str(BIG_DEM), str(tmp_path / "tin.gpkg"), "--tolerances",
                            "40,20,10", "--workers", "2", "-q", *extra], cwd=REPO, stdin=subprocess.DEVNULL,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        workers = set()
        while len(workers) < 2 and time.monotonic() < deadline and run.poll() is None:
            time.sleep(0.05)
            # the pool's two workers, not the resource tracker (it ends once its pipe closes)
            workers = {p for p in children(run.pid) if "resource_tracker" not in Path(f"/proc/{p}/cmdline")
                       .read_bytes().decode(errors="replace")} if Path(f"/proc/{run.pid}").exists() else set()
        assert len(workers) >= 2, "the run ended before its workers started"
        time.sleep(1.0)  # at work
        os.kill(run.pid, signal.SIGKILL)
        run.wait(timeout=10)
        deadline = time.monotonic() + 10
        while any(alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in workers if alive(p)], "workers outlived their caller"
    finally:
        if run.poll() is None:
            run.kill()
