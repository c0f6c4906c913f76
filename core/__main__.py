# SPDX-License-Identifier: GPL-2.0-or-later
"""Command line: python3 -m core DEM OUT.gpkg --tolerances 80,40,20,10

and the uses of a hierarchy: python3 -m core extract | sample | export HIERARCHY ... (commands.py)"""
import argparse
import signal
import sys
import time

from .commands import COMMANDS, run
from .dem import read_dem
from .errors import Cancelled, InputError
from .geopackage import check_output_path, write_geopackage
from .inputs import parse_caps, parse_tolerances
from .tiles import write_tiled
from .triangulate import build_hierarchy
from .workers import check_workers


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in COMMANDS:
        return _command(argv)
    parser = argparse.ArgumentParser(
        prog="python3 -m core",
        description="Triangulate a DEM into a hierarchy of TINs, one level per tolerance, "
                    "written as one GeoPackage (Scarlatos & Pavlidis).",
        epilog="Using a hierarchy: python3 -m core extract|sample|export --help")
    parser.add_argument("dem", help="a raster GDAL reads: GeoTIFF, DTED, SRTM .hgt, USGS .dem, ASCII grid, VRT...")
    parser.add_argument("output", help="the GeoPackage to write (.gpkg); an existing file is replaced")
    parser.add_argument("--tolerances", required=True,
                        help="decreasing heights, one per level, coarsest first, e.g. 80,40,20,10")
    parser.add_argument("--band", type=int, default=1, help="raster band (default 1)")
    parser.add_argument("--method", choices=("adaptive", "defloriani"), default="adaptive")
    parser.add_argument("--significance", choices=("tolerance", "percent"), default="tolerance",
                        help="a point is significant above the tolerance, or above --percent of its "
                             "triangle's largest error")
    parser.add_argument("--percent", type=float, default=75.0, help="for --significance percent (default 75)")
    parser.add_argument("--centre", choices=("edge", "usual"), default="edge",
                        help="a centre joins an edge split only if at least as significant as the edge "
                             "point (edge), or by the usual rule (usual)")
    parser.add_argument("--max-triangles", default="0",
                        help="cap on the triangles of a level: one number for all, or one per level "
                             "(e.g. 300,1000,3000); 0: no cap (default)")
    parser.add_argument("--start", choices=("grid", "rectangle"), default="grid",
                        help="start from a grid of cells (default) or from the rectangle split in two (the paper)")
    parser.add_argument("--cell", type=int, default=0,
                        help="grid cell size in posts (default 0: chosen from the DEM)")
    parser.add_argument("--no-flips", dest="flips", action="store_false",
                        help="no edge flips inside parents")
    parser.add_argument("--no-guard", dest="guard", action="store_false",
                        help="do not cut thin triangles at their longest edge")
    parser.add_argument("--no-worst-first", dest="worst_first", action="store_false",
                        help="split every failing triangle in each pass, not only the worst around them")
    parser.add_argument("--paper", action="store_true",
                        help="the paper's algorithm exactly: --start rectangle --no-flips --no-guard --no-worst-first")
    parser.add_argument("--tile-size", type=int, default=0,
                        help="cut the DEM into tiles of this many posts a side, sharing their borders, and "
                             "triangulate them apart (default 0: one piece); for DEMs too large for memory")
    parser.add_argument("--workers", type=int, default=1,
                        help="processes at work at once (default 1; 0: one per core): with --tile-size, "
                             "triangulating tiles, then binding the GeoPackage's rows; without, binding the rows")
    parser.add_argument("--scheduler", default="",
                        help="with --tile-size: run the tiles on the dask.distributed scheduler at this address "
                             "(e.g. tcp://host:8786); every worker must open the DEM at the same path or URL")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress indicator")
    args = parser.parse_args(argv)
    if args.paper:
        args.start, args.flips, args.guard, args.worst_first = "rectangle", False, False, False

    cancel = _CtrlC()
    show = _Progress(enabled=not args.quiet and sys.stderr.isatty())
    try:
        tolerances = parse_tolerances(args.tolerances)
        check_output_path(args.output, inputs=[args.dem])
        check_workers(args.workers)
        if args.scheduler and not args.tile_size:
            raise InputError("--scheduler shares out tiles: expected --tile-size too")
        if args.tile_size:
            with cancel:
                h, warnings = write_tiled(
                    args.dem, args.output, tolerances, args.tile_size, band=args.band, workers=args.workers,
                    scheduler=args.scheduler or None, method=args.method, significance=args.significance,
                    percent=args.percent, centre=args.centre, max_triangles=args.max_triangles, start=args.start,
                    cell=args.cell, flips=args.flips, guard=args.guard, worst_first=args.worst_first,
                    progress=show.phase("triangulating tiles", 0.0, 1.0), is_cancelled=cancel, log=show.log)
            show.done()
            for warning in warnings:
                print(f"warning: {warning}", file=sys.stderr)
            return _report(h, args)
        dem = read_dem(args.dem, band=args.band)
        for warning in dem.warnings:
            print(f"warning: {warning}", file=sys.stderr)
        with cancel:
            h = build_hierarchy(dem.z, dem.valid, dem.spacing, tolerances, method=args.method,
                                significance=args.significance, percent=args.percent, centre=args.centre,
                                max_triangles=args.max_triangles, start=args.start, cell=args.cell,
                                flips=args.flips, guard=args.guard, worst_first=args.worst_first,
                                progress=show.phase("triangulating", 0.0, 0.8),
                                is_cancelled=cancel)
            write_geopackage(args.output, h, dem, progress=show.phase("writing", 0.8, 1.0), is_cancelled=cancel,
                             log=show.log, workers=args.workers)
        show.done()
    except InputError as e:
        show.done()
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # disk full, permissions...: the file was not written either
        show.done()
        print(f"error: {e}", file=sys.stderr)
        return 1
    except (Cancelled, KeyboardInterrupt):
        show.done()
        print("cancelled: nothing was written", file=sys.stderr)
        return 128 + int(cancel.signal)
    except Exception as e:  # a bug: say so in one line; nothing was written either
        show.done()
        print(f"error: unexpected {type(e).__name__}: {e} (a bug in aht: please report it with the command line)",
              file=sys.stderr)
        return 1
    return _report(h, args)


