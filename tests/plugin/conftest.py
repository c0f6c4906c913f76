# SPDX-License-Identifier: GPL-2.0-or-later
"""Fixtures: the plugin as users get it, the zip `make package` builds, unpacked into a throwaway
QGIS profile and driven through qgis_process."""
import json
import subprocess
import zipfile

import pytest

from plugin_env import ALGORITHM, QGIS_PROCESS, enable_plugin, headless_env, make, real_dem


@pytest.fixture(scope="session")
def package(tmp_path_factory):
    """dist/aht.zip as `make package` builds it, built into a temporary folder."""
    work = tmp_path_factory.mktemp("package")
    built = make("package", f"BUILD={work / 'build'}", f"DIST={work / 'dist'}")
    assert built.returncode == 0, built.stdout + built.stderr
    zips = sorted((work / "dist").glob("*.zip"))
    assert [z.name for z in zips] == ["aht.zip"], f"make package wrote {zips}"
    return zips[0]


@pytest.fixture(scope="session")
def profile(package, tmp_path_factory):
    """A QGIS config folder whose default profile has the packaged plugin installed and enabled."""
    config = tmp_path_factory.mktemp("qgis-config")
    plugins = config / "profiles" / "default" / "python" / "plugins"
    plugins.mkdir(parents=True)
    with zipfile.ZipFile(package) as archive:
        archive.extractall(plugins)
    enable_plugin(config)
    return config


@pytest.fixture(scope="session")
def qgis_process(profile):
    """qgis_process(*arguments) -> CompletedProcess, on the throwaway profile."""
    if QGIS_PROCESS is None:
        pytest.fail("qgis_process is not installed: run `make deps`")

    def run(*arguments):
        return subprocess.run([QGIS_PROCESS, *arguments], capture_output=True, text=True, timeout=900,
                              env=headless_env(profile), stdin=subprocess.DEVNULL)
    return run


@pytest.fixture(scope="session")
def run(qgis_process):
    """run(algorithm, **parameters) -> (CompletedProcess, parsed JSON or None) of aht:<algorithm>."""
    def go(algorithm, **parameters):
        done = qgis_process("--json", "run", f"aht:{algorithm}", "--",
                            *(f"{name}={value}" for name, value in parameters.items()))
        try:
            return done, json.loads(done.stdout)
        except json.JSONDecodeError:
            return done, None
    return go


@pytest.fixture(scope="session")
def run_algorithm(run):
    """run_algorithm(**parameters) -> (CompletedProcess, parsed JSON or None) of aht:hierarchicaltin."""
    return lambda **parameters: run(ALGORITHM.split(":", 1)[1], **parameters)


@pytest.fixture(scope="session")
def srtm_crop(tmp_path_factory):
    """200 x 200 posts of the Alps around Mont Blanc (SRTM3 N45E006), with 71 void posts."""
    tile = real_dem("N45E006.hgt")
    crop = tmp_path_factory.mktemp("dem") / "N45E006_crop.tif"
    subprocess.run(["gdal_translate", "-q", "-srcwin", "600", "650", "200", "200", str(tile), str(crop)],
                   check=True, stdin=subprocess.DEVNULL)
    return crop
