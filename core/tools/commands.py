# SPDX-License-Identifier: GPL-2.0-or-later
"""The command line's uses of a hierarchy: python3 -m core extract | sample | export | terrain HIERARCHY ...

Vector files are read and written with fiona (extract: any format it reads; GeoPackage out), the
points of sample with GDAL's OGR (their geometries copied as they are, M values included, which
fiona drops), CRSs compared and transformed with pyproj.
"""
import argparse
import contextlib
import os
import re

import numpy as np
from osgeo import gdal, ogr

from ..errors import InputError
from .extract import extract_tin
from .export import FORMATS, level_mesh, utm_zone, write_mesh
from ..geopackage import GEOMETRY_COLUMN
from .locate import locate
from ..safe_output import check_output_path, written_atomically
from .stored import open_hierarchy
from .terrain import DATUM_NOTE, write_terrain

COMMANDS = ("extract", "sample", "export", "terrain")


def parser():
    top = argparse.ArgumentParser(prog="python3 -m core", description="Use a hierarchy written by aht.")
    sub = top.add_subparsers(dest="command", required=True)

    extract = sub.add_parser("extract", help="one level, or a crack-free TIN finer inside areas",
                             description="Write one level of the hierarchy as it is, or (with --areas) a "
                                         "crack-free TIN of mixed resolution: inside each polygon the coarsest "
                                         "level within its tolerance, elsewhere --outside-tolerance's.")
    extract.add_argument("hierarchy", help="the GeoPackage written by aht")
    extract.add_argument("output", help="the TIN to write (.gpkg): Polygon Z, tri_id, level, max_error")
    extract.add_argument("--level", type=int, help="the level to write as it is (default: the finest)")
    extract.add_argument("--areas", help="a polygon layer (any file fiona reads), for a TIN by area")
    extract.add_argument("--tolerance-field", help="the field of --areas holding each area's tolerance")
    extract.add_argument("--outside-tolerance", type=float,
                         help="the tolerance outside the areas (default: the coarsest level's)")

    sample = sub.add_parser("sample", help="heights of a level at points, found by descending the tree",
                            description="Copy the points with z_tin (the level's height under each) and tri_id "
                                        "(the triangle holding it); points outside the TIN get none.")
    sample.add_argument("hierarchy", help="the GeoPackage written by aht")
    sample.add_argument("points", help="a point layer (any file fiona reads, any CRS)")
    sample.add_argument("output", help="the points to write (.gpkg)")
    sample.add_argument("--level", type=int, help="the level (default: the finest)")

    export = sub.add_parser("export", help="a level as a mesh file: 2DM (QGIS mesh), OBJ or PLY",
                            description="Write a level as a mesh whose vertices carry their heights.")
    export.add_argument("hierarchy", help="the GeoPackage written by aht")
    export.add_argument("output", help="the mesh to write: .2dm, .obj or .ply")
    export.add_argument("--level", type=int, help="the level (default: the finest)")
    export.add_argument("--format", choices=tuple(FORMATS), help="default: from the output's extension")
    export.add_argument("--target-crs", help="reproject to this CRS (EPSG:32619, WKT...; 'utm': the UTM zone at "
                                             "the centre of a geographic hierarchy)")

    terrain = sub.add_parser("terrain", help="Cesium terrain: a quantized-mesh-1.0 tile pyramid",
                             description="Write z/x/y.terrain tiles (geographic TMS scheme, EPSG:4326) and "
                                         "layer.json: each zoom the coarsest level within its geometric error, "
                                         f"cut at the tiles' borders. Note: {DATUM_NOTE}.")
    terrain.add_argument("hierarchy", help="the GeoPackage written by aht")
    terrain.add_argument("outdir", help="the folder to write (new, or empty)")
    terrain.add_argument("--workers", type=int, default=1, help="processes making tiles (0: one per core; default 1)")
    terrain.add_argument("--scheduler", metavar="ADDRESS",
                         help="make the tiles on the dask.distributed scheduler at ADDRESS (tcp://host:8786) "
                              "instead of --workers: the same files")
    return top


def run(argv):
    """Run a subcommand; returns the lines to print (InputError for bad input)."""
    args = parser().parse_args(argv)
    return {"extract": _extract, "sample": _sample, "export": _export, "terrain": _terrain}[args.command](args)


def _level(stored, level):
    return stored.n_levels if level is None else stored.check_level(level, "--level")


