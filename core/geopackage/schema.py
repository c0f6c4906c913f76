# SPDX-License-Identifier: GPL-2.0-or-later
"""The GeoPackage's tables, made by OGR: the file and its page size, the layers with their fields,
SRS and empty spatial indexes, the small tables (levels, header) and the layers' QGIS styles.

The triangles and points are not written here: writer.py bulk-inserts them afterwards.
"""
import configparser
import datetime
import fnmatch
import json
import os

import numpy as np
from osgeo import gdal, ogr, osr

from ..errors import InputError
from .parts import GEOMETRY_COLUMN, PAGE_SIZE
from .styles import (ERRORS, LEVEL_DISPLAY, LEVEL_FIELDS, POINT_DISPLAY, POINT_FIELDS, TERRAIN, TERRAIN_OUTLINED,
                     data_columns, level_style, triangle_sides, with_fields, with_outline)

# The core package's folder: metadata.txt and resources/ are beside it (repository or plugin zip).
_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_LEVEL_FIELDS = (("tri_id", ogr.OFTInteger), ("parent_id", ogr.OFTInteger),
                 ("nbr1", ogr.OFTInteger), ("nbr2", ogr.OFTInteger), ("nbr3", ogr.OFTInteger),
                 ("v1", ogr.OFTInteger), ("v2", ogr.OFTInteger), ("v3", ogr.OFTInteger),
                 ("max_error", ogr.OFTReal), ("sliver", ogr.OFTReal), ("split", ogr.OFTString))
_POINT_FIELDS = (("pt_id", ogr.OFTInteger), ("row", ogr.OFTInteger), ("col", ogr.OFTInteger),
                 ("level", ogr.OFTInteger), ("filled", ogr.OFTInteger), ("z", ogr.OFTReal))
POINT_COLUMNS = tuple(name for name, _ in _POINT_FIELDS)  # after fid and geometry
_LEVELS_FIELDS = (("level", ogr.OFTInteger), ("tolerance", ogr.OFTReal), ("n_points", ogr.OFTInteger),
                  ("n_triangles", ogr.OFTInteger), ("max_error", ogr.OFTReal), ("rmse", ogr.OFTReal),
                  ("mean_sliver", ogr.OFTReal), ("mean_children", ogr.OFTReal), ("met", ogr.OFTInteger))
_HEADER_FIELDS = (("origin_x", ogr.OFTReal), ("origin_y", ogr.OFTReal), ("spacing_x", ogr.OFTReal),
                  ("spacing_y", ogr.OFTReal), ("rows", ogr.OFTInteger), ("cols", ogr.OFTInteger),
                  ("z_min", ogr.OFTReal), ("z_max", ogr.OFTReal), ("n_levels", ogr.OFTInteger),
                  ("crs", ogr.OFTString), ("method", ogr.OFTString), ("options", ogr.OFTString),
                  ("source", ogr.OFTString), ("band", ogr.OFTInteger), ("version", ogr.OFTString),
                  ("tile_size", ogr.OFTInteger))
# A tiled run's triangles also record their tile (merge.py), numbered row by row from 0.
_TILE_FIELD = (("tile", ogr.OFTInteger),)
# QGIS's own layer_styles schema (QgsOgrProviderMetadata::saveStyle): QGIS applies the
# row with useAsDefault = 1 when it opens the layer.
_STYLE_FIELDS = (("f_table_catalog", ogr.OFTString, 256), ("f_table_schema", ogr.OFTString, 256),
                 ("f_table_name", ogr.OFTString, 256), ("f_geometry_column", ogr.OFTString, 256),
                 ("styleName", ogr.OFTString, 30), ("styleQML", ogr.OFTString, 0),
                 ("styleSLD", ogr.OFTString, 0), ("useAsDefault", ogr.OFTInteger, 0),
                 ("description", ogr.OFTString, 0), ("owner", ogr.OFTString, 30),
                 ("ui", ogr.OFTString, 30), ("update_time", ogr.OFTDateTime, 0))

# The GeoPackage schema extension's tables (GeoPackage 1.2.1, F.9), as its specification writes them.
_DATA_COLUMNS = ("CREATE TABLE gpkg_data_columns (table_name TEXT NOT NULL, column_name TEXT NOT NULL, name TEXT, "
                 "title TEXT, description TEXT, mime_type TEXT, constraint_name TEXT, "
                 "CONSTRAINT pk_gdc PRIMARY KEY (table_name, column_name), "
                 "CONSTRAINT gdc_tn UNIQUE (table_name, name))")
