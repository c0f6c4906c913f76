# SPDX-License-Identifier: GPL-2.0-or-later
"""Adaptive hierarchical triangulation of a DEM (Scarlatos & Pavlidis), without QGIS.

    run("N44W072.hgt", "tin.gpkg", [80, 40, 20, 10])             # the whole job (pipeline.py)

    dem = read_dem("N44W072.hgt")                                   # or step by step
    h = build_hierarchy(dem.z, dem.valid, dem.spacing, [80, 40, 20, 10], Options(flips=False))
    write_geopackage("tin.gpkg", h, dem)

The layers, each a sub-package importing only those before it: engine/ (the triangulation, numpy
only), geopackage/ (writing and reading the file), parallel/ (worker processes, Dask), tiling/
(tiled runs), tools/ (what uses a hierarchy: extract, sample, export). At the top: the errors, the
hierarchy records, the options, the DEM reader and the pipeline.
"""
from .dem import Dem, read_dem
from .errors import Cancelled, InputError, OutputError
from .geopackage import read_geopackage, write_geopackage
from .hierarchy import SPLIT_NAMES, Hierarchy, Level
from .options import Options, parse_tolerances
from .pipeline import build_hierarchy, run
from .safe_output import check_output_path

__all__ = ["run", "build_hierarchy", "read_dem", "write_geopackage", "read_geopackage", "check_output_path",
           "parse_tolerances", "Options", "Dem", "Hierarchy", "Level", "SPLIT_NAMES", "InputError", "OutputError",
           "Cancelled"]
