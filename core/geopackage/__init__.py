# SPDX-License-Identifier: GPL-2.0-or-later
"""A Hierarchy as one GeoPackage, and back.

schema.py makes the file and its tables with OGR, writer.py bulk-inserts the triangles and points
(parts.py builds and binds their rows, here or in worker processes; rtree.py packs the spatial
indexes), reader.py reads a file back into a Hierarchy.
"""
from .parts import GEOMETRY_COLUMN
from .reader import read_geopackage, read_with_points
from .schema import plugin_version
from .writer import write_geopackage

__all__ = ["write_geopackage", "read_geopackage", "read_with_points", "GEOMETRY_COLUMN", "plugin_version"]
