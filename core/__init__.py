# SPDX-License-Identifier: GPL-2.0-or-later
"""Adaptive hierarchical triangulation of a DEM (Scarlatos & Pavlidis), without QGIS.

    dem = read_dem("N44W072.hgt")
    h = build_hierarchy(dem.z, dem.valid, dem.spacing, [80, 40, 20, 10])
    write_geopackage("tin.gpkg", h, dem)
"""
from .errors import Cancelled, InputError, OutputError
from .hierarchy import SPLIT_NAMES, Hierarchy, Level
from .inputs import parse_tolerances
from .triangulate import build_hierarchy
from .dem import Dem, read_dem
from .geopackage import read_geopackage, write_geopackage
from .safe_output import check_output_path

__all__ = ["build_hierarchy", "read_dem", "write_geopackage", "read_geopackage", "check_output_path",
           "parse_tolerances", "Dem", "Hierarchy", "Level", "SPLIT_NAMES", "InputError", "OutputError", "Cancelled"]