def _extract(args):
    stored = open_hierarchy(args.hierarchy)
    check_output_path(args.output, inputs=[args.hierarchy, args.areas])
    if args.areas is None:
        if args.tolerance_field or args.outside_tolerance is not None:
            raise InputError("--tolerance-field and --outside-tolerance need --areas")
        tin = extract_tin(stored, level=_level(stored, args.level))
    else:
        if args.level is not None:
            raise InputError("--level and --areas: give one of them (--areas builds a TIN by area)")
        if not args.tolerance_field:
            raise InputError("--areas needs --tolerance-field, the field holding each area's tolerance")
        areas = read_areas(args.areas, args.tolerance_field, stored.crs_wkt)
        tin = extract_tin(stored, areas=areas, outside=args.outside_tolerance)
    h = stored.hierarchy
    T = tin.triangles
    x, y, z = stored.point_x[T], stored.point_y[T], h.point_z[T]
    rings = np.stack([x, y, z], axis=2)[:, [0, 1, 2, 0]].tolist()
    records = ({"geometry": {"type": "Polygon", "coordinates": [ring]},
                "properties": {"tri_id": tri_id, "level": level, "max_error": error}}
               for ring, tri_id, level, error in zip(rings, tin.tri_id.tolist(), tin.level.tolist(),
                                                     tin.max_error.tolist()))
    schema = {"geometry": "3D Polygon", "properties": {"tri_id": "int", "level": "int", "max_error": "float"}}
    _write_layer(args.output, schema, stored.crs_wkt, "tin", records)
    counts = np.bincount(tin.level, minlength=stored.n_levels + 1)[1:]
    return [f"{len(T)} triangles: " + ", ".join(f"{c} of level {k}" for k, c in enumerate(counts, 1) if c),
            f"wrote {args.output}"]


def _sample(args):
    stored = open_hierarchy(args.hierarchy)
    level = _level(stored, args.level)
    check_output_path(args.output, inputs=[args.hierarchy, args.points])
    with _ogr_quiet():
        source = _open_vector(args.points)
        layer = source.GetLayer(0)
        kind = layer.GetGeomType()
        if ogr.GT_Flatten(kind) != ogr.wkbPoint:
            raise InputError(f"{args.points}: expected a layer of single points, got {ogr.GeometryTypeToName(kind)}")
        crs_wkt = _srs_wkt(layer.GetSpatialRef())
        features = list(layer)
        xy = np.full((len(features), 2), np.nan)
        for i, feature in enumerate(features):
            geometry = feature.GetGeometryRef()
            if geometry is None or geometry.IsEmpty():
                continue  # no position: it gets no height, as a point outside the TIN
            if ogr.GT_Flatten(geometry.GetGeometryType()) != ogr.wkbPoint:
                # A layer declared Point may hold other geometries (GeoPackage allows it with a warning);
                # GetX() of one would be 0, or its first vertex: refused, not guessed.
                raise InputError(f"{args.points}: feature {feature.GetFID()} is a "
                                 f"{ogr.GeometryTypeToName(geometry.GetGeometryType())}, expected a point "
                                 "(the layer is declared Point); make its features single points first "
                                 "(ogr2ogr -explodecollections, or in QGIS Vector geometry > Multipart to singleparts)")
            xy[i] = geometry.GetX(), geometry.GetY()
        x, y = _to_crs(xy[:, 0], xy[:, 1], crs_wkt, stored.crs_wkt, args.points)
        row, col = stored.to_grid(x, y)
        found = locate(stored.hierarchy, level, np.nan_to_num(row, nan=-1e9), np.nan_to_num(col, nan=-1e9))
        first = stored.first_id(level)
        heights = [(z, first + t) if t >= 0 else None for z, t in zip(found.z.tolist(), found.triangle.tolist())]
        _write_points(args.output, layer, crs_wkt, os.path.splitext(os.path.basename(args.points))[0], features,
                      heights)
    outside = int((found.triangle < 0).sum())
    return [f"{len(features) - outside} points sampled on level {level}; {outside} outside the TIN got none",
            f"wrote {args.output}"]


