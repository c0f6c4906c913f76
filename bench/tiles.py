# SPDX-License-Identifier: GPL-2.0-or-later
"""Tiled runs on the Borneo strip: memory over all processes, time with 1 and 2 workers, what the
seams cost in triangles against the untiled run, the same output every way, and growth with size.

python3 -m bench.tiles [--tile-size T] [--quick]
"""
import argparse
import hashlib
import math
import os
import sqlite3
import statistics
import subprocess
import sys
import time

from .common import Printed, work_folder
from .end_to_end import timed

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BORNEO = os.path.join(REPO, "..", "shared", "dem", "borneo")
TOLERANCES = (80, 40, 20, 10, 5)
TILE_SIZE = 401
TARGET_MB, TARGET_SPEEDUP, TARGET_TRIANGLES, TARGET_EXPONENT = 1500, 0.6, 0.03, 1.1
PAIRS = 3  # runs with 1 and 2 workers, in turn


def borneo_vrt(work, n_tiles=7):
    """A VRT of the first n_tiles tiles of the strip (west to east)."""
    names = sorted(f for f in os.listdir(BORNEO) if f.endswith(".hgt"))[:n_tiles]
    vrt = os.path.join(work, f"borneo_{n_tiles}.vrt")
    subprocess.run(["gdalbuildvrt", "-q", vrt] + [os.path.join(BORNEO, n) for n in names], check=True,
                   stdin=subprocess.DEVNULL)
    return vrt


def timed_tree(command, env=None):
    """(seconds, peak MB summed over the process and its descendants, processes) of a command."""
    return timed(command, env, tree=True)


def run_cli(dem, out, extra=()):
    command = [sys.executable, "-m", "core", dem, out, "--tolerances", ",".join(map(str, TOLERANCES)), "-q",
               *extra]
    return timed_tree(command, dict(os.environ, GDAL_PAM_ENABLED="NO"))


def host_seconds():
    """(busy, stolen, idle) CPU seconds of the whole machine so far, summed over its cores, from
    /proc/stat; None without it. Stolen: time the hypervisor ran something else while a core of
    this virtual machine had work."""
    try:
        with open("/proc/stat") as stat:
            user, nice, system, idle, iowait, irq, softirq, steal = map(int, stat.readline().split()[1:9])
    except (OSError, ValueError):
        return None
    hz = os.sysconf("SC_CLK_TCK")
    return (user + nice + system + irq + softirq) / hz, steal / hz, (idle + iowait) / hz


def level_counts(path):
    con = sqlite3.connect(path)
    try:
        return [n for (n,) in con.execute("SELECT n_triangles FROM levels ORDER BY level")]
    finally:
        con.close()


def content_digest(path):
    """A digest of every level's and the points' rows (the file's bytes hold a timestamp)."""
    con = sqlite3.connect(path)
    digest = hashlib.sha256()
    try:
        tables = [n for (n,) in con.execute("SELECT table_name FROM gpkg_contents WHERE table_name LIKE 'level_%' "
                                            "OR table_name = 'points' ORDER BY table_name")]
        for table in tables:
            for row in con.execute(f'SELECT * FROM "{table}" ORDER BY fid'):
                digest.update(repr(row).encode())
    finally:
        con.close()
    return digest.hexdigest()


def on_cluster(dem, out, tile_size):
    """The same run through a 2-worker LocalCluster (no network beyond this machine)."""
    code = ("import sys\nfrom distributed import LocalCluster\nfrom core.__main__ import main\n"
            "if __name__ == '__main__':\n"
            "    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as c:\n"
            f"        sys.exit(main([{dem!r}, {out!r}, '--tolerances', {','.join(map(str, TOLERANCES))!r}, '-q', "
            f"'--tile-size', '{tile_size}', '--scheduler', c.scheduler_address]))\n")
    script = os.path.join(os.path.dirname(out), "cluster_run.py")
    with open(script, "w") as f:
        f.write(code)
    return timed_tree([sys.executable, script], dict(os.environ, GDAL_PAM_ENABLED="NO",
                                                     PYTHONPATH=REPO))


