# SPDX-License-Identifier: GPL-2.0-or-later
"""Fixtures of the desktop tier: the plugin as users get it (the zip `make package` builds) installed in a
throwaway profile of the real QGIS desktop application, which runs under a virtual X server (Xvfb, started
here: no display, no standard input needed) with desktop_driver.py driving its dialogs.

One QGIS session runs every scenario (QGIS takes a while to start); the tests read its report. Set
AHT_DESKTOP_SHOTS to a folder (e.g. docs) to keep the screenshots it takes.
"""
import json
import os
import shutil
import signal
import subprocess
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

import data

REPO = Path(__file__).resolve().parents[2]
DRIVER = Path(__file__).with_name("desktop_driver.py")
SAMPLE_DEM = REPO / "resources" / "mount_washington_srtm3.tif"
BIG_DEM = data.DEM_DIR / "N44W072.hgt"
QGIS = shutil.which("qgis")
XVFB = shutil.which("Xvfb")
XWD = shutil.which("xwd")  # optional: a picture of the screen when QGIS stalls
SESSION_TIMEOUT = 900  # seconds for the whole QGIS session; the driver starts no scenario after 600
STARTUP = 180  # seconds for QGIS to start and the driver to write its first report
STALL = 420  # seconds a scenario may take (the whole SRTM tile: about 60)
_summary = {}


@dataclass
class Desktop:
    returncode: int
    report: dict
    log: str
    leftovers: list
    shots: Path
    work: Path
    root: Path

    def scenario(self, name):
        assert self.report is not None, "QGIS wrote no report:\n" + self.log[-5000:]
        found = self.report["scenarios"].get(name)
        assert found is not None, f"scenario {name} did not run"
        assert "error" not in found, found["error"]
        return found


def make(*args):
    return subprocess.run(["make", "-C", str(REPO), *args], capture_output=True, text=True, timeout=600,
                          stdin=subprocess.DEVNULL)


@pytest.fixture(scope="session")
def package(tmp_path_factory):
    """dist/aht.zip as `make package` builds it, built into a temporary folder."""
    work = tmp_path_factory.mktemp("package")
    built = make("package", f"BUILD={work / 'build'}", f"DIST={work / 'dist'}")
    assert built.returncode == 0, built.stdout + built.stderr
    return work / "dist" / "aht.zip"


def profile_with_plugin(package, config):
    """A QGIS config folder whose default profile has the packaged plugin installed and enabled."""
    plugins = config / "profiles" / "default" / "python" / "plugins"
    plugins.mkdir(parents=True)
    with zipfile.ZipFile(package) as archive:
        archive.extractall(plugins)
    ini = config / "profiles" / "default" / "QGIS" / "QGIS3.ini"
    ini.parent.mkdir(parents=True)
    ini.write_text("[PythonPlugins]\naht=true\nprocessing=true\n")
    return config


def processes_in_group(group):
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return []
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if os.getpgid(int(entry.name)) == group:
                    found.append((entry / "comm").read_text().strip())
            except (ProcessLookupError, FileNotFoundError, PermissionError):
                pass
    return found


