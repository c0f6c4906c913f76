# SPDX-License-Identifier: GPL-2.0-or-later
"""What a user waits for: the CLI and qgis_process from start to exit, their peak memory, the file."""
import os
import re
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
import zipfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QGIS_PROCESS = shutil.which("qgis_process.bin")  # the wrapper adds --noversioncheck, which 3.22 rejects
# The file the writer made before multi-row inserts and envelope-free blobs, for the same triangles:
# N44W072 at 80/40/20/10/5 m, default configuration, measured at commit 7eb59ee.
BEFORE_BYTES = 306_860_032


def timed(command, env=None, tree=False, said=None):
    """(seconds, peak resident MB) of a command run to its end.

    The peak is the process's VmHWM, read until it exits: it never falls, and a child's own
    getrusage() maximum would start from the size of this (large) bench process. tree: the sum of the
    peaks of the process and of all its descendants (each one's own peak, whenever it came, so at
    least the true peak of the whole), and the number of processes, as a third value. said: a list,
    given what the command wrote (stdout and stderr; the CLI and QGIS log the engine's path there)."""
    # stderr to a file, not a pipe: nothing is read from a pipe while the process runs, and a full one would stall it.
    with tempfile.TemporaryFile("w+") as stderr:
        start = time.perf_counter()
        stdout = subprocess.DEVNULL if said is None else stderr
        process = subprocess.Popen(command, cwd=REPO, env=env, stdin=subprocess.DEVNULL, stdout=stdout,
                                   stderr=stderr, text=True)
        peaks = {}
        while process.poll() is None:
            for pid in _descendants(process.pid) if tree else [process.pid]:
                try:
                    with open(f"/proc/{pid}/status") as status:
                        kb = next(int(line.split()[1]) for line in status if line.startswith("VmHWM"))
                    peaks[pid] = max(peaks.get(pid, 0), kb)
                except (OSError, StopIteration):
                    pass
            time.sleep(0.05 if tree else 0.02)
        seconds = time.perf_counter() - start
        stderr.seek(0)
        errors = stderr.read()
    if said is not None:
        said.append(errors)
    if process.returncode:
        raise RuntimeError(f"{command[0]} failed ({process.returncode}): {errors.strip()[-800:]}")
    if tree:
        return seconds, sum(peaks.values()) / 1024, len(peaks)
    return seconds, peaks.get(process.pid, 0) / 1024


def _descendants(root):
    """root and every process below it, from /proc: each thread's children file where the kernel
    has them (a few reads, where listing all of /proc 20 times a second took 4 % of a core while the
    run needs both), else every process's parent."""
    children = _children if os.path.exists(f"/proc/{root}/task/{root}/children") else _children_by_parent()
    found, todo = [], [root]
    while todo:
        pid = todo.pop()
        found.append(pid)
        todo.extend(children(pid))
    return found


def _children(pid):
    found = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                found.extend(int(child) for child in f.read().split())
    except OSError:  # it has just ended
        pass
    return found


def _children_by_parent():
    """pid -> its children, from one look at every process's parent."""
    children = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    parent = int(f.read().rsplit(")", 1)[1].split()[1])
                children.setdefault(parent, []).append(int(name))
            except (OSError, ValueError, IndexError):
                pass
    return lambda pid: children.get(pid, ())


