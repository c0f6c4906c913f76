# SPDX-License-Identifier: GPL-2.0-or-later
"""A hierarchy as Cesium terrain: a quantized-mesh-1.0 tile pyramid (z/x/y.terrain and layer.json).

The tiling is the geographic TMS scheme of the specification (EPSG:4326, two root tiles at zoom 0,
y counted from the south). Each zoom takes the coarsest level whose error bound fits the geometric
error a client gives that zoom (CesiumJS's TerrainProvider.getEstimatedLevelZeroGeometricErrorForAHeightmap
for a 65-post heightmap and two root tiles, halved at every zoom; cesium-native's layer.json loader
gives 8 times it, for its default screen-space error of 16 against CesiumJS's 2: the same pixels).
Zooms coarser than every level take the coarsest; the pyramid ends at the first zoom of the finest.

A level's triangles are cut at the tile's borders; the cut points lie on the triangle's plane, so the
level's bound holds inside every tile. A point where a triangle edge crosses a border is computed from
that edge and that border alone (the edge taken from its lower point index), so the two tiles beside
a border hold the same points on it, and every vertex is numbered in order of first use (what the
high-water-mark index code needs). Normals come from the whole level, not from the tile, so that
they agree along the borders too. Heights stay in metres above the DEM's vertical datum: no geoid
is applied. Each tile depends on nothing but the hierarchy, so tiles are made in any order, in any
process, with the same bytes (gzip with no time stamp). The caller reads only the header, the levels
table and the R*trees' extents; each block of tiles is made by a worker that reads its own piece of the
level through the level's R*tree (Piece, geopackage/window.py), with the ring of triangles around it
that the normals need, and says how many of the level's triangles it owns, so that an R*tree that
misses one is caught. The zooms are made finest first, so that each tile's metadata names the children
that were written.

Both root tiles are always written: given `metadataAvailability` (without which it cannot read the
metadata extension), CesiumJS takes both zoom-0 tiles as available whatever `available` says, and asks
for them; a root without data is written empty (no vertices, no triangles), which it decodes as such
(tests/core/test_viewer.py). It is the one tile without data that is written.
"""
import contextlib
import dataclasses
import functools
import gzip
import json
import math
import os
import shutil
import struct
import tempfile
import types

import numpy as np

from ..errors import Cancelled, InputError
from ..geopackage import window
from ..geopackage.reader import connected, read_summary
from ..options import TERRAIN_ZOOM_0_ERROR
from ..parallel.pool import check_workers, run_tasks, shared_pool

WGS84_A = 6378137.0
WGS84_B = 6356752.314245179
_E2 = 1.0 - (WGS84_B / WGS84_A) ** 2
LEVEL_ZERO_ERROR = TERRAIN_ZOOM_0_ERROR  # CesiumJS's, for a 65-post heightmap and two root tiles
MAX_ZOOM = 24  # a tolerance of about 5 mm; finer is a typo
QUANTUM = 32767  # u, v and height are quantised to 0 .. 32767
BLOCK = 8  # tiles a side per task: a worker's unit of work
FORMAT = "quantized-mesh-1.0"
EXTENSIONS = ("octvertexnormals", "metadata")
_OCT_NORMALS, _METADATA = 1, 4  # the extension ids of the specification
DATUM_NOTE = ("heights are metres above the DEM's vertical datum (no geoid or ellipsoid correction); "
              "Cesium reads them as heights above the WGS84 ellipsoid")


def zoom_error(zoom):
    """The geometric error (metres) a client gives a tile of `zoom`."""
    return LEVEL_ZERO_ERROR / 2.0 ** zoom


def level_bound(level):
    """The error bound a level keeps: its tolerance, or its largest error when its cap stopped it first."""
    return float(level.tolerance) if level.met else float(max(level.tolerance, level.error))


def zoom_levels(bounds):
    """[level (1-based) of zoom 0, of zoom 1, ...] for levels with these error bounds (coarsest
    first): each zoom the coarsest level within its geometric error (the coarsest when none is), up
    to the first zoom of the finest level."""
    bounds = [float(b) for b in bounds]
    if not bounds or any(not b > 0 or not math.isfinite(b) for b in bounds):
        raise InputError(f"levels: expected positive error bounds, got {bounds}")
    chosen = []
    for zoom in range(MAX_ZOOM + 1):
        fits = [k for k, b in enumerate(bounds, 1) if b <= zoom_error(zoom)]
        chosen.append(fits[0] if fits else 1)
        if fits and fits[0] == len(bounds):
            return chosen
    raise InputError(f"levels: expected a finest bound the zooms up to {MAX_ZOOM} reach "
                     f"({zoom_error(MAX_ZOOM):.3g} m), got {bounds[-1]:g} m")


def tile_of(zoom, lon, lat):
    """(x, y) arrays: the tiles of `zoom` holding the points (lon, lat) in degrees (on a border: the
    tile east or north of it; the world's east and north edges in the last tiles)."""
    d = 180.0 / 2 ** zoom
    return (np.clip(np.floor((lon + 180.0) / d), 0, 2 ** (zoom + 1) - 1),
            np.clip(np.floor((lat + 90.0) / d), 0, 2 ** zoom - 1))


