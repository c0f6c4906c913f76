# SPDX-License-Identifier: GPL-2.0-or-later
"""The Cesium terrain pyramid, decoded by software no one here wrote: PyPI's quantized-mesh-tile.

It is pure Python and pins nothing (numpy, shapely and future, which Debian has), so it is installed
with pip (--target, no dependencies) into the user's cache, ~/.cache/aht (outside the repository,
where `make lint` would read it), not into a virtual environment. It knows
the normals extension but not the metadata one, and wants the file to end after the extensions it
knows: the metadata extension is cut off by this file's own reading of the layout first, and checked
here. Its 32-bit branch is broken (it switches at 65,636 vertices, not 65,536, and reads the edge lists
with the triangle index table), so the 32-bit layout is checked here alone, on a synthetic mesh.
"""
import gzip
import importlib
import io
import json
import math
import os
import sqlite3
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from osgeo import gdal

from core import InputError
from core.tools import terrain
from core.tools.stored import open_hierarchy

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "resources" / "mount_washington_srtm3.tif"
TOLERANCES = (80.0, 40.0, 20.0, 10.0)
QMT = "quantized-mesh-tile==0.6.1"


@pytest.fixture(scope="module")
def qmt():
    """quantized_mesh_tile.terrain, installed from PyPI into the user's cache the first time."""
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    target = os.path.join(cache, "aht", "quantized-mesh-tile-0.6.1")
    if not os.path.isdir(os.path.join(target, "quantized_mesh_tile")):
        done = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", target,
                               "--disable-pip-version-check", QMT], capture_output=True, text=True, timeout=300)
        if done.returncode:
            if any(word in done.stderr for word in ("NewConnectionError", "Temporary failure in name resolution",
                                                    "Network is unreachable", "Max retries exceeded")):
                pytest.skip(f"PyPI is unreachable, so {QMT} cannot be installed: {done.stderr.strip()[-300:]}")
            raise AssertionError(f"pip install {QMT} failed: {done.stderr}")
    sys.path.insert(0, target)
    try:
        return importlib.import_module("quantized_mesh_tile.terrain")
    finally:
        sys.path.remove(target)


@pytest.fixture(scope="module")
def hierarchy(tmp_path_factory):
    path = tmp_path_factory.mktemp("terrain") / "mw.gpkg"
    subprocess.run([sys.executable, "-m", "core", str(SAMPLE), str(path), "--tolerances",
                    ",".join(f"{t:g}" for t in TOLERANCES), "--quiet"], check=True, cwd=ROOT, capture_output=True)
    return path


@pytest.fixture(scope="module")
def pyramid(hierarchy, tmp_path_factory):
    out = tmp_path_factory.mktemp("pyramid") / "tiles"
    figures = terrain.write_terrain(hierarchy, out, workers=1)
    return out, figures


def split(data):
    """(the tile up to and with the normals extension, {extension id: payload}) by the specification's layout."""
    n = struct.unpack_from("<I", data, 88)[0]
    at = 92 + 6 * n
    wide = n > 65536
    size = 4 if wide else 2
    if wide and at % 4:
        at += 4 - at % 4
    triangles = struct.unpack_from("<I", data, at)[0]
    at += 4 + 3 * triangles * size
    for _ in range(4):
        count = struct.unpack_from("<I", data, at)[0]
        at += 4 + count * size
    extensions, core_end = {}, None
    while at < len(data):
        ident, length = struct.unpack_from("<BI", data, at)
        extensions[ident] = data[at + 5:at + 5 + length]
        at += 5 + length
        if ident == 1:
            core_end = at
    assert at == len(data)
    return data[:core_end], extensions


def tiles_on_disk(out):
    return {(int(p.parts[-3]), int(p.parts[-2]), int(p.stem)) for p in Path(out).glob("*/*/*.terrain")}


def vertex_count(out, tile):
    z, x, y = tile
    return struct.unpack_from("<I", gzip.decompress((Path(out) / str(z) / str(x) / f"{y}.terrain").read_bytes()), 88)[0]


def tiles_with_data(out):
    """The tiles on disk but the empty roots (checked on their own)."""
    return {tile for tile in tiles_on_disk(out) if vertex_count(out, tile)}


def expand(ranges):
    return {(x, y) for r in ranges
            for x in range(r["startX"], r["endX"] + 1) for y in range(r["startY"], r["endY"] + 1)}