# One tile's work, three times over: the engine as the tiled runs' workers run it.
_ONE_TILE = ("import sys\nfrom core import build_hierarchy, read_dem\n"
             "dem = read_dem(sys.argv[1], window=(400, 400, {T}, {T}))\n"
             "for _ in range(3):\n"
             "    build_hierarchy(dem.z, dem.valid, dem.spacing, {tolerances})\n")


def two_at_once(dem, T, repeats=3):
    """(seconds of one tile's engine work alone, seconds of two copies of it at once), medians of
    `repeats`: what two processes can gain on this machine, whatever runs them (two cores share
    their caches and memory bandwidth)."""
    code = _ONE_TILE.format(T=T, tolerances=TOLERANCES)

    def run(copies):
        start = time.perf_counter()
        processes = [subprocess.Popen([sys.executable, "-c", code, dem], cwd=REPO, stdin=subprocess.DEVNULL,
                                      env=dict(os.environ, GDAL_PAM_ENABLED="NO")) for _ in range(copies)]
        if any([p.wait() for p in processes]):  # a list: wait for every one
            raise RuntimeError("the one-tile engine run failed")
        return time.perf_counter() - start
    return (statistics.median(run(1) for _ in range(repeats)),
            statistics.median(run(2) for _ in range(repeats)))


