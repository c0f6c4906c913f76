# SPDX-License-Identifier: GPL-2.0-or-later
"""Run every benchmark and write docs/benchmarks.md with its plots (`make bench`).

    python3 -m bench.report [--smoke] [--out DIR] [--repeat N]

--smoke runs the same code on small inputs with one repeat, into build/bench-smoke
(the test suite runs it so that the benchmark cannot rot).
"""
import argparse
import datetime
import os
import platform
import sqlite3
import sys
import tempfile
import time

import numpy as np
from osgeo import gdal

from core import build_hierarchy, read_dem, write_geopackage

from . import anchors, end_to_end, lean, paper_tables, search, speed, terrain as terrain_bench, tiles as tiles_bench
from .common import DEM, WINDOWS, growth_exponent, median_time, window

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCALE_DEM = os.path.join(DEM, "N44W072.hgt")
SCALE_SERIES = (80, 40, 20, 10, 5)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="small inputs, one repeat, into build/bench-smoke")
    parser.add_argument("--out", help="folder for benchmarks.md and the plots (default docs/)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per timing; the median is reported")
    parser.add_argument("--no-anchors", action="store_true",
                        help="leave out every comparison with pydelatin and pymartini (not installed)")
    parser.add_argument("--only", help="these sections alone, into build/bench-only unless --out: any of "
                        + ", ".join(SECTIONS))
    args = parser.parse_args(argv)
    smoke = args.smoke
    only = set(args.only.split(",")) if args.only else set(SECTIONS)
    if only - set(SECTIONS):
        sys.exit(f"bench: --only: expected sections among {', '.join(SECTIONS)}, got {', '.join(only - set(SECTIONS))}")
    out = args.out or os.path.join(REPO, "build/bench-smoke" if smoke else "build/bench-only" if args.only else "docs")
    drawn_from = {"anchors", "growth"} - only  # what the plots beside pydelatin draw
    if "plots" in only and drawn_from and not args.no_anchors:
        sys.exit(f"bench: --only plots: expected with {' and '.join(sorted(drawn_from))}, which it draws from")
    repeat = 1 if smoke else args.repeat
    os.makedirs(out, exist_ok=True)
    with_anchors = not args.no_anchors
    if with_anchors and not anchors.available():
        sys.exit("bench: pydelatin and pymartini are missing: run `make bench`, which installs them in a venv, "
                 "or pass --no-anchors")
    # The runs' files (hundreds of MB) go with the folder, whatever happens.
    with tempfile.TemporaryDirectory(prefix="aht-bench-") as work:
        measure(out, smoke, repeat, with_anchors, work, only)


# The sections of benchmarks.md, in order (plots draws from lean, anchors, speed and growth).
SECTIONS = ("paper", "whole", "lean", "anchors", "speed", "growth", "large", "search", "writer", "tiles",
            "terrain", "plots")


def measure(out, smoke, repeat, with_anchors, work, only=frozenset(SECTIONS)):
    """The sections `only` of benchmarks.md, written into `out`; the runs' files into `work`."""
    started = time.time()
    doc = Document(smoke, repeat, with_anchors)

    if "paper" in only:
        say("paper tables on the four windows")
        doc.paper_tables(paper_tables.windows())
    tiles = ["pysheds_dem.tif"] if smoke else [WINDOWS[t][0] for t in WINDOWS]
    if "whole" in only:
        say(f"paper measures on whole tiles {tiles}")
        doc.whole_tiles(paper_tables.whole_tiles(tiles))
    scale_size = 150 if smoke else None
    scale_name = f"{os.path.basename(SCALE_DEM)}" + (f" (top-left {scale_size}^2 crop)" if smoke else "")
    z, valid, spacing = window(SCALE_DEM, 0, 0, scale_size)
    scale_path = SCALE_DEM
    if smoke:
        scale_path = os.path.join(work, "crop.tif")
        gdal.Translate(scale_path, SCALE_DEM, srcWin=[0, 0, scale_size, scale_size])
    if with_anchors:
        against_anchors(doc, smoke, repeat, scale_path, scale_name, (z, valid, spacing), work, only)
    else:
        doc.add("## Beside pydelatin and pymartini", "", "Left out: they could not be installed from PyPI.", "")

    if "search" in only:
        say("heights at points: tree descent, STRtree, GDAL")
        doc.search(search.heights(scale_path, SCALE_SERIES, 20_000 if smoke else 1_000_000, repeat))
    if "writer" in only:
        say("writer throughput")
        doc.writer(writer_ratio(scale_path, (80, 40, 20, 10), repeat, work))
    if "tiles" in only and smoke:
        doc.add("## Tiles: the Borneo strip", "", "Left out of the smoke run (minutes of work).", "")
    elif "tiles" in only:
        say("tiles: the Borneo strip, 1 and 2 workers and a LocalCluster")
        doc.tiles(tiles_bench.measure())
    if "terrain" in only and smoke:
        doc.add("## Cesium terrain", "", "Left out of the smoke run (minutes of work).", "")
    elif "terrain" in only:
        say("Cesium terrain: N44W072 and the Borneo strip, 1 and 2 workers")
        doc.terrain(terrain_bench.measure())
    if "plots" in only:
        say("plots")
        doc.plots(out, z, valid, spacing, scale_name)
    doc.footer(time.time() - started)
    path = os.path.join(out, "benchmarks.md")
    with open(path, "w", encoding="utf-8") as f:
        f.write(doc.text())
    say(f"wrote {path}")