def tile_rectangle(zoom, x, y):
    """(west, south, east, north) in degrees; exact in binary floating point, so shared borders are equal."""
    d = 180.0 / 2 ** zoom
    return -180.0 + x * d, -90.0 + y * d, -180.0 + (x + 1) * d, -90.0 + (y + 1) * d


# -- a level's piece under a block of tiles, read from the file through its R*tree --------------

@dataclasses.dataclass(frozen=True)
class Source:
    """What a block's worker needs to read its piece: the file, its CRS, and per level its first
    tri_id, its triangles, points and widest box (in the file's CRS). Small: it goes with every task."""
    path: str
    crs_wkt: str
    levels: tuple  # ((first tri_id, n_triangles, n_points, (widest, tallest box)), ...)


@functools.lru_cache(maxsize=4)
def _transformers(crs_wkt):
    """(the file's CRS to EPSG:4326, back), both None when the file is in EPSG:4326."""
    import pyproj

    source, degrees = pyproj.CRS.from_wkt(crs_wkt), pyproj.CRS.from_epsg(4326)
    if source.equals(degrees, ignore_axis_order=True):
        return None, None
    return (pyproj.Transformer.from_crs(source, degrees, always_xy=True),
            pyproj.Transformer.from_crs(degrees, source, always_xy=True))


def _to_degrees(crs_wkt, x, y):
    forward, _ = _transformers(crs_wkt)
    if forward is None:
        lon, lat = x.copy(), y.copy()
    else:
        lon, lat = (np.asarray(v, np.float64) for v in forward.transform(x, y))
    if not (np.isfinite(lon).all() and np.isfinite(lat).all()) or (len(lon) and (
            np.abs(lat).max() > 90 or np.abs(lon).max() > 180)):
        raise InputError("hierarchy: expected points that fall on the globe in EPSG:4326, got some outside "
                         "it (the CRS's area of use?)")
    return lon, lat


def _box_in_file(crs_wkt, rect, widest):
    """(minx, maxx, miny, maxy) in the file's CRS holding every triangle whose box in degrees meets
    `rect`: the rectangle itself in EPSG:4326 (the R*tree's boxes are rounded outwards); else its
    transformed bounds, widened by the level's widest box (a box in degrees and one in the file's CRS
    are not each other's image)."""
    w, s, e, n = rect
    _, back = _transformers(crs_wkt)
    if back is None:
        return w, e, s, n
    x0, y0, x1, y1 = back.transform_bounds(w, s, e, n, densify_pts=21)
    return x0 - widest[0], x1 + widest[0], y0 - widest[1], y1 + widest[1]


class Piece:
    """A level's triangles whose boxes (in degrees) meet a rectangle, with what cutting them needs, read
    from the file by the worker that cuts them. The points are renumbered in their order, so that an
    edge's lower point is the same here as in the whole level. Normals come from the whole level: a
    point's from every triangle around it, an edge's from both its triangles; those are read too (the
    triangles whose boxes meet the piece's points' box hold every triangle around them), and added in
    the level's order, so they are the same bits in every piece."""

    def __init__(self, source, level, rect):
        first, n_triangles, n_points, widest = source.levels[level - 1]
        read = _Points(source, n_points)
        with connected(source.path) as con:
            window.prepare(con)
            box = _box_in_file(source.crs_wkt, rect, widest)
            fids = window.triangle_ids(con, level, n_triangles, [box])
            ids, corners, neighbours = window.triangles(con, level, first, n_triangles, n_points, fids)
            lon, lat = read.degrees(con, corners)
            mine = ((lon.max(1) >= rect[0]) & (lon.min(1) <= rect[2]) & (lat.max(1) >= rect[1])
                    & (lat.min(1) <= rect[3]))
            self.empty = not mine.any()
            if self.empty:
                return
            # The triangles around the piece's points: those read, and those whose boxes meet the
            # points' box outside the box read (a ring one triangle wide).
            x, y = read.xy(corners[mine])
            ring = np.setdiff1d(window.triangle_ids(con, level, n_triangles, _outside(
                (x.min(), x.max(), y.min(), y.max()), box)), fids, assume_unique=True)
            if len(ring):
                more = window.triangles(con, level, first, n_triangles, n_points, ring)
                order = np.argsort(np.concatenate([ids, more[0]]), kind="stable")
                ids, corners, neighbours = (np.concatenate([old, new])[order] for old, new in
                                            zip((ids, corners, neighbours), more))
                mine = np.concatenate([mine, np.zeros(len(ring), bool)])[order]
                lon, lat = read.degrees(con, corners)
        corners, neighbours = _counter_clockwise(corners, neighbours, lon, lat)
        face = _faces(read.ecef(corners))
        at = np.flatnonzero(mine)
        points, local = np.unique(corners[at], return_inverse=True)
        self.triangles = local.reshape(-1, 3).astype(np.int32)
        lon, lat = lon[at], lat[at]
        self.lo_lon, self.hi_lon, self.lo_lat, self.hi_lat = lon.min(1), lon.max(1), lat.min(1), lat.max(1)
        self.face = face[at]
        self.edge_normal = _edge_normals(ids, corners, neighbours, face, at, source.path, level)
        self.lonlatz = read.lonlatz(points)
        self.vertex_normal = _vertex_normals(corners, face, points, n_points)

    @property
    def lon(self):
        return self.lonlatz[:, 0]

    @property
    def lat(self):
        return self.lonlatz[:, 1]

    @property
    def z(self):
        return self.lonlatz[:, 2]

    def owned(self, zoom, x0, y0, x1, y1):
        """How many of the piece's triangles have the south-west corner of their box in the block
        x0..x1, y0..y1 of `zoom`: each triangle of the level is owned by one block of the zoom."""
        if self.empty:
            return 0
        tx, ty = tile_of(zoom, self.lo_lon, self.lo_lat)
        return int(((tx >= x0) & (tx <= x1) & (ty >= y0) & (ty <= y1)).sum())

    def extent(self):
        """(west, south, east, north) of the piece's triangles."""
        return self.lo_lon.min(), self.lo_lat.min(), self.hi_lon.max(), self.hi_lat.max()


