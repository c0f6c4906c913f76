# SPDX-License-Identifier: GPL-2.0-or-later
"""The single-level meshers beside us, on the same DEMs and tolerances, checked by our checker.

pydelatin: Garland-Heckbert greedy insertion (near-minimal triangle counts).
pymartini: right-triangulated irregular network; needs a (2^k + 1)^2 grid, so the DEM
is padded by repeating its last row and column, and triangles wholly in the padding
are not counted. Both come from PyPI (`make bench` installs them into a venv).
"""
import numpy as np

from core import build_hierarchy

from .common import OPTIONS, filled, median_time, mesh_quality


def available():
    try:
        import pydelatin  # noqa: F401
        import pymartini  # noqa: F401
    except ImportError:
        return False
    return True


def delatin_mesh(z, tolerance):
    from pydelatin import Delatin

    mesh = Delatin(np.asarray(z, np.float32), max_error=float(tolerance))
    v = mesh.vertices  # x = col, y = rows - 1 - row (y up), z
    return z.shape[0] - 1 - np.rint(v[:, 1]).astype(np.int64), np.rint(v[:, 0]).astype(np.int64), mesh.triangles


def martini_mesh(z, tolerance):
    """(rows, cols, triangles) over the padded grid; triangles wholly in the padding dropped."""
    from pymartini import Martini

    rows, cols = z.shape
    size = _martini_size(z.shape)
    padded = np.pad(np.asarray(z, np.float32), ((0, size - rows), (0, size - cols)), mode="edge")
    vertices, triangles = Martini(size).create_tile(padded.ravel()).get_mesh(float(tolerance))
    r, c = vertices[:, 1].astype(np.int64), vertices[:, 0].astype(np.int64)
    T = triangles.astype(np.int64)
    return r, c, T[((r[T] < rows) & (c[T] < cols)).any(axis=1)]


def _martini_size(shape):
    return 2 ** int(np.ceil(np.log2(max(shape) - 1))) + 1


def compare(name, z, valid, spacing, tolerances, repeat):
    """Rows of (dem, tolerance, method, quality..., seconds) for ours and both anchors."""
    fill = filled(z, valid)  # the anchors know no nodata
    rows = []
    seconds, h = median_time(lambda: build_hierarchy(z, valid, spacing, tolerances, **OPTIONS[1]), repeat)
    for level in h.levels:
        q = mesh_quality(z, valid, spacing, h.point_row, h.point_col, h.point_z, level.triangles)
        rows.append(dict(dem=name, tolerance=level.tolerance, method="aht, defaults (all levels)",
                         seconds=seconds, **q))
    for tol in tolerances:
        seconds, (r, c, t) = median_time(lambda: delatin_mesh(fill, tol), repeat)
        rows.append(dict(dem=name, tolerance=tol, method="pydelatin", seconds=seconds,
                         **mesh_quality(z, valid, spacing, r, c, fill[r, c], t)))
        seconds, (r, c, t) = median_time(lambda: martini_mesh(fill, tol), repeat)
        # Measured over the padded grid, errors counted at the DEM's own valid posts only.
        size = _martini_size(z.shape)
        pad = ((0, size - z.shape[0]), (0, size - z.shape[1]))
        q = mesh_quality(np.pad(z, pad, mode="edge"), np.pad(valid, pad), spacing, r, c,
                         np.pad(fill, pad, mode="edge")[r, c], t)
        rows.append(dict(dem=name, tolerance=tol, method="pymartini", seconds=seconds, **q))
    return rows
