# SPDX-License-Identifier: GPL-2.0-or-later
"""Paths and helpers of the plugin tests (a name of its own, unlike conftest, so that test modules
can import it even when tests/core has a conftest too).

Real DEMs come from AHT_DEM_DIR (default /work/shared/dem, read-only); tests that need them are
skipped when it is missing. The sample DEM shipped in resources/ is always there.
"""
import os
import shutil
import sqlite3
import subprocess
from pathlib import Path

import pytest
import data

REPO = Path(__file__).resolve().parents[2]
SAMPLE_DEM = REPO / "resources" / "mount_washington_srtm3.tif"
DEM_DIR = data.DEM_DIR
# The qgis_process wrapper adds --noversioncheck, which QGIS 3.22 rejects: call the binary.
QGIS_PROCESS = shutil.which("qgis_process.bin") or shutil.which("qgis_process")
ALGORITHM = "aht:hierarchicaltin"


def headless_env(config_path, **extra):
    """Environment for QGIS without a display, on the profile folder `config_path`.

    GDAL_PAM_ENABLED=NO: QGIS computes band statistics when it opens a raster, and GDAL would
    save them as DEM.aux.xml beside the DEM, in resources/ or the shared DEM folder.
    """
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", QGIS_CUSTOM_CONFIG_PATH=str(config_path),
               GDAL_PAM_ENABLED="NO")
    env.update(extra)
    return env


def enable_plugin(config_path):
    """qgis_process loads a Python plugin only when the profile's QGIS3.ini enables it."""
    ini = Path(config_path) / "profiles" / "default" / "QGIS" / "QGIS3.ini"
    ini.parent.mkdir(parents=True, exist_ok=True)
    ini.write_text("[PythonPlugins]\naht=true\n")


def make(*args, **env):
    return subprocess.run(["make", "-C", str(REPO), *args], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, **env) if env else None, stdin=subprocess.DEVNULL)


def gpkg_tables(path):
    """Table names listed in gpkg_contents, in file order."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return [row[0] for row in con.execute("SELECT table_name FROM gpkg_contents ORDER BY rowid")]
    finally:
        con.close()


def query(path, sql):
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return con.execute(sql).fetchall()
    finally:
        con.close()


def real_dem(name):
    path = DEM_DIR / name
    if not path.exists():
        pytest.skip(f"{path} is not here: set AHT_DEM_DIR to the folder of the project's real DEMs")
    return path
