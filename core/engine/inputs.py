# SPDX-License-Identifier: GPL-2.0-or-later
"""What the engine accepts: a checked elevation grid that fits in memory, a starting triangulation."""
import os

import numpy as np

from ..errors import InputError
from .geometry import orient

MIN_SPACING, MAX_SPACING = 1e-6, 1e9
# No terrain on Earth comes near this; a value beyond it is a fill value nobody declared.
MAX_ABS_HEIGHT = 1e6


# Peak memory per DEM post of a whole run (read, levels, output arrays), measured down to 5 m:
# 310 bytes on N44W072 (0.57 triangles per post at 5 m), 405 on the Borneo strip (1.0), rounded up.
BYTES_PER_POST = 420


def available_memory():
    """Bytes the system can still give this process (Linux MemAvailable), None where unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def check_memory(rows, cols, where):
    """Refuse, before allocating anything large, a DEM whose run would not fit in memory."""
    need = rows * cols * BYTES_PER_POST
    have = available_memory()
    if have is not None and need > have:
        raise InputError(
            f"{where}: {cols} x {rows} posts would need about {need / 1e9:.1f} GB of memory, "
            f"{have / 1e9:.1f} GB is available: crop the DEM (gdal_translate -srcwin, or QGIS Raster > "
            "Extraction > Clip) or resample it to coarser posts (gdalwarp -tr) and run again")


def check_heights(z, valid, where):
    """Valid posts must hold heights: ±inf or ±1e30 is a nodata value nobody declared."""
    bad = valid & ~(np.abs(z) <= MAX_ABS_HEIGHT)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        value = z[r, c]
        raise InputError(
            f"{where} holds {value:g} at {int(bad.sum())} post{'s' if bad.sum() > 1 else ''} "
            f"(first at row {r}, column {c}), "
            f"expected heights within ±{MAX_ABS_HEIGHT:g}: it is probably a nodata value the file does not "
            f"declare. Declare it (gdal_translate -a_nodata {value:g} IN OUT.tif; in QGIS: Raster > "
            "Conversion > Translate, 'Assign a specified nodata value') and use the new file")


def checked_grid(z, valid, spacing):
    z = np.asarray(z)
    if z.ndim != 2:
        raise InputError(f"elevation: expected a 2-D array (rows x cols), got {z.ndim} dimension(s)")
    if z.shape[0] < 2 or z.shape[1] < 2:
        raise InputError(f"elevation: expected at least 2 x 2 posts, got {z.shape[0]} x {z.shape[1]}: "
                         "no triangle can be made")
    if not np.issubdtype(z.dtype, np.number) or np.issubdtype(z.dtype, np.complexfloating):
        raise InputError(f"elevation: expected real numbers, got dtype {z.dtype}")
    check_memory(z.shape[0], z.shape[1], "elevation")
    z = z.astype(np.float64, copy=False)
    ok = ~np.isnan(z)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != z.shape:
            raise InputError(f"valid: expected the shape of the elevation {z.shape}, got {valid.shape}")
        ok &= valid
    if not ok.any():
        raise InputError("elevation: every post is nodata; nothing to triangulate")
    check_heights(z, ok, "elevation")
    try:
        sx, sy = (float(s) for s in spacing)
    except (TypeError, ValueError):
        raise InputError(f"spacing: expected two numbers (x, y), got {spacing!r}") from None
    if not (np.isfinite(sx) and np.isfinite(sy) and sx > 0 and sy > 0):
        raise InputError(f"spacing: expected two positive numbers, got ({sx:g}, {sy:g})")
    check_spacing(sx, sy, "spacing")
    return z, ok, (sx, sy)


def check_spacing(sx, sy, where):
    """Post spacings the engine's squared ground distances neither under- nor overflow."""
    if not (MIN_SPACING <= sx <= MAX_SPACING and MIN_SPACING <= sy <= MAX_SPACING):
        raise InputError(f"{where}: expected post spacings from {MIN_SPACING:g} to {MAX_SPACING:g} ground units "
                         f"(metres), got ({sx:g}, {sy:g}): the geotransform's pixel size is probably wrong")


def initial_triangulation(grid, initial):
    """(points (n, 2) int64 row/col, triangles (m, 3) int64 counter-clockwise)."""
    if initial is None:
        r, c = grid.rows - 1, grid.cols - 1
        points = np.array([[0, 0], [r, 0], [r, c], [0, c]], np.int64)
        return points, np.array([[0, 1, 2], [0, 2, 3]], np.int64)
    try:
        points, triangles = initial
        points = np.asarray(points)
        triangles = np.asarray(triangles)
    except (TypeError, ValueError):
        raise InputError("initial: expected (points, triangles)") from None
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
        raise InputError(f"initial points: expected an (n >= 3, 2) array of (row, col), got shape {points.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) < 1:
        raise InputError("initial triangles: expected an (m >= 1, 3) array of point indices, "
                         f"got shape {triangles.shape}")
    if not (np.issubdtype(points.dtype, np.integer) and np.issubdtype(triangles.dtype, np.integer)):
        raise InputError("initial: expected integer posts and indices (vertices are DEM posts)")
    points, triangles = points.astype(np.int64), triangles.astype(np.int64)
    if (points < 0).any() or (points[:, 0] >= grid.rows).any() or (points[:, 1] >= grid.cols).any():
        raise InputError(f"initial points: expected posts inside the {grid.rows} x {grid.cols} grid")
    if len(np.unique(points, axis=0)) != len(points):
        raise InputError("initial points: expected distinct posts, got duplicates")
    if (triangles < 0).any() or (triangles >= len(points)).any():
        raise InputError(f"initial triangles: expected indices in 0..{len(points) - 1}")
    R, C = points[triangles, 0], points[triangles, 1]
    area2 = orient(R[:, 0], C[:, 0], R[:, 1], C[:, 1], R[:, 2], C[:, 2])
    if (area2 == 0).any():
        raise InputError(f"initial triangles: triangle {int(np.flatnonzero(area2 == 0)[0])} is degenerate")
    triangles = np.where((area2 < 0)[:, None], triangles[:, [0, 2, 1]], triangles)
    check_conforming(points, triangles)
    return points, triangles


def check_conforming(points, triangles):
    """A given initial triangulation must be a proper one: no overlap, no T-junction."""
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    edges = np.sort(np.stack([triangles, np.roll(triangles, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    keys, uses = np.unique(edges, axis=0, return_counts=True)
    if (uses > 2).any():
        raise InputError("initial triangles: an edge is shared by more than two triangles")
    polygons = [Polygon(points[t][:, ::-1]) for t in triangles]
    total = sum(p.area for p in polygons)
    if abs(unary_union(polygons).area - total) > 1e-9 * total:
        raise InputError("initial triangles: triangles overlap")
    border = keys[uses == 1]
    a, b = points[border[:, 0]], points[border[:, 1]]
    for p in points:
        on = (orient(a[:, 0], a[:, 1], b[:, 0], b[:, 1], p[0], p[1]) == 0) \
            & (np.minimum(a[:, 0], b[:, 0]) <= p[0]) & (p[0] <= np.maximum(a[:, 0], b[:, 0])) \
            & (np.minimum(a[:, 1], b[:, 1]) <= p[1]) & (p[1] <= np.maximum(a[:, 1], b[:, 1])) \
            & ~((a == p).all(1) | (b == p).all(1))
        if on.any():
            raise InputError(f"initial triangles: point (row {p[0]}, col {p[1]}) lies inside another "
                             "triangle's edge (a T-junction)")