class _Points:
    """The points a piece reads, each once, by index: map coordinates, degrees, heights."""

    def __init__(self, source, n_points):
        self.source = source
        self.row = np.full(n_points, -1, np.int64)  # of each point index, its row in the arrays below
        self.xyz = np.zeros((0, 3))
        self.lon_lat = np.zeros((0, 2))

    def degrees(self, con, corners):
        """(lon, lat) shaped as `corners` (point indexes), reading the points not read yet."""
        wanted = np.unique(corners)
        new = wanted[self.row[wanted] < 0]
        if len(new):
            xyz = window.points(con, new)
            lon, lat = _to_degrees(self.source.crs_wkt, xyz[:, 0], xyz[:, 1])
            self.row[new] = len(self.xyz) + np.arange(len(new))
            self.xyz = np.concatenate([self.xyz, xyz])
            self.lon_lat = np.concatenate([self.lon_lat, np.stack([lon, lat], 1)])
        rows = self.row[corners]
        return self.lon_lat[rows, 0], self.lon_lat[rows, 1]

    def xy(self, corners):
        rows = self.row[corners]
        return self.xyz[rows, 0], self.xyz[rows, 1]

    def lonlatz(self, ids):
        rows = self.row[ids]
        return np.column_stack([self.lon_lat[rows, 0], self.lon_lat[rows, 1], self.xyz[rows, 2]])

    def ecef(self, corners):
        """(m, 3, 3) the corners in ECEF."""
        rows = self.row[corners]
        return ecef(self.lon_lat[rows, 0], self.lon_lat[rows, 1], self.xyz[rows, 2])


def _outside(outer, inner):
    """Boxes (minx, maxx, miny, maxy) covering the part of box `outer` outside box `inner`."""
    (x0, x1, y0, y1), (i0, i1, j0, j1) = outer, inner
    boxes = [(x0, i0, y0, y1)] if x0 < i0 else []
    boxes += [(i1, x1, y0, y1)] if x1 > i1 else []
    boxes += [(max(x0, i0), min(x1, i1), y0, j0)] if y0 < j0 else []
    boxes += [(max(x0, i0), min(x1, i1), j1, y1)] if y1 > j1 else []
    return boxes


def _counter_clockwise(corners, neighbours, lon, lat):
    """Corners counter-clockwise in degrees (east, north), whatever the file's CRS's orientation;
    swapping corners 1 and 2 turns edges (0-1, 1-2, 2-0) into (0-2, 2-1, 1-0)."""
    flip = (lon[:, 1] - lon[:, 0]) * (lat[:, 2] - lat[:, 0]) - (lon[:, 2] - lon[:, 0]) * (lat[:, 1] - lat[:, 0]) < 0
    corners, neighbours = corners.copy(), neighbours.copy()
    corners[flip] = corners[flip][:, [0, 2, 1]]
    neighbours[flip] = neighbours[flip][:, [2, 1, 0]]
    return corners, neighbours


def _faces(p):
    """(n, 3) each triangle's normal, twice its area long (ECEF, outwards)."""
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def _vertex_normals(corners, face, points, n_points):
    """(len(points), 3) each point's normal: the faces of its triangles (all of them among `corners`)
    added in the level's order, so weighted by their areas."""
    slot = np.full(n_points, -1, np.int64)
    slot[points] = np.arange(len(points))
    vertex = np.zeros((len(points), 3))
    for k in range(3):
        at = slot[corners[:, k]]
        np.add.at(vertex, at[at >= 0], face[at >= 0])
    return vertex


def _edge_normals(ids, corners, neighbours, face, at, path, level):
    """(len(at), 3, 3) the normal of a cut point on edge k (corners k, k + 1) of the triangles at `at`:
    the edge's two triangles' faces added, the lower index first (so the same from either side), or
    the triangle's own on the border."""
    t = ids[at][:, None]
    o = neighbours[at]
    inner = o >= 0
    where = np.minimum(np.searchsorted(ids, np.where(inner, o, t)), len(ids) - 1)
    ends = corners[at][..., None], np.roll(corners[at], -1, axis=1)[..., None]
    shared = (corners[where] == ends[0]).any(-1) & (corners[where] == ends[1]).any(-1)
    if (ids[where] != np.where(inner, o, t)).any() or not (shared & (o != t) | ~inner).all():
        raise InputError(f"{path}: level_{level}.nbr1..nbr3, rtree_level_{level}_geom: expected each triangle's "
                         "neighbours around it (sharing an edge, their boxes where they are), got one that is not")
    own = np.broadcast_to(at[:, None], o.shape)
    a, b = np.where(inner & (o < t), where, own), np.where(inner & (o < t), own, where)
    return np.where(inner[..., None], face[a] + face[b], face[own])


