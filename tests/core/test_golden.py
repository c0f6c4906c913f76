# SPDX-License-Identifier: GPL-2.0-or-later
"""The GeoPackage a run writes, byte for byte in content, against digests recorded before the
core was reorganised (issue 29): the same triangles, ids, attributes, points, tables and R*trees.

A change that is meant to change the output must say so and record the new digests in
tests/golden.py (`/usr/bin/python3 -m pytest tests/core/test_golden.py --golden-print -s` prints them)."""
import os

import pytest
from osgeo import gdal

from core.__main__ import main
from golden import GOLDEN, GOLDEN_CASES, content_digest
import data

DEM_DIR = str(data.DEM_DIR)


@pytest.fixture(scope="module")
def golden_dem(tmp_path_factory):
    folder = tmp_path_factory.mktemp("golden")

    def get(file, window):
        if window is None:
            return os.path.join(DEM_DIR, file)
        path = str(folder / f"{file}.{'_'.join(map(str, window))}.tif")
        if not os.path.exists(path):
            gdal.Translate(path, os.path.join(DEM_DIR, file), srcWin=list(window))
        return path
    return get


def golden_run(dem, output, options):
    assert main([dem, str(output), "--tolerances", "80,40,20,10", "-q", *options]) == 0
    return content_digest(output)


@pytest.mark.parametrize("case", sorted(GOLDEN_CASES))
def test_output_unchanged(case, golden_dem, tmp_path, request):
    file, window, options = GOLDEN_CASES[case]
    digest = golden_run(golden_dem(file, window), tmp_path / "out.gpkg", options)
    if request.config.getoption("--golden-print"):
        print(f'\n    "{case}": "{digest}",')
    assert digest == GOLDEN.get(case)