def start_x_server(root):
    """A virtual X server on a free display (Xvfb -displayfd: it says which once it takes clients)."""
    read, write = os.pipe()
    server = subprocess.Popen([XVFB, "-displayfd", str(write), "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=open(root / "xvfb.log", "w"), pass_fds=(write,), start_new_session=True)
    os.close(write)
    number = b""
    with os.fdopen(read, "rb") as pipe:
        while not number.endswith(b"\n"):
            chunk = pipe.read(1)
            if not chunk:
                break
            number += chunk
    if not number.strip():
        server.kill()
        server.wait()
        pytest.fail("Xvfb did not start: " + (root / "xvfb.log").read_text())
    return server, f":{number.decode().strip()}"


def watch(process, report, started):
    """Waits for QGIS to end; None if it stalled: no report after STARTUP seconds (a dialog at startup?),
    or no scenario ending for STALL seconds."""
    while process.poll() is None:
        now = time.time()
        if now - started > SESSION_TIMEOUT:
            return None
        last = report.stat().st_mtime if report.is_file() else None
        if (last is None and now - started > STARTUP) or (last is not None and now - last > STALL):
            return None
        time.sleep(1)
    return process.returncode


def stop(process):
    """Ends `process` and every process of its session; the names of those still there after it ended."""
    end = time.monotonic() + 15
    while processes_in_group(process.pid) and time.monotonic() < end:
        time.sleep(0.2)
    left = processes_in_group(process.pid)
    if left:
        os.killpg(process.pid, signal.SIGKILL)
    if process.poll() is None:
        process.wait()
    return left


@pytest.fixture(scope="session")
def desktop(package, tmp_path_factory):
    """Runs QGIS desktop once through every scenario of desktop_driver.py; what came of it."""
    if QGIS is None or XVFB is None:
        pytest.fail("the QGIS desktop (qgis) or Xvfb is not installed: run `make deps`")
    root = tmp_path_factory.mktemp("desktop")
    config = profile_with_plugin(package, root / "config")
    work, shots = root / "work", root / "shots"
    work.mkdir()
    shots.mkdir()
    (root / "runtime").mkdir(mode=0o700)
    report_file = root / "report.json"
    spec = {"report": str(report_file), "shots": str(shots), "work": str(work), "stacks": str(root / "stacks.txt"),
            "sample_dem": str(SAMPLE_DEM), "big_dem": str(BIG_DEM) if BIG_DEM.is_file() else None,
            "timeout": 600, "stall": STALL - 60}
    (root / "spec.json").write_text(json.dumps(spec))
    server, display = start_x_server(root)
    env = dict(os.environ, DISPLAY=display, QGIS_CUSTOM_CONFIG_PATH=str(config), GDAL_PAM_ENABLED="NO",
               AHT_DESKTOP_SPEC=str(root / "spec.json"), XDG_RUNTIME_DIR=str(root / "runtime"))
    for name in ("QT_QPA_PLATFORM", "WAYLAND_DISPLAY", "XAUTHORITY"):
        env.pop(name, None)  # always the virtual X server, whatever the calling shell has
    try:
        with open(root / "qgis.log", "w") as log:
            process = subprocess.Popen([QGIS, "--nologo", "--noversioncheck", "--code", str(DRIVER)],
                                       stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                                       cwd=root, start_new_session=True)
            returncode = watch(process, report_file, time.time())
            if returncode is None:
                if XWD:  # what the screen showed when it stalled, for whoever looks
                    subprocess.run([XWD, "-root", "-silent", "-display", display, "-out", str(root / "stalled.xwd")],
                                   stdin=subprocess.DEVNULL, capture_output=True, timeout=60)
                os.killpg(process.pid, signal.SIGKILL)
            leftovers = stop(process)
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    report = json.loads(report_file.read_text()) if report_file.is_file() else None
    keep = os.environ.get("AHT_DESKTOP_SHOTS")
    if keep:
        for shot in shots.glob("*.png"):
            shutil.copy(shot, Path(keep) / (shot.name if shot.name.startswith("desktop_") else f"desktop_{shot.name}"))
    log = (root / "qgis.log").read_text(errors="replace")
    if (root / "stacks.txt").is_file():
        log += "\n--- Python stacks of a stalled scenario ---\n" + (root / "stacks.txt").read_text(errors="replace")
    found = Desktop(returncode, report, log, leftovers, shots, work, root)
    _summary["desktop"] = found
    return found


def pytest_terminal_summary(terminalreporter):
    """The drawing time, printed rather than asserted (it depends on the machine)."""
    found = _summary.get("desktop")
    drawing = (found.report or {}).get("scenarios", {}).get("drawing_time") if found else None
    if not drawing:
        return
    terminalreporter.section("desktop: canvas drawing time")
    if "render_seconds" not in drawing:
        terminalreporter.write_line(f"not measured: {drawing.get('skipped') or drawing.get('error')}")
        return
    terminalreporter.write_line(
        f"N44W072 at 80,40,20,10 (run from the dialog in {drawing['seconds']} s): finest level "
        f"{drawing['visible_layers']} {drawing['features']} drawn at full extent on a "
        f"{drawing['canvas_pixels'][0]}x{drawing['canvas_pixels'][1]} canvas in {drawing['render_seconds']} s "
        f"(median {drawing['render_median']} s)")
