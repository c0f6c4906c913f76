# SPDX-License-Identifier: GPL-2.0-or-later
"""A run's worker processes as the process table shows them (Linux /proc), for the tests that kill
one with SIGKILL (what the out-of-memory killer does) in the middle of a run: the command line's
(tests/core/test_workers.py) and qgis_process's (tests/plugin/test_workers_plugin.py)."""
import os
import signal
import time
from pathlib import Path

import pytest

OLD = b"the previous result, which a failed run must leave alone\n" * 50
LOST = "a worker process was lost (killed, out of memory?): nothing was written"
BOUND = 20.0  # seconds a run may take to end once a worker is lost
HAS_PROC = Path("/proc/self/task").is_dir()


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


def workers(pid):
    """The pool's worker processes of the run `pid`: its children but the resource tracker (which
    ends once its pipe closes)."""
    found = set()
    for child in children(pid):
        try:
            command = Path(f"/proc/{child}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if "resource_tracker" not in command:
            found.add(child)
    return found


def temporary_files(folder, target):
    """The files of the run in `folder` but its target: the part files in the run's private
    directory (or beside the target)."""
    found = []
    for root, _, names in os.walk(folder):
        found += [Path(root) / name for name in names if Path(root) / name != target]
    return found


def writing(folder, target):
    """Whether the GeoPackage is being written: its part file is there."""
    return any(path.name.endswith(".gpkg") for path in temporary_files(folder, target))


def tiles_kept(folder, target):
    """Whether tiles have ended: their results wait in part files."""
    return any(path.name.endswith(".npz") for path in temporary_files(folder, target))


def kill_a_worker(run, stage, folder, target, timeout=300):
    """Wait for `stage` ("tiles": tiles have ended, the write has not started; "write": the part file
    is there) with two workers at work, then SIGKILL one of them. Returns (the run's workers seen,
    the time of the kill)."""
    deadline = time.monotonic() + timeout
    seen = set()
    while time.monotonic() < deadline:
        if run.poll() is not None:
            pytest.fail(f"the run ended before its {stage} stage: {run.communicate()}")
        current = workers(run.pid)
        seen |= current
        if len(current) >= 2:
            if stage == "tiles" and tiles_kept(folder, target) and not writing(folder, target):
                break
            if stage == "write" and writing(folder, target):
                time.sleep(0.3)  # well into the write
                current = workers(run.pid)
                seen |= current
                if len(current) >= 2:
                    break
        time.sleep(0.05)
    else:
        pytest.fail(f"no {stage} stage with two workers seen in {timeout} s")
    victim = min(current)
    os.kill(victim, signal.SIGKILL)
    return seen, time.monotonic()


def ended_after_killing_a_worker(run, stage, folder, target):
    """Kill a worker at `stage` (kill_a_worker) and wait for the run to end. Returns (the workers seen,
    its stdout, its stderr, the seconds from the kill to its end)."""
    try:
        seen, killed = kill_a_worker(run, stage, folder, target)
        out, err = run.communicate(timeout=BOUND)
        return seen, out, err, time.monotonic() - killed
    finally:
        reap(run)


def workers_at_work(run, timeout=300):
    """Wait until the run has had two workers and still has one, half a second into their work;
    returns every worker seen."""
    deadline = time.monotonic() + timeout
    seen = set()
    while not (len(seen) >= 2 and workers(run.pid)) and time.monotonic() < deadline and run.poll() is None:
        seen |= workers(run.pid)
        time.sleep(0.05)
    time.sleep(0.5)
    return seen | workers(run.pid)


def reap(run):
    """A run a test has done with, killed if it still runs (a failed test leaves nothing behind)."""
    if run.poll() is None:
        run.kill()
        run.communicate()


def assert_no_worker_left(pids, wait=10.0):
    deadline = time.monotonic() + wait
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in pids if alive(p)], "workers outlived the run"
