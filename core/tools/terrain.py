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
process, with the same bytes (gzip with no time stamp). The caller reads the GeoPackage once and gives
each block of tiles its piece of the level (Piece): the workers read no file. The zooms are made finest
first, so that each tile's metadata names the children that were written.

Both root tiles are always written: given `metadataAvailability` (without which it cannot read the
metadata extension), CesiumJS takes both zoom-0 tiles as available whatever `available` says, and asks
for them; a root without data is written empty (no vertices, no triangles), which it decodes as such
(tests/core/test_viewer.py). It is the one tile without data that is written.
"""
import contextlib
import gzip
import json
import math
import os
import shutil
import struct
import tempfile

import numpy as np

from ..errors import Cancelled, InputError
from ..options import TERRAIN_ZOOM_0_ERROR
from ..parallel.pool import check_workers, run_tasks, shared_pool
from .stored import open_hierarchy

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


def tile_rectangle(zoom, x, y):
    """(west, south, east, north) in degrees; exact in binary floating point, so shared borders are equal."""
    d = 180.0 / 2 ** zoom
    return -180.0 + x * d, -90.0 + y * d, -180.0 + (x + 1) * d, -90.0 + (y + 1) * d


# -- the hierarchy, ready for cutting (once per process) --------------------------------------

class Prepared:
    """The points in degrees and ECEF, and per level the triangles' boxes and area-weighted normals."""

    def __init__(self, stored):
        import pyproj

        self.stored = stored
        h = stored.hierarchy
        if not stored.crs_wkt:
            raise InputError("hierarchy: expected a CRS to place it on the globe, got none; "
                             "rebuild it from a DEM with a CRS (gdal_translate -a_srs)")
        source = pyproj.CRS.from_wkt(stored.crs_wkt)
        x, y = np.asarray(stored.point_x, np.float64), np.asarray(stored.point_y, np.float64)
        if source.equals(pyproj.CRS.from_epsg(4326), ignore_axis_order=True):
            lon, lat = x.copy(), y.copy()
        else:
            lon, lat = pyproj.Transformer.from_crs(source, pyproj.CRS.from_epsg(4326), always_xy=True).transform(x, y)
            lon, lat = np.asarray(lon, np.float64), np.asarray(lat, np.float64)
        if not (np.isfinite(lon).all() and np.isfinite(lat).all()) or np.abs(lat).max() > 90 \
                or np.abs(lon).max() > 180:
            raise InputError("hierarchy: expected points that fall on the globe in EPSG:4326, got some outside "
                             "it (the CRS's area of use?)")
        self.lon, self.lat, self.z = lon, lat, np.asarray(h.point_z, np.float64)
        self.lonlatz = np.column_stack([lon, lat, self.z])
        self.ecef = ecef(lon, lat, self.z)
        self.bounds = [level_bound(lv) for lv in h.levels]
        self.levels = [_LevelGeometry(lv, self) for lv in h.levels]


class _LevelGeometry:
    def __init__(self, level, prepared):
        t = level.triangles.astype(np.int64)
        lon, lat = prepared.lon[t], prepared.lat[t]
        # Counter-clockwise in degrees (east, north), whatever the source CRS's orientation.
        flip = (lon[:, 1] - lon[:, 0]) * (lat[:, 2] - lat[:, 0]) - (lon[:, 2] - lon[:, 0]) * (lat[:, 1] - lat[:, 0]) < 0
        t[flip] = t[flip][:, [0, 2, 1]]
        self.triangles = t
        self.neighbours = level.neighbours.astype(np.int64).copy()
        # Swapping corners 1 and 2 turns edges (0-1, 1-2, 2-0) into (0-2, 2-1, 1-0).
        self.neighbours[flip] = self.neighbours[flip][:, [2, 1, 0]]
        self.lo_lon, self.hi_lon = lon.min(1), lon.max(1)
        self.lo_lat, self.hi_lat = lat.min(1), lat.max(1)
        self._ecef, self._points = prepared.ecef, len(prepared.z)
        self._face = self._vertex_normal = self._edge_normal = None

    # The normals are made on first use: a run's caller, which only plans the tiles, never needs them.
    @property
    def face(self):
        """(n, 3) each triangle's normal, twice its area long (ECEF, outwards)."""
        if self._face is None:
            p = self._ecef[self.triangles]
            self._face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        return self._face

    @property
    def vertex_normal(self):
        """(m, 3) each point's normal: its triangles' normals added, so weighted by their areas."""
        if self._vertex_normal is None:
            vertex = np.zeros((self._points, 3))
            for k in range(3):
                np.add.at(vertex, self.triangles[:, k], self.face)
            self._vertex_normal = vertex
        return self._vertex_normal

    @property
    def edge_normal(self):
        """(n, 3, 3) the normal of a cut point on each triangle's edge k: the edge's two triangles' normals
        added, the lower index first (so the same from either side), or the triangle's own on the border."""
        if self._edge_normal is None:
            t = np.arange(len(self.triangles))[:, None]
            o = self.neighbours
            inner = o >= 0
            a, b = np.where(inner, np.minimum(t, o), t), np.where(inner, np.maximum(t, o), t)
            face = self.face
            self._edge_normal = np.where(inner[..., None], face[a] + face[b], face[t])
        return self._edge_normal