def median_of(runs):
    runs = sorted(runs)
    return runs[len(runs) // 2]


def cli(path, tolerances, repeat, work, workers=None, env=None):
    """workers: --workers (None: the CLI's default, 1); peak_mb is summed over the run's processes.
    env: variables added to the environment (AHT_NUMBA=0, NUMBA_CACHE_DIR); engine: the path the
    engine ran, as the run's log says it."""
    out = os.path.join(work, "cli.gpkg")
    command = [sys.executable, "-m", "core", path, out, "--tolerances", ",".join(map(str, tolerances))]
    command += [] if workers is None else ["--workers", str(workers)]
    said = []
    runs = [timed(command, dict(os.environ, GDAL_PAM_ENABLED="NO", **(env or {})), tree=workers != 1, said=said)
            for _ in range(repeat)]
    return {"seconds": median_of(r[0] for r in runs), "peak_mb": max(r[1] for r in runs),
            "bytes": os.path.getsize(out), "rows": _rows(out), "engine": engine_path(said)}


def cli_empty_cache(path, tolerances, work):
    """The CLI's first run with an empty numba cache (a new NUMBA_CACHE_DIR: the kernels are
    compiled into it), then one more run with the same cache (they are loaded from it)."""
    env = {"NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="numba-", dir=work)}
    return {"empty": cli(path, tolerances, 1, work, env=env), "warm": cli(path, tolerances, 1, work, env=env)}


def engine_path(said):
    """The engine's path from the runs' logs ("numba 0.56.4 kernels", "numpy (AHT_NUMBA=0)"), the
    cache's folder left out; the distinct ones joined where runs differ, "not said" where none says it."""
    paths = []
    for text in said:
        for line in text.splitlines():
            found = re.search(r"engine: (.*)", line)
            if found:
                path = re.sub(r" \(cached in [^)]*\)", "", found.group(1).strip())
                if path not in paths:
                    paths.append(path)
    return "; ".join(paths) or "not said"


def qgis_process(path, tolerances, repeat, work, env=None, first_run=False, startup=True):
    """The packaged plugin in a throwaway profile, as `make demo` runs it; None without QGIS.
    env: variables added to the environment (AHT_NUMBA=0). first_run: one run more before the
    `repeat` runs, reported apart (first_s, first_peak_mb): the profile is new, and so is its numba
    cache, where the plugin compiles the kernels. startup: also time QGIS's own start-up."""
    if QGIS_PROCESS is None:
        return None
    profile = _profile(work)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", QGIS_CUSTOM_CONFIG_PATH=profile, GDAL_PAM_ENABLED="NO",
               **(env or {}))
    out = os.path.join(work, "qgis.gpkg")
    command = [QGIS_PROCESS, "run", "aht:hierarchicaltin", "--", f"INPUT={os.path.abspath(path)}",
               f"TOLERANCES={','.join(map(str, tolerances))}", f"OUTPUT={out}"]
    said = []
    # tree: its worker processes too (WORKERS is one per core by default), as for the CLI.
    first = timed(command, env, tree=True, said=said)[:2] if first_run else (None, None)
    runs = [timed(command, env, tree=True, said=said)[:2] for _ in range(repeat)]
    # QGIS's own start-up, with the plugin loaded
    startup_s = timed([QGIS_PROCESS, "list"], env)[0] if startup else None
    return {"seconds": median_of(s for s, _ in runs), "peak_mb": max(p for _, p in runs), "startup_s": startup_s,
            "bytes": os.path.getsize(out), "first_s": first[0], "first_peak_mb": first[1],
            "engine": engine_path(said)}


def _profile(work):
    """The throwaway QGIS profile in `work` with the packaged plugin installed and enabled, made once."""
    profile = os.path.join(work, "profile")
    plugins = os.path.join(profile, "profiles", "default", "python", "plugins")
    if os.path.isdir(os.path.join(plugins, "aht")):
        return profile
    build = os.path.join(work, "package")
    made = subprocess.run(["make", "-C", REPO, "package", f"BUILD={build}/build", f"DIST={build}/dist"],
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if made.returncode:
        raise RuntimeError(f"make package failed: {made.stderr.strip()[-500:]}")
    os.makedirs(plugins, exist_ok=True)
    with zipfile.ZipFile(os.path.join(build, "dist", "aht.zip")) as archive:
        archive.extractall(plugins)
    ini = os.path.join(profile, "profiles", "default", "QGIS", "QGIS3.ini")
    os.makedirs(os.path.dirname(ini), exist_ok=True)
    with open(ini, "w") as f:
        f.write("[PythonPlugins]\naht=true\n")
    return profile


def _rows(path):
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return sum(n for (n,) in con.execute("SELECT feature_count FROM gpkg_ogr_contents"))
    finally:
        con.close()