_DATA_COLUMN_CONSTRAINTS = ("CREATE TABLE gpkg_data_column_constraints (constraint_name TEXT NOT NULL, "
                            "constraint_type TEXT NOT NULL, value TEXT, min NUMERIC, min_is_inclusive BOOLEAN, "
                            "max NUMERIC, max_is_inclusive BOOLEAN, description TEXT, "
                            "CONSTRAINT gdcc_ntv UNIQUE (constraint_name, constraint_type, value))")

# A large GeoPackage has 64 KiB pages (parts.PAGE_SIZE), as the workers' part files: a sixteenth
# of the page reads and writes per row. Copying a part's rows took 0.62 us a row, 0.97 with 4 KiB pages;
# the Borneo strip's 2-worker writer 98.5-100.0 s, 113.3-117.4 s with 4 KiB pages (measured). A small
# one keeps SQLite's 4 KiB: each table and index takes a page at least (the shipped sample's file, at
# 40/20 m: 1.95 MB, 3.87 MB with 64 KiB pages).
_LARGE_PAGES_FROM = 1_000_000  # rows (triangles and points)
_SMALL_PAGE_SIZE = 4096
_PRAGMA_OPTION = "OGR_SQLITE_PRAGMA"


def level_tables(n_levels):
    """The levels' table names, level 1 first."""
    return [f"level_{k}" for k in range(1, n_levels + 1)]


def level_columns(tiled):
    """The columns of a level's table after fid and geometry, in order."""
    return tuple(name for name, _ in _level_fields(tiled))


def create_schema(path, hierarchy, dem, styles, tile_size):
    """Create the GeoPackage at path with every table of `hierarchy` (built on `dem`, tiled in tiles of
    tile_size posts or 0): the feature tables and their spatial indexes empty, the others filled.

    styles: {layer-name pattern: QML text}; a level's QML has its classes scaled to its tolerance."""
    # The page size is fixed when the file is made: GDAL applies this pragma before its first table.
    # In this thread only (QGIS runs algorithms in threads), before the host's own pragmas if any.
    rows = sum(level.n_triangles for level in hierarchy.levels) + hierarchy.n_points
    pages = f"page_size={PAGE_SIZE if rows >= _LARGE_PAGES_FROM else _SMALL_PAGE_SIZE}"
    before = gdal.GetThreadLocalConfigOption(_PRAGMA_OPTION, None)
    pragmas = ",".join(filter(None, [pages, gdal.GetConfigOption(_PRAGMA_OPTION)]))
    gdal.SetThreadLocalConfigOption(_PRAGMA_OPTION, pragmas)
    try:
        ds = _ogr_call(ogr.GetDriverByName("GPKG").CreateDataSource, path)
    finally:
        gdal.SetThreadLocalConfigOption(_PRAGMA_OPTION, before)
    try:
        _fill_schema(ds, hierarchy, dem, styles, tile_size)
    finally:
        # Closed before sqlite3 opens the file, or before a failed one is removed (which
        # Windows refuses while it is open). Close() since GDAL 3.8, when layers hold
        # their dataset; before, dropping the last reference closes it.
        if hasattr(ds, "Close"):
            ds.Close()
        ds = None


def default_styles():
    """{layer-name pattern: [(style name, QML)]} from resources/, the default style first: for the levels
    the terrain (level_terrain.qml), the terrain outlined and the error classes (level.qml), for the
    points points.qml; those that exist, with the fields' aliases, display precision and display
    expression (styles.LEVEL_FIELDS, POINT_FIELDS)."""
    def read(file):
        path = os.path.join(os.path.dirname(_PACKAGE), "resources", file)
        if os.path.isfile(path):
            with open(path, encoding="utf-8") as f:
                return f.read()
        return None

    terrain, errors, points = read("level_terrain.qml"), read("level.qml"), read("points.qml")
    levels = [(TERRAIN, terrain), (TERRAIN_OUTLINED, terrain and with_outline(terrain)), (ERRORS, errors)]
    styles = {}
    for pattern, found, fields, display in (("level_*", levels, LEVEL_FIELDS, LEVEL_DISPLAY),
                                            ("points", [("points", points)], POINT_FIELDS, POINT_DISPLAY)):
        found = [(name, with_fields(qml, fields, display)) for name, qml in found if qml is not None]
        if found:
            styles[pattern] = found
    return styles