def _median_run(runs):
    """The run (seconds, MB, processes) of median time."""
    return sorted(runs)[len(runs) // 2]


def _count(n, word, plural):
    return f"{n} {word if n == 1 else plural}"


def fit_exponent(sizes, values):
    lx = [math.log(s) for s in sizes]
    ly = [math.log(v) for v in values]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sum((a - mx) ** 2 for a in lx)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 -m bench.tiles")
    parser.add_argument("--tile-size", type=int, default=TILE_SIZE)
    parser.add_argument("--quick", action="store_true", help="2 tiles of the strip, no growth table")
    args = parser.parse_args(argv)
    return measure(args.tile_size, args.quick)


def measure(T=TILE_SIZE, quick=False):
    """The figures, as printed lines (also returned, for docs/benchmarks.md)."""
    lines = say = Printed()
    with work_folder() as work:
        n_tiles = 2 if quick else 7
        dem = borneo_vrt(work, n_tiles)
        say(f"Borneo strip, {n_tiles} SRTM3 tiles (1201 x {1200 * n_tiles + 1} posts), "
            f"{'/'.join(map(str, TOLERANCES))} m, tiles of {T} posts")
        untiled = os.path.join(work, "untiled.gpkg")
        s0, m0, _ = run_cli(dem, untiled)
        say(f"untiled:               {s0:7.1f} s  {m0:7.0f} MB")
        # 1 and 2 workers in turn, PAIRS times: on this machine one run's time moves by 5-10 %, so
        # a single pair's ratio says little; each pair's ratio is printed and their median judged.
        one, two = os.path.join(work, "one.gpkg"), os.path.join(work, "two.gpkg")
        pairs = []
        n_pairs = 1 if quick else PAIRS
        cpu = {1: [], 2: []}  # per run: (busy core-seconds, stolen seconds, the stolen share of the cores' time)
        for _ in range(n_pairs):
            pair = []
            for workers, out in ((1, one), (2, two)):
                before = host_seconds()
                pair.append(run_cli(dem, out, ["--tile-size", str(T), "--workers", str(workers)]))
                after = host_seconds()
                if before and after:
                    busy, steal, idle = (b - a for a, b in zip(before, after))
                    cpu[workers].append((busy, steal, steal / max(busy + steal + idle, 1e-9)))
            pairs.append(tuple(pair))
        (s1, m1, p1), (s2, m2, p2) = (_median_run([pair[i] for pair in pairs]) for i in (0, 1))
        median = f"median of {_count(n_pairs, 'run', 'runs')}"
        say(f"tiled, 1 worker:       {s1:7.1f} s  {m1:7.0f} MB  ({_count(p1, 'process', 'processes')}; {median})")
        say(f"tiled, 2 workers:      {s2:7.1f} s  {m2:7.0f} MB  ({_count(p2, 'process', 'processes')}; {median})")
        cluster = os.path.join(work, "cluster.gpkg")
        s3, m3, p3 = on_cluster(dem, cluster, T)
        say(f"tiled, 2-worker LocalCluster: {s3:7.1f} s  {m3:7.0f} MB  "
            f"({_count(p3, 'process', 'processes')}, the scheduler's included)")
        say()
        worst_mb = max(m for pair in pairs for _, m, _ in pair)
        say(f"peak memory, summed over processes: {worst_mb:.0f} MB (target <= {TARGET_MB}): "
            f"{'met' if worst_mb <= TARGET_MB else 'NOT met'}")
        ratios = [b[0] / a[0] for a, b in pairs]
        ratio = statistics.median(ratios)
        say(f"2 workers / 1 worker: {ratio:.2f}, the median of {_count(n_pairs, 'pair', 'pairs')} run in turn ("
            + ", ".join(f"{a[0]:.1f} / {b[0]:.1f} s = {r:.2f}" for (a, b), r in zip(pairs, ratios))
            + f"; target <= {TARGET_SPEEDUP}): {'met' if ratio <= TARGET_SPEEDUP else 'NOT met'}")
        alone, pair = two_at_once(dem, T)
        say(f"  this machine: one tile's engine work {alone:.1f} s alone, {pair:.1f} s for two copies at once: two "
            f"processes do {2 * alone / pair:.2f}x the work of one, so even a run that is all parallel work "
            f"takes at best {pair / (2 * alone):.2f} of its 1-worker time here")
        if cpu[1] and cpu[2]:
            b_1, s_1, f_1, b_2, s_2, f_2 = (statistics.median(run[i] for run in cpu[w])
                                            for w in (1, 2) for i in range(3))
            say(f"  CPU (/proc/stat, medians of the runs): 1 worker {b_1:.1f} core-s busy, {s_1:.1f} s stolen by the "
                f"host ({f_1:.1%} of the cores' time); 2 workers {b_2:.1f} core-s busy, {s_2:.1f} s stolen ({f_2:.1%})")
        a, b = level_counts(untiled), level_counts(one)
        ratios = [y / x for x, y in zip(a, b)]
        say("triangles, tiled / untiled, per level: " + ", ".join(f"{r:.3f}" for r in ratios)
            + f" (target within {TARGET_TRIANGLES:.0%}): "
            + ("met" if all(abs(r - 1) <= TARGET_TRIANGLES for r in ratios) else "NOT met"))
        say("untiled triangles per level: " + ", ".join(map(str, a)))
        runs = (("1 worker", one), ("2 workers", two), ("LocalCluster", cluster))
        digests = {name: content_digest(p) for name, p in runs}
        same = len(set(digests.values())) == 1
        say(f"same output with 1 worker, 2 workers and the LocalCluster: {'yes' if same else 'NO'} "
            f"({next(iter(digests.values()))[:12]})")
        if not quick:
            say()
            say("growth, tiled with 2 workers: tiles of the strip, posts, seconds, MB summed")
            sizes, times, mems = [], [], []
            for n in (1, 2, 4, 7):
                path = dem if n == 7 else borneo_vrt(work, n)
                if n == 7:
                    s, m = s2, m2
                else:
                    s, m, _ = run_cli(path, os.path.join(work, f"g{n}.gpkg"), ["--tile-size", str(T), "--workers", "2"])
                posts = 1201 * (1200 * n + 1)
                sizes.append(posts), times.append(s), mems.append(m)
                say(f"  {n} tiles  {posts:>10,d} posts  {s:7.1f} s  {m:7.0f} MB")
            e_t, e_m = fit_exponent(sizes, times), fit_exponent(sizes, mems)
            say(f"growth exponent: time {e_t:.2f}, memory {e_m:.2f} (target <= {TARGET_EXPONENT}): "
                f"{'met' if max(e_t, e_m) <= TARGET_EXPONENT else 'NOT met'}")
    return lines


if __name__ == "__main__":
    main()