def decode(qmt, out, tile):
    z, x, y = tile
    data = gzip.decompress((Path(out) / str(z) / str(x) / f"{y}.terrain").read_bytes())
    head, extensions = split(data)
    w, s, e, n = terrain.tile_rectangle(z, x, y)
    t = qmt.TerrainTile(west=w, south=s, east=e, north=n)
    t.fromBytesIO(io.BytesIO(head), hasLighting=True)
    lon, lat, h = (np.array(a) for a in zip(*t.getVerticesCoordinates()))
    return t, lon, lat, h, json.loads(extensions[4][4:].decode("utf-8"))


@pytest.fixture(scope="module")
def decoded(qmt, pyramid):
    out, _ = pyramid
    return {tile: decode(qmt, out, tile) for tile in sorted(tiles_with_data(out))}


def test_level_zero_error_is_cesiums_and_zooms_take_the_coarsest_level_that_fits():
    # CesiumJS: 6378137 * 2 pi * 0.25 / (65 * 2).
    assert terrain.LEVEL_ZERO_ERROR == pytest.approx(77067.34, abs=0.01)
    assert terrain.zoom_levels(TOLERANCES) == [1] * 10 + [2, 3, 4]  # zoom 9: 150 m; 10: 75; 11: 38; 12: 19
    assert terrain.zoom_levels([1e3, 500]) == [1] * 7 + [2]  # zoom 6: 1204 m; 7: 602 m
    assert terrain.zoom_levels([5e5, 1e3]) == [2]  # a level coarser than zoom 0 needs is never used
    with pytest.raises(InputError, match="expected positive error bounds"):
        terrain.zoom_levels([10.0, 0.0])
    with pytest.raises(InputError, match="expected a finest bound"):
        terrain.zoom_levels([1e-3, 1e-4])  # level 1 would take zooms past 24


def test_high_water_mark_needs_first_use_order():
    assert terrain.high_water_mark([0, 1, 2, 0, 2, 3]).tolist() == [0, 0, 0, 3, 1, 0]
    with pytest.raises(ValueError, match="order of first use"):
        terrain.high_water_mark([1, 0, 2])