def _write_points(path, source, crs_wkt, name, features, heights):
    """The points of the OGR layer `source` (its `features`), their geometries as they are (Z and M
    kept, as the plugin's sink does) and their fields but z_tin and tri_id, which follow: heights
    holds (z_tin, tri_id) or None per feature."""
    fields = source.GetLayerDefn()
    kept = [i for i in range(fields.GetFieldCount()) if fields.GetFieldDefn(i).GetName() not in ("z_tin", "tri_id")]
    mapping = [-1] * fields.GetFieldCount()
    for j, i in enumerate(kept):
        mapping[i] = j
    srs = source.GetSpatialRef().Clone() if crs_wkt else None
    with written_atomically(os.path.abspath(path)) as part:
        ds = _ogr(gdal.GetDriverByName("GPKG").Create, part, 0, 0, 0, gdal.GDT_Unknown)
        try:
            layer = _ogr(ds.CreateLayer, name, srs, source.GetGeomType(), [f"GEOMETRY_NAME={GEOMETRY_COLUMN}"])
            for i in kept:
                _ogr(layer.CreateField, fields.GetFieldDefn(i))
            _ogr(layer.CreateField, ogr.FieldDefn("z_tin", ogr.OFTReal))
            _ogr(layer.CreateField, ogr.FieldDefn("tri_id", ogr.OFTInteger64))
            out = layer.GetLayerDefn()
            z_index, tri_index = out.GetFieldIndex("z_tin"), out.GetFieldIndex("tri_id")
            _ogr(layer.StartTransaction)
            for feature, height in zip(features, heights):
                copy = ogr.Feature(out)
                _ogr(copy.SetFromWithMap, feature, 1, mapping)
                if height is not None:
                    copy.SetField(z_index, height[0])
                    copy.SetField(tri_index, height[1])
                _ogr(layer.CreateFeature, copy)
            _ogr(layer.CommitTransaction)
        finally:
            ds = None


def _open_vector(path):
    """The vector file at `path` opened with GDAL (OGR), or InputError."""
    try:
        gdal.ErrorReset()
        ds = gdal.OpenEx(os.fspath(path), gdal.OF_VECTOR)
        reason = gdal.GetLastErrorMsg()
    except RuntimeError as e:  # the host turned gdal.UseExceptions() on
        ds, reason = None, str(e)
    if ds is None or not ds.GetLayerCount():
        raise InputError(f"{path}: expected a vector layer GDAL reads, cannot open it ({reason or 'no layer'})")
    return ds


def _ogr(fn, *args):
    """An OGR call that makes something or returns an error code: a failure (None, a code, or an
    exception) as OSError."""
    gdal.ErrorReset()
    try:
        result = fn(*args)
    except RuntimeError as e:
        raise OSError(f"GDAL: {e}") from None
    if result is None or isinstance(result, int) and result != 0:  # what it made, or OGRERR_NONE
        raise OSError(f"GDAL: {gdal.GetLastErrorMsg() or 'failed'}")
    return result


@contextlib.contextmanager
def _ogr_quiet():
    """GDAL's messages are not printed: a failure says its own in one line."""
    gdal.PushErrorHandler("CPLQuietErrorHandler")
    try:
        yield
    finally:
        gdal.PopErrorHandler()


def _srs_wkt(srs):
    """An OGR layer's CRS as WKT, '' for none (a GeoPackage's srs_id 0 and -1 are undefined, not a CRS)."""
    wkt = srs.ExportToWkt() if srs is not None else ""
    return "" if re.match(r'^[A-Z]+\["Undefined (geographic|cartesian) SRS"', wkt, re.IGNORECASE) else wkt


def _export(args):
    stored = open_hierarchy(args.hierarchy)
    level = _level(stored, args.level)
    fmt = args.format or os.path.splitext(args.output)[1].lower().lstrip(".")
    if fmt not in FORMATS:
        raise InputError(f"{args.output}: expected a .2dm, .obj or .ply file, or --format")
    check_output_path(args.output, inputs=[args.hierarchy], extensions=(FORMATS[fmt],))
    target = args.target_crs
    lines = []
    if target and target.lower() == "utm":
        zone = utm_zone(stored)
        if zone is None:
            raise InputError("--target-crs utm: the hierarchy is not in geographic coordinates; "
                             "give the CRS itself (e.g. EPSG:32619)")
        target = f"EPSG:{zone}"
    elif not target and utm_zone(stored):
        lines.append(f"note: the hierarchy is geographic; QGIS's 3D view needs projected coordinates: "
                     f"--target-crs EPSG:{utm_zone(stored)} is its UTM zone")
    vertices, faces = level_mesh(stored, level, target)
    write_mesh(args.output, vertices, faces, fmt, name=f"{os.path.basename(args.hierarchy)} level {level}")
    return lines + [f"level {level}: {len(vertices)} vertices, {len(faces)} triangles"
                    + (f", in {target}" if target else ""), f"wrote {args.output}"]


