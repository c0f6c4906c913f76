# SPDX-License-Identifier: GPL-2.0-or-later
"""Every option of the engine in one record: its default, its check, and the names the command line
and the QGIS dialog show for it.

The CLI's flags (core/__main__.py) and the plugin's parameters (aht_qgis/hierarchicaltin.py) are made
from these fields; adding an option means a field here and the engine code that reads it.
"""
import dataclasses
import math
import re

import numpy as np

from .errors import InputError

MAX_LEVELS = 16
MAX_CAP = 2 ** 31 - 1  # triangles: what a GeoPackage integer id of one level can count


def parse_tolerances(text):
    """'80, 40, 20, 10' (or a sequence of numbers) -> (80.0, 40.0, 20.0, 10.0), coarsest level first.

    Items are separated by commas, semicolons or spaces.
    """
    if isinstance(text, str):
        items = [item for item in re.split(r"[,;\s]+", text.strip()) if item]
    else:
        items = list(text)
    if not items:
        raise InputError("tolerances: expected one or more heights such as '80, 40, 20, 10', got nothing")
    values = []
    for item in items:
        try:
            value = float(item)
        except (TypeError, ValueError):
            raise InputError(f"tolerances: expected numbers such as '80, 40, 20, 10', got {item!r}") from None
        if not math.isfinite(value) or value <= 0:
            raise InputError(f"tolerances: expected positive heights, got {item!r} (a decimal comma? write "
                             "decimals with a point, 0.5 not 0,5)")
        values.append(value)
    read = ", ".join(f"{v:g}" for v in values)
    how = ("separate levels with commas, semicolons or spaces, and write decimals with a point "
           "(12.5, not 12,5)")
    for i, value in enumerate(values):
        if value in values[:i]:
            raise InputError(f"tolerances: {value:g} appears twice (read as {read}): each level needs its own "
                             f"tolerance; {how}")
    for coarse, fine in zip(values, values[1:]):
        if fine >= coarse:
            raise InputError(f"tolerances: expected them to decrease from the coarsest level to the finest, "
                             f"got {coarse:g} then {fine:g} (read as {read}); {how}")
    if len(values) > MAX_LEVELS:
        raise InputError(f"tolerances: at most {MAX_LEVELS} levels, got {len(values)}")
    return tuple(values)


AUTOMATIC, AUTOMATIC_TERRAIN = "auto", "auto-terrain"
# The automatic series: at most this many levels, from relief / 8 down to twice the heights' step.
AUTO_LEVELS, AUTO_COARSEST, AUTO_FINEST = 8, 1 / 8, 2.0
# The geometric error CesiumJS gives a terrain tile of zoom 0, halved at each zoom: its
# ellipsoid.maximumRadius * 2 pi * 0.25 / (65 * 2), for a 65-post heightmap and two root tiles.
TERRAIN_ZOOM_0_ERROR = 6378137.0 * 2.0 * math.pi * 0.25 / (65 * 2)


def is_automatic(tolerances):
    """Whether `tolerances` asks for a series chosen from the DEM: auto or auto-terrain."""
    return isinstance(tolerances, str) and tolerances.strip().lower() in (AUTOMATIC, AUTOMATIC_TERRAIN)


def automatic_tolerances(relief, step, tolerances=AUTOMATIC):
    """Tolerances for a DEM of `relief` (its height range) with heights written in steps of `step`,
    halving from the largest at most relief / 8 (level 1 then splits its start everywhere but on
    plains), down to no less than twice the step (the data's own precision), AUTO_LEVELS at most.
    auto: powers of two; auto-terrain: the geometric errors of terrain zooms (TERRAIN_ZOOM_0_ERROR /
    2**zoom), so that each zoom of a terrain export gets a level of its own."""
    finest = AUTO_FINEST * step
    largest = max(relief * AUTO_COARSEST, finest)
    if tolerances.strip().lower() == AUTOMATIC_TERRAIN:
        first = TERRAIN_ZOOM_0_ERROR / 2.0 ** max(0, math.ceil(math.log2(TERRAIN_ZOOM_0_ERROR / largest)))
    else:
        first = 2.0 ** math.floor(math.log2(largest))
    # Halving by powers of two is exact: zoom z + k's error to the last bit.
    series = [first / 2 ** k for k in range(AUTO_LEVELS) if first / 2 ** k >= finest]
    return tuple(series) or (first,)


def parse_caps(value, n_levels=None):
    """max_triangles: 0 (no cap), one whole number for every level, or one per level, as numbers or
    text ('300, 1000, 3000') -> a tuple of n_levels whole numbers (0: that level has no cap).
    n_levels None: the caps as given (one, or one per level), checked but for their count."""
    if isinstance(value, str):
        items = [item for item in re.split(r"[,;\s]+", value.strip()) if item]
    elif isinstance(value, (list, tuple, np.ndarray)):
        items = list(value)
    else:
        items = [value]
    caps = []
    for item in items:
        try:
            number = float(item) if isinstance(item, str) else item
            whole = not isinstance(number, (bool, np.bool_)) and float(number).is_integer()
        except (TypeError, ValueError, OverflowError):
            whole = False
        if not whole or not 0 <= number <= MAX_CAP:
            raise InputError(f"max_triangles: expected whole numbers from 0 (no cap) to {MAX_CAP}, got {item!r}")
        caps.append(int(number))
    if not caps:
        caps = [0]
    if len(caps) == 1:
        return tuple(caps) * (n_levels or 1)
    if n_levels is not None and len(caps) != n_levels:
        raise InputError(f"max_triangles: expected one cap for every level or one per level ({n_levels}), "
                         f"got {len(caps)}: {', '.join(map(str, caps))}")
    limited = [cap for cap in caps if cap]
    if any(b < a for a, b in zip(limited, limited[1:])):
        raise InputError(f"max_triangles: expected caps that do not decrease from level to level (a level holds "
                         f"at least the triangles of the level above), got {', '.join(map(str, caps))}")
    return tuple(caps)