def test_layer_json_names_exactly_the_files_written(pyramid):
    out, figures = pyramid
    layer = json.loads((out / "layer.json").read_text())
    assert layer["format"] == "quantized-mesh-1.0" and layer["scheme"] == "tms"
    assert layer["projection"] == "EPSG:4326" and layer["tiles"] == ["{z}/{x}/{y}.terrain?v={version}"]
    assert layer["extensions"] == ["octvertexnormals", "metadata"]
    assert "vertical datum" in layer["description"]
    assert layer["minzoom"] == 0 and layer["maxzoom"] == 12 == len(layer["available"]) - 1
    on_disk = tiles_on_disk(out)
    for z, ranges in enumerate(layer["available"]):
        assert expand(ranges) == {(x, y) for (zz, x, y) in on_disk if zz == z}
    assert figures["tiles"] == [sum(1 for t in on_disk if t[0] == z) for z in range(13)]
    assert figures["tiles"][0] == 2 and figures["tiles"][12] == 25  # the east root is empty (below)
    # A client walks down from the roots: every tile's parent is there (the levels are nested).
    assert all((z - 1, x // 2, y // 2) in on_disk for (z, x, y) in on_disk if z > 0)


def test_every_tile_decodes_within_its_bounds_with_its_edge_lists_and_metadata(pyramid, decoded):
    out, _ = pyramid
    on_disk = tiles_on_disk(out)
    spacing = gdal.Open(str(SAMPLE)).GetGeoTransform()[1]
    flipped = total = 0
    for (z, x, y), (t, lon, lat, h, metadata) in decoded.items():
        w, s, e, n = terrain.tile_rectangle(z, x, y)
        u, v = np.array(t.u), np.array(t.v)
        assert ((w <= lon) & (lon <= e) & (s <= lat) & (lat <= n)).all()
        assert t.header["minimumHeight"] <= h.min() and h.max() <= t.header["maximumHeight"]
        assert np.array(t.h).min() == 0 and np.array(t.h).max() == terrain.QUANTUM
        tri = np.array(t.indices).reshape(-1, 3)
        assert len(tri) and tri.max() == len(u) - 1 and set(tri.ravel().tolist()) == set(range(len(u)))
        du1, dv1 = u[tri[:, 1]] - u[tri[:, 0]], v[tri[:, 1]] - v[tri[:, 0]]
        du2, dv2 = u[tri[:, 2]] - u[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]]
        area = du1 * dv2 - du2 * dv1
        if (e - w) / terrain.QUANTUM <= 2 * spacing:
            assert (area >= 0).all()  # counter-clockwise (a few collapse to nothing at 16 bits)
        else:  # zooms 0 and 1: steps of 610 m and 305 m over posts 90 m apart turn a few over
            flipped, total = flipped + int((area < 0).sum()), total + len(area)
        for listed, on_edge, along in ((t.westI, u == 0, v), (t.southI, v == 0, u),
                                       (t.eastI, u == terrain.QUANTUM, v), (t.northI, v == terrain.QUANTUM, u)):
            assert sorted(listed) == np.flatnonzero(on_edge).tolist()
            assert (np.diff(along[list(listed)]) >= 0).all()  # along the edge: south to north, west to east
        # The bounding sphere holds every vertex (up to the quantisation).
        centre = np.array([t.header[f"boundingSphereCenter{c}"] for c in "XYZ"])
        points = terrain.ecef(lon, lat, h)
        reach = np.linalg.norm(points - centre, axis=1).max()
        quantum = (e - w) / terrain.QUANTUM * math.pi / 180 * terrain.WGS84_A
        assert reach <= t.header["boundingSphereRadius"] + 2 * quantum + (h.max() - h.min()) / terrain.QUANTUM
        # Normals: unit vectors pointing away from the Earth, one per vertex.
        normals = np.array(t.vLight)
        assert normals.shape == (len(u), 3)
        up = points / np.linalg.norm(points, axis=1, keepdims=True)
        assert ((normals * up).sum(axis=1) > 0.3).all()
        # The metadata extension names the children that were written.
        children = {(cx, cy) for cy in (2 * y, 2 * y + 1) for cx in (2 * x, 2 * x + 1) if (z + 1, cx, cy) in on_disk}
        assert expand(metadata["available"][0] if metadata["available"] else []) == children
        assert len(metadata["available"]) == (1 if children else 0)
    assert total == 2 * 683 and flipped <= 0.01 * total


def test_a_root_without_data_is_written_empty(pyramid):
    """CesiumJS asks for both roots once layer.json has metadataAvailability (tests/core/test_viewer.py sees
    it decode this one): the east root, with no data here, is a tile of no vertices and no triangles, its
    bounding sphere and horizon point on the ellipsoid at its centre, listed in layer.json (above)."""
    out, figures = pyramid
    assert figures["empty"] == [(0, 1, 0)] and (0, 1, 0) not in tiles_with_data(out)
    data = gzip.decompress((Path(out) / "0" / "1" / "0.terrain").read_bytes())
    header = struct.unpack_from("<3d2f4d3d", data, 0)
    assert header == pytest.approx((0, terrain.WGS84_A, 0, 0, 0, 0, terrain.WGS84_A, 0, 0, 0, 1, 0), abs=1e-6)
    assert struct.unpack_from("<6I", data, 88) == (0, 0, 0, 0, 0, 0)  # vertices, triangles, 4 edge lists
    head, extensions = split(data)
    assert len(head) == 88 + 24 + 5 and extensions[1] == b""
    assert json.loads(extensions[4][4:].decode("utf-8")) == {"available": []}
    assert json.loads((out / "layer.json").read_text())["metadataAvailability"] == 1


def shared_edges(decoded):
    """How many pairs of neighbouring tiles there are; each pair's common border holds the same vertices,
    in the same order, at the same heights up to the coarser tile's height step."""
    pairs = 0
    for (z, x, y), (t, lon, lat, h, _) in decoded.items():
        step = (t.header["maximumHeight"] - t.header["minimumHeight"]) / terrain.QUANTUM
        for other, mine, theirs, key in (((z, x + 1, y), "eastI", "westI", "v"),
                                         ((z, x, y + 1), "northI", "southI", "u")):
            if other not in decoded:
                continue
            o, olon, olat, oh, _ = decoded[other]
            ostep = (o.header["maximumHeight"] - o.header["minimumHeight"]) / terrain.QUANTUM
            a, b = list(getattr(t, mine)), list(getattr(o, theirs))
            assert len(a) == len(b) > 1, (z, x, y, mine)
            assert [getattr(t, key)[i] for i in a] == [getattr(o, key)[i] for i in b]  # same places, same order
            assert np.abs(h[a] - oh[b]).max() <= max(step, ostep)
            pairs += 1
    return pairs


def test_neighbouring_tiles_share_their_edge_vertices(decoded):
    assert shared_edges(decoded) >= 60


def test_every_valid_post_is_within_its_levels_bound(pyramid, decoded, hierarchy):
    """Inside every tile of the zooms whose 16-bit grid is finer than a tenth of the posts' spacing
    (zooms 7-12 here: 1 m at zoom 7; zoom 0's is 610 m, coarser than the DEM's 30 posts across,
    where no format of 32,767 steps can hold a 10 m bound), each valid post is within its zoom's
    level's bound, plus one height step of the tile and what moving the point by one step of u and
    of v changes on the decoded triangle."""
    import matplotlib.tri as mtri

    _, figures = pyramid
    ds = gdal.Open(str(SAMPLE))
    dem = ds.GetRasterBand(1).ReadAsArray().astype(np.float64)
    nodata = ds.GetRasterBand(1).GetNoDataValue()
    gt = ds.GetGeoTransform()
    rows, cols = np.mgrid[0:dem.shape[0], 0:dem.shape[1]]
    post_lon, post_lat = gt[0] + (cols + 0.5) * gt[1], gt[3] + (rows + 0.5) * gt[5]
    valid = np.isfinite(dem) if nodata is None else (dem != nodata) & np.isfinite(dem)
    bounds = [terrain.level_bound(lv) for lv in open_hierarchy(hierarchy).hierarchy.levels]
    spacing = gt[1]
    checked, worst = 0, {}
    for (z, x, y), (t, lon, lat, h, _) in decoded.items():
        w, s, e, n = terrain.tile_rectangle(z, x, y)
        q = (e - w) / terrain.QUANTUM
        if q > spacing / 10:
            continue
        inside = valid & (post_lon >= w) & (post_lon <= e) & (post_lat >= s) & (post_lat <= n)
        px, py, pz = post_lon[inside], post_lat[inside], dem[inside]
        mesh = mtri.Triangulation(lon, lat, np.array(t.indices).reshape(-1, 3))
        found = mesh.get_trifinder()(px, py)
        # Posts on the DEM's outer border may fall a quantum outside the decoded mesh; no other may.
        rim = ((px - post_lon.min() < 2 * q) | (post_lon.max() - px < 2 * q)
               | (py - post_lat.min() < 2 * q) | (post_lat.max() - py < 2 * q))
        assert (found >= 0)[~rim].all()
        px, py, pz, found = px[found >= 0], py[found >= 0], pz[found >= 0], found[found >= 0]
        tri = np.array(t.indices).reshape(-1, 3)[found]
        x0, y0, h0 = lon[tri[:, 0]], lat[tri[:, 0]], h[tri[:, 0]]
        ax, ay, ah = lon[tri[:, 1]] - x0, lat[tri[:, 1]] - y0, h[tri[:, 1]] - h0
        bx, by, bh = lon[tri[:, 2]] - x0, lat[tri[:, 2]] - y0, h[tri[:, 2]] - h0
        det = ax * by - bx * ay
        ok = det != 0
        gx = np.where(ok, (ah * by - bh * ay) / np.where(ok, det, 1), 0)  # the triangle's slope, m per degree
        gy = np.where(ok, (ax * bh - bx * ah) / np.where(ok, det, 1), 0)
        tin = h0 + gx * (px - x0) + gy * (py - y0)
        step = (t.header["maximumHeight"] - t.header["minimumHeight"]) / terrain.QUANTUM
        allowed = bounds[figures["zooms"][z] - 1] + step + (np.abs(gx) + np.abs(gy)) * q
        error = np.abs(tin - pz)
        assert (error[ok] <= allowed[ok]).all(), (z, x, y, float((error - allowed)[ok].max()))
        worst[z] = max(worst.get(z, 0.0), float(error[ok].max()) if ok.any() else 0.0)
        checked += int(ok.sum())
    assert sorted(worst) == list(range(7, 13))
    assert checked > 6 * 190 * 190  # every zoom covers about the whole DEM
    for z in range(10, 13):  # the levels made for these zooms are used to the full
        assert worst[z] > 0.5 * bounds[figures["zooms"][z] - 1]


def test_one_and_two_workers_write_the_same_bytes(hierarchy, pyramid, tmp_path):
    out, _ = pyramid
    two = tmp_path / "two"
    terrain.write_terrain(hierarchy, two, workers=2)
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file())
    assert len(files) == 54  # 53 tiles (the empty east root among them) and layer.json
    for name in files:
        assert (out / name).read_bytes() == (two / name).read_bytes(), name