def _terrain(args):
    import time

    lines = []
    start = time.perf_counter()
    figures = write_terrain(args.hierarchy, args.outdir, workers=args.workers, log=lines.append,
                            scheduler=args.scheduler)
    seconds = time.perf_counter() - start
    tiles = sum(figures["tiles"])
    per_zoom = zip(figures["zooms"], figures["tiles"])
    where = (f"on the Dask scheduler {args.scheduler}" if args.scheduler else "one worker per core" if not args.workers
             else f"{args.workers} worker{'s' if args.workers != 1 else ''}")
    rate = f"{tiles / max(seconds, 1e-9):.1f} tiles/s, {where}"
    empty = f" ({len(figures['empty'])} of them empty: CesiumJS asks for both roots)" if figures["empty"] else ""
    return lines + [f"zoom {z} (level {k}): {n} tile{'s' if n != 1 else ''}" + (empty if z == 0 else "")
                    for z, (k, n) in enumerate(per_zoom)] + [
        f"{tiles} tiles, {figures['vertices']} vertices, {figures['triangles']} triangles in {seconds:.2f} s ({rate})",
        f"wrote {args.outdir}"]


def read_areas(path, field, crs_wkt):
    """[(shapely polygon in the CRS `crs_wkt`, tolerance)] of a polygon layer and its tolerance field."""
    from shapely.geometry import shape

    with _opened(path) as source:
        kind = source.schema["geometry"].replace("3D ", "")
        if kind not in ("Polygon", "MultiPolygon"):
            raise InputError(f"{path}: expected a polygon layer, got {source.schema['geometry']}")
        if field not in source.schema["properties"]:
            raise InputError(f"--tolerance-field: {path} has no field {field!r}; its fields: "
                             f"{', '.join(source.schema['properties']) or 'none'}")
        if not source.schema["properties"][field].split(":")[0] in ("int", "float", "int32", "int64"):
            raise InputError(f"--tolerance-field {field}: expected a numeric field, got "
                             f"{source.schema['properties'][field]}")
        features = [(shape(f.geometry), f.properties[field]) for f in source
                    if f.geometry is not None and f.properties[field] is not None]
        source_wkt = _crs_wkt(source)
    features = [(polygon, float(tolerance)) for polygon, tolerance in features if not polygon.is_empty]
    if not features:
        raise InputError(f"{path}: expected polygons with a tolerance in {field}, found none")
    if _transformer(source_wkt, crs_wkt, path) is not None:
        from shapely.ops import transform

        features = [(transform(lambda x, y, z=None: _to_crs(x, y, source_wkt, crs_wkt, path), polygon), tolerance)
                    for polygon, tolerance in features]
    return features


def _crs_wkt(source):
    """A layer's CRS as WKT, '' for none (a GeoPackage's srs_id 0 and -1 are undefined, not a CRS)."""
    wkt = source.crs_wkt or ""
    return "" if re.match(r'^[A-Z]+\["Undefined (geographic|cartesian) SRS"', wkt, re.IGNORECASE) else wkt


def _to_crs(x, y, source_wkt, target_wkt, what):
    transformer = _transformer(source_wkt, target_wkt, what)
    if transformer is None:
        return np.asarray(x, np.float64), np.asarray(y, np.float64)
    x, y = transformer.transform(x, y)
    return np.asarray(x, np.float64), np.asarray(y, np.float64)


def _transformer(source_wkt, target_wkt, what):
    """pyproj's transformer from a layer's CRS to the hierarchy's; None when they are the same."""
    import pyproj

    if bool(source_wkt) != bool(target_wkt):
        name = os.path.basename(what)
        has, lacks = (name, "the hierarchy") if source_wkt else ("the hierarchy", name)
        raise InputError(f"{name}: {has} has a CRS and {lacks} has none, so there is no transform between "
                         "them; assign the right CRS first (ogr2ogr -a_srs, gdal_translate -a_srs)")
    if not source_wkt:
        return None
    source, target = pyproj.CRS.from_wkt(source_wkt), pyproj.CRS.from_wkt(target_wkt)
    if source.equals(target, ignore_axis_order=True):
        return None
    return pyproj.Transformer.from_crs(source, target, always_xy=True)


class _opened:
    """fiona.open(path) as a context, with InputError when fiona cannot read it."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        import fiona

        try:
            self.source = fiona.open(self.path)
        except (fiona.errors.FionaError, OSError) as e:
            raise InputError(f"{self.path}: expected a vector layer fiona reads, cannot open it ({e})") from None
        return self.source.__enter__()

    def __exit__(self, *exc):
        return self.source.__exit__(*exc)


def _write_layer(path, schema, crs_wkt, layer, records):
    import fiona

    with written_atomically(os.path.abspath(path)) as part:
        with fiona.open(part, "w", driver="GPKG", schema=schema, crs_wkt=crs_wkt or None, layer=layer,
                        GEOMETRY_NAME=GEOMETRY_COLUMN) as sink:
            sink.writerecords(records)