class Piece:
    """A level's triangles whose boxes meet a rectangle, with what cutting them needs: what a task
    carries to its worker, so that a worker reads no file. The points are renumbered in their order,
    so that an edge's lower point is the same here as in the whole level."""

    def __init__(self, prep, level, rect):
        geometry = prep.levels[level - 1]
        ids = np.sort(np.concatenate(_candidates(geometry, rect)))  # the level's order
        points, local = np.unique(geometry.triangles[ids], return_inverse=True)
        self.triangles = local.reshape(-1, 3).astype(np.int32)
        self.lo_lon, self.hi_lon = geometry.lo_lon[ids], geometry.hi_lon[ids]
        self.lo_lat, self.hi_lat = geometry.lo_lat[ids], geometry.hi_lat[ids]
        self.face, self.edge_normal = geometry.face[ids], geometry.edge_normal[ids]
        self.lonlatz = prep.lonlatz[points]
        self.vertex_normal = geometry.vertex_normal[points]

    @property
    def lon(self):
        return self.lonlatz[:, 0]

    @property
    def lat(self):
        return self.lonlatz[:, 1]

    @property
    def z(self):
        return self.lonlatz[:, 2]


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

def _plan(prep, zooms):
    """Blocks (zoom, x0, y0, x1, y1) of at most BLOCK x BLOCK tiles of each zoom over the levels' extent."""
    tasks = []
    for zoom, level in enumerate(zooms):
        g = prep.levels[level - 1]
        if not len(g.triangles):
            continue
        d = 180.0 / 2 ** zoom
        x0, x1 = (int(np.clip(math.floor((v + 180.0) / d), 0, 2 ** (zoom + 1) - 1))
                  for v in (g.lo_lon.min(), g.hi_lon.max()))
        y0, y1 = (int(np.clip(math.floor((v + 90.0) / d), 0, 2 ** zoom - 1)) for v in (g.lo_lat.min(), g.hi_lat.max()))
        for by in range(y0, y1 + 1, BLOCK):
            for bx in range(x0, x1 + 1, BLOCK):
                tasks.append((zoom, bx, by, min(bx + BLOCK - 1, x1), min(by + BLOCK - 1, y1)))
    # The finest zoom first: the order they are made in (the files do not depend on it).
    return sorted(tasks, key=lambda task: -task[0])


def make_block(task, is_cancelled=lambda: False):
    """The gzipped tiles of one block: [(zoom, x, y, bytes, vertices, triangles)] (tiles with data only).
    task: (zoom, x0, y0, x1, y1, the block's Piece, the tiles written at zoom + 1 under the block)."""
    zoom, x0, y0, x1, y1, piece, below = task
    out = []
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
    return out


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
    scheduler whose workers make the blocks instead (workers is then ignored). The blocks carry their
    pieces of the level, so the cluster's workers need aht's code but not the GeoPackage; the files are
    written here, with the same bytes either way."""
    log = log or (lambda message: None)
    progress = progress or (lambda fraction: None)
    workers = check_workers(workers)
    if scheduler is not None:
        from ..parallel.cluster import check_scheduler  # Dask is imported only for a cluster run
        check_scheduler(scheduler)
    hierarchy_path = os.path.abspath(os.fspath(hierarchy_path))
    outdir = os.path.abspath(os.fspath(outdir))
    _check_outdir(outdir)
    prep = Prepared(open_hierarchy(hierarchy_path))
    zooms = zoom_levels(prep.bounds)
    log(f"zooms 0-{len(zooms) - 1}: " + ", ".join(
        f"{z}: level {k} ({prep.bounds[k - 1]:g} m <= {zoom_error(z):.4g} m)" if prep.bounds[k - 1] <= zoom_error(z)
        else f"{z}: level {k}" for z, k in enumerate(zooms)))
    log(DATUM_NOTE)
    blocks = _plan(prep, zooms)
    g = prep.levels[-1]
    bounds = (g.lo_lon.min(), g.lo_lat.min(), g.hi_lon.max(), g.hi_lat.max())
    part = tempfile.mkdtemp(prefix=".aht-terrain-", dir=os.path.dirname(outdir))
    written, done = [], [0]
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
        for tile in result:
            write(*tile)
        done[0] += 1
        progress(done[0] / max(1, len(blocks)))

    def zoom_tasks(zoom):
        """The zoom's blocks, each with its piece of the level (made here: the workers read no file) and
        the tiles written under it one zoom down (for the metadata: the finer zooms are made first)."""
        below = {(x, y) for (z, x, y) in written if z == zoom + 1}
        for z, x0, y0, x1, y1 in blocks:
            if z == zoom:
                rect = tile_rectangle(z, x0, y0)[:2] + tile_rectangle(z, x1, y1)[2:]
                mine = frozenset((x, y) for x, y in below if 2 * x0 <= x <= 2 * x1 + 1 and 2 * y0 <= y <= 2 * y1 + 1)
                yield z, x0, y0, x1, y1, Piece(prep, zooms[z], rect), mine

    try:
        # The same processes for every zoom; a cluster keeps its own workers.
        with contextlib.nullcontext() if scheduler else shared_pool(workers):
            for zoom in reversed(range(len(zooms))):
                run_tasks(make_block, list(zoom_tasks(zoom)), workers=workers, scheduler=scheduler,
                          is_cancelled=is_cancelled, on_result=on_result, say=log)
        # CesiumJS asks for both roots (see above): one without data is written empty.
        for x in [x for x in (0, 1) if (0, x, 0) not in written]:
            figures["empty"].append((0, x, 0))
            write(0, x, 0, gzip.compress(empty_tile(tile_rectangle(0, x, 0)), compresslevel=6, mtime=0), 0, 0)
        name = os.path.splitext(os.path.basename(hierarchy_path))[0]
        with open(os.path.join(part, "layer.json"), "x", encoding="utf-8") as f:
            json.dump(layer_json(name, zooms, written, bounds), f, indent=1, sort_keys=True)
            f.write("\n")
        _chmod_tree(part)
        if os.path.isdir(outdir):
            os.rmdir(outdir)  # empty: checked before the work
        os.rename(part, outdir)
    except BaseException:
        shutil.rmtree(part, ignore_errors=True)
        raise
    return figures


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