def ecef(lon, lat, height):
    """Earth-centred, Earth-fixed coordinates (metres) of WGS84 longitudes, latitudes and heights."""
    lon, lat = np.radians(lon), np.radians(lat)
    n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.stack([(n + height) * np.cos(lat) * np.cos(lon), (n + height) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - _E2) + height) * np.sin(lat)], axis=-1)


# -- cutting a level at a tile's borders ------------------------------------------------------

def _candidates(geometry, rect):
    """(triangles inside the rectangle, triangles whose boxes cross its border) of a level or a piece."""
    w, s, e, n = rect
    ids = np.arange(len(geometry.triangles))
    keep = ((geometry.hi_lon[ids] >= w) & (geometry.lo_lon[ids] <= e)
            & (geometry.hi_lat[ids] >= s) & (geometry.lo_lat[ids] <= n))
    ids = ids[keep]
    whole = ((geometry.lo_lon[ids] >= w) & (geometry.hi_lon[ids] <= e)
             & (geometry.lo_lat[ids] >= s) & (geometry.hi_lat[ids] <= n))
    return ids[whole], ids[~whole]


def _cut(piece, t, rect):
    """The polygon (counter-clockwise list of (lon, lat, z, normal)) where triangle t meets the
    rectangle, or None when they meet in no area. Plain Python floats: a tile cuts hundreds of
    triangles, and numpy's per-call cost on three points would dominate."""
    w, s, e, n = rect
    ids = piece.triangles[t].tolist()
    pts = piece.lonlatz[ids].tolist()
    points = {}

    def add(x, y, height, source):
        key = (x + 0.0, y + 0.0)  # -0.0 and 0.0 are one place
        if key not in points:
            points[key] = (height, _normal(piece, t, ids, source))

    for k in range(3):
        x, y, height = pts[k]
        if w <= x <= e and s <= y <= n:
            add(x, y, height, ("vertex", k))
    for axis, value, lo, hi in ((0, w, s, n), (0, e, s, n), (1, s, w, e), (1, n, w, e)):
        chord = _chord(pts, ids, axis, value)
        if chord is None:
            continue
        (a, za, sa), (b, zb, sb) = chord
        if b < lo or a > hi:
            continue
        for along, height, source in ((a, za, sa) if a >= lo else (lo, None, ("face",)),
                                      (b, zb, sb) if b <= hi else (hi, None, ("face",))):
            x, y = (value, along) if axis == 0 else (along, value)
            if height is None:  # a corner of the tile inside the triangle: on its plane
                height = _plane(pts, x, y)
            add(x, y, height, source)
    if len(points) < 3:
        return None
    keys = list(points)
    cx, cy = sum(k[0] for k in keys) / len(keys), sum(k[1] for k in keys) / len(keys)
    keys.sort(key=lambda k: math.atan2(k[1] - cy, k[0] - cx))
    area = sum(keys[i - 1][0] * keys[i][1] - keys[i][0] * keys[i - 1][1] for i in range(len(keys)))
    if not area > 0:
        return None
    return [(x, y, *points[(x, y)]) for x, y in keys]


def _chord(pts, ids, axis, value):
    """Where the line lon = value (axis 0) or lat = value (axis 1) meets the triangle of corners
    `pts` (point indices `ids`): its two ends as (coordinate along the line, height, normal source),
    lowest first; None when it misses. A crossing is computed from its edge alone, the edge taken
    from its lower point index, so the triangles on both sides of the edge, in the tiles on both
    sides of the line, find the same point."""
    other = 1 - axis
    found = [(p[other], p[2], ("vertex", k)) for k, p in enumerate(pts) if p[axis] == value]
    for k in range(3):
        a, b = (k, (k + 1) % 3) if ids[k] < ids[(k + 1) % 3] else ((k + 1) % 3, k)
        pa, pb = pts[a], pts[b]
        if (pa[axis] - value) * (pb[axis] - value) < 0:
            f = (value - pa[axis]) / (pb[axis] - pa[axis])
            found.append((pa[other] + f * (pb[other] - pa[other]), pa[2] + f * (pb[2] - pa[2]), ("edge", k)))
    if not found:
        return None
    return min(found, key=lambda item: item[0]), max(found, key=lambda item: item[0])


def _normal(piece, t, ids, source):
    """A cut point's normal: its vertex's (a corner of the triangle), its edge's, or the triangle's own
    (inside it)."""
    if source[0] == "vertex":
        return piece.vertex_normal[ids[source[1]]]
    if source[0] == "edge":
        return piece.edge_normal[t, source[1]]
    return piece.face[t]


def _plane(pts, x, y):
    """The height at (x, y) on the plane through the triangle's three corners."""
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = pts
    d = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    b1 = ((x - x0) * (y2 - y0) - (x2 - x0) * (y - y0)) / d
    b2 = ((x1 - x0) * (y - y0) - (x - x0) * (y1 - y0)) / d
    return z0 + b1 * (z1 - z0) + b2 * (z2 - z0)


