# SPDX-License-Identifier: GPL-2.0-or-later
"""The benchmark's figures (matplotlib, headless)."""
import os
import types

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LightSource  # noqa: E402

from core import build_hierarchy, read_dem  # noqa: E402
from core.engine.geometry import sliver  # noqa: E402

from .anchors import delatin_mesh, martini_mesh  # noqa: E402
from .common import OPTIONS, filled  # noqa: E402
from .paper_tables import PAPER_CONFIG  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(REPO, "resources", "mount_washington_srtm3.tif")
COLOURS = {"aht, defaults": "#b2182b", "aht, paper": "#f4a582", "De Floriani 1984": "#2166ac",
           "pydelatin": "#4d9221", "pymartini": "#8073ac"}


def make(out, doc, z, valid, spacing, name, with_anchors=True):
    if not with_anchors:  # every other figure sets us beside pydelatin and pymartini
        return [levels_over_hillshade(out)]
    figures = [triangles_against_tolerance(out, doc, z, valid, spacing, name),
               sliver_distributions(out, z, valid, spacing, name),
               time_against_size(out, doc.growth_result),
               levels_over_hillshade(out)]
    figures += [side_by_side(out, z, valid, spacing, name, config) for config in ("defaults", "paper")]
    return figures


def _save(fig, out, file):
    fig.savefig(os.path.join(out, file), dpi=110, bbox_inches="tight")
    plt.close(fig)
    return file


def triangles_against_tolerance(out, doc, z, valid, spacing, name):
    rows = [r for r in doc.anchor_rows if r["dem"] == name]
    series = sorted({float(r["tolerance"]) for r in rows}, reverse=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    lines = {"aht, defaults": [r for r in rows if r["method"].startswith("aht")],
             "pydelatin": [r for r in rows if r["method"] == "pydelatin"],
             "pymartini": [r for r in rows if r["method"] == "pymartini"]}
    for label, data in lines.items():
        ax.plot([r["tolerance"] for r in data], [r["triangles"] for r in data], "o-", label=label, color=COLOURS[label])
    for label, kw in (("aht, paper", dict(OPTIONS[1], **PAPER_CONFIG)),
                      ("De Floriani 1984", dict(PAPER_CONFIG, method="defloriani"))):
        h = build_hierarchy(z, valid, spacing, series, **kw)
        ax.plot(series, [level.n_triangles for level in h.levels], "o-", label=label, color=COLOURS[label])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.invert_xaxis()
    ax.set_xlabel("tolerance (m)")
    ax.set_ylabel("triangles")
    ax.set_title(f"Triangles per tolerance, {name}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return (_save(fig, out, "triangles_vs_tolerance.png"),
            f"Triangles against tolerance on {name}: every method, every level of ours and De Floriani's.")


def sliver_distributions(out, z, valid, spacing, name, tolerance=10.0):
    grid = types.SimpleNamespace(dx=spacing[0], dy=spacing[1])
    fill = filled(z, valid)
    meshes = {}
    for label, kw in (("aht, defaults", {}), ("aht, paper", dict(OPTIONS[1], **PAPER_CONFIG)),
                      ("De Floriani 1984", dict(PAPER_CONFIG, method="defloriani"))):
        h = build_hierarchy(z, valid, spacing, (80, 40, 20, tolerance), **kw)
        t = h.levels[-1].triangles
        meshes[label] = (h.point_row[t], h.point_col[t])
    r, c, t = delatin_mesh(fill, tolerance)
    meshes["pydelatin"] = (r[t], c[t])
    r, c, t = martini_mesh(fill, tolerance)
    meshes["pymartini"] = (r[t], c[t])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for label, (R, C) in meshes.items():
        s = np.sort(sliver(grid, R.astype(np.float64), C.astype(np.float64)))
        ax.plot(s, np.arange(1, len(s) + 1) / len(s), color=COLOURS[label], linewidth=1.6,
                label=f"{label}: {len(s):,} triangles, mean {s.mean():.1f}, median {np.median(s):.1f}")
    ax.set_xscale("log")
    ax.set_xlabel("sliveriness (1 = equilateral; log scale)")
    ax.set_ylabel("share of triangles at most this slivery")
    ax.set_title(f"Triangle shapes at {tolerance:g} m, {name}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return (_save(fig, out, "sliver_distribution.png"),
            f"Sliveriness of every triangle at {tolerance:g} m on {name}, per method.")


def time_against_size(out, g):
    posts = [r["posts"] for r in g["rows"]]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(posts, [r["engine_s"] for r in g["rows"]], "o-", color=COLOURS["aht, defaults"],
            label=f"aht, 5 levels (exponent {g['exponent']:.2f})")
    if g.get("numpy_exponent") is not None:
        ax.plot(posts, [r["engine_numpy_s"] for r in g["rows"]], "o--", color=COLOURS["aht, defaults"], alpha=0.5,
                label=f"aht on the numpy path (AHT_NUMBA=0; exponent {g['numpy_exponent']:.2f})")
    ax.plot(posts, [r["delatin_s"] for r in g["rows"]], "o-", color=COLOURS["pydelatin"],
            label=f"pydelatin, one 5 m mesh (exponent {g['delatin_exponent']:.2f})")
    large = g.get("with_large")
    if large:
        ax.plot([large["posts"]], [large["engine_s"]], "s", color=COLOURS["aht, defaults"],
                label=f"aht on the Borneo strip (exponent with it {large['exponent']:.2f})")
        ax.plot([large["posts"]], [large["delatin_s"]], "s", color=COLOURS["pydelatin"], label="pydelatin on it")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("posts")
    ax.set_ylabel("seconds (median)")
    ax.set_title("Time against DEM size (crops of N44W072" + ("; the Borneo strip)" if large else ")"))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, out, "time_vs_size.png"), "Engine time against DEM size, with pydelatin's."


