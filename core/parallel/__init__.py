# SPDX-License-Identifier: GPL-2.0-or-later
"""Parallel runs: worker processes on this machine (pool.py) and a Dask cluster (cluster.py), for
the tiles and for the GeoPackage writer's parts."""