def against_anchors(doc, smoke, repeat, scale_path, scale_name, scale, work, only):
    """Everything measured beside pydelatin and pymartini."""
    if "lean" in only:
        lean_tiles = ["pysheds_dem.tif"] if smoke else list(lean.TILES)
        say(f"lean levels against pydelatin on {lean_tiles}")
        doc.lean(lean.tiles(lean_tiles, lean.SERIES))
    if "anchors" in only:
        say("modern anchors")
        rows = []
        for terrain, (name, r, c, _) in WINDOWS.items():
            rows += anchors.compare(f"{terrain} window", *window(name, r, c, 75), (80, 40, 20, 10), repeat)
        rows += anchors.compare(scale_name, *scale, SCALE_SERIES, repeat)
        doc.anchors(rows)
    if "speed" in only:
        speed_and_end_to_end(doc, smoke, repeat, scale_path, work)
    if "growth" in only:
        say("growth")
        sizes = (50, 100, 150) if smoke else (150, 300, 600, 1201)
        doc.growth(speed.growth(SCALE_DEM, sizes, SCALE_SERIES, repeat))
    if "large" in only and not smoke:
        say("Borneo mosaic")
        vrt = speed.mosaic(os.path.join(DEM, "borneo"), os.path.join(work, "borneo.vrt"))
        doc.large(speed.large(vrt, SCALE_SERIES, repeat))


def speed_and_end_to_end(doc, smoke, repeat, scale_path, work):
    say("speed against pydelatin")
    measured = speed.engine_against_delatin(scale_path, SCALE_SERIES, repeat)
    say("end to end: the CLI and qgis_process")
    numpy_path = {"AHT_NUMBA": "0"}
    runs = {"cli": end_to_end.cli(scale_path, SCALE_SERIES, repeat, work),
            "cli_numpy": end_to_end.cli(scale_path, SCALE_SERIES, repeat, work, env=numpy_path),
            # Compiling the kernels takes 7 s or more: left out of the smoke run.
            "cli_cache": None if smoke else end_to_end.cli_empty_cache(scale_path, SCALE_SERIES, work),
            "cli_workers": end_to_end.cli(scale_path, SCALE_SERIES, repeat, work, workers=2),
            # Its first run in the new profile apart (the kernels compiled there); not on the smoke crop's numpy.
            "qgis": end_to_end.qgis_process(scale_path, SCALE_SERIES, repeat, work, first_run=not smoke),
            "qgis_numpy": end_to_end.qgis_process(scale_path, SCALE_SERIES, repeat, work, env=numpy_path,
                                                  startup=False),
            "before_bytes": None if smoke else end_to_end.BEFORE_BYTES}
    doc.speed(measured, speed.peak_memory(scale_path, SCALE_SERIES), runs)


def say(message):
    print(f"bench: {message}", file=sys.stderr, flush=True)


def writer_ratio(path, tolerances, repeat, work):
    from .bench_writer import plain_loop

    d = read_dem(path)
    h = build_hierarchy(d.z, d.valid, d.spacing, tolerances)
    ours, _ = median_time(lambda: write_geopackage(os.path.join(work, "ours.gpkg"), h, d, styles={}), repeat)
    plain, _ = median_time(lambda: plain_loop(os.path.join(work, "plain.gpkg"), h, d), repeat)
    features = h.total_triangles + h.n_points
    return {"dem": d.name, "tolerances": tolerances, "features": features, "ours_s": ours, "plain_s": plain,
            "ratio": plain / ours, "repeat": repeat}


