# SPDX-License-Identifier: GPL-2.0-or-later
"""Mesh files of a level, read back by independent parsers: every vertex with its height, every face."""
import numpy as np
import pyproj
import pytest

from core import InputError
from core.tools.export import level_mesh, utm_zone, write_mesh


def read_2dm(path):
    nodes, faces = {}, []
    with open(path, encoding="ascii") as f:
        assert f.readline().strip() == "MESH2D"
        for line in f:
            card, *rest = line.split()
            if card == "ND":
                nodes[int(rest[0])] = [float(v) for v in rest[1:4]]
            elif card == "E3T":
                faces.append([int(v) for v in rest[1:4]])
    ids = sorted(nodes)
    assert ids == list(range(1, len(ids) + 1))
    return np.array([nodes[i] for i in ids]), np.array(faces) - 1


def read_obj(path):
    vertices, faces = [], []
    with open(path, encoding="ascii") as f:
        for line in f:
            if line.startswith("v "):
                vertices.append([float(v) for v in line.split()[1:]])
            elif line.startswith("f "):
                faces.append([int(v) for v in line.split()[1:]])
    return np.array(vertices), np.array(faces) - 1


def read_ply(path):
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    n_vertices = int(next(line for line in header if line.startswith("element vertex")).split()[2])
    n_faces = int(next(line for line in header if line.startswith("element face")).split()[2])
    vertices = np.frombuffer(data, "<f8", 3 * n_vertices, end).reshape(-1, 3)
    face = np.frombuffer(data, np.dtype([("n", "u1"), ("v", "<i4", 3)]), n_faces, end + 24 * n_vertices)
    assert (face["n"] == 3).all() and end + 24 * n_vertices + 13 * n_faces == len(data)
    return vertices, face["v"]


READERS = {"2dm": read_2dm, "obj": read_obj, "ply": read_ply}


@pytest.mark.parametrize("fmt", READERS)
@pytest.mark.parametrize("level", [1, 4])
def test_a_level_reads_back_exactly(stored, tmp_path, fmt, level):
    _, s = stored("helens")
    h = s.hierarchy
    lv = h.levels[level - 1]
    path = tmp_path / f"level.{fmt}"
    write_mesh(path, *level_mesh(s, level), fmt)
    vertices, faces = READERS[fmt](path)
    assert vertices.shape == (lv.n_points, 3) and faces.shape == (lv.n_triangles, 3)
    assert (faces == lv.triangles).all()
    assert (vertices[:, 0] == s.point_x[:lv.n_points]).all() and (vertices[:, 1] == s.point_y[:lv.n_points]).all()
    assert (vertices[:, 2] == h.point_z[:lv.n_points]).all()
    # Counter-clockwise seen from above, on the map (y up): positive signed area.
    a, b, c = (vertices[faces[:, i], :2] for i in range(3))
    assert (np.cross(b - a, c - a) > 0).all()
    assert not list(tmp_path.glob(".*part*")), "a part file was left behind"


def test_reprojected_to_the_utm_zone_of_a_geographic_tile(stored):
    _, s = stored("alps")  # N45E006: zone 32 north
    assert utm_zone(s) == 32632
    vertices, faces = level_mesh(s, 2, "EPSG:32632")
    x, y = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(
        s.point_x[:len(vertices)], s.point_y[:len(vertices)])
    assert np.allclose(vertices[:, 0], x, atol=1e-6) and np.allclose(vertices[:, 1], y, atol=1e-6)
    assert (vertices[:, 2] == s.hierarchy.point_z[:len(vertices)]).all()
    assert 280_000 < vertices[:, 0].min() < vertices[:, 0].max() < 330_000  # metres, about 6.1-6.3 E
    # A projected hierarchy needs no zone.
    assert utm_zone(stored("helens")[1]) is None


@pytest.mark.parametrize("target, message", [
    ("EPSG:999999", "target CRS: expected a CRS pyproj knows"),
    ("not a crs", "target CRS: expected a CRS pyproj knows"),
])
def test_a_bad_target_crs_is_named(stored, target, message):
    with pytest.raises(InputError, match=message):
        level_mesh(stored("alps")[1], 1, target)


def test_a_bad_format_or_extension_is_named(stored, tmp_path):
    vertices, faces = level_mesh(stored("alps")[1], 1)
    with pytest.raises(InputError, match="format: expected one of 2dm, obj, ply, got 'stl'"):
        write_mesh(tmp_path / "x.stl", vertices, faces, "stl")
    with pytest.raises(InputError, match=r"x.obj: expected a file name ending in .2dm"):
        write_mesh(tmp_path / "x.obj", vertices, faces, "2dm")


def read_strictly(path, fmt):
    """(header name, vertices, faces) of a mesh file that is every line what its format allows: 2DM and
    OBJ ASCII lines of their cards, PLY an ASCII header whose counts are exactly the binary body's."""
    data = path.read_bytes()
    if fmt == "ply":
        end = data.index(b"end_header\n") + len(b"end_header\n")
        header = data[:end].decode("ascii").splitlines()
        n_vertices, n_faces = int(header[3].split()[2]), int(header[7].split()[2])
        assert header == ["ply", "format binary_little_endian 1.0", header[2], f"element vertex {n_vertices}",
                          "property double x", "property double y", "property double z", f"element face {n_faces}",
                          "property list uchar int vertex_indices", "end_header"], header
        assert header[2].startswith("comment ") and len(data) == end + 24 * n_vertices + 13 * n_faces
        vertices, faces = read_ply(path)
        return header[2][len("comment "):], vertices, faces
    lines = data.decode("ascii").split("\n")
    assert lines[-1] == "" and all(" " <= c <= "~" for line in lines for c in line), "a character not ASCII"
    lines = lines[:-1]
    if fmt == "2dm":
        assert lines[0] == "MESH2D" and lines[1].startswith('MESHNAME "') and lines[1].count('"') == 2, lines[:2]
        cards = {"E3T": 6, "ND": 5}
        assert all(len(line.split()) == cards.get(line.split()[0]) for line in lines[2:]), "a line of no card"
        vertices, faces = read_2dm(path)
        return lines[1][len('MESHNAME "'):-1], vertices, faces
    assert lines[0].startswith("# ") and lines[1] == "o aht", lines[:2]
    assert all(line.split()[0] in ("v", "f") and len(line.split()) == 4 for line in lines[2:]), "a line of no card"
    vertices, faces = read_obj(path)
    assert faces.min() >= 0 and faces.max() < len(vertices)
    return lines[0][2:], vertices, faces


@pytest.mark.parametrize("fmt", READERS)
def test_a_hierarchy_named_in_any_characters_gives_a_valid_header(stored, tmp_path, fmt):
    """Issue 31: høyde.gpkg made a UnicodeEncodeError, a newline in the name an OBJ with one vertex
    more and every face off by one, a 2DM or PLY header broken. The name is written escaped."""
    import shutil

    from core import __main__ as cli

    _, s = stored("helens")
    named = tmp_path / 'høyde\nv 1 2 3\n"€.gpkg'
    shutil.copyfile(s.path, named)
    out = tmp_path / f"u.{fmt}"
    assert cli.main(["export", str(named), str(out), "--level", "3"]) == 0
    name, vertices, faces = read_strictly(out, fmt)
    assert name == r"h\xf8yde\x0av 1 2 3\x0a\x22\u20ac.gpkg level 3"
    lv = s.hierarchy.levels[2]
    assert vertices.shape == (lv.n_points, 3) and (faces == lv.triangles).all()
    assert (vertices[:, 2] == s.hierarchy.point_z[:lv.n_points]).all()
