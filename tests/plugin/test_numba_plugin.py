# SPDX-License-Identifier: GPL-2.0-or-later
"""The packaged plugin with and without numba (issue 32): qgis_process writes the golden file on both
paths and its log says which ran. "Without" is a QGIS whose Python cannot import numba: a numba
package first on PYTHONPATH that raises ImportError, as a missing one does."""
import os
import subprocess

import pytest

from golden import GOLDEN, GOLDEN_CASES, content_digest
from plugin_env import ALGORITHM, QGIS_PROCESS, headless_env, real_dem

CASE = "default_alps_voids"


@pytest.fixture(scope="module")
def dem(tmp_path_factory):
    file, window, _ = GOLDEN_CASES[CASE]
    # The same file name as the core's golden test: the header records it.
    path = tmp_path_factory.mktemp("numba") / f"{file}.{'_'.join(map(str, window))}.tif"
    subprocess.run(["gdal_translate", "-q", "-srcwin", *map(str, window), str(real_dem(file)), str(path)],
                   check=True, stdin=subprocess.DEVNULL, env=dict(os.environ, GDAL_PAM_ENABLED="NO"))
    return path


@pytest.mark.parametrize("numba, said", [
    (True, "engine: numba "),
    (False, "engine: numpy (numba not installed: apt install python3-numba, or pip install numba in QGIS's Python"),
], ids=["with-numba", "without-numba"])
def test_the_plugin_writes_the_golden_file_with_and_without_numba(profile, dem, tmp_path, numba, said):
    extra = {"AHT_NUMBA": "1"}  # the kernels even on this small DEM, where they can be had
    if not numba:
        hidden = tmp_path / "no-numba" / "numba"
        hidden.mkdir(parents=True)
        (hidden / "__init__.py").write_text('raise ImportError("No module named \'numba\' (hidden by the test)")\n')
        extra["PYTHONPATH"] = os.pathsep.join(filter(None, [str(hidden.parent), os.environ.get("PYTHONPATH")]))
    output = tmp_path / "out.gpkg"
    done = subprocess.run([QGIS_PROCESS, "run", ALGORITHM, "--", f"INPUT={dem}", "TOLERANCES=80,40,20,10",
                           f"OUTPUT={output}"], capture_output=True, text=True, timeout=900,
                          env=headless_env(profile, **extra), stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stdout + done.stderr
    assert said in done.stdout + done.stderr, done.stdout + done.stderr
    assert content_digest(output) == GOLDEN[CASE]