def test_a_dask_cluster_writes_the_same_bytes_as_one_worker(hierarchy, pyramid, tmp_path):
    """The blocks made on a LocalCluster's worker processes, through write_terrain and through the command
    line's --scheduler: every file the same bytes as one worker's."""
    distributed = pytest.importorskip("distributed")
    out, _ = pyramid
    on_api, on_cli = tmp_path / "cluster", tmp_path / "cluster-cli"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None,
                                  processes=True) as local:
        figures = terrain.write_terrain(hierarchy, on_api, scheduler=local.scheduler_address)
        done = subprocess.run([sys.executable, "-m", "core", "terrain", str(hierarchy), str(on_cli), "--scheduler",
                               local.scheduler_address], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"on the Dask scheduler {local.scheduler_address}" in done.stdout and "53 tiles" in done.stdout
    assert sum(figures["tiles"]) == 53
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert len(files) == 54  # 53 tiles (the empty east root among them) and layer.json
    for folder in (on_api, on_cli):
        assert files == sorted(p.relative_to(folder) for p in folder.rglob("*") if p.is_file())
        for name in files:
            assert (out / name).read_bytes() == (folder / name).read_bytes(), (folder, name)


def test_a_scheduler_that_is_no_address_is_refused_before_any_output(hierarchy, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "never"
    with pytest.raises(InputError, match="expected the address of a running dask.distributed scheduler"):
        terrain.write_terrain(hierarchy, out, scheduler="tcp://no such host:8786")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_32_bit_indices_past_64_ki_vertices():
    side = 300  # 90,000 vertices
    r, c = np.mgrid[0:side, 0:side]
    lon, lat = -72 + c.ravel() / (side - 1) * 0.5, 44 + r.ravel() / (side - 1) * 0.5
    z = np.hypot(r, c).ravel()
    a = (r[:-1, :-1] * side + c[:-1, :-1]).ravel()
    tri = np.concatenate([np.stack([a, a + 1, a + side + 1], 1), np.stack([a, a + side + 1, a + side], 1)])
    order, first = np.unique(tri.ravel(), return_index=True)
    renumber = np.empty(len(lon), np.int64)
    renumber[order[np.argsort(first)]] = np.arange(len(order))
    ids = order[np.argsort(first)]
    rect = (-72.0, 44.0, -71.5, 44.5)
    data = terrain.encode_tile(rect, lon[ids], lat[ids], z[ids], np.tile([0.0, 0.0, 1.0], (len(ids), 1)),
                               renumber[tri], {"available": []})
    n = struct.unpack_from("<I", data, 88)[0]
    assert n == side * side
    at = 92 + 6 * n
    at += (4 - at % 4) % 4  # 32-bit indices start on a multiple of 4
    count = struct.unpack_from("<I", data, at)[0]
    codes = np.frombuffer(data, "<u4", 3 * count, at + 4)
    highest, decoded_ids = 0, []
    for code in codes.tolist():
        decoded_ids.append(highest - code)
        highest += code == 0
    assert decoded_ids == renumber[tri].ravel().tolist()
    at += 4 + 12 * count
    west = struct.unpack_from("<I", data, at)[0]
    assert west == side
    assert set(np.frombuffer(data, "<u4", west, at + 4).tolist()) == set(renumber[::side][:side].tolist())
    head, extensions = split(data)
    assert json.loads(extensions[4][4:]) == {"available": []} and len(extensions[1]) == 2 * n


def test_the_horizon_occlusion_point_is_quantized_mesh_tiles_own(qmt, decoded):
    """Its horizon_occlusion_point.fromPoints, on the decoded vertices and our sphere's centre (it
    leaves the centre's direction unnormalised, CesiumJS normalises it: they differ by about 1e-6)."""
    hop = importlib.import_module("quantized_mesh_tile.horizon_occlusion_point")
    for (z, x, y), (t, lon, lat, h, _) in decoded.items():
        centre = [t.header[f"boundingSphereCenter{c}"] for c in "XYZ"]
        ours = np.array([t.header[f"horizonOcclusionPoint{c}"] for c in "XYZ"])
        theirs = np.array(hop.fromPoints(terrain.ecef(lon, lat, h).tolist(), type("S", (), {"center": centre})))
        assert np.linalg.norm(ours - theirs) <= 1e-5 * np.linalg.norm(theirs), (z, x, y)


def test_a_cancel_writes_nothing(hierarchy, tmp_path):
    from core.errors import Cancelled

    asked = []
    with pytest.raises(Cancelled):
        terrain.write_terrain(hierarchy, tmp_path / "tiles", workers=1, is_cancelled=lambda: asked.append(1) or
                              len(asked) > 30)
    assert len(asked) > 30 and os.listdir(tmp_path) == []


def test_a_folder_with_files_in_it_is_refused(hierarchy, tmp_path):
    (tmp_path / "old.terrain").write_bytes(b"")
    with pytest.raises(InputError, match="expected a new or empty folder"):
        terrain.write_terrain(hierarchy, tmp_path, workers=1)


def test_the_command_line(hierarchy, tmp_path):
    out = tmp_path / "cli"
    done = subprocess.run([sys.executable, "-m", "core", "terrain", str(hierarchy), str(out), "--workers", "2"],
                          cwd=ROOT, capture_output=True, text=True, check=True)
    assert "vertical datum" in done.stdout and "zoom 12 (level 4): 25 tiles" in done.stdout
    assert "53 tiles" in done.stdout and f"wrote {out}" in done.stdout
    assert "zoom 0 (level 1): 2 tiles (1 of them empty: CesiumJS asks for both roots)" in done.stdout
    assert len(tiles_on_disk(out)) == 53


def write_dem(path, z, geotransform, wkt, nodata=-32768):
    ds = gdal.GetDriverByName("GTiff").Create(str(path), z.shape[1], z.shape[0], 1, gdal.GDT_Int16)
    ds.SetGeoTransform(geotransform)
    ds.SetProjection(wkt)
    band = ds.GetRasterBand(1)
    band.SetNoDataValue(nodata)
    band.WriteArray(z)
    ds = None
    return path


def build(dem, gpkg):
    subprocess.run([sys.executable, "-m", "core", str(dem), str(gpkg), "--tolerances", "80,40,20,10", "--quiet"],
                   check=True, cwd=ROOT, capture_output=True)
    return gpkg


def test_nodata_gets_no_triangles_and_tiles_without_any_are_not_written(qmt, pyramid, tmp_path):
    """The DEM's east 90 columns made nodata: the hierarchy leaves out the triangles there (but for those
    bridging to its filled corners), and zoom 12's column 2475, which had 5 tiles, has none and is not
    available."""
    full, _ = pyramid
    src = gdal.Open(str(SAMPLE))
    z = src.GetRasterBand(1).ReadAsArray().astype(np.int16)
    z[:, 110:] = -32768
    gpkg = build(write_dem(tmp_path / "east.tif", z, src.GetGeoTransform(), src.GetProjection()), tmp_path / "e.gpkg")
    out = tmp_path / "tiles"
    figures = terrain.write_terrain(gpkg, out, workers=1)
    on_disk = tiles_on_disk(out)
    assert {t for t in tiles_on_disk(full) if t[:2] == (12, 2475)} == {(12, 2475, y) for y in range(3053, 3058)}
    assert not {t for t in on_disk if t[:2] == (12, 2475)} and figures["tiles"][12] == 20
    layer = json.loads((out / "layer.json").read_text())
    assert all(x < 2475 for x, _ in expand(layer["available"][12]))
    for z_, ranges in enumerate(layer["available"]):
        assert expand(ranges) == {(x, y) for (zz, x, y) in on_disk if zz == z_}
    stored = open_hierarchy(gpkg)
    decoded = {tile: decode(qmt, out, tile) for tile in sorted(tiles_with_data(out))}
    for (zoom, x, y), (t, lon, lat, h, _) in decoded.items():
        level = stored.hierarchy.levels[figures["zooms"][zoom] - 1]
        reach = stored.point_x[level.triangles].max()
        q = 180.0 / 2 ** zoom / terrain.QUANTUM
        assert lon.max() <= reach + q  # nothing east of the level's own triangles
    assert shared_edges(decoded) >= 40


def test_a_projected_hierarchy_is_transformed_to_degrees_with_seamless_tiles(qmt, tmp_path):
    """The sample warped to UTM 19N (30 m posts): its points go to EPSG:4326 through pyproj."""
    utm = tmp_path / "utm.tif"
    gdal.Warp(str(utm), str(SAMPLE), dstSRS="EPSG:32619", xRes=90, yRes=90, resampleAlg="bilinear",
              dstNodata=-32768, outputType=gdal.GDT_Int16)
    gpkg = build(utm, tmp_path / "utm.gpkg")
    out = tmp_path / "tiles"
    figures = terrain.write_terrain(gpkg, out, workers=2)
    on_disk = tiles_on_disk(out)
    assert figures["zooms"] == [1] * 10 + [2, 3, 4] and len(on_disk) == sum(figures["tiles"]) > 40
    decoded = {tile: decode(qmt, out, tile) for tile in sorted(tiles_with_data(out))}
    stored = open_hierarchy(gpkg)
    import pyproj

    lon, lat = pyproj.Transformer.from_crs("EPSG:32619", "EPSG:4326", always_xy=True).transform(
        stored.point_x, stored.point_y)
    for (zoom, x, y), (t, dlon, dlat, h, _) in decoded.items():
        q = 180.0 / 2 ** zoom / terrain.QUANTUM
        assert dlon.min() >= lon.min() - q and dlon.max() <= lon.max() + q
        assert dlat.min() >= lat.min() - q and dlat.max() <= lat.max() + q
    assert shared_edges(decoded) >= 40


def whole_level_piece(stored, level, rect):
    """What a Piece must hold, made from the whole level read by the file's full reader: the triangles
    whose boxes in degrees meet `rect`, counter-clockwise, normals summed over the whole level."""
    import pyproj

    lv = stored.hierarchy.levels[level - 1]
    source = pyproj.CRS.from_wkt(stored.crs_wkt)
    if source.equals(pyproj.CRS.from_epsg(4326), ignore_axis_order=True):
        lon, lat = stored.point_x.copy(), stored.point_y.copy()
    else:
        lon, lat = (np.asarray(v) for v in pyproj.Transformer.from_crs(source, "EPSG:4326", always_xy=True)
                    .transform(stored.point_x, stored.point_y))
    t = lv.triangles.astype(np.int64)
    nb = lv.neighbours.astype(np.int64).copy()
    tl, ta = lon[t], lat[t]
    flip = (tl[:, 1] - tl[:, 0]) * (ta[:, 2] - ta[:, 0]) - (tl[:, 2] - tl[:, 0]) * (ta[:, 1] - ta[:, 0]) < 0
    t[flip], nb[flip] = t[flip][:, [0, 2, 1]], nb[flip][:, [2, 1, 0]]
    p = terrain.ecef(lon, lat, stored.hierarchy.point_z)[t]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    vertex = np.zeros((len(lon), 3))
    for k in range(3):
        np.add.at(vertex, t[:, k], face)
    own = np.arange(len(t))[:, None]
    lo, hi = np.where(nb >= 0, np.minimum(own, nb), own), np.where(nb >= 0, np.maximum(own, nb), own)
    edge = np.where((nb >= 0)[..., None], face[lo] + face[hi], face[own])
    w, s, e, n = rect
    ids = np.flatnonzero((tl.max(1) >= w) & (tl.min(1) <= e) & (ta.max(1) >= s) & (ta.min(1) <= n))
    points, local = np.unique(t[ids], return_inverse=True)
    return {"triangles": local.reshape(-1, 3), "face": face[ids], "edge_normal": edge[ids],
            "vertex_normal": vertex[points], "lonlatz": np.column_stack([lon, lat, stored.hierarchy.point_z])[points]}


@pytest.mark.parametrize("projected", [False, True], ids=["degrees", "UTM"])
def test_a_worker_reads_its_piece_through_the_r_tree_as_the_whole_level_has_it(hierarchy, tmp_path, projected):
    """Each block's worker reads its rectangle of the level and the ring of triangles around it through
    the R*tree, not the level: its piece, normals too, is bit for bit what the whole level gives."""
    gpkg = hierarchy
    if projected:
        utm = tmp_path / "utm.tif"
        gdal.Warp(str(utm), str(SAMPLE), dstSRS="EPSG:32619", xRes=90, yRes=90, dstNodata=-32768,
                  outputType=gdal.GDT_Int16)
        gpkg = build(utm, tmp_path / "utm.gpkg")
    stored = open_hierarchy(gpkg)
    source, _, extents = terrain._open(str(gpkg))
    for level in range(1, 5):
        w, s, e, n = extents[level - 1]
        for rect in ((w, s, (w + e) / 2, (s + n) / 2), ((w + e) / 2, (s + n) / 2, e, n),
                     (w + (e - w) / 3, s + (n - s) / 3, w + (e - w) / 2.5, s + (n - s) / 2.5)):
            piece, expected = terrain.Piece(source, level, rect), whole_level_piece(stored, level, rect)
            assert 0 < len(piece.triangles) < stored.hierarchy.levels[level - 1].n_triangles
            for name, value in expected.items():
                assert np.array_equal(getattr(piece, name), value), (level, rect, name)


def damaged(hierarchy, tmp_path, *statements):
    path = tmp_path / "damaged.gpkg"
    path.write_bytes(Path(hierarchy).read_bytes())
    con = sqlite3.connect(path)
    # The R*tree's triggers call SpatiaLite's functions on every change of a geometry.
    for (trigger,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'trigger'").fetchall():
        con.execute(f'DROP TRIGGER "{trigger}"')
    for statement in statements:
        con.execute(statement)
    con.commit()
    con.close()
    return path


MOVED = 683 + 2029 + 5027 + 101  # the fid of a triangle of level 4 (the sample's levels hold 683, 2029, 5027, 11405)


@pytest.mark.parametrize("statements, message", [
    (["DELETE FROM rtree_level_3_geom WHERE id = (SELECT min(id) FROM rtree_level_3_geom)"],
     "rtree_level_3_geom: expected a box for each of level 3's 5027 triangles, got 5026"),
    (["UPDATE rtree_level_4_geom SET minx = minx + 0.5, maxx = maxx + 0.5 WHERE id = "
      "(SELECT id FROM rtree_level_4_geom ORDER BY id LIMIT 1 OFFSET 100)"],
     "level_4.nbr1..nbr3, rtree_level_4_geom: expected each triangle's neighbours around it"),
    # Its neighbours told it is none of theirs (a border made), which no piece can see: the owned count does.
    ([f"UPDATE level_4 SET nbr{k} = NULL WHERE nbr{k} = {MOVED}" for k in (1, 2, 3)]
     + [f"UPDATE level_4 SET nbr1 = NULL, nbr2 = NULL, nbr3 = NULL WHERE fid = {MOVED}",
        f"UPDATE rtree_level_4_geom SET minx = minx - 0.5, maxx = maxx - 0.5 WHERE id = {MOVED}"],
     "rtree_level_4_geom: expected the boxes of level 4's 11405 triangles where their points are, found 11404"),
    (["UPDATE level_4 SET nbr1 = (SELECT min(fid) FROM level_4) WHERE fid = (SELECT max(fid) FROM level_4)"],
     "level_4.nbr1..nbr3, rtree_level_4_geom: expected each triangle's neighbours around it"),
    (["DROP TABLE rtree_level_2_geom", "CREATE TABLE rtree_level_2_geom (id, minx, maxx, miny, maxy)"],
     "rtree_level_2_geom: expected the GeoPackage R\\*tree of level_2 \\(its spatial index\\), got 'CREATE TABLE"),
    (["DROP TABLE rtree_level_2_geom"], "rtree_level_2_geom: expected the GeoPackage R\\*tree of level_2"),
    (["UPDATE level_4 SET v1 = 99999 WHERE fid = (SELECT min(fid) FROM level_4) + 7"],
     "level_4.v1..v3: expected the points of the level, 1..5788, got 99999"),
    (["UPDATE level_4 SET tri_id = tri_id + 1 WHERE fid = (SELECT min(fid) FROM level_4) + 7"],
     "level_4.tri_id: expected"),
    (["UPDATE level_4 SET nbr2 = 'garbage' WHERE fid = (SELECT min(fid) FROM level_4) + 7"],
     "level_4: expected integers in tri_id, v1..v3 and nbr1..nbr3, got 'garbage'"),
    (["DELETE FROM points WHERE fid = 5"], "points: expected a row of fid 5"),
], ids=["a box missing", "a box moved", "a box moved, its neighbours told", "a far neighbour", "a plain table",
        "no R*tree", "a corner out of range", "a tri_id not its fid", "a neighbour as text", "a point missing"])
def test_a_damaged_file_is_refused_in_one_line_with_nothing_written(hierarchy, tmp_path, statements, message):
    """What the workers read is checked as the whole-file reader checks it; an R*tree that misses a
    triangle, or holds a box where its triangle is not, is caught by the blocks' owned counts."""
    gpkg = damaged(hierarchy, tmp_path, *statements)
    out = tmp_path / "tiles"
    with pytest.raises(InputError, match=message) as caught:
        terrain.write_terrain(gpkg, out, workers=1)
    assert "\n" not in str(caught.value) and str(gpkg) in str(caught.value)
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["damaged.gpkg"]


def test_the_benchmarks_decoder_reads_what_quantized_mesh_tile_reads(pyramid, decoded):
    """bench/terrain.py decodes the tiles itself (quantized-mesh-tile is too slow for the Borneo strip's
    4,980): on every tile of the sample, the same vertices and triangles as quantized-mesh-tile's."""
    from bench import terrain as bench_terrain

    out, _ = pyramid
    for (z, x, y), (t, lon, lat, h, _) in decoded.items():
        data = (Path(out) / str(z) / str(x) / f"{y}.terrain").read_bytes()
        b_lon, b_lat, b_h, b_tri = bench_terrain.decode(data, terrain.tile_rectangle(z, x, y))
        assert np.array_equal(b_tri.ravel(), np.array(t.indices)), (z, x, y)
        for ours, theirs in ((b_lon, lon), (b_lat, lat), (b_h, h)):
            assert np.allclose(ours, theirs, rtol=0, atol=1e-9), (z, x, y)
    worst = bench_terrain.worst_errors(SAMPLE, out)
    assert sorted(worst) == list(range(7, 13)) and 10 <= worst[12] <= 10.1 and 20 <= worst[11] <= 20.2
