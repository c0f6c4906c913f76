# SPDX-License-Identifier: GPL-2.0-or-later
"""Hostile hierarchy files (issue 31): copies of ONE real hierarchy with a header value, a column's type
or a reference tampered with, the tools run on each, and an independent checker of what they accept.

The checker reads the tampered file with sqlite3 and struct alone (nothing of core's reader) and
the tools' outputs with OGR and a strict parser of its own: whatever a tool accepts must hold
together as the file itself says (every face on vertices there are, every vertex a post of the
grid the points span, each triangle as the file has it, no overlap, the whole of the original
level's area covered, each sampled height inside its triangle). The terrain export, which reads the file
its own way, is run on the same cases by tests/core/test_hostile_files.py (check_terrain).

`/usr/bin/python3 tests/hostile.py [WORD...]` prints the table of every case (or those whose name
holds a WORD) and its outcome, in Markdown.
"""
import math
import os
import shutil
import sqlite3
import struct
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SAMPLE_DEM = REPO / "resources" / "mount_washington_srtm3.tif"
TOLERANCES = (80, 40, 20, 10)
EXPORT_LEVEL = 2  # the level whose rows the column cases tamper with
COLUMNS = {
    "header": ("origin_x", "origin_y", "spacing_x", "spacing_y", "rows", "cols", "z_min", "z_max", "n_levels",
               "crs", "method", "options", "source", "band", "version", "tile_size"),
    "levels": ("level", "tolerance", "n_points", "n_triangles", "max_error", "rmse", "mean_sliver",
               "mean_children", "met"),
    "level_2": ("tri_id", "parent_id", "nbr1", "nbr2", "nbr3", "v1", "v2", "v3", "max_error", "sliver", "split",
                "geom"),
    "points": ("pt_id", "row", "col", "level", "filled", "z", "geom"),
}
VALUES = {"NULL": "NULL", "text": "'garbage'", "negative": "-1", "zero": "0", "huge": "9223372036854775807",
          "real": "1.5", "inf": "9e999", "blob": "x'00ff'"}
# The row each column case changes: the header's one, level 2's, a triangle and a point in the middle.
ROW = {"header": 0, "levels": 1, "level_2": 5, "points": 7}


def _row(table):
    return f'fid = (SELECT fid FROM "{table}" ORDER BY fid LIMIT 1 OFFSET {ROW[table]})'


def _recursive(columns, rows):
    return (f"WITH RECURSIVE r(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM r{rows}) "
            f"SELECT {columns} FROM old, r")