def levels_over_hillshade(out, tolerances=(80, 40, 20, 10)):
    d = read_dem(SAMPLE)
    h = build_hierarchy(d.z, d.valid, d.spacing, tolerances)
    shade = LightSource(azdeg=315, altdeg=45).hillshade(d.z, vert_exag=2, dx=d.spacing[0], dy=d.spacing[1])
    fig, axes = plt.subplots(1, len(h.levels), figsize=(4 * len(h.levels), 4.4))
    x, y = h.point_col * d.spacing[0], -h.point_row * d.spacing[1]
    extent = (-0.5 * d.spacing[0], (d.z.shape[1] - 0.5) * d.spacing[0], -(d.z.shape[0] - 0.5) * d.spacing[1],
              0.5 * d.spacing[1])
    for ax, level in zip(axes, h.levels):
        ax.imshow(shade, cmap="gray", extent=extent)
        ax.triplot(x, y, level.triangles, color="#b2182b", linewidth=0.35)
        ax.set_title(f"{level.tolerance:g} m: {level.n_triangles:,} triangles")
        ax.set_axis_off()
    fig.suptitle(f"Levels of the hierarchy over a hillshade of {d.name} (Mount Washington, SRTM3)")
    return _save(fig, out, "levels_hillshade.png"), "The levels of one hierarchy, drawn over the DEM's hillshade."


def side_by_side(out, z, valid, spacing, name, config, tolerance=10.0, view=(300, 300, 160)):
    """aht's level at `tolerance` (levels 80 m down to it) beside pydelatin's mesh, over a hillshade
    of a 160 x 160-post view of the tile; the figures in the titles are the whole tile's."""
    from matplotlib.collections import LineCollection

    grid = types.SimpleNamespace(dx=spacing[0], dy=spacing[1])
    kw = {} if config == "defaults" else dict(OPTIONS[1], **PAPER_CONFIG)
    h = build_hierarchy(z, valid, spacing, (80, 40, 20, tolerance), **kw)
    r, c, t = delatin_mesh(filled(z, valid), tolerance)
    meshes = ((f"aht, {config}", h.point_row[h.levels[-1].triangles], h.point_col[h.levels[-1].triangles], "#b2182b"),
              ("pydelatin", r[t], c[t], "#4d9221"))
    r0, c0, n = view
    n = min(n, z.shape[0] - r0, z.shape[1] - c0) if z.shape[0] > r0 and z.shape[1] > c0 else n
    if z.shape[0] <= r0 or z.shape[1] <= c0:
        r0 = c0 = 0
        n = min(z.shape)
    shade = LightSource(azdeg=315, altdeg=45).hillshade(filled(z, valid)[r0:r0 + n, c0:c0 + n], vert_exag=2,
                                                        dx=spacing[0], dy=spacing[1])
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.8))
    titles = []
    for ax, (label, R, C, colour) in zip(axes, meshes):
        s = sliver(grid, R.astype(np.float64), C.astype(np.float64))
        titles.append(f"{label}: {len(s):,} triangles, mean sliveriness {s.mean():.2f}")
        near = (R.max(1) >= r0) & (R.min(1) < r0 + n) & (C.max(1) >= c0) & (C.min(1) < c0 + n)
        segments = np.concatenate([np.stack([np.stack([C[near, k], R[near, k]], 1),
                                             np.stack([C[near, (k + 1) % 3], R[near, (k + 1) % 3]], 1)], 1)
                                   for k in range(3)])
        ax.imshow(shade, cmap="gray", extent=(c0 - 0.5, c0 + n - 0.5, r0 + n - 0.5, r0 - 0.5))
        ax.add_collection(LineCollection(segments, colors=colour, linewidths=0.4))
        ax.set_xlim(c0 - 0.5, c0 + n - 0.5)
        ax.set_ylim(r0 + n - 0.5, r0 - 0.5)
        ax.set_aspect(spacing[1] / spacing[0])
        ax.set_axis_off()
        ax.set_title(titles[-1], fontsize=10)
    fig.suptitle(f"{name} at {tolerance:g} m (whole-tile figures; a {n} x {n}-post view)", fontsize=11)
    caption = (f"{name} at {tolerance:g} m: aht in the {config} configuration (the {tolerance:g} m level of "
               f"80/40/20/{tolerance:g} m; {titles[0].split(': ', 1)[1]}) beside pydelatin "
               f"({titles[1].split(': ', 1)[1]}).")
    return _save(fig, out, f"side_by_side_{config}.png"), caption
