# SPDX-License-Identifier: GPL-2.0-or-later
"""The GeoPackage a run writes, byte for byte in content, against digests recorded before the
core was reorganised (issue 29): the same triangles, ids, attributes, points, tables and R*trees.

A change that is meant to change the output must say so and record the new digests here
(`/usr/bin/python3 -m pytest tests/core/test_golden.py --golden-print` prints them)."""
import os

import pytest
from osgeo import gdal

from core.__main__ import main
from golden import content_digest
import data

DEM_DIR = str(data.DEM_DIR)

# name -> (file, srcWin or None, command-line options)
GOLDEN_CASES = {
    "default_alps_voids": ("N47E011.hgt", (420, 300, 300, 260), []),
    "paper_alps_voids": ("N47E011.hgt", (420, 300, 300, 260), ["--paper"]),
    "defloriani_alps": ("N47E011.hgt", (420, 300, 300, 260), ["--method", "defloriani"]),
    "percent_usual_capped": ("N45E006.hgt", (300, 300, 240, 200),
                             ["--significance", "percent", "--percent", "60", "--centre", "usual",
                              "--max-triangles", "600,1500,3000,0"]),
    "rectangle_noflips": ("S17W069.hgt", (200, 360, 200, 200), ["--start", "rectangle", "--no-flips"]),
    "helens_cell12": ("SainteHelens.dem", None, ["--cell", "12"]),
    "default_N44W072": ("N44W072.hgt", None, []),
    "tiled_alps": ("N47E011.hgt", (420, 300, 300, 260), ["--tile-size", "101"]),
    "tiled_alps_2_workers": ("N47E011.hgt", (420, 300, 300, 260), ["--tile-size", "101", "--workers", "2"]),
    "tiled_paper_helens": ("SainteHelens.dem", None, ["--tile-size", "64", "--paper"]),
    "untiled_2_workers": ("N47E011.hgt", (420, 300, 300, 260), ["--workers", "2"]),
}

GOLDEN = {
    "default_N44W072": "1e6e48e1e2ffd191",
    "default_alps_voids": "5da7725cc0c378f7",
    "defloriani_alps": "51f2d7d6e4eed6f0",
    "helens_cell12": "22dbd4e3886a3669",
    "paper_alps_voids": "d5daa139f2f34762",
    "percent_usual_capped": "02b274b49e2894e6",
    "rectangle_noflips": "6af3985627bbb0cc",
    "tiled_alps": "ccbc4f6a1ed660fa",
    "tiled_alps_2_workers": "ccbc4f6a1ed660fa",
    "tiled_paper_helens": "ba7ab8ab8051fa98",
    "untiled_2_workers": "5da7725cc0c378f7",
}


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
