# SPDX-License-Identifier: GPL-2.0-or-later
"""qgis_process writes the GeoPackage the golden digests record (tests/core/test_golden.py): the
plugin's parameters reach the same pipeline, untiled and tiled, in the default and the paper's
configuration."""
import os
import subprocess

import pytest

from golden import GOLDEN, GOLDEN_CASES, content_digest
from plugin_env import real_dem

# case -> the plugin's parameters for the command-line options of that case
CASES = {
    "default_alps_voids": {},
    "paper_alps_voids": {"START": 1, "FLIPS": "false", "GUARD": "false", "WORST_FIRST": "false"},
    "defloriani_alps": {"METHOD": 1},
    "tiled_alps_2_workers": {"TILE_SIZE": 101, "WORKERS": 2},
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_plugin_writes_the_golden_output(run_algorithm, tmp_path, case):
    file, window, _ = GOLDEN_CASES[case]
    # The same file name as the core's test: the header records it.
    dem = tmp_path / f"{file}.{'_'.join(map(str, window))}.tif"
    subprocess.run(["gdal_translate", "-q", "-srcwin", *map(str, window), str(real_dem(file)), str(dem)],
                   check=True, stdin=subprocess.DEVNULL, env=dict(os.environ, GDAL_PAM_ENABLED="NO"))
    output = tmp_path / "out.gpkg"
    done, _ = run_algorithm(INPUT=dem, TOLERANCES="80,40,20,10", OUTPUT=output, **CASES[case])
    assert done.returncode == 0, done.stdout + done.stderr
    assert content_digest(output) == GOLDEN[case]