def cases():
    """{name: SQL statements that make the tampered copy}."""
    out = {"untouched (the original)": []}
    for table, columns in COLUMNS.items():
        for column in columns:
            for label, value in VALUES.items():
                out[f"{table}.{column} {label}"] = [f'UPDATE "{table}" SET "{column}" = {value} WHERE {_row(table)}']
    p, t1, t2 = _row("points"), "fid = (SELECT min(fid) FROM level_1)", _row("level_2")
    out.update({
        # the header's values, out of range with the right type
        "header crs not WKT": ["UPDATE header SET crs = 'EPSG:4326 but not WKT'"],
        "header crs empty (no CRS)": ["UPDATE header SET crs = ''"],
        "header options bad JSON": ["UPDATE header SET options = '{\"start\": '"],
        "header options a list": ["UPDATE header SET options = '[1, 2]'"],
        "header n_levels 0": ["UPDATE header SET n_levels = 0"],
        "header n_levels -1": ["UPDATE header SET n_levels = -1"],
        "header n_levels 3 (one level less)": ["UPDATE header SET n_levels = 3"],
        "header n_levels 5 (one level more)": ["UPDATE header SET n_levels = 5"],
        "header rows 1 (points beyond it)": ["UPDATE header SET rows = 1"],
        "header rows 2147483647": ["UPDATE header SET rows = 2147483647"],
        "header two rows": ["INSERT INTO header SELECT NULL, origin_x, origin_y, spacing_x, spacing_y, rows, "
                            "cols, z_min, z_max, n_levels, crs, method, options, source, band, version, tile_size "
                            "FROM header"],
        "header empty": ["DELETE FROM header"],
        "header a view over an endless recursive query": [
            "ALTER TABLE header RENAME TO old", "CREATE VIEW header AS " + _recursive("old.*", "")],
        # the counts
        "levels n_points 0 (level 2)": ["UPDATE levels SET n_points = 0 WHERE level = 2"],
        "levels n_points one less (level 2)": ["UPDATE levels SET n_points = n_points - 1 WHERE level = 2"],
        "levels n_points one more (level 2)": ["UPDATE levels SET n_points = n_points + 1 WHERE level = 2"],
        "levels n_points one less (finest)": ["UPDATE levels SET n_points = n_points - 1 WHERE level = 4"],
        "levels n_points one more (finest)": ["UPDATE levels SET n_points = n_points + 1 WHERE level = 4"],
        "levels n_triangles one less (level 2)": ["UPDATE levels SET n_triangles = n_triangles - 1 WHERE level = 2"],
        "levels n_triangles one more (level 2)": ["UPDATE levels SET n_triangles = n_triangles + 1 WHERE level = 2"],
        "levels tolerance of level 2 = level 1's": [
            "UPDATE levels SET tolerance = (SELECT tolerance FROM levels WHERE level = 1) WHERE level = 2"],
        "levels row of level 3 missing": ["DELETE FROM levels WHERE level = 3"],
        "levels level numbers swapped": ["UPDATE levels SET level = 5 - level WHERE level IN (2, 3)"],
        # the points
        "points empty": ["DELETE FROM points"],
        "points one row missing": ["DELETE FROM points WHERE " + p],
        "points one row more": ["INSERT INTO points SELECT NULL, geom, pt_id + 1, row, col, level, filled, z "
                                "FROM points WHERE fid = (SELECT max(fid) FROM points)"],
        "points a view of 3e9 rows": [
            "ALTER TABLE points RENAME TO old",
            "CREATE VIEW points AS " + _recursive("old.*", " LIMIT 3000000000")],
        "points pt_id duplicated": [f"UPDATE points SET pt_id = pt_id + 1 WHERE {p}"],
        "points row changed by one": [f"UPDATE points SET row = row + 1 WHERE {p}"],
        "points col changed by one": [f"UPDATE points SET col = col + 1 WHERE {p}"],
        "points row on another point's post": [
            f"UPDATE points SET row = (SELECT row FROM points WHERE fid = 1), col = (SELECT col FROM points "
            f"WHERE fid = 1) WHERE {p}"],
        "points level 1 of a point new in level 4": [
            "UPDATE points SET level = 1 WHERE fid = (SELECT max(fid) FROM points)"],
        "points geom truncated": [f"UPDATE points SET geom = substr(geom, 1, 20) WHERE {p}"],
        "points geom garbage of the right length": [f"UPDATE points SET geom = zeroblob(length(geom)) WHERE {p}"],
        "points geom a 2D point": [
            f"UPDATE points SET geom = CAST(substr(geom, 1, 9) || x'01000000' || substr(geom, 14, 16) AS BLOB) "
            f"WHERE {p}"],
        "points geom not finite": [f"UPDATE points SET geom = CAST(substr(geom, 1, 13) || x'000000000000f07f' || "
                                   f"substr(geom, 22) AS BLOB) WHERE {p}"],
        "points geom z changed (and z with it)": [
            f"UPDATE points SET geom = CAST(substr(geom, 1, 29) || x'0000000000408f40' AS BLOB), z = 1000.0 WHERE {p}"],
        "points geom z changed (z not)": [
            f"UPDATE points SET geom = CAST(substr(geom, 1, 29) || x'0000000000408f40' AS BLOB) WHERE {p}"],
        "points geom x moved by a post (and col not)": ["MOVE X"],
        "points geom big-endian (valid)": ["BIG ENDIAN"],
        # the references
        "level_1 v1 99999": [f"UPDATE level_1 SET v1 = 99999 WHERE {t1}"],
        "level_1 v1 0": [f"UPDATE level_1 SET v1 = 0 WHERE {t1}"],
        "level_1 v1 a point of level 2 only": [
            f"UPDATE level_1 SET v1 = (SELECT n_points + 1 FROM levels WHERE level = 1) WHERE {t1}"],
        "level_1 v1 = v2": [f"UPDATE level_1 SET v1 = v2 WHERE {t1}"],
        "level_1 v1 and v2 swapped": [f"UPDATE level_1 SET v1 = v2, v2 = v1 WHERE {t1}"],
        "level_2 v1 another vertex of the level": [f"UPDATE level_2 SET v1 = 1 + (v1 % 4) WHERE {t2}"],
        "level_2 parent_id 0": [f"UPDATE level_2 SET parent_id = 0 WHERE {t2}"],
        "level_2 parent_id 99999": [f"UPDATE level_2 SET parent_id = 99999 WHERE {t2}"],
        "level_2 parent_id a triangle of level 2": [f"UPDATE level_2 SET parent_id = tri_id WHERE {t2}"],
        "level_2 parent_id a far triangle of level 1": [
            f"UPDATE level_2 SET parent_id = (SELECT min(tri_id) FROM level_1) + (parent_id + 7) % "
            f"(SELECT count(*) FROM level_1) WHERE {t2}"],
        "level_2 parent_id NULL (all rows)": ["UPDATE level_2 SET parent_id = NULL"],
        "level_2 nbr1 its own tri_id": [f"UPDATE level_2 SET nbr1 = tri_id WHERE {t2}"],
        "level_2 nbr1 99999": [f"UPDATE level_2 SET nbr1 = 99999 WHERE {t2}"],
        "level_2 nbr1 a triangle of level 1": [f"UPDATE level_2 SET nbr1 = 1 WHERE {t2}"],
        "level_2 nbr1 NULL (a border made)": [
            "UPDATE level_2 SET nbr1 = NULL WHERE fid = (SELECT fid FROM level_2 WHERE nbr1 IS NOT NULL "
            "ORDER BY fid LIMIT 1)"],
        "level_2 tri_id duplicated": [f"UPDATE level_2 SET tri_id = tri_id + 1 WHERE {t2}"],
        "level_2 split unknown": [f"UPDATE level_2 SET split = 'sideways' WHERE {t2}"],
        "level_2 one row missing": [f"DELETE FROM level_2 WHERE {t2}"],
        "level_2 empty": ["DELETE FROM level_2"],
        "level_2 a view of itself": ["ALTER TABLE level_2 RENAME TO old", "CREATE VIEW level_2 AS SELECT * FROM old"],
        "level_3 table missing": ["DROP TABLE level_3"],
        "level_3 a virtual table": ["DROP TABLE level_3", "CREATE VIRTUAL TABLE level_3 USING rtree(fid, a, b)"],
        "level_2 max_error changed (a number)": [f"UPDATE level_2 SET max_error = 1e300 WHERE {t2}"],
        "levels mean_sliver changed (a number)": ["UPDATE levels SET mean_sliver = 12345 WHERE level = 2"],
    })
    return out