def fmt(value, digits=2):
    if isinstance(value, (int, np.integer)):
        return f"{int(value):,}"
    if isinstance(value, float):
        return "nan" if value != value else f"{value:,.{digits}f}"
    return str(value)


class Document:
    def __init__(self, smoke, repeat, with_anchors=True):
        self.smoke, self.repeat, self.with_anchors = smoke, repeat, with_anchors
        self.parts = []
        self.figures = {}

    def add(self, *lines):
        self.parts.extend(lines)

    def text(self):
        return "\n".join(self.parts) + "\n"

    def header(self):
        versions = "pydelatin and pymartini not installed"
        if self.with_anchors:
            import pydelatin
            import pymartini
            versions = (f"pydelatin {getattr(pydelatin, '__version__', '?')}, "
                        f"pymartini {getattr(pymartini, '__version__', '?')}")

        cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
                   platform.processor()) if os.path.exists("/proc/cpuinfo") else platform.processor()
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30
        return [
            "# Benchmarks", "",
            f"Written by `make bench` (`bench/report.py`) on {datetime.date.today().isoformat()}"
            + (" — SMOKE RUN: small inputs, one repeat; not the published figures" if self.smoke else "") + ".",
            f"Machine: {cpu}, {os.cpu_count()} cores, {memory:.0f} GiB; {platform.platform()}.",
            f"Software: Python {platform.python_version()}, numpy {np.__version__}, GDAL {gdal.__version__}, "
            f"SQLite {sqlite3.sqlite_version}, {versions}.",
            f"Times are medians of {self.repeat} runs on this machine; ratios are against pydelatin measured in the "
            "same run. Errors are measured by our own checker at every valid post. Sliveriness is the paper's "
            "perimeter² / area in ground units, normalised to 1 for an equilateral triangle (mean over the "
            "finest level's triangles).", ""]

    # -- the paper -------------------------------------------------------------
    def paper_tables(self, measured):
        self.parts[:0] = self.header()
        terrains = list(measured)
        self.add("## The paper's Tables 1-4 on the paper-like windows", "",
                 "The four 75 x 75 windows of `shared/dem/MANIFEST.md` stand for the paper's four terrain types "
                 "(two DTED Level 1 AOIs each; we have one SRTM3/HydroSHEDS window each, the same 3\" spacing). "
                 f"Adaptive options 1-4: five levels {', '.join(map(str, paper_tables.SERIES))} m. "
                 "De Floriani et al. 1984: one run to 10 m; its hierarchy is its tree of splits. "
                 "Cells read *ours* (paper AOI a / b).", "")
        cols = " | ".join(f"{t} ({measured[t][0]})" for t in terrains)
        aoi_index = {t: 2 * i for i, t in enumerate(terrains)}
        for key, title, digits in (("sliver", "Table 1: mean sliveriness at 10 m", 2),
                                   ("levels", "Table 2a: number of levels", 0),
                                   ("children", "Table 2b: average children per parent", 2),
                                   ("total", "Table 3: total triangles in the hierarchy", 0),
                                   ("finest", "Table 4: triangles at the finest level (10 m)", 0)):
            self.add(f"**{title}**", "", f"| method | {cols} |", "|---|" + "---|" * len(terrains))
            for method in paper_tables.METHODS:
                cells = []
                for t in terrains:
                    ours = measured[t][1][method][key]
                    paper = paper_tables.PAPER[key].get(method)
                    a, b = (None, None) if paper is None else (paper[aoi_index[t]], paper[aoi_index[t] + 1])
                    given = "" if paper is None else f" ({fmt(a, digits)} / {fmt(b, digits)})"
                    cells.append((fmt(ours, digits) if digits else fmt(int(ours))) + given)
                self.add(f"| {method} | " + " | ".join(cells) + " |")
            self.add("")
        ratios = {t: measured[t][1]["DeFloriani-1"]["sliver"] / measured[t][1]["Option 1"]["sliver"] for t in terrains}
        fewer = [t for t in terrains
                 if measured[t][1]["Option 1"]["finest"] <= measured[t][1]["DeFloriani-1"]["finest"]]
        self.add("**Targets.** Option 1's mean sliveriness is "
                 + ", ".join(f"1/{ratios[t]:.1f} ({t})" for t in terrains)
                 + " of De Floriani's (target: at most 1/5 on every window: "
                 + ("met" if min(ratios.values()) >= 5 else "NOT met") + "). Option 1 has no more finest-level "
                 f"triangles than De Floriani on {len(fewer)} of 4 windows ({', '.join(fewer) or 'none'}; "
                 "target: 3).", "",
                 "**Where we agree with the paper, and where not.** The shape of every result is the paper's: the "
                 "adaptive options are an order of magnitude less slivery than De Floriani, whose hierarchy needs "
                 "three to four times the levels for about 2.5 children per parent; options 1 and 2 beat 3 and 4 "
                 "(a centre should split a triangle only when it is at least as significant as the edge point); the "
                 "adaptive hierarchies hold fewer triangles in total and at the finest level. Our absolute "
                 "figures differ because the data differ: SRTM3 windows, not the paper's DTED AOIs (its flat AOIs "
                 "still needed over a thousand triangles at 10 m; our flat window, 40 m of relief, needs dozens), "
                 "and the paper does not give its tolerance series or the technical report's special handling of "
                 "thin triangles. Our option-1 sliveriness is lower than the paper's (3-5 against 4-15).", "")
        self.measured_windows = measured

    def whole_tiles(self, measured):
        self.add("## The same measures on whole tiles", "",
                 "Levels 160, 80, 40, 20, 10 m, in both configurations. *Paper*: the rectangle split in two, no "
                 "flips, no guard, every failing triangle split in each pass: the first levels are cut out of "
                 "triangles hundreds of posts long, and the one-edge split joins its split point to the opposite "
                 "corner, so a corner facing an edge split again and again gathers a fan of thin triangles; most "
                 "triangles stay well shaped (the median), but that tail dominates the mean. *Default*: the grid "
                 "start, flips inside parents, the thin-triangle guard and worst-first passes (De Floriani takes "
                 "the same start and flips).", "",
                 "| DEM | configuration | method | sliveriness | median sliveriness | levels | children | total | "
                 "finest | error at 10 m |", "|---|---|---|---|---|---|---|---|---|---|")
        for name, configurations in measured.items():
            for config, methods in configurations.items():
                for method in paper_tables.METHODS:
                    m = methods.get(method)
                    if m is None:
                        continue
                    self.add(f"| {name} | {config} | {method} | {fmt(m['sliver'])} | "
                             f"{fmt(m.get('median_sliver', float('nan')))} | {m['levels']} | {fmt(m['children'])} | "
                             f"{fmt(int(m['total']))} | {fmt(int(m['finest']))} | {fmt(m['error'])} |")
        self.add("")

    def lean(self, rows):
        self.add("## Lean levels: every level against pydelatin", "",
                 f"The default configuration on whole tiles, levels {', '.join(map(str, lean.SERIES))} m; each "
                 "level beside pydelatin's single mesh at the same tolerance (voids filled by GDAL for pydelatin). "
                 f"Targets: at most {lean.MAX_RATIO}x pydelatin's triangles at every level; mean sliveriness at "
                 f"most {lean.MAX_FINEST_SLIVER} at the finest level and {lean.MAX_LEVEL_SLIVER} at every level; "
                 "the independent checker (tests/invariants.py) clean at every level; a second run identical bit "
                 "for bit.", "",
                 "| DEM | tolerance | triangles | pydelatin | ratio | target | sliveriness | target |",
                 "|---|---|---|---|---|---|---|---|")
        for r in rows:
            for i, lv in enumerate(r["levels"]):
                limit = lean.MAX_FINEST_SLIVER if i == len(r["levels"]) - 1 else lean.MAX_LEVEL_SLIVER
                self.add(f"| {r['dem']} | {fmt(float(lv['tolerance']), 0)} | {fmt(lv['triangles'])} | "
                         f"{fmt(lv['delatin'])} | {lv['ratio']:.3f} | {lean.met(lv['ratio'] <= lean.MAX_RATIO)} | "
                         f"{lv['sliver']:.2f} | {lean.met(lv['sliver'] <= limit)} (at most {limit}) |")
        self.add("")
        for r in rows:
            self.add(f"- {r['dem']}: automatic cell {r['cell']} posts; checker {r['checked']} at every level "
                     f"({lean.met(r['checked'] == 'clean')}); rerun identical bit for bit: "
                     f"{'yes' if r['same'] else 'NO'} ({lean.met(r['same'])}); {len(r['levels'])} levels.")
        self.add("")
        self.lean_rows = rows

    # -- modern anchors --------------------------------------------------------
    def anchors(self, rows):
        self.add("## Beside the modern single-level meshers", "",
                 "pydelatin (Garland-Heckbert greedy insertion) and pymartini (right-triangulated irregular network, "
                 "on the DEM padded to a 2^k + 1 grid by repeating its edge) each make one mesh per tolerance; our "
                 "row is one level of the hierarchy built for the whole series in one run (its time is the whole "
                 "series'). Voids are filled by GDAL for the anchors, which know no nodata; our errors and theirs "
                 "are measured at valid posts only.", "",
                 "| DEM | tolerance | method | triangles | vertices | sliveriness | max error (checked) | covers "
                 "| seconds |",
                 "|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            self.add(f"| {r['dem']} | {fmt(float(r['tolerance']), 0)} | {r['method']} | {fmt(r['triangles'])} | "
                     f"{fmt(r['vertices'])} | {fmt(r['sliver'])} | {fmt(r['max_error'])} | "
                     f"{'yes' if r['covers'] else 'NO'} | {fmt(r['seconds'], 3)} |")
        self.add("")
        self.anchor_rows = rows
        windows = []
        for terrain in WINDOWS:
            ours = next(r for r in rows if r["dem"] == f"{terrain} window" and r["method"].startswith("aht")
                        and r["tolerance"] == 10)
            theirs = next(r for r in rows if r["dem"] == f"{terrain} window" and r["method"] == "pydelatin"
                          and r["tolerance"] == 10)
            windows.append((terrain, ours["triangles"] / theirs["triangles"]))
        self.add("**Target on the windows** (default configuration, 10 m, at most "
                 f"{lean.MAX_WINDOW_RATIO}x pydelatin's triangles): "
                 + ", ".join(f"{t} {ratio:.3f}" for t, ratio in windows) + ": "
                 + lean.met(all(ratio <= lean.MAX_WINDOW_RATIO for _, ratio in windows)) + ".", "")

    # -- speed -------------------------------------------------------------------
    def speed(self, s, memory, runs):
        self.add("## Speed and memory", "",
                 f"{s['dem']} ({s['shape'][0]} x {s['shape'][1]} posts), levels "
                 f"{', '.join(map(str, s['tolerances']))} m ({', '.join(fmt(n) for n in s['levels'])} triangles); "
                 f"pydelatin builds one {s['tolerances'][-1]} m mesh "
                 f"({fmt(s['delatin_triangles'])} triangles) of the same tile. Medians of {s['repeat']} runs.", "",
                 "| measure | seconds | ratio to pydelatin |", "|---|---|---|",
                 f"| pydelatin, one {s['tolerances'][-1]} m mesh | {fmt(s['delatin_s'], 2)} | 1 |",
                 f"| engine (build_hierarchy) | {fmt(s['engine_s'], 2)} | {fmt(s['engine_ratio'], 1)} "
                 f"(target: at most 8.7: {lean.met(s['engine_ratio'] <= 8.7)}) |",
                 *self._numpy_engine_row(s),
                 f"| whole run in one process (read, build, write GeoPackage) | {fmt(s['whole_run_s'], 2)} | "
                 f"{fmt(s['whole_ratio'], 1)} |",
                 *self._end_to_end_rows(s, runs),
                 "",
                 f"Where the whole run's time goes: the engine {s['engine_s'] / s['whole_run_s']:.0%}, reading "
                 f"and writing {1 - s['engine_s'] / s['whole_run_s']:.0%}.", "",
                 *self._end_to_end_memory(runs),
                 *self._paths_line(s),
                 *self._numpy_path_line(s, None if self.smoke else speed.BEFORE_NUMBA_RATIO),
                 *self._runs_paths_line(runs),
                 f"A cancel is answered within {s['cancel_gap_s']:.2f} s: the widest gap between two of the "
                 "engine's is_cancelled() calls in those runs (target: under a second).", "",
                 f"Peak resident memory of a fresh process reading the DEM and building the hierarchy: "
                 f"{memory['peak_mb']:.0f} MB (after imports {memory['imports_mb']:.0f} MB, after reading "
                 f"{memory['read_mb']:.0f} MB; target: at most 1 GB).", "")
        self.speed_result = s

    @staticmethod
    def _numpy_engine_row(s):
        if s["engine_numpy_s"] is None:
            return []
        return [f"| engine on the numpy path (AHT_NUMBA=0) | {fmt(s['engine_numpy_s'], 2)} | "
                f"{fmt(s['engine_numpy_s'] / s['delatin_s'], 1)} |"]

    @staticmethod
    def _paths_line(s):
        """The engine's path, and the compiled kernels against the numpy path (issue 32)."""
        path = s["engine_path"].removeprefix("engine: ")
        if s["engine_numpy_s"] is None:
            return [f"The engine ran on the numpy path ({path}): no ratio to the compiled kernels.", ""]
        ratio = s["engine_numpy_s"] / s["engine_s"]
        return [f"The engine's path: {path}. Against the numpy path, measured run by run in turn: "
                f"**{ratio:.2f}x** faster (target: at least 3x: {lean.met(ratio >= 3)}).", ""]

    @staticmethod
    def _numpy_path_line(s, before):
        """The numpy path no slower than before numba (issue 32): its engine / pydelatin ratio in this
        run against the last bench's before numba (a ratio: machines differ); None: not compared."""
        numpy_s = s["engine_s"] if s["engine_numpy_s"] is None else s["engine_numpy_s"]
        ratio = numpy_s / s["delatin_s"]
        line = (f"The numpy path against the last bench before numba: the engine on the numpy path took "
                f"{ratio:.2f} times pydelatin's time in this run")
        if before is None:
            return [line + " (the figure before numba is the whole N44W072's: not compared on this crop).", ""]
        return [line + f", {before:.1f} times before (target: no slower, within 5 %, the run-to-run spread: at "
                f"most {before * speed.SPREAD:.2f}: {lean.met(ratio <= before * speed.SPREAD)}).", ""]

    @staticmethod
    def _runs_paths_line(runs):
        """The engine's path in each end-to-end run, as the run's log says."""
        named = [("the CLI", runs["cli"]), ("the CLI with `AHT_NUMBA=0`", runs["cli_numpy"])]
        if runs["cli_cache"]:
            named += [("the CLI with an empty cache", runs["cli_cache"]["empty"]),
                      ("its next run", runs["cli_cache"]["warm"])]
        if runs["qgis"]:
            named += [("qgis_process", runs["qgis"]), ("qgis_process with `AHT_NUMBA=0`", runs["qgis_numpy"])]
        return ["The engine's path in each run, as its log says: "
                + "; ".join(f"{name}, {run['engine']}" for name, run in named) + ".", ""]

    @staticmethod
    def _end_to_end_rows(s, runs):
        cli, qgis, cache = runs["cli"], runs["qgis"], runs["cli_cache"]

        def row(measure, seconds, target=None):
            ratio = seconds / s["delatin_s"]
            judged = "" if target is None else f" (target: at most {target}: {lean.met(ratio <= target)})"
            return f"| {measure} | {fmt(seconds, 2)} | {fmt(ratio, 1)}{judged} |"

        two = runs["cli_workers"]
        rows = [row("CLI `python3 -m core`, start to exit (the defaults: `--workers 1`)", cli["seconds"], 6),
                row(f"the same with `--workers 2` (the rows bound by two worker processes; peak memory "
                    f"{two['peak_mb']:.0f} MB)", two["seconds"]),
                row("the CLI on the numpy path (`AHT_NUMBA=0`)", runs["cli_numpy"]["seconds"])]
        if cache:
            rows += [row("the CLI's first run with an empty numba cache (`NUMBA_CACHE_DIR` a new folder: the kernels "
                         "compiled; one run)", cache["empty"]["seconds"]),
                     row("its next run, with that cache (one run)", cache["warm"]["seconds"])]
        else:
            rows.append("| the CLI's first run with an empty numba cache | left out of the smoke run (compiling the "
                        "kernels takes 7 s or more) | |")
        if qgis:
            rows += [row("`qgis_process run aht:hierarchicaltin`, start to exit (QGIS's own start-up with the "
                         f"plugin: {qgis['startup_s']:.1f} s)", qgis["seconds"], 8),
                     row("qgis_process on the numpy path (`AHT_NUMBA=0`)", runs["qgis_numpy"]["seconds"])]
            if qgis["first_s"] is not None:
                rows.append(row("qgis_process's first run in its new profile (the kernels compiled into the "
                                "profile's cache; one run, before those above)", qgis["first_s"]))
        return rows

    @staticmethod
    def _end_to_end_memory(runs):
        cli, qgis = runs["cli"], runs["qgis"]
        line = (f"Peak resident memory, start to exit, summed over each run's processes: the CLI "
                f"{cli['peak_mb']:.0f} MB (target: at most 450 MB: {lean.met(cli['peak_mb'] <= 450)}; "
                f"{runs['cli_numpy']['peak_mb']:.0f} MB on the numpy path)")
        if qgis:
            line += (f", qgis_process (its default `WORKERS=0`: a writer worker per core) {qgis['peak_mb']:.0f} MB "
                     f"(target: at most 600 MB: "
                     f"{lean.met(qgis['peak_mb'] <= 600)}; {runs['qgis_numpy']['peak_mb']:.0f} MB on the numpy path)")
        else:
            line += ", qgis_process not installed"
        firsts = []
        if runs["cli_cache"]:
            firsts.append(f"the CLI's run with an empty cache {runs['cli_cache']['empty']['peak_mb']:.0f} MB")
        if qgis and qgis["first_peak_mb"] is not None:
            firsts.append(f"qgis_process's first run {qgis['first_peak_mb']:.0f} MB")
        if firsts:
            line += "; compiling the kernels: " + ", ".join(firsts)
        lines = [line + "."]
        size = f"The GeoPackage: {cli['bytes'] / 1e6:.1f} MB for {fmt(cli['rows'])} features"
        if runs["before_bytes"]:
            ratio = cli["bytes"] / runs["before_bytes"]
            # Issue 32 dropped the size target of the issue before it: it cannot be met in this schema.
            size += (f", {ratio:.0%} of the {runs['before_bytes'] / 1e6:.1f} MB the writer made of the same "
                     f"triangles before")
        return lines + ["", size + ".", ""]

    def growth(self, g):
        both = g["numpy_exponent"] is not None
        path = g["engine_path"].removeprefix("engine: ")
        self.add(f"**Growth** (top-left crops of N44W072, levels {', '.join(map(str, g['tolerances']))} m, medians "
                 f"of {g['repeat']} runs; the engine's path: {path}"
                 + ("; the numpy path run by run in turn" if both else "") + "):", "",
                 "| crop | posts | engine s |" + (" numpy path s |" if both else "") + " pydelatin s | "
                 "finest triangles |", "|---|---|---|" + ("---|" if both else "") + "---|---|")
        for r in g["rows"]:
            numpy = f" {fmt(r['engine_numpy_s'], 2)} |" if both else ""
            self.add(f"| {r['size']}² | {fmt(r['posts'])} | {fmt(r['engine_s'], 2)} |{numpy} "
                     f"{fmt(r['delatin_s'], 3)} | {fmt(r['finest'])} |")
        self.add("", f"Fitted exponent of time against posts: engine {g['exponent']:.2f}"
                 + (f", on the numpy path {g['numpy_exponent']:.2f}" if both else "")
                 + f", pydelatin {g['delatin_exponent']:.2f}; an exact n log n over these sizes would fit "
                 f"{g['nlogn_exponent']:.2f} (the paper claims O(n log n)).", "")
        self.growth_result = g

    def large(self, b):
        g = self.growth_result
        posts = [r["posts"] for r in g["rows"]] + [b["posts"]]
        g["with_large"] = {"posts": b["posts"], "engine_s": b["engine_s"], "delatin_s": b["delatin_s"],
                           "exponent": growth_exponent(posts, [r["engine_s"] for r in g["rows"]] + [b["engine_s"]])}
        self.add(f"**The Borneo strip** ({b['dem']}, a VRT of the 7 tiles, {b['shape'][0]} x {b['shape'][1]} = "
                 f"{fmt(b['posts'])} posts, levels {', '.join(map(str, b['tolerances']))} m): engine "
                 f"{b['engine_s']:.1f} s, pydelatin {b['tolerances'][-1]} m {b['delatin_s']:.1f} s "
                 f"(ratio {b['ratio']:.1f}); levels {', '.join(fmt(n) for n in b['levels'])} triangles; "
                 f"peak memory {b['memory']['peak_mb']:.0f} MB. "
                 f"Medians of {b['repeat']} runs. With it beside the crops, the fitted exponent is "
                 f"{g['with_large']['exponent']:.2f}.", "")

    def search(self, s):
        levels = s["levels"]
        finest = levels[-1]
        self.add("## Heights at points: the paper's fast spatial search", "",
                 f"{s['dem']} ({s['shape'][0]} x {s['shape'][1]} posts), levels "
                 f"{', '.join(map(str, s['tolerances']))} m, {fmt(s['points'])} random points over the tile, the same "
                 "points for every method. `core.tools.locate` (`aht:sampleheights`) finds each point in level 1 "
                 "through a bucket grid, then among the children of the triangle holding it, level after level, and "
                 f"walks the neighbour links where a child lies outside its parent. Medians of {s['repeat']} runs; "
                 "the flat search and GDAL are timed once.", "",
                 "| method | seconds | points per second | triangles examined per point |", "|---|---|---|---|")
        for r in levels:
            self.add(f"| descent to level {r['level']} ({r['tolerance']:g} m, {fmt(r['triangles'])} triangles) | "
                     f"{fmt(r['seconds'], 2)} | {fmt(round(r['per_s']))} | {fmt(r['steps'], 1)} |")
        self.add(f"| flat search of level {finest['level']}: shapely STRtree, exact test vectorised (index built in "
                 f"{fmt(s['strtree_build_s'], 1)} s, not counted) | {fmt(s['strtree_s'], 2)} | "
                 f"{fmt(round(s['strtree_per_s']))} | |",
                 f"| GDAL bilinear sampling of the DEM (one RasterIO per point) | {fmt(s['gdal_s'], 2)} | "
                 f"{fmt(round(s['gdal_per_s']))} | |", "")
        per_level = np.diff([0.0] + [r["seconds"] for r in levels]) * 1e6 / s["points"]
        steps = np.diff([0.0] + [r["steps"] for r in levels])
        growth = [b["triangles"] / a["triangles"] for a, b in zip(levels, levels[1:])]
        self.add(f"The descent and the flat search give the same triangle and height at every point: "
                 f"{'yes' if s['strtree_agrees'] else 'NO'}. The descent to the finest level answers "
                 f"{finest['per_s'] / s['strtree_per_s']:.1f} times as many points per second as the flat search "
                 f"(not counting the flat index's build) and {finest['per_s'] / s['gdal_per_s']:.1f} times as many "
                 "as GDAL's bilinear sampling of the grid. Its cost grows with the number of levels, not with "
                 f"the triangles: each level adds {min(steps[1:]):.1f}-{max(steps[1:]):.1f} triangles "
                 f"examined per point and {min(per_level[1:]):.2f}-{max(per_level[1:]):.2f} s per million "
                 f"points, while each level holds {min(growth):.1f}-{max(growth):.1f} times the triangles of the "
                 "one above: the paper's cost, \"the number of levels and the number of child nodes\".", "")

    def writer(self, w):
        self.add("## Writing the GeoPackage", "",
                 f"{w['dem']}, levels {', '.join(map(str, w['tolerances']))} m: {fmt(w['features'])} features. "
                 f"`write_geopackage` {w['ours_s']:.2f} s against {w['plain_s']:.2f} s for a plain per-feature OGR "
                 f"loop writing the same layers: **{w['ratio']:.1f}x** (target: at least 5x). Medians of "
                 f"{w['repeat']} runs.", "")

    # -- plots -------------------------------------------------------------------
    def tiles(self, lines):
        self.add("## Tiles: the Borneo strip", "",
                 "`bench/tiles.py`: the command line with `--tile-size`, `--workers 1` and `--workers 2`, and through "
                 "a 2-worker `LocalCluster`; memory is each process's peak (VmHWM), summed over the run's processes. "
                 f"1 and 2 workers {tiles_bench.PAIRS} times each, in turn, their median shown; the others one run "
                 "each (the targets are those of issue 14). The CPU line is the whole machine's, from `/proc/stat`: "
                 "time *stolen* is time a core of this virtual machine had work and the hypervisor ran something "
                 "else.", "", "```", *lines, "```", "")

    def terrain(self, lines):
        self.add("## Cesium terrain", "",
                 "`bench/terrain.py`: `python3 -m core terrain` on a hierarchy of levels "
                 f"{'/'.join(map(str, terrain_bench.TOLERANCES))} m, with `--workers 1` and `--workers 2`, "
                 f"{terrain_bench.PAIRS} runs each in turn, medians shown. Each block of tiles is made by a worker "
                 "that reads its piece of the level through the R*tree. The worst error is over the valid posts "
                 "inside the tiles of the zooms whose 16-bit grid is finer than a tenth of the posts' spacing "
                 "(zooms 7 and finer): each level's bound plus what the grid moves.", "", "```", *lines, "```", "")

    def plots(self, out, z, valid, spacing, name):
        from . import plots

        self.add("## Plots", "")
        for file, caption in plots.make(out, self, z, valid, spacing, name, self.with_anchors):
            self.add(f"![{caption}]({file})", "", f"*{caption}*", "")

    def footer(self, seconds):
        self.add(f"The whole benchmark took {seconds / 60:.1f} minutes.")


if __name__ == "__main__":
    main()