def _report(h, args):
    caps = parse_caps(args.max_triangles, len(h.levels))
    for k, level in enumerate(h.levels, 1):
        print(f"level {k}: tolerance {level.tolerance:g}, {level.n_triangles} triangles, "
              f"{level.n_points} points, error reached {level.error:.6g}, rmse {level.rmse:.4g}"
              + ("" if level.met else f"; capped at {caps[k - 1]} triangles: the tolerance {level.tolerance:g} "
                                      f"is missed by {level.error - level.tolerance:.4g}"))
    print(f"wrote {args.output}")
    return 0


def _command(argv):
    try:
        lines = run(argv)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("cancelled: nothing was written", file=sys.stderr)
        return 130
    except Exception as e:  # a bug: say so in one line; nothing was written either
        print(f"error: unexpected {type(e).__name__}: {e} (a bug in aht: please report it with the command line)",
              file=sys.stderr)
        return 1
    print("\n".join(lines))
    return 0


class _CtrlC:
    """The first Ctrl-C or SIGTERM asks the work to stop cleanly (is_cancelled): nothing is written,
    nothing is left behind. A second Ctrl-C interrupts."""

    def __init__(self):
        self.requested = False
        self.signal = signal.SIGINT

    def __call__(self):
        return self.requested

    def __enter__(self):
        def handler(signum, frame):
            if self.requested:
                raise KeyboardInterrupt
            self.requested, self.signal = True, signum
            print("\ncancelling...", file=sys.stderr)
        self.previous = {number: signal.signal(number, handler) for number in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc):
        for number, previous in self.previous.items():
            signal.signal(number, previous)


class _Progress:
    def __init__(self, enabled):
        self.enabled, self.shown, self.start = enabled, "", time.monotonic()

    def phase(self, label, begin, end):
        def progress(fraction):
            if self.enabled:
                percent = 100 * (begin + (end - begin) * fraction)
                text = f"\r{label} {percent:5.1f}%  {time.monotonic() - self.start:6.1f} s"
                if text != self.shown:
                    sys.stderr.write(text)
                    sys.stderr.flush()
                    self.shown = text
        return progress

    def log(self, message):
        self.done()
        print(message, file=sys.stderr)

    def done(self):
        if self.enabled and self.shown:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.shown = ""


if __name__ == "__main__":
    sys.exit(main())
