# SPDX-License-Identifier: GPL-2.0-or-later
"""One level of the hierarchy as a mesh file: 2DM for QGIS (MDAL), Wavefront OBJ and PLY for 3D tools.

Vertices carry their heights; faces are the level's triangles, counter-clockwise seen from above.
Simple formats, written directly: meshio (Debian 12's 5.0) writes OBJ and PLY but has no 2DM
writer at all, and the two others take a few lines each, so no dependency is added for them.
A target CRS reprojects the vertices (pyproj): QGIS's 3D view wants projected coordinates.
"""
import numpy as np

from ..errors import InputError
from ..safe_output import check_output_path, created, written_atomically

FORMATS = {"2dm": ".2dm", "obj": ".obj", "ply": ".ply"}


def level_mesh(stored, level, target_crs=None):
    """(vertices (n, 3) x, y, z, faces (m, 3) 0-based) of `level` (1-based), in `target_crs`
    (any pyproj CRS input: WKT, 'EPSG:32619'...; None: the hierarchy's own)."""
    h = stored.hierarchy
    k = stored.check_level(level)
    lv = h.levels[k - 1]
    n = lv.n_points  # level k uses exactly the points 0 .. n_points - 1
    x, y = stored.point_x[:n], stored.point_y[:n]
    if target_crs:
        x, y = reproject(stored.crs_wkt, target_crs, x, y)
    return np.column_stack([x, y, h.point_z[:n]]), lv.triangles.astype(np.int64)


def reproject(source_wkt, target, x, y):
    import pyproj

    if not source_wkt:
        raise InputError("the hierarchy has no CRS: it cannot be reprojected; leave the target CRS empty")
    try:
        transformer = pyproj.Transformer.from_crs(pyproj.CRS.from_user_input(source_wkt),
                                                  pyproj.CRS.from_user_input(target), always_xy=True)
    except pyproj.exceptions.CRSError as e:
        raise InputError(f"target CRS: expected a CRS pyproj knows (e.g. EPSG:32619), got {target!r} ({e})") from None
    x, y = transformer.transform(x, y)
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise InputError(f"target CRS {target}: some vertices fall outside its area of use")
    return np.asarray(x), np.asarray(y)


def utm_zone(stored):
    """The EPSG code of the UTM zone at the hierarchy's centre (for a geographic one), else None."""
    import pyproj

    if not stored.crs_wkt or not pyproj.CRS.from_user_input(stored.crs_wkt).is_geographic:
        return None
    lon, lat = float(np.mean(stored.point_x)), float(np.mean(stored.point_y))
    zone = int((lon + 180) // 6) % 60 + 1
    return (32600 if lat >= 0 else 32700) + zone


def write_mesh(path, vertices, faces, fmt, name="aht level"):
    """Write the mesh to `path` in `fmt` (a key of FORMATS), atomically (in the run's private directory:
    its part file is created there, never opened through anything already at its name). `name` goes
    into the file's header as header_text(name)."""
    if fmt not in FORMATS:
        raise InputError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    check_output_path(path, extensions=(FORMATS[fmt],))
    with written_atomically(path) as part:
        {"2dm": _write_2dm, "obj": _write_obj, "ply": _write_ply}[fmt](part, vertices, faces, header_text(name))


def header_text(name):
    """`name` as printable ASCII, any other character as its escape (\\xf8 for ø, \\x0a for a newline,
    \\u20ac for €): a PLY header is ASCII, and in every format a newline would end the header's line and
    a quote the 2DM MESHNAME, making what follows a vertex or a face, or breaking the file."""
    return "".join(c if " " <= c <= "~" and c not in '"\\' else
                   f"\\x{ord(c):02x}" if ord(c) < 0x100 else c.encode("unicode_escape").decode("ascii")
                   for c in name)


def _lines(f, template, table):
    """`template` % row for every row of `table`, in chunks (np.savetxt without its per-row Python)."""
    for lo in range(0, len(table), 100_000):
        f.write("".join(template % tuple(row) for row in table[lo:lo + 100_000].tolist()))


def _write_2dm(path, vertices, faces, name):
    ids = np.arange(1, len(vertices) + 1)
    with created(path, "w", encoding="ascii") as f:
        f.write(f"MESH2D\nMESHNAME \"{name}\"\n")
        # E3T id n1 n2 n3 material; ND id x y z (z: the bed elevation)
        _lines(f, "E3T %d %d %d %d 1\n", np.column_stack([np.arange(1, len(faces) + 1), faces + 1]))
        _lines(f, "ND %d %.17g %.17g %.17g\n", np.column_stack([ids, vertices]).astype(object))


def _write_obj(path, vertices, faces, name):
    with created(path, "w", encoding="ascii") as f:
        f.write(f"# {name}\no aht\n")
        _lines(f, "v %.17g %.17g %.17g\n", vertices)
        _lines(f, "f %d %d %d\n", faces + 1)


def _write_ply(path, vertices, faces, name):
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"comment {name}\n"
              f"element vertex {len(vertices)}\nproperty double x\nproperty double y\nproperty double z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    face = np.zeros(len(faces), np.dtype([("n", "u1"), ("v", "<i4", 3)]))
    face["n"], face["v"] = 3, faces
    with created(path) as f:
        f.write(header.encode("ascii"))
        f.write(np.ascontiguousarray(vertices, "<f8").tobytes())
        f.write(face.tobytes())