def build(folder):
    """A small real hierarchy made by the core's pipeline from a crop of the sample DEM (SRTM3,
    EPSG:4326): 80 x 70 posts, 4 levels."""
    from osgeo import gdal

    from core import run

    folder = Path(folder)
    crop = str(folder / "crop.tif")
    gdal.Translate(crop, str(SAMPLE_DEM), srcWin=[60, 50, 80, 70])
    out = folder / "original.gpkg"
    run(crop, str(out), TOLERANCES)
    return out


def tamper(original, name, folder):
    """A copy of `original` with case `name` applied; its path."""
    path = Path(folder) / "tampered.gpkg"
    shutil.copyfile(original, path)
    con = sqlite3.connect(path)
    try:
        # A hostile file need not keep aht's NOT NULL constraints: dropped from the schema (the
        # rows' format is the same), so that any value can be written.
        con.execute("PRAGMA writable_schema = ON")
        con.execute("UPDATE sqlite_master SET sql = replace(sql, ' NOT NULL', '') WHERE type = 'table' AND "
                    "(name IN ('header', 'levels', 'points') OR name LIKE 'level\\_%' ESCAPE '\\')")
        con.commit()
        con.close()
        con = sqlite3.connect(path)
        # Nor its R*tree triggers, which call SpatiaLite's functions on every change of a geometry.
        for (trigger,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'trigger'").fetchall():
            con.execute(f'DROP TRIGGER "{trigger}"')
        for sql in cases()[name]:
            if sql == "MOVE X":
                _move_x(con)
            elif sql == "BIG ENDIAN":
                _big_endian(con)
            else:
                con.execute(sql)
        con.commit()
    finally:
        con.close()
    return path


def _move_x(con):
    fid, blob = con.execute("SELECT fid, geom FROM points WHERE " + _row("points")).fetchone()
    gp, spacing = _geometry(blob), _raw_grid(con)[1][0]
    x = gp[0] + spacing
    con.execute("UPDATE points SET geom = ? WHERE fid = ?", (blob[:13] + struct.pack("<d", x) + blob[21:], fid))


def _big_endian(con):
    fid, blob = con.execute("SELECT fid, geom FROM points WHERE " + _row("points")).fetchone()
    x, y, z = _geometry(blob)
    big = blob[:3] + bytes([blob[3] & ~1]) + blob[4:8][::-1] + b"\x00" + struct.pack(">Iddd", 1001, x, y, z)
    con.execute("UPDATE points SET geom = ? WHERE fid = ?", (big, fid))


# ---------------------------------------------------------------- the independent checker

def _geometry(blob):
    """x, y, z of a GeoPackage POINT Z blob, read by the specification (no envelope or any)."""
    assert isinstance(blob, bytes) and blob[:2] == b"GP" and blob[2] == 0, f"not a GeoPackage blob: {blob!r:.40}"
    flags = blob[3]
    envelope = {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}[(flags >> 1) & 7]
    at = 8 + envelope
    order = "<" if blob[at] == 1 else ">"
    kind, x, y, z = struct.unpack(order + "Iddd", blob[at + 1:at + 29])
    assert kind in (1001, 0x80000001) and len(blob) == at + 29, f"not a POINT Z: type {kind}, {len(blob)} bytes"
    assert all(map(math.isfinite, (x, y, z))), f"a point at {x}, {y}, {z}"
    return x, y, z


def _raw_grid(con):
    """(points {pt_id: (row, col, x, y, z)}, (dx, dy)) of the raw file, the points checked to sit on one
    grid: x linear in col, y in row, exactly (to rounding)."""
    points = {}
    for pt_id, row, col, blob in con.execute("SELECT pt_id, row, col, geom FROM points ORDER BY fid"):
        assert isinstance(pt_id, int) and isinstance(row, int) and isinstance(col, int), (pt_id, row, col)
        assert pt_id not in points, f"pt_id {pt_id} twice"
        points[pt_id] = (row, col) + _geometry(blob)
    P = np.array(list(points.values()), np.float64)
    spacing = []
    for axis, coord in ((1, 2), (0, 3)):  # x from col, y from row: a least-squares line, then every residual
        a = np.vstack([P[:, axis], np.ones(len(P))]).T
        (slope, intercept), *_ = np.linalg.lstsq(a, P[:, coord], rcond=None)
        assert slope != 0 and np.abs(P[:, coord] - (slope * P[:, axis] + intercept)).max() <= 1e-6 * abs(slope), \
            "the points are not on one grid"
        spacing.append(slope)
    posts = P[:, 0] * 1e9 + P[:, 1]
    assert len(np.unique(posts)) == len(P), "two points on one post"
    return points, spacing


def _raw_level(con, k, points):
    """{tri_id: (3, 3) corners x, y, z} of level k as the raw file has it, each CCW on a post."""
    triangles = {}
    for tri_id, *v in con.execute(f"SELECT tri_id, v1, v2, v3 FROM level_{k} ORDER BY fid"):
        assert tri_id not in triangles, f"level {k}: tri_id {tri_id} twice"
        assert all(i in points for i in v), f"level {k}: triangle {tri_id} on no point: {v}"
        corners = np.array([points[i][2:] for i in v])
        triangles[tri_id] = corners
    return triangles


def _area(c):
    """Signed area of triangle corners (3, >=2) x, y."""
    return 0.5 * ((c[1, 0] - c[0, 0]) * (c[2, 1] - c[0, 1]) - (c[2, 0] - c[0, 0]) * (c[1, 1] - c[0, 1]))


def check_tiling(triangles, reference_area, what):
    """The triangles (x, y corners) are counter-clockwise, do not overlap and cover reference_area."""
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    areas = np.array([_area(c) for c in triangles])
    assert (areas > 0).all(), f"{what}: {int((areas <= 0).sum())} flat or clockwise triangles"
    union = unary_union([Polygon(c[:, :2]) for c in triangles]).area
    assert abs(union - areas.sum()) <= 1e-9 * union, f"{what}: triangles overlap ({areas.sum()} > {union})"
    assert abs(union - reference_area) <= 1e-9 * reference_area, \
        f"{what}: covers {union}, the original level covers {reference_area}"


def level_area(path, k):
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        points, _ = _raw_grid(con)
        return float(sum(_area(c) for c in _raw_level(con, k, points).values()))
    finally:
        con.close()


def check_extract(tampered, output, reference_area):
    """A TIN by area, written by extract: every triangle the file's own, as the file has it, the
    whole a tiling of the original's area."""
    from osgeo import ogr

    con = sqlite3.connect(f"file:{tampered}?mode=ro", uri=True)
    try:
        points, _ = _raw_grid(con)
        levels = {k: _raw_level(con, k, points) for k in range(1, 5)}
    finally:
        con.close()
    ds = ogr.Open(str(output))
    layer = ds.GetLayer(0)
    got = []
    for f in layer:
        tri_id, k = f["tri_id"], f["level"]
        assert tri_id in levels.get(k, {}), f"extract: triangle {tri_id} of level {k} is not in the file"
        ring = np.array(f.GetGeometryRef().GetGeometryRef(0).GetPoints())
        assert len(ring) == 4 and (ring[0] == ring[3]).all()
        assert (ring[:3] == levels[k][tri_id]).all(), f"extract: triangle {tri_id} is not as the file has it"
        got.append(ring[:3])
    assert got, "extract: no triangle"
    check_tiling(got, reference_area, "extract")


def check_sample(tampered, output, level):
    """Each sampled point: its tri_id a triangle of `level` that holds it, z_tin the plane's there;
    a point without one lies outside every triangle of the level."""
    from osgeo import ogr
    from shapely.geometry import Point, Polygon
    from shapely.ops import unary_union

    con = sqlite3.connect(f"file:{tampered}?mode=ro", uri=True)
    try:
        points, _ = _raw_grid(con)
        triangles = _raw_level(con, level, points)
    finally:
        con.close()
    cover = unary_union([Polygon(c[:, :2]) for c in triangles.values()])
    ds = ogr.Open(str(output))
    n = 0
    for f in ds.GetLayer(0):
        x, y = f.GetGeometryRef().GetX(), f.GetGeometryRef().GetY()
        if f["tri_id"] is None:
            assert cover.distance(Point(x, y)) > 0, f"sample: the point at {x}, {y} is in the TIN but got NULL"
            continue
        c = triangles.get(f["tri_id"])
        assert c is not None, f"sample: tri_id {f['tri_id']} is not of level {level}"
        w = np.array([_area(np.array([c[(e + 1) % 3], c[(e + 2) % 3], [x, y, 0]])) for e in range(3)])
        assert (w >= -1e-9 * abs(_area(c))).all(), f"sample: triangle {f['tri_id']} does not hold {x}, {y}"
        z = float(w @ c[:, 2] / w.sum())
        assert abs(f["z_tin"] - z) <= 1e-6 * max(1.0, abs(z)), f"sample: z_tin {f['z_tin']}, the plane {z}"
        n += 1
    assert n, "sample: no point found"


def read_obj_strictly(path):
    """(vertices, faces 1-based) of an OBJ file whose every line is a comment, an object name, a vertex
    of three numbers or a triangle of three vertex numbers that exist."""
    vertices, faces = [], []
    with open(path, "rb") as f:
        for number, raw in enumerate(f, 1):
            line = raw.decode("ascii")
            assert line.endswith("\n") and "\r" not in line, f"line {number}: {line!r}"
            card, *rest = line.split()
            if card == "#":
                continue
            if card == "o":
                assert len(rest) == 1 and number <= 2, f"line {number}: {line!r}"
            elif card == "v":
                assert len(rest) == 3 and not faces, f"line {number}: {line!r}"
                vertices.append([float(v) for v in rest])
            elif card == "f":
                assert len(rest) == 3, f"line {number}: {line!r}"
                faces.append([int(v) for v in rest])
            else:
                raise AssertionError(f"line {number}: {line!r}")
    faces = np.array(faces, np.int64).reshape(-1, 3)
    assert len(faces) and faces.min() >= 1 and faces.max() <= len(vertices), "a face on no vertex"
    return np.array(vertices), faces


def check_export(tampered, output, level):
    """The OBJ of `level`: exactly the level's points 1 .. n_points, in order, and its triangles."""
    con = sqlite3.connect(f"file:{tampered}?mode=ro", uri=True)
    try:
        points, _ = _raw_grid(con)
        (n_points,), = con.execute("SELECT n_points FROM levels WHERE level = ?", (level,)).fetchall()
        faces = con.execute(f"SELECT v1, v2, v3 FROM level_{level} ORDER BY fid").fetchall()
    finally:
        con.close()
    vertices, got = read_obj_strictly(output)
    assert len(vertices) == n_points == len({v for face in faces for v in face}), \
        f"export: {len(vertices)} vertices, the level has {n_points}"
    assert (vertices == np.array([points[i][2:] for i in range(1, n_points + 1)])).all(), "export: vertices"
    assert got.tolist() == [list(face) for face in faces], "export: faces"


def read_terrain_tile_strictly(data, rect):
    """(lon, lat, height, (n, 3) triangles) of a gzipped quantized-mesh-1.0 tile, read by the
    specification: every index a vertex, the edge lists and extensions where they belong, nothing after."""
    import gzip

    data = gzip.decompress(data)
    lo_h, hi_h = struct.unpack_from("<2f", data, 24)
    n, = struct.unpack_from("<I", data, 88)
    at, size = 92 + 6 * n, 4 if n > 65536 else 2
    q = [np.cumsum([(c >> 1) ^ -(c & 1) for c in struct.unpack_from(f"<{n}H", data, 92 + 2 * n * k)])
         for k in range(3)]
    assert all(((v >= 0) & (v <= 32767)).all() for v in q), "terrain: u, v or height outside 0..32767"
    at += (-at) % size
    count, = struct.unpack_from("<I", data, at)
    codes, highest, indices = struct.unpack_from(f"<{3 * count}{'I' if size == 4 else 'H'}", data, at + 4), 0, []
    for code in codes:
        assert code <= highest, "terrain: a high-water-mark code past the highest vertex"
        indices.append(highest - code)
        highest += code == 0
    assert highest == n, f"terrain: {highest} vertices used of {n}"
    at += 4 + 3 * count * size
    for _ in range(4):  # the west, south, east and north edge lists
        edge, = struct.unpack_from("<I", data, at)
        assert all(i < n for i in struct.unpack_from(f"<{edge}{'I' if size == 4 else 'H'}", data, at + 4))
        at += 4 + edge * size
    while at < len(data):
        ident, length = struct.unpack_from("<BI", data, at)
        assert ident in (1, 4) and at + 5 + length <= len(data), f"terrain: extension {ident} of {length} bytes"
        at += 5 + length
    w, s, e, n_ = rect
    u, v, h = (np.array(a, np.float64) / 32767 for a in q)
    return w + u * (e - w), s + v * (n_ - s), lo_h + h * (hi_h - lo_h), np.array(indices, np.int64).reshape(-1, 3)


def check_terrain(tampered, output):
    """The pyramid: layer.json lists exactly the tiles written, each tile reads by the specification,
    its heights those of the file's points, and the finest zoom's tiles cover the finest level's area as
    the file has it (its points' geometries, its corners)."""
    import json

    con = sqlite3.connect(f"file:{tampered}?mode=ro", uri=True)
    try:
        points = {fid: _geometry(blob) for fid, blob in con.execute("SELECT fid, geom FROM points")}
        finest, = con.execute("SELECT max(level) FROM levels").fetchone()
        corners = con.execute(f"SELECT v1, v2, v3 FROM level_{finest}").fetchall()
    finally:
        con.close()
    z = np.array([p[2] for p in points.values()])
    area = sum(abs(_area(np.array([points[v][:2] for v in c]))) for c in corners)
    layer = json.loads((Path(output) / "layer.json").read_text())
    files = {tuple(int(p) for p in f.relative_to(output).with_suffix("").parts)
             for f in Path(output).glob("*/*/*.terrain")}
    listed = {(zoom, x, y) for zoom, ranges in enumerate(layer["available"]) for r in ranges
              for x in range(r["startX"], r["endX"] + 1) for y in range(r["startY"], r["endY"] + 1)}
    assert listed == files, f"terrain: layer.json lists {len(listed)} tiles, {len(files)} written"
    covered = 0.0
    for zoom, x, y in sorted(files):
        d = 180.0 / 2 ** zoom
        lon, lat, h, tri = read_terrain_tile_strictly((Path(output) / str(zoom) / str(x) / f"{y}.terrain")
                                                      .read_bytes(), (-180 + x * d, -90 + y * d, -180 + (x + 1) * d,
                                                                      -90 + (y + 1) * d))
        assert not len(h) or z.min() - 1e-3 <= h.min() and h.max() <= z.max() + 1e-3, \
            f"terrain: heights {h.min()}..{h.max()} in tile {zoom}/{x}/{y}, the points' {z.min()}..{z.max()}"
        if zoom == layer["maxzoom"]:
            covered += sum(abs(_area(np.column_stack([lon[t], lat[t]]))) for t in tri)
    # The 16-bit grid moves the sample's cover by 3e-6 of it; its smallest triangle is 9e-5 of it.
    assert abs(covered - area) <= 2e-5 * area, f"terrain: the finest zoom covers {covered}, the finest level {area}"


# ---------------------------------------------------------------- a case, run

def sample_points(original, path):
    """Points where the sample is asked for: on vertices, inside triangles and outside the DEM, in
    the hierarchy's CRS, written with OGR."""
    from osgeo import ogr, osr

    con = sqlite3.connect(f"file:{original}?mode=ro", uri=True)
    try:
        xy = [_geometry(b)[:2] for (b,) in con.execute("SELECT geom FROM points ORDER BY fid LIMIT 40")]
        wkt = con.execute("SELECT crs FROM header").fetchone()[0]
    finally:
        con.close()
    xy = np.array(xy)
    centre = xy.mean(axis=0)
    xy = np.vstack([xy, 0.6 * xy[:20] + 0.4 * centre, [[centre[0] + 10, centre[1]]]])
    srs = osr.SpatialReference()
    srs.ImportFromWkt(wkt)
    ds = ogr.GetDriverByName("GPKG").CreateDataSource(str(path))
    layer = ds.CreateLayer("asked", srs, ogr.wkbPoint)
    for x, y in xy:
        feature = ogr.Feature(layer.GetLayerDefn())
        feature.SetGeometry(ogr.CreateGeometryFromWkt(f"POINT ({x!r} {y!r})"))
        layer.CreateFeature(feature)
    ds = None
    return path


def area_of_interest(original):
    """A polygon around the middle of the DEM, as GeoJSON, for an extract by area."""
    con = sqlite3.connect(f"file:{original}?mode=ro", uri=True)
    try:
        xy = np.array([_geometry(b)[:2] for (b,) in con.execute("SELECT geom FROM points")])
    finally:
        con.close()
    (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
    a, b, c, d = x0 + 0.3 * (x1 - x0), x0 + 0.6 * (x1 - x0), y0 + 0.3 * (y1 - y0), y0 + 0.6 * (y1 - y0)
    return ('{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"tol": 10}, '
            f'"geometry": {{"type": "Polygon", "coordinates": [[[{a}, {c}], [{b}, {c}], [{b}, {d}], [{a}, {d}], '
            f'[{a}, {c}]]]}}}}]}}')


TOOLS = ("extract", "sample", "export")


def run_case(original, name, folder, asked, areas, reference_area):
    """{tool: (outcome, detail)} of the case: ("refused", the one-line message) or ("accepted",
    "checked"); AssertionError when an accepted output fails the checker, anything else raised as it
    came (a crash)."""
    from core import InputError
    from core.tools.commands import run

    folder = Path(folder)
    tampered = tamper(original, name, folder)
    outputs = {"extract": folder / "tin.gpkg", "sample": folder / "sampled.gpkg", "export": folder / "mesh.obj"}
    argv = {"extract": ["extract", str(tampered), str(outputs["extract"]), "--areas", str(areas),
                        "--tolerance-field", "tol"],
            "sample": ["sample", str(tampered), str(asked), str(outputs["sample"])],
            "export": ["export", str(tampered), str(outputs["export"]), "--level", str(EXPORT_LEVEL)]}
    results = {}
    for tool in TOOLS:
        if outputs[tool].exists():
            outputs[tool].unlink()
        try:
            run(argv[tool])
        except InputError as e:
            message = str(e)
            assert "\n" not in message and "unexpected" not in message, message
            assert not outputs[tool].exists(), f"{tool} refused and wrote {outputs[tool]}"
            results[tool] = ("refused", message.replace(f"{tampered}: ", ""))
            continue
        {"extract": lambda: check_extract(tampered, outputs["extract"], reference_area),
         "sample": lambda: check_sample(tampered, outputs["sample"], 4),
         "export": lambda: check_export(tampered, outputs["export"], EXPORT_LEVEL)}[tool]()
        results[tool] = ("accepted", "checked")
    return results


def table(rows):
    """Markdown: one line per case, one outcome for the three tools when they agree; the values of one
    column that had the same outcome on one line ("header.z_min NULL, text, ...")."""
    lines, merged = ["| case | extract, sample, export |", "|---|---|"], []
    for name, results in rows:
        cells = [("accepted, checked" if outcome == "accepted" else f"{outcome}: {detail}").replace("|", "\\|")
                 for outcome, detail in (results[tool] for tool in TOOLS)]
        shown = cells[0] if len(set(cells)) == 1 else "; ".join(f"{tool}: {c}" for tool, c in zip(TOOLS, cells))
        column, _, value = name.rpartition(" ")
        if merged and value in VALUES and merged[-1][0] == column and merged[-1][2] == shown:
            merged[-1][1].append(value)
        else:
            merged.append((column, [value], shown) if value in VALUES else (name, [], shown))
    lines += [f"| {' '.join([name, ', '.join(values)]).strip()} | {shown} |" for name, values, shown in merged]
    return "\n".join(lines)


def main():
    import tempfile

    sys.path[:0] = [str(REPO), str(REPO / "tests")]
    with tempfile.TemporaryDirectory() as work:
        original = build(work)
        asked = sample_points(original, Path(work) / "asked.gpkg")
        areas = Path(work) / "areas.geojson"
        areas.write_text(area_of_interest(original))
        reference = level_area(original, 4)
        rows = []
        for name in cases():
            if sys.argv[1:] and not any(word in name for word in sys.argv[1:]):
                continue
            case = Path(work) / "case"
            case.mkdir()
            try:
                rows.append((name, run_case(original, name, case, asked, areas, reference)))
            except Exception as e:  # a crash or a failed check: in the table, for all to see
                rows.append((name, {tool: ("FAILED", f"{type(e).__name__}: {e}") for tool in TOOLS}))
            shutil.rmtree(case)
    refused = sum(r[t][0] == "refused" for _, r in rows for t in TOOLS)
    print(f"{len(rows)} cases, {3 * len(rows)} runs: {refused} refused, {3 * len(rows) - refused} accepted and "
          "checked\n")
    print(table(rows))


if __name__ == "__main__":
    os.environ.setdefault("GDAL_PAM_ENABLED", "NO")
    main()