def _choice(name, value, choices):
    if value not in choices:
        raise InputError(f"{name}: expected one of {choices}, got {value!r}")
    return value


def _percent(name, value):
    try:
        percent = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number in (0, 100], got {value!r}") from None
    if not 0 < percent <= 100:
        raise InputError(f"{name}: expected a number in (0, 100], got {value}")
    return percent


def _cell(name, value):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 0 or value == 1:
        raise InputError(f"{name}: expected 0 (chosen from the DEM) or a whole number of posts >= 2, got {value!r}")
    return int(value)


def _switch(name, value):
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def _option(default, check, *, cli, qgis, label, help, choices=(), labels=(), bounds=(None, None)):
    """A field of Options. check(name, value) -> the value kept, or raises InputError. cli: the flag
    (a switch that is on by default shows as --no-...); qgis: the Processing parameter's name and
    label; choices: the core's keywords, labels: the dialog's words for them, in the same order;
    bounds: (least, most) a number's widget offers (None: no bound; the check decides)."""
    return dataclasses.field(default=default, metadata=dict(
        check=check, cli=cli, qgis=qgis, label=label, help=help, choices=tuple(choices), labels=tuple(labels),
        bounds=bounds))


@dataclasses.dataclass(frozen=True)
class Options:
    """How the engine refines, checked when made (InputError naming the option)."""

    method: str = _option(
        "adaptive", lambda n, v: _choice(n, v, ("adaptive", "defloriani")), cli="--method", qgis="METHOD",
        label="Method", choices=("adaptive", "defloriani"),
        labels=("Adaptive (Scarlatos & Pavlidis)", "De Floriani et al. 1984"),
        help="adaptive (Scarlatos & Pavlidis) or defloriani (De Floriani et al. 1984: always split at the "
             "interior post of largest error)")
    significance: str = _option(
        "tolerance", lambda n, v: _choice(n, v, ("tolerance", "percent")), cli="--significance",
        qgis="SIGNIFICANCE", label="Significant error", choices=("tolerance", "percent"),
        labels=("Above the level tolerance", "Above a percentage of the triangle's largest error"),
        help="a point is significant above the tolerance, or above --percent of its triangle's largest error")
    percent: float = _option(
        75.0, _percent, cli="--percent", qgis="PERCENT", label="Percentage of the triangle's largest error",
        help="for --significance percent (default 75)", bounds=(0.0, 100.0))
    centre: str = _option(
        "edge", lambda n, v: _choice(n, v, ("edge", "usual")), cli="--centre", qgis="CENTER",
        label="Also split at the centre, with one split edge", choices=("edge", "usual"),
        labels=("Only when the centre's error is at least the edge point's (the paper's advice)",
                "Whenever the centre's error is significant"),
        help="a centre joins an edge split only if at least as significant as the edge point (edge), or by "
             "the usual rule (usual)")
    max_triangles: tuple = _option(
        (0,), lambda n, v: parse_caps(v), cli="--max-triangles", qgis="MAX_TRIANGLES",
        label="Maximum triangles per level: one for all, or one per level (0: no cap)",
        help="cap on the triangles of a level: one number for all, or one per level (e.g. 300,1000,3000); "
             "0: no cap (default)")
    start: str = _option(
        "grid", lambda n, v: _choice(n, v, ("grid", "rectangle")), cli="--start", qgis="START", label="Start",
        choices=("grid", "rectangle"), labels=("Grid of cells", "Rectangle split in two (the paper)"),
        help="start from a grid of cells (default) or from the rectangle split in two (the paper)")
    cell: int = _option(
        0, _cell, cli="--cell", qgis="CELL", label="Grid cell size in posts (0: chosen from the DEM)",
        help="grid cell size in posts (default 0: chosen from the DEM)", bounds=(0, None))
    flips: bool = _option(
        True, _switch, cli="--no-flips", qgis="FLIPS", label="Flip edges inside each parent for better shapes",
        help="no edge flips inside parents")
    guard: bool = _option(
        True, _switch, cli="--no-guard", qgis="GUARD", label="Also cut thin triangles at their longest edge",
        help="do not cut thin triangles at their longest edge")
    worst_first: bool = _option(
        True, _switch, cli="--no-worst-first", qgis="WORST_FIRST",
        label="Split the worst triangles first (fewer triangles)",
        help="split every failing triangle in each pass, not only the worst around them")

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, f.metadata["check"](f.name, getattr(self, f.name)))

    @classmethod
    def given(cls, options=None, **values):
        """options (None: the defaults) with the fields in `values` replaced."""
        options = cls() if options is None else options
        return dataclasses.replace(options, **values) if values else options

    def caps(self, n_levels):
        """One cap per level (0: none), checked against the number of levels."""
        return parse_caps(self.max_triangles, n_levels)

    def recorded(self, caps, start, cell):
        """What the GeoPackage header records of them: the options that shaped this run, the
        start and cell it took (the automatic cell resolved), the adaptive method's own only with it."""
        options = {"max_triangles": caps[0] if len(set(caps)) == 1 else list(caps), "start": start,
                   "cell": cell, "flips": self.flips}
        if self.method == "adaptive":
            options.update(significance=self.significance, percent=self.percent, centre=self.centre,
                           guard=self.guard, worst_first=self.worst_first)
        return options


# The paper's algorithm exactly (--paper on the command line).
PAPER = dict(start="rectangle", flips=False, guard=False, worst_first=False)


def option_fields():
    """The fields of Options, in order, with their metadata."""
    return dataclasses.fields(Options)