def plugin_version():
    """The `version` of metadata.txt beside the package (repository or plugin zip), else '0'."""
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    try:
        parser.read(os.path.join(os.path.dirname(_PACKAGE), "metadata.txt"), encoding="utf-8")
        return parser.get("general", "version", fallback="0").strip() or "0"
    except (configparser.Error, OSError, UnicodeError):
        return "0"


def _level_fields(tiled):
    return _LEVEL_FIELDS + (_TILE_FIELD if tiled else ())


def _fill_schema(ds, h, dem, styles, tile_size):
    srs = None
    if dem.crs_wkt:
        srs = osr.SpatialReference()
        if srs.ImportFromWkt(dem.crs_wkt) != 0:
            raise InputError(f"{dem.name}: its CRS cannot be parsed, expected WKT")
    options = ["SPATIAL_INDEX=NO", f"GEOMETRY_NAME={GEOMETRY_COLUMN}", "FID=fid"]
    n = len(h.levels)
    layers = level_tables(n)
    for k, level in enumerate(h.levels, 1):
        layer = _ogr_call(ds.CreateLayer, f"level_{k}", srs, ogr.wkbPolygon25D,
                          options + [f"DESCRIPTION=level {k} of {n}: tolerance {level.tolerance:g}"])
        _add_fields(layer, _level_fields(tile_size))
    layer = _ogr_call(ds.CreateLayer, "points", srs, ogr.wkbPoint25D,
                      options + ["DESCRIPTION=points of the triangulation; level L uses pt_id 1..n_points"])
    _add_fields(layer, _POINT_FIELDS)
    # GDAL makes each spatial index (R*tree, triggers, extension row) while the
    # table is empty, which is instant; rtree.py fills it after the inserts.
    for name in layers + ["points"]:
        _ogr_sql(ds, f"SELECT CreateSpatialIndex('{name}', '{GEOMETRY_COLUMN}')")

    table = _ogr_call(ds.CreateLayer, "levels", None, ogr.wkbNone, ["FID=fid", "DESCRIPTION=one row per level"])
    _add_fields(table, _LEVELS_FIELDS)
    for k, level in enumerate(h.levels, 1):
        _add_row(table, dict(level=k, tolerance=float(level.tolerance), n_points=int(level.n_points),
                             n_triangles=int(level.n_triangles), max_error=float(level.error),
                             rmse=float(level.rmse), mean_sliver=float(level.mean_sliver),
                             # Level 1 has no parent level: "children per parent" means nothing there.
                             mean_children=None if k == 1 else float(level.mean_children),
                             met=int(bool(level.met))))
    table = _ogr_call(ds.CreateLayer, "header", None, ogr.wkbNone, ["FID=fid", "DESCRIPTION=header record"])
    _add_fields(table, _HEADER_FIELDS)
    ox, oy = dem.post_xy(dem.shape[0] - 1, 0)
    z = np.asarray(h.point_z, np.float64)
    _add_row(table, dict(origin_x=float(ox), origin_y=float(oy), spacing_x=float(dem.spacing[0]),
                         spacing_y=float(dem.spacing[1]), rows=int(h.shape[0]), cols=int(h.shape[1]),
                         z_min=float(z.min()) if len(z) else None, z_max=float(z.max()) if len(z) else None,
                         n_levels=n, crs=dem.crs_wkt or "", method=str(h.method),
                         options=json.dumps(h.options, sort_keys=True, default=_json_default),
                         source=dem.name, band=int(dem.band), version=plugin_version(),
                         tile_size=int(tile_size)))
    _write_styles(ds, h, layers, styles)
    _write_data_columns(ds, layers, tile_size)


