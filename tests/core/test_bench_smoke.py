# SPDX-License-Identifier: GPL-2.0-or-later
"""A small run of `make bench`, so that the benchmark cannot rot (it installs pydelatin and
pymartini from PyPI into build/bench-venv the first time)."""
import os
import re
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_benchmark_smoke_run_writes_every_table_and_plot():
    out = os.path.join(REPO, "build", "bench-smoke")
    done = subprocess.run([sys.executable, "bench/run_all.py", "--smoke"], cwd=REPO, capture_output=True,
                          text=True, stdin=subprocess.DEVNULL, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    with open(os.path.join(out, "benchmarks.md"), encoding="utf-8") as f:
        text = f.read()
    for title in ("Table 1", "Table 2a", "Table 2b", "Table 3", "Table 4", "Beside the modern single-level meshers",
                  "Speed and memory", "Growth", "Writing the GeoPackage"):
        assert title in text, title
    # The paper's targets on its windows, and every anchor mesh checked.
    assert "(target: at most 1/5 on every window: met)" in text
    assert "| NO |" not in text, "a mesh left a valid post uncovered"
    ratio = re.search(r"engine \(build_hierarchy\) \| ([\d.]+) \| ([\d.]+)", text)
    assert ratio and float(ratio.group(1)) > 0
    for plot in ("triangles_vs_tolerance.png", "sliver_distribution.png", "time_vs_size.png", "levels_hillshade.png"):
        assert os.path.getsize(os.path.join(out, plot)) > 10_000, plot
