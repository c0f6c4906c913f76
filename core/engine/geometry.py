# SPDX-License-Identifier: GPL-2.0-or-later
"""Shapes and distances in ground units (x = col * dx, y = row * dy)."""
import numpy as np

from . import compiled

EQUILATERAL = 12 * np.sqrt(3)  # perimeter^2 / area of an equilateral triangle, 20.78


def orient(r0, c0, r1, c1, r2, c2):
    """Twice the signed area, positive when counter-clockwise on the map (x=col, y=-row)."""
    return (r1 - r0) * (c2 - c0) - (c1 - c0) * (r2 - r0)


def sliver(grid, r, c):
    """perimeter^2 / area in ground units, normalised to 1 for an equilateral triangle, of the
    triangles whose corners are the last axis of r and c."""
    kernels = compiled.kernels()
    if kernels is not None:
        r, c = np.asarray(r, np.int64), np.asarray(c, np.int64)
        return kernels.sliver(r.reshape(-1, 3), c.reshape(-1, 3), grid.dx, grid.dy, EQUILATERAL).reshape(r.shape[:-1])
    x, y = c * grid.dx, r * grid.dy
    perimeter = 0.0
    for i in range(3):
        j = (i + 1) % 3
        perimeter = perimeter + np.sqrt((x[..., j] - x[..., i]) ** 2 + (y[..., j] - y[..., i]) ** 2)
    area = orient(r[..., 0], c[..., 0], r[..., 1], c[..., 1], r[..., 2], c[..., 2]) * (grid.dx * grid.dy / 2)
    with np.errstate(divide="ignore"):
        return perimeter ** 2 / np.abs(area) / EQUILATERAL


def distance_to_triangles(grid, pr, pc, R, C):
    """Ground distance from posts to closed triangles (0 inside)."""
    x, y = pc * grid.dx, pr * grid.dy
    X, Y = C * grid.dx, R * grid.dy
    inside = np.ones(len(pr), bool)
    best = np.full(len(pr), np.inf)
    for k in range(3):
        j = (k + 1) % 3
        inside &= orient(R[:, k], C[:, k], R[:, j], C[:, j], pr, pc) >= 0
        ex, ey = X[:, j] - X[:, k], Y[:, j] - Y[:, k]
        t = np.clip(((x - X[:, k]) * ex + (y - Y[:, k]) * ey) / (ex * ex + ey * ey), 0, 1)
        best = np.minimum(best, np.hypot(x - X[:, k] - t * ex, y - Y[:, k] - t * ey))
    return np.where(inside, 0.0, best)
