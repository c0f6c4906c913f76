# SPDX-License-Identifier: GPL-2.0-or-later
"""The start the levels are refined from: a grid of cells fitted to the DEM.

The paper starts from "a rectangular area split in two"; on a whole tile level 1
is then cut out of two triangles a thousand posts long, over dozens of passes. A
grid of cells near the size of the terrain's features starts level 1 close to the
scale it needs. The coarsest level keeps every vertex of the start, so the cells
must not be finer than that level needs: the automatic size is the smallest cell
of which at most a tenth would already be within the coarsest tolerance as its two
triangles, and a DEM that flat at every size starts from the rectangle.
"""
import numpy as np

# Cell sizes tried by automatic_cell, in posts (about x1.5 apart).
LADDER = (8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024, 1536, 2048, 3072, 4096)
FLAT_SHARE = 0.1


def grid_start(grid, cell):
    """(points (n, 2) row/col, triangles (m, 3) counter-clockwise): cells of `cell` posts
    along the axis of wider spacing, and as many along the other as make them square on
    the ground, each split along the diagonal from its top-left corner."""
    return lattice(*start_lines(grid.rows, grid.cols, grid.dx, grid.dy, cell))


def start_lines(rows, cols, dx, dy, cell):
    """The rows and the columns of grid_start's cell corners."""
    side = cell * max(dx, dy)
    return _lines(rows, side / dy), _lines(cols, side / dx)


def lattice(row_lines, col_lines):
    """(points, triangles) of the cells between the given rows and columns, as grid_start."""
    nr, nc = len(row_lines), len(col_lines)
    r, c = np.meshgrid(row_lines, col_lines, indexing="ij")
    points = np.stack([r.ravel(), c.ravel()], 1).astype(np.int64)
    i, j = (a.ravel() for a in np.mgrid[0:nr - 1, 0:nc - 1])
    top_left, bottom_left = i * nc + j, (i + 1) * nc + j
    # Counter-clockwise on the map (x = col east, y = -row north). Both diagonals of a
    # rectangle give congruent pairs; one diagonal everywhere gives every inner vertex six edges.
    triangles = np.stack([np.stack([top_left, bottom_left, bottom_left + 1], 1),
                          np.stack([top_left, bottom_left + 1, top_left + 1], 1)], 1).reshape(-1, 3)
    return points, triangles


def automatic_cell(grid, tolerance):
    """The smallest cell of LADDER of which at most FLAT_SHARE would be within `tolerance`
    as two triangles; 0 when no cell smaller than the DEM qualifies (start from the rectangle)."""
    z = grid.z.reshape(grid.rows, grid.cols)
    valid = grid.valid.reshape(grid.rows, grid.cols)
    return choose_cell(grid.rows, grid.cols, grid.dx, grid.dy, tolerance,
                       lambda row, n: (z[row:row + n], valid[row:row + n]))


def choose_cell(rows, cols, dx, dy, tolerance, read):
    """automatic_cell of a DEM read in strips: read(row, n) gives (z, valid) of rows row..row+n-1
    (a tiled run never holds the whole DEM)."""
    for cell in LADDER:
        sr, sc = (max(1, int(round(cell * max(dx, dy) / s))) for s in (dy, dx))
        if sr >= rows - 1 and sc >= cols - 1:
            break
        ni, nj = (rows - 1) // sr, (cols - 1) // sc
        per_strip = max(1, _STRIP_POSTS // (sr * cols))  # cell rows read at a time
        flat = usable = 0
        for i in range(0, ni, per_strip):
            # Too many flat cells already, whatever the cells still unread: the answer is known (on
            # a strip of tiles, the small cells are ruled out within a strip or two of a whole read).
            if flat > FLAT_SHARE * (usable + (ni - i) * nj):
                break
            n = min(per_strip, ni - i)
            f, u = _flat_counts(*read(i * sr, n * sr + 1), sr, sc, tolerance)
            flat, usable = flat + f, usable + u
        if usable and flat / usable <= FLAT_SHARE:
            return cell
    return 0


_STRIP_POSTS = 1 << 21


def _flat_counts(z, valid, sr, sc, tolerance):
    """(flat, usable): of the whole sr x sc cells with valid corners and posts, how many have
    two triangles within `tolerance` of every valid post."""
    ni, nj = (z.shape[0] - 1) // sr, (z.shape[1] - 1) // sc
    if ni < 1 or nj < 1:
        return 0, 0
    corner = z[:ni * sr + 1:sr, :nj * sc + 1:sc]
    corner_ok = valid[:ni * sr + 1:sr, :nj * sc + 1:sc]
    tl, tr, bl, br = (corner[a:a + ni, b:b + nj, None, None].transpose(0, 2, 1, 3)
                      for a, b in ((0, 0), (0, 1), (1, 0), (1, 1)))
    u = (np.arange(sr) / sr)[None, :, None, None]  # down the cell
    v = (np.arange(sc) / sc)[None, None, None, :]  # across it
    # The two triangles of grid_start: below the diagonal (u >= v) and above it.
    surface = np.where(u >= v, tl + (bl - tl) * u + (br - bl) * v, tl + (tr - tl) * v + (br - tr) * u)
    block = z[:ni * sr, :nj * sc].reshape(ni, sr, nj, sc)
    inside = valid[:ni * sr, :nj * sc].reshape(ni, sr, nj, sc)
    with np.errstate(invalid="ignore"):
        error = np.where(inside, np.abs(block - surface), 0.0).max(axis=(1, 3))
    usable = corner_ok[:-1, :-1] & corner_ok[1:, :-1] & corner_ok[:-1, 1:] & corner_ok[1:, 1:] \
        & inside.any(axis=(1, 3))
    return int((error[usable] <= tolerance).sum()), int(usable.sum())


def _lines(n, step):
    """Posts 0 .. n - 1 cut into cells of about `step` posts (at least one cell)."""
    cells = max(1, int(round((n - 1) / max(step, 1.0))))
    return np.unique(np.round(np.linspace(0, n - 1, cells + 1)).astype(np.int64))
