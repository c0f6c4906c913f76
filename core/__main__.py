# SPDX-License-Identifier: GPL-2.0-or-later
"""Command line: python3 -m core DEM OUT.gpkg --tolerances 80,40,20,10

and the uses of a hierarchy: python3 -m core extract | sample | export | terrain HIERARCHY ... (tools/commands.py)"""
import argparse
import difflib
import os
import signal
import sys
import time

from .errors import Cancelled, InputError
from .options import PAPER, Options, option_fields
from .pipeline import run
from .tools.commands import COMMANDS, run as run_command


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in COMMANDS:
        return _command(argv)
    if argv and _mistyped_command(argv[0]):
        return 2
    args = parser().parse_args(argv)

    cancel = _CtrlC()
    show = _Progress(enabled=not args.quiet and sys.stderr.isatty())
    stages = {"read": "reading the DEM", "level": "triangulating", "tiles": "triangulating tiles",
              "write": "writing"}
    try:
        options = Options(**{**{f.name: getattr(args, f.name) for f in option_fields() if hasattr(args, f.name)},
                             **(PAPER if args.paper else {})})
        with cancel:
            made = run(args.dem, args.output, args.tolerances, options, band=args.band, tile_size=args.tile_size,
                       workers=args.workers, scheduler=args.scheduler or None, progress=show.progress,
                       is_cancelled=cancel, log=show.log, on_info=show.log,
                       on_stage=lambda stage, **_: show.stage(stages[stage]),
                       on_warning=lambda message: show.log(f"warning: {message}"))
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
    return _report(made.hierarchy, options, args.output)


def parser():
    """The command line's arguments; the engine's options come from options.Options."""
    parser = argparse.ArgumentParser(
        prog="python3 -m core",
        description="Triangulate a DEM into a hierarchy of TINs, one level per tolerance, "
                    "written as one GeoPackage (Scarlatos & Pavlidis).",
        epilog="Using a hierarchy: python3 -m core extract|sample|export --help")
    parser.add_argument("dem", help="a raster GDAL reads: GeoTIFF, DTED, SRTM .hgt, USGS .dem, ASCII grid, VRT...")
    parser.add_argument("output", help="the GeoPackage to write (.gpkg); an existing file is replaced")
    parser.add_argument("--tolerances", required=True,
                        help="decreasing heights, one per level, coarsest first, e.g. 80,40,20,10; or auto: a "
                             "halving series from the DEM's relief down to its heights' precision; or "
                             "auto-terrain: the same from the geometric errors of Cesium terrain zooms, one level "
                             "per zoom (python3 -m core terrain)")
    parser.add_argument("--band", type=int, default=1, help="raster band (default 1)")
    add_option_flags(parser)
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
    return parser


def add_option_flags(parser):
    """The engine's options (options.Options) as flags; only those given reach Options."""
    for f in option_fields():
        m = f.metadata
        if f.type is bool:  # on by default: the flag turns it off
            parser.add_argument(m["cli"], dest=f.name, action="store_false", default=argparse.SUPPRESS,
                                help=m["help"])
        else:
            parser.add_argument(m["cli"], dest=f.name, choices=m["choices"] or None, default=argparse.SUPPRESS,
                                type={int: int, float: float}.get(f.type, str), help=m["help"])


def _report(h, options, output):
    """The levels as a table, with units; then where they were written."""
    caps = options.caps(len(h.levels))
    rows = [("level", "tolerance (m)", "triangles", "points", "largest error (m)", "RMSE (m)", "tolerance met")]
    for k, level in enumerate(h.levels, 1):
        met = "yes" if level.met else (f"no: capped at {caps[k - 1]:,} triangles, missed by "
                                       f"{level.error - level.tolerance:.2f} m")
        rows.append((str(k), f"{level.tolerance:g}", f"{level.n_triangles:,}", f"{level.n_points:,}",
                     f"{level.error:.2f}", f"{level.rmse:.2f}", met))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]) - 1)]
    for row in rows:
        print("  ".join(cell.rjust(width) for cell, width in zip(row, widths)) + "  " + row[-1])
    print(f"wrote {output}")
    return 0


def _mistyped_command(word):
    """A first word that is no file and reads like a command ("exprt"): say so, rather than call
    it a DEM that is not there."""
    if os.path.exists(word) or word.startswith("-") or os.sep in word or "." in word:
        return False
    close = difflib.get_close_matches(word, COMMANDS, n=1, cutoff=0.6)
    if not close:
        return False
    print(f"error: unknown command {word!r}: did you mean {close[0]!r}? The commands are "
          f"{', '.join(COMMANDS)} (python3 -m core COMMAND --help); to triangulate a DEM: "
          "python3 -m core DEM OUT.gpkg --tolerances 80,40,20,10", file=sys.stderr)
    return True


def _command(argv):
    try:
        lines = run_command(argv)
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
        self.enabled, self.shown, self.start, self.label = enabled, "", time.monotonic(), ""

    def stage(self, label):
        self.label = label

    def progress(self, fraction):
        if self.enabled:
            text = f"\r{self.label} {100 * fraction:5.1f}%  {time.monotonic() - self.start:6.1f} s"
            if text != self.shown:
                sys.stderr.write(text)
                sys.stderr.flush()
                self.shown = text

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