def tile_mesh(piece, rect):
    """(lon, lat, z, normals, triangles) of the piece's triangles cut to `rect` (inside the piece's),
    vertices numbered in order of first use; None when the level has no area in it."""
    whole, crossing = _candidates(piece, rect)
    corners = piece.triangles[whole].ravel()  # the whole triangles' corners, then the cut ones'
    lon, lat, z = piece.lon[corners], piece.lat[corners], piece.z[corners]
    normals = piece.vertex_normal[corners]
    cut = []
    for t in crossing.tolist():
        polygon = _cut(piece, t, rect)
        if polygon is not None:
            for i in range(1, len(polygon) - 1):
                cut.extend((polygon[0], polygon[i], polygon[i + 1]))
    if not len(corners) and not cut:
        return None
    if cut:
        lon = np.concatenate([lon, [c[0] for c in cut]])
        lat = np.concatenate([lat, [c[1] for c in cut]])
        z = np.concatenate([z, [c[2] for c in cut]])
        normals = np.concatenate([normals, np.array([c[3] for c in cut], np.float64).reshape(-1, 3)])
    # One vertex per place (a stable sort: `first` is each place's first corner), numbered in order of first use.
    _, first, inverse = np.unique(np.stack([lon + 0.0, lat + 0.0], axis=1), axis=0, return_index=True,
                                  return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    keep = first[order]
    return lon[keep], lat[keep], z[keep], normals[keep], rank[inverse.ravel()].reshape(-1, 3)


# -- encoding ---------------------------------------------------------------------------------

def _float32_below(value):
    f = np.float32(value)
    return f if float(f) <= value else np.nextafter(f, np.float32(-np.inf))


def _float32_above(value):
    f = np.float32(value)
    return f if float(f) >= value else np.nextafter(f, np.float32(np.inf))


def _quantise(values, lo, hi, on_lo, on_hi):
    """0 .. QUANTUM; only the values exactly on a border (on_lo, on_hi) get 0 and QUANTUM, so that
    the edge lists (u = 0, ...) hold the border's vertices and no others."""
    q = np.rint((values - lo) / (hi - lo) * QUANTUM).astype(np.int64)
    q = np.clip(q, 1, QUANTUM - 1)
    q[on_lo] = 0
    q[on_hi] = QUANTUM
    return q


def _zigzag_delta(values):
    d = np.diff(values, prepend=0).astype(np.int32)
    return ((d << 1) ^ (d >> 31)).astype("<u2")


def high_water_mark(indices):
    """The specification's index code; the vertices must be numbered in order of first use."""
    indices = np.asarray(indices, np.int64).ravel()
    highest = np.concatenate([[0], np.maximum.accumulate(indices)[:-1] + 1])
    if len(indices) and (indices > highest).any():
        raise ValueError("high-water-mark: vertices not numbered in order of first use")
    return highest - indices


def oct_encode(normals):
    """(n, 2) uint8 oct-encoded unit vectors (CesiumJS's AttributeCompression.octEncode)."""
    length = np.sqrt(np.sum(normals * normals, axis=1, keepdims=True))
    n = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    n = n / np.maximum(np.abs(n).sum(axis=1, keepdims=True), 1e-300)
    x, y = n[:, 0].copy(), n[:, 1].copy()
    below = n[:, 2] < 0
    sx, sy = np.where(x >= 0, 1.0, -1.0), np.where(y >= 0, 1.0, -1.0)
    x[below], y[below] = ((1.0 - np.abs(n[:, 1])) * sx)[below], ((1.0 - np.abs(n[:, 0])) * sy)[below]
    return np.rint((np.clip(np.stack([x, y], 1), -1.0, 1.0) * 0.5 + 0.5) * 255).astype(np.uint8)


def horizon_occlusion_point(points, direction):
    """CesiumJS's EllipsoidalOccluder.computeHorizonCullingPoint, in the ellipsoid's scaled space;
    None when the points allow none (they span too much of the globe)."""
    radii = np.array([WGS84_A, WGS84_A, WGS84_B])
    scaled_direction = direction / radii
    # No BLAS (dot, @, a vector's norm) here or anywhere in a tile: made in QGIS's own process (a zoom of
    # one block is made by the caller), a dot product through BLAS gave other last bits than in python3's,
    # and a tile must be the same bytes wherever it is made.
    scaled_direction = scaled_direction / math.sqrt(float(np.sum(scaled_direction * scaled_direction)))
    scaled = points / radii
    magnitude_sq = np.sum(scaled * scaled, axis=1)
    magnitude = np.sqrt(magnitude_sq)
    unit = scaled / magnitude[:, None]
    magnitude_sq, magnitude = np.maximum(magnitude_sq, 1.0), np.maximum(magnitude, 1.0)
    cos_alpha = np.sum(unit * scaled_direction, axis=1)
    cross = np.cross(unit, scaled_direction)
    sin_alpha = np.sqrt(np.sum(cross * cross, axis=1))
    cos_beta = 1.0 / magnitude
    sin_beta = np.sqrt(magnitude_sq - 1.0) * cos_beta
    denominator = cos_alpha * cos_beta - sin_alpha * sin_beta
    if (denominator <= 0).any():
        return None
    result = float(np.max(1.0 / denominator))
    return scaled_direction * result


def encode_tile(rect, lon, lat, z, normals, triangles, metadata):
    """The quantized-mesh-1.0 bytes (not gzipped) of a mesh in degrees and metres, its vertices
    numbered in order of first use; metadata: the JSON object of the metadata extension."""
    w, s, e, n = rect
    count = len(lon)
    lo_h, hi_h = _float32_below(z.min()), _float32_above(z.max())
    u = _quantise(lon, w, e, lon == w, lon == e)
    v = _quantise(lat, s, n, lat == s, lat == n)
    span = float(hi_h) - float(lo_h)
    h = np.rint((z - float(lo_h)) / span * QUANTUM).astype(np.int64) if span > 0 else np.zeros(count, np.int64)
    h = np.clip(h, 0, QUANTUM)
    points = ecef(lon, lat, z)
    box_lo, box_hi = points.min(axis=0), points.max(axis=0)
    centre = (box_lo + box_hi) / 2
    radius = float(np.sqrt(np.max(np.sum((points - centre) ** 2, axis=1))))
    horizon = horizon_occlusion_point(points, centre)
    if horizon is None:
        # Points over more than a hemisphere (a continent-wide DEM at zoom 0-1) have no horizon point:
        # one far out on the centre's ray, seen from wherever any of the tile can be, stands in.
        horizon = centre / np.array([WGS84_A, WGS84_A, WGS84_B]) * 1e3
    out = bytearray()
    out += struct.pack("<3d2f4d3d", *centre, float(lo_h), float(hi_h), *centre, radius, *horizon)
    out += struct.pack("<I", count)
    for q in (u, v, h):
        out += _zigzag_delta(q).tobytes()
    wide = count > 65536  # the specification: 32-bit indices past 64 Ki vertices
    index = "<u4" if wide else "<u2"
    if wide and len(out) % 4:
        out += b"\0" * (4 - len(out) % 4)
    out += struct.pack("<I", len(triangles))
    out += high_water_mark(triangles).astype(index).tobytes()
    for on_edge, along in ((u == 0, v), (v == 0, u), (u == QUANTUM, v), (v == QUANTUM, u)):  # W, S, E, N
        ids = np.flatnonzero(on_edge)
        ids = ids[np.lexsort((lon[ids] if along is u else lat[ids], along[ids]))]
        out += struct.pack("<I", len(ids)) + ids.astype(index).tobytes()
    octs = oct_encode(normals)
    out += struct.pack("<BI", _OCT_NORMALS, 2 * count) + octs.tobytes()
    text = json.dumps(metadata, separators=(",", ":"), sort_keys=True).encode("utf-8")
    out += struct.pack("<BII", _METADATA, 4 + len(text), len(text)) + text
    return bytes(out)


def empty_tile(rect):
    """The quantized-mesh-1.0 bytes (not gzipped) of a tile with no vertices: a root tile without data.
    Its bounding sphere is the point on the ellipsoid at the tile's centre, radius 0, and so is its
    horizon point (in the ellipsoid's scaled space)."""
    w, s, e, n = rect
    centre = ecef(np.array([(w + e) / 2]), np.array([(s + n) / 2]), np.zeros(1))[0]
    horizon = centre / np.array([WGS84_A, WGS84_A, WGS84_B])
    text = json.dumps({"available": []}, separators=(",", ":"), sort_keys=True).encode("utf-8")
    return (struct.pack("<3d2f4d3d", *centre, 0.0, 0.0, *centre, 0.0, *horizon)
            + struct.pack("<I", 0) + struct.pack("<I", 0) + struct.pack("<4I", 0, 0, 0, 0)
            + struct.pack("<BI", _OCT_NORMALS, 0) + struct.pack("<BII", _METADATA, 4 + len(text), len(text)) + text)


def ranges(tiles):
    """[{startX, startY, endX, endY}] covering exactly the set of (x, y): runs of x in each row,
    rows with the same runs one after another merged."""
    rows = {}
    for x, y in sorted(tiles, key=lambda t: (t[1], t[0])):
        runs = rows.setdefault(y, [])
        if runs and runs[-1][1] == x - 1:
            runs[-1][1] = x
        else:
            runs.append([x, x])
    out, open_ = [], {}
    for y in sorted(rows):
        current = {}
        for x0, x1 in rows[y]:
            box = open_.get((x0, x1))
            if box is not None and box["endY"] == y - 1:
                box["endY"] = y
            else:
                box = {"startX": x0, "startY": y, "endX": x1, "endY": y}
                out.append(box)
            current[(x0, x1)] = box
        open_ = current
    return sorted(out, key=lambda b: (b["startY"], b["startX"]))


# -- the pyramid ------------------------------------------------------------------------------

def _open(path):
    """(Source, the levels' error bounds, each level's extent (west, south, east, north) in degrees)
    of a hierarchy GeoPackage, from its header, its levels table and its R*trees: no triangle is read
    here, each worker reads its own (Piece)."""
    import pyproj

    with connected(path) as con:
        header, stats = read_summary(con)
        crs = header[7] or ""
        if not crs:
            raise InputError("hierarchy: expected a CRS to place it on the globe, got none; "
                             "rebuild it from a DEM with a CRS (gdal_translate -a_srs)")
        try:
            pyproj.CRS.from_wkt(crs)
        except pyproj.exceptions.CRSError:
            raise InputError(f"header.crs: expected the WKT of a CRS, got {crs[:60]!r}") from None
        levels, extents, first = [], [], 1
        for level, _, n_points, n_triangles, *_ in stats:
            box, widest = window.level_extent(con, level, n_triangles)
            levels.append((first, n_triangles, n_points, widest))
            extents.append(_extent_in_degrees(crs, box))
            first += n_triangles
    bounds = [level_bound(types.SimpleNamespace(tolerance=s[1], met=bool(s[6]), error=s[4])) for s in stats]
    return Source(path=path, crs_wkt=crs, levels=tuple(levels)), bounds, extents


def _extent_in_degrees(crs_wkt, box):
    """(west, south, east, north) holding a box (minx, maxx, miny, maxy) of the file's CRS: its
    transformed bounds and 1 % more each way (a few blocks of tiles more, all empty, cost little; one
    too few would lose triangles, which the owned count would say)."""
    minx, maxx, miny, maxy = box
    forward, _ = _transformers(crs_wkt)
    if forward is None:
        return minx, miny, maxx, maxy
    w, s, e, n = forward.transform_bounds(minx, miny, maxx, maxy, densify_pts=21)
    dx, dy = (e - w) / 100, (n - s) / 100
    return max(w - dx, -180.0), max(s - dy, -90.0), min(e + dx, 180.0), min(n + dy, 90.0)


def _plan(extents, zooms):
    """Blocks (zoom, x0, y0, x1, y1) of at most BLOCK x BLOCK tiles of each zoom over its level's extent."""
    tasks = []
    for zoom, level in enumerate(zooms):
        w, s, e, n = extents[level - 1]
        (x0, x1), (y0, y1) = (a.astype(int).tolist() for a in tile_of(zoom, np.array([w, e]), np.array([s, n])))
        for by in range(y0, y1 + 1, BLOCK):
            for bx in range(x0, x1 + 1, BLOCK):
                tasks.append((zoom, bx, by, min(bx + BLOCK - 1, x1), min(by + BLOCK - 1, y1)))
    # The finest zoom first: the order they are made in (the files do not depend on it).
    return sorted(tasks, key=lambda task: -task[0])


def make_block(task, is_cancelled=lambda: False):
    """One block's tiles: (zoom, [(zoom, x, y, gzipped bytes, vertices, triangles)] of the tiles with data,
    the level's triangles the block owns (Piece.owned), the extent of those it read or None).
    task: (zoom, x0, y0, x1, y1, Source, level, the tiles written at zoom + 1 under the block)."""
    zoom, x0, y0, x1, y1, source, level, below = task
    rect = tile_rectangle(zoom, x0, y0)[:2] + tile_rectangle(zoom, x1, y1)[2:]
    piece = Piece(source, level, rect)
    out = []
    if piece.empty:
        return zoom, out, 0, None
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            if is_cancelled():
                raise Cancelled()
            rect = tile_rectangle(zoom, x, y)
            mesh = tile_mesh(piece, rect)
            if mesh is None:
                continue
            children = [(cx, cy) for cy in (2 * y, 2 * y + 1) for cx in (2 * x, 2 * x + 1) if (cx, cy) in below]
            metadata = {"available": [ranges(children)] if children else []}
            data = encode_tile(rect, *mesh, metadata)
            out.append((zoom, x, y, gzip.compress(data, compresslevel=6, mtime=0), len(mesh[0]), len(mesh[4])))
    return zoom, out, piece.owned(zoom, x0, y0, x1, y1), piece.extent()


def layer_json(name, zooms, written, bounds):
    available = [ranges([(x, y) for (z, x, y) in written if z == zoom]) for zoom in range(len(zooms))]
    return {
        "tilejson": "2.1.0",
        "name": name,
        "description": f"aht hierarchy {name}: {DATUM_NOTE}",
        "version": "1.0.0",
        "format": FORMAT,
        "attribution": "",
        "scheme": "tms",
        "projection": "EPSG:4326",
        "tiles": ["{z}/{x}/{y}.terrain?v={version}"],
        "bounds": [float(b) for b in bounds],
        "minzoom": 0,
        "maxzoom": len(zooms) - 1,
        "available": available,
        "extensions": list(EXTENSIONS),
        "metadataAvailability": 1,  # each tile's metadata extension says which of its children exist
    }


def write_terrain(hierarchy_path, outdir, workers=1, progress=None, is_cancelled=None, log=None, scheduler=None):
    """Write the pyramid of the hierarchy GeoPackage at `hierarchy_path` into the new (or empty)
    folder `outdir`. Returns a dict of figures: zooms (level per zoom), tiles per zoom (the empty roots
    among them), vertices, triangles, empty (the empty root tiles written).

    workers: processes on this machine (0: one per core); scheduler: the address of a dask.distributed
    scheduler whose workers make the blocks instead (workers is then ignored). Each block's worker reads
    its piece of the file through the R*tree, so a cluster's workers need aht's code and the file at
    the same path (a shared disk), as tiled runs need the DEM; the tiles are written here, with the same
    bytes every way."""
    log = log or (lambda message: None)
    progress = progress or (lambda fraction: None)
    workers = check_workers(workers)
    if scheduler is not None:
        from ..parallel.cluster import check_scheduler  # Dask is imported only for a cluster run
        check_scheduler(scheduler)
    hierarchy_path = os.path.abspath(os.fspath(hierarchy_path))
    outdir = os.path.abspath(os.fspath(outdir))
    _check_outdir(outdir)
    source, levels_bounds, extents = _open(hierarchy_path)
    zooms = zoom_levels(levels_bounds)
    log(f"zooms 0-{len(zooms) - 1}: " + ", ".join(
        f"{z}: level {k} ({levels_bounds[k - 1]:g} m <= {zoom_error(z):.4g} m)"
        if levels_bounds[k - 1] <= zoom_error(z) else f"{z}: level {k}" for z, k in enumerate(zooms)))
    log(DATUM_NOTE)
    blocks = _plan(extents, zooms)
    part = tempfile.mkdtemp(prefix=".aht-terrain-", dir=os.path.dirname(outdir))
    written, done, owned, bounds = [], [0], [0] * len(zooms), []
    figures = {"zooms": zooms, "tiles": [0] * len(zooms), "vertices": 0, "triangles": 0, "empty": []}

    def write(zoom, x, y, data, vertices, triangles):
        folder = os.path.join(part, str(zoom), str(x))
        os.makedirs(folder, exist_ok=True)
        with open(os.path.join(folder, f"{y}.terrain"), "xb") as f:
            f.write(data)
        written.append((zoom, x, y))
        figures["tiles"][zoom] += 1
        figures["vertices"] += vertices
        figures["triangles"] += triangles

    def on_result(result):
        zoom, tiles, mine, extent = result
        for tile in tiles:
            write(*tile)
        owned[zoom] += mine
        if extent is not None and zoom == len(zooms) - 1:
            bounds.append(extent)
        done[0] += 1
        progress(done[0] / max(1, len(blocks)))

    def zoom_tasks(zoom):
        """The zoom's blocks, each with the tiles written under it one zoom down (for the metadata: the
        finer zooms are made first)."""
        below = {(x, y) for (z, x, y) in written if z == zoom + 1}
        for z, x0, y0, x1, y1 in blocks:
            if z == zoom:
                mine = frozenset((x, y) for x, y in below if 2 * x0 <= x <= 2 * x1 + 1 and 2 * y0 <= y <= 2 * y1 + 1)
                yield z, x0, y0, x1, y1, source, zooms[z], mine

    try:
        # The same processes for every zoom; a cluster keeps its own workers.
        with contextlib.nullcontext() if scheduler else shared_pool(workers):
            for zoom in reversed(range(len(zooms))):
                run_tasks(make_block, list(zoom_tasks(zoom)), workers=workers, scheduler=scheduler,
                          is_cancelled=is_cancelled, on_result=on_result, say=log)
                _check_owned(source, zooms[zoom], owned[zoom])
        # CesiumJS asks for both roots (see above): one without data is written empty.
        for x in [x for x in (0, 1) if (0, x, 0) not in written]:
            figures["empty"].append((0, x, 0))
            write(0, x, 0, gzip.compress(empty_tile(tile_rectangle(0, x, 0)), compresslevel=6, mtime=0), 0, 0)
        name = os.path.splitext(os.path.basename(hierarchy_path))[0]
        extent = (min(b[0] for b in bounds), min(b[1] for b in bounds), max(b[2] for b in bounds),
                  max(b[3] for b in bounds))
        with open(os.path.join(part, "layer.json"), "x", encoding="utf-8") as f:
            json.dump(layer_json(name, zooms, written, extent), f, indent=1, sort_keys=True)
            f.write("\n")
        _chmod_tree(part)
        if os.path.isdir(outdir):
            os.rmdir(outdir)  # empty: checked before the work
        os.rename(part, outdir)
    except BaseException:
        shutil.rmtree(part, ignore_errors=True)
        raise
    return figures


def _check_owned(source, level, owned):
    """Each triangle of the level is owned by one block of each zoom that uses it, found there through
    the R*tree: fewer found is an R*tree that misses boxes, or boxes that are not their triangles'."""
    n = source.levels[level - 1][1]
    if owned != n:
        raise InputError(f"{source.path}: rtree_level_{level}_geom: expected the boxes of level {level}'s "
                         f"{n} triangles where their points are, found {owned} of them there")


def _check_outdir(outdir):
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise InputError(f"{outdir}: expected a folder for the tiles, got a file")
    if os.path.isdir(outdir) and os.listdir(outdir):
        raise InputError(f"{outdir}: expected a new or empty folder (stale tiles would mix in), got one holding "
                         f"{len(os.listdir(outdir))} entries")
    parent = os.path.dirname(outdir)
    if not os.path.isdir(parent):
        raise InputError(f"the folder {parent} does not exist: create it or choose another")
    if not os.access(parent, os.W_OK):
        raise InputError(f"cannot write in the folder {parent}: choose another folder")


def _chmod_tree(root):
    """mkdtemp's folder is private (0700): the pyramid is served, so it gets a new folder's mode."""
    umask = os.umask(0)
    os.umask(umask)
    for folder, _, _ in os.walk(root):
        os.chmod(folder, 0o777 & ~umask)
