# SPDX-License-Identifier: GPL-2.0-or-later
"""The paper's Tables 1-4, measured on our data beside the figures the paper printed.

Levels: 160, 80, 40, 20, 10 m (five levels ending at 10 m, each half the one above;
the paper does not give its series). De Floriani et al. 1984 runs to 10 m in one go:
its hierarchy is the tree of every split, so its levels are its passes (+1 for the
start), its total the tree's nodes, its children per parent the tree's average.
The paper's own configuration (PAPER_CONFIG) unless another is given.
"""
import numpy as np

from core import build_hierarchy

from .common import OPTIONS, WINDOWS, window

SERIES = (160, 80, 40, 20, 10)
METHODS = ("DeFloriani-1", "Option 1", "Option 2", "Option 3", "Option 4")
PAPER_CONFIG = dict(start="rectangle", flips=False, guard=False, worst_first=False)

# The paper's Tables 1-4, AOI 1 to 8 (AOI 1-2 plateaus, 3-4 flat, 5-6 foothills, 7-8 rugged).
PAPER = {
    "sliver": {
        "DeFloriani-1": (32.294, 52.487, 35.889, 50.682, 56.835, 40.932, 51.261, 39.925),
        "Option 1": (5.086, 9.645, 5.934, 11.315, 14.843, 5.305, 4.352, 5.949),
        "Option 2": (5.113, 11.882, 5.672, 10.969, 8.757, 5.371, 4.932, 6.200),
        "Option 3": (6.301, 11.074, 6.398, 12.581, 14.329, 7.376, 6.089, 6.805),
        "Option 4": (6.578, 11.107, 5.998, 12.854, 8.676, 7.437, 7.367, 7.153),
    },
    "levels": {"DeFloriani-1": (15, 17, 17, 17, 19, 18, 17, 18), "Option 1": (5,) * 8},
    # The paper assumed 2.5 children for De Floriani; it measured Option 1's.
    "children": {"DeFloriani-1": (2.5,) * 8, "Option 1": (2.8, 2.4, 3.6, 3.6, 2.4, 2.5, 2.4, 2.3)},
    "total": {
        "DeFloriani-1": (2918, 4198, 2576, 2007, 5433, 3935, 4908, 7962),
        "Option 1": (2866, 3964, 1862, 1551, 5339, 3283, 4655, 7927),
        "Option 2": (2876, 4124, 1806, 1525, 5179, 3289, 4735, 8125),
        "Option 3": (3208, 4344, 2022, 1737, 5508, 3624, 4995, 8312),
        "Option 4": (3195, 4364, 2055, 1757, 5372, 3604, 5109, 8516),
    },
    "finest": {
        "DeFloriani-1": (1741, 2474, 1547, 1211, 3185, 2318, 2883, 4568),
        "Option 1": (1852, 2330, 1353, 1123, 3072, 1979, 2745, 4418),
        "Option 2": (1858, 2380, 1309, 1111, 3062, 1992, 2769, 4414),
        "Option 3": (1942, 2442, 1439, 1196, 3127, 2167, 2899, 4436),
        "Option 4": (1935, 2452, 1470, 1237, 3135, 2137, 2901, 4586),
    },
}


def measures(z, valid, spacing, config=PAPER_CONFIG, options=(1, 2, 3, 4)):
    """{method: {sliver, levels, children, total, finest, error}} on one DEM."""
    out = {}
    for option in options:
        h = build_hierarchy(z, valid, spacing, SERIES, **OPTIONS[option], **config)
        finest = h.levels[-1]
        out[f"Option {option}"] = dict(sliver=finest.mean_sliver, median_sliver=float(np.median(finest.sliver)),
                                       levels=len(h.levels), children=h.mean_children,
                                       total=h.total_triangles, finest=finest.n_triangles, error=finest.error)
    h = build_hierarchy(z, valid, spacing, SERIES[-1:], method="defloriani", **config)
    finest = h.levels[-1]
    nodes = h.initial_triangles + finest.created
    internal = nodes - finest.n_triangles
    out["DeFloriani-1"] = dict(sliver=finest.mean_sliver, median_sliver=float(np.median(finest.sliver)),
                               levels=finest.passes + 1,
                               children=finest.created / internal if internal else float("nan"),
                               total=nodes, finest=finest.n_triangles, error=finest.error)
    return out


def windows():
    """The four paper-like windows: {terrain: (aoi label, measures)}."""
    return {terrain: (aoi, measures(*window(name, row, col, 75)))
            for terrain, (name, row, col, aoi) in WINDOWS.items()}


def whole_tiles(names):
    """{tile: {configuration: measures}}: every method in the paper's configuration, option 1
    and De Floriani in the default one."""
    return {name: {"paper": measures(*window(name)), "default": measures(*window(name), config={}, options=(1,))}
            for name in names}