def _write_styles(ds, h, layers, styles):
    """The layer_styles rows: for each layer the styles of its name, else of the first pattern that matches
    it; a level's classes are made for it (styles.level_style). A style is a QML text (the layer's
    default) or a list of (name, QML), the first the default, the others listed by name in QGIS's
    Style > Load Style > From database."""
    rows = []
    heights = np.asarray(h.point_z, np.float64)
    z_range = (float(heights.min()), float(heights.max())) if len(heights) else None
    sides = triangle_sides(h)
    for k, name in enumerate(layers + ["points"]):
        # An exact name wins over a pattern; otherwise the first pattern that matches.
        found = styles.get(name)
        if found is None:
            found = next((q for pattern, q in styles.items() if fnmatch.fnmatchcase(name, pattern)), None)
        if not found:
            continue
        named = [(name, found)] if isinstance(found, str) else [
            (style if style == name else f"{name} {style}", qml) for style, qml in found]
        for i, (style, qml) in enumerate(named):
            if k < len(layers):
                level = h.levels[k]
                qml = level_style(qml, level.tolerance, met=bool(level.met), z_range=z_range,
                                  triangle_side=sides[k])
            if qml:
                rows.append((name, style, qml, i == 0))
    if not rows:
        return
    table = _ogr_call(ds.CreateLayer, "layer_styles", None, ogr.wkbNone, ["FID=id"])
    for name, kind, width in _STYLE_FIELDS:
        field = ogr.FieldDefn(name, kind)
        field.SetWidth(width)
        if name == "useAsDefault":
            field.SetSubType(ogr.OFSTBoolean)
        _ogr_ok(table.CreateField(field), f"field {name}")
    now = datetime.datetime.now(datetime.timezone.utc)
    for name, style, qml, default in rows:
        feature = ogr.Feature(table.GetLayerDefn())
        for key, value in dict(f_table_catalog="", f_table_schema="", f_table_name=name,
                               f_geometry_column=GEOMETRY_COLUMN, styleName=style, styleQML=qml,
                               styleSLD="", useAsDefault=int(default),
                               description="aht default style" if default else f"aht style: {style}",
                               owner="", ui="").items():
            feature.SetField(key, value)
        feature.SetField("update_time", now.year, now.month, now.day, now.hour, now.minute,
                         float(now.second), 100)
        _ogr_ok(table.CreateFeature(feature), "style row")


def _write_data_columns(ds, layers, tiled):
    """The fields' titles and descriptions in gpkg_data_columns, the GeoPackage's schema extension (its
    constraints table empty), for the readers that show them (GDAL 3.7 and later)."""
    fields = {name: meta for name, meta in LEVEL_FIELDS.items() if tiled or name != "tile"}
    rows = [row for name in layers for row in data_columns(name, fields)] + data_columns("points", POINT_FIELDS)
    for sql in (_DATA_COLUMNS, _DATA_COLUMN_CONSTRAINTS):
        _ogr_sql(ds, sql)
    for table in ("gpkg_data_columns", "gpkg_data_column_constraints"):
        _ogr_sql(ds, "INSERT INTO gpkg_extensions (table_name, column_name, extension_name, definition, scope) "
                     f"VALUES ('{table}', NULL, 'gpkg_schema', 'http://www.geopackage.org/spec121/#extension_schema', "
                     "'read-write')")
    values = ", ".join("(" + ", ".join(_sql_text(v) for v in row) + ")" for row in rows)
    _ogr_sql(ds, f"INSERT INTO gpkg_data_columns (table_name, column_name, name, title, description) VALUES {values}")


def _add_fields(layer, fields):
    for name, kind in fields:
        field = ogr.FieldDefn(name, kind)
        if name in ("tri_id", "v1", "v2", "v3", "pt_id", "level"):
            field.SetNullable(False)
        _ogr_ok(layer.CreateField(field), f"field {name}")


def _add_row(table, values):
    feature = ogr.Feature(table.GetLayerDefn())
    for key, value in values.items():
        if value is None:
            feature.SetFieldNull(key)
        else:
            feature.SetField(key, value)
    _ogr_ok(table.CreateFeature(feature), f"row of {table.GetName()}")


def _sql_text(value):
    return "'" + str(value).replace("'", "''") + "'"


def _ogr_call(fn, *args):
    """GDAL returns None on failure unless the host enabled exceptions; both end here."""
    gdal.ErrorReset()
    result = fn(*args)
    if result is None:
        raise OSError(f"GDAL: {gdal.GetLastErrorMsg() or 'failed'}")
    return result


def _ogr_sql(ds, sql):
    gdal.ErrorReset()
    result = ds.ExecuteSQL(sql)
    if result is not None:
        ds.ReleaseResultSet(result)
    if gdal.GetLastErrorType() >= gdal.CE_Failure:
        raise OSError(f"GDAL: {sql}: {gdal.GetLastErrorMsg()}")


def _ogr_ok(err, what):
    if err != 0:
        raise OSError(f"GDAL: cannot write {what}: {gdal.GetLastErrorMsg() or f'error {err}'}")


def _json_default(value):
    """numpy values in Hierarchy.options become plain JSON; anything else its text."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    return str(value)
