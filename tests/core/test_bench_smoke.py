# SPDX-License-Identifier: GPL-2.0-or-later
"""A small run of `make bench`, so that the benchmark cannot rot. It installs pydelatin and pymartini
from PyPI into build/bench-venv the first time; where PyPI cannot be reached, our own benchmarks
run anyway and the comparisons with those two are skipped, with the reason."""
import os
import re
import subprocess
import sys
import tempfile

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT = os.path.join(REPO, "build", "bench-smoke")


@pytest.fixture(scope="module")
def smoke():
    before = _work_folders()
    done = subprocess.run([sys.executable, "bench/run_all.py", "--smoke"], cwd=REPO, capture_output=True,
                          text=True, stdin=subprocess.DEVNULL, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    # Its runs' files go with its work folder (they were left in /tmp, 774 MB a full run).
    assert _work_folders() <= before, "the bench left its work folder behind"
    with open(os.path.join(OUT, "benchmarks.md"), encoding="utf-8") as f:
        text = f.read()
    left_out = re.search(r"bench: (cannot install .*)", done.stderr)
    return text, left_out.group(1) if left_out else None


def _work_folders():
    return {name for name in os.listdir(tempfile.gettempdir()) if name.startswith("aht-bench-")}


def test_our_own_benchmarks_write_the_paper_tables_and_the_writer(smoke):
    text, _ = smoke
    for title in ("Table 1", "Table 2a", "Table 2b", "Table 3", "Table 4", "The same measures on whole tiles",
                  "Writing the GeoPackage", "Heights at points: the paper's fast spatial search"):
        assert title in text, title
    # The paper's configuration keeps the paper's result on its windows.
    assert "(target: at most 1/5 on every window: met)" in text
    assert os.path.getsize(os.path.join(OUT, "levels_hillshade.png")) > 10_000
    assert "the same triangle and height at every point: yes" in text


def test_beside_pydelatin_and_pymartini(smoke):
    text, left_out = smoke
    if left_out:
        pytest.skip(left_out)
    for title in ("Lean levels: every level against pydelatin", "Beside the modern single-level meshers",
                  "Speed and memory", "Growth", "Target on the windows"):
        assert title in text, title
    assert "| NO |" not in text, "a mesh left a valid post uncovered"
    assert "checker clean at every level (met)" in text and "identical bit for bit: yes" in text
    ratio = re.search(r"engine \(build_hierarchy\) \| ([\d.]+) \| ([\d.]+)", text)
    assert ratio and float(ratio.group(1)) > 0
    cli = re.search(r"CLI `python3 -m core`, start to exit \([^|]*\) \| ([\d.]+) \| ([\d.]+) "
                    r"\(target: at most 6: (met|NOT met)\)", text)
    assert cli and float(cli.group(1)) > 0, "the end-to-end CLI row"
    memory = re.search(r"Peak resident memory, start to exit, summed over each run's processes: the CLI (\d+) MB",
                       text)
    assert memory and int(memory.group(1)) > 50, "the CLI's peak memory"
    assert "`qgis_process run aht:hierarchicaltin`, start to exit" in text
    # Issue 32: both paths end to end and in the growth table, and the numpy path against before numba.
    assert "| the CLI on the numpy path (`AHT_NUMBA=0`) |" in text
    assert "| qgis_process on the numpy path (`AHT_NUMBA=0`) |" in text
    assert "| the CLI's first run with an empty numba cache | left out of the smoke run" in text
    for run in ("the CLI", "qgis_process"):  # the environment reaches the engine
        assert f"{run} with `AHT_NUMBA=0`, numpy (AHT_NUMBA=0)" in text, "the path each run's log says"
    assert "The numpy path against the last bench before numba: the engine on the numpy path took" in text
    if "| numpy path s |" in text:  # numba is installed
        assert re.search(r"Fitted exponent of time against posts: engine [\d.-]+, on the numpy path [\d.-]+", text)
    for plot in ("triangles_vs_tolerance.png", "sliver_distribution.png", "time_vs_size.png",
                 "side_by_side_defaults.png", "side_by_side_paper.png"):
        assert os.path.getsize(os.path.join(OUT, plot)) > 10_000, plot


def test_the_tile_sizes_bench_prints_each_size_against_the_untiled_run():
    sample = os.path.join(REPO, "resources", "mount_washington_srtm3.tif")  # 200 x 200 posts
    done = subprocess.run([sys.executable, "-m", "bench.tile_sizes", "--dem", sample, "--sizes", "41,101"], cwd=REPO,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = re.findall(r"^\s*(\d+)\s+(\d+)\s+([\d.]+) \(\s*([\d.]+)\)\s+(\d+) \(([\d.]+)\)\s+(\d+) MB$", done.stdout,
                      re.MULTILINE)
    assert [(int(size), int(tiles)) for size, tiles, *_ in rows] == [(41, 25), (101, 4)], done.stdout
    for _, _, seconds, _, _, triangles, peak in rows:
        assert float(seconds) > 0 and abs(float(triangles) - 1) <= 0.03 and int(peak) > 50, done.stdout
