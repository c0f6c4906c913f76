# SPDX-License-Identifier: GPL-2.0-or-later
"""Lean, well-shaped levels: each level of the default hierarchy against pydelatin's single mesh
at the same tolerance, with the independent checker and a bit-for-bit rerun on every tile."""
import numpy as np

from core import build_hierarchy
from invariants import check_hierarchy

from .anchors import delatin_mesh
from .common import filled, window

TILES = ("N44W072.hgt", "N47E011.hgt", "N45E006.hgt", "S17W069.hgt")
SERIES = (80, 40, 20, 10, 5)
# The targets, printed beside each figure.
MAX_RATIO = 1.15          # triangles per level / pydelatin's at the same tolerance
MAX_FINEST_SLIVER = 2.0   # mean sliveriness of the finest level
MAX_LEVEL_SLIVER = 2.5    # ... of every level
MAX_WINDOW_RATIO = 1.10   # on the 75 x 75 windows at 10 m


def tiles(names, series):
    """Per tile: the default hierarchy's levels beside pydelatin, the checker's verdict, the rerun."""
    out = []
    for name in names:
        z, valid, spacing = window(name)
        h = build_hierarchy(z, valid, spacing, series)
        again = build_hierarchy(z, valid, spacing, series)
        fill = filled(z, valid)  # pydelatin knows no nodata
        try:
            check_hierarchy(h, z, valid, overlap_with_shapely=False)
            checked = "clean"
        except AssertionError as e:
            checked = f"FAILED: {e}"
        levels = []
        for level in h.levels:
            delatin = len(delatin_mesh(fill, level.tolerance)[2])
            levels.append({"tolerance": level.tolerance, "triangles": level.n_triangles, "delatin": delatin,
                           "ratio": level.n_triangles / delatin, "sliver": level.mean_sliver, "met": level.met})
        out.append({"dem": name, "cell": h.options["cell"], "levels": levels, "checked": checked,
                    "same": _identical(h, again), "hierarchy": h})
    return out


def _identical(a, b):
    arrays = ("point_row", "point_col", "point_z", "point_level", "point_filled")
    if not all(np.array_equal(getattr(a, n), getattr(b, n)) for n in arrays):
        return False
    fields = ("triangles", "parent", "neighbours", "max_error", "split", "sliver")
    return all(getattr(x, n).tobytes() == getattr(y, n).tobytes() for x, y in zip(a.levels, b.levels) for n in fields)


def met(ok):
    return "met" if ok else "NOT met"
