# SPDX-License-Identifier: GPL-2.0-or-later
"""The whole job: a DEM file in, a hierarchy GeoPackage out, in one piece or in tiles, in this
process, in worker processes or on a Dask cluster.

The command line (core/__main__.py) and the QGIS algorithm (aht_qgis/hierarchicaltin.py) call
run() and only translate their arguments and their feedback.
"""
import contextlib
import functools
import os
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from .dem import filled_heights, read_dem
from .engine import triangulate
from .errors import InputError
from .geopackage import write_geopackage
from .options import Options, parse_tolerances
from .parallel.pool import check_workers, run_tasks, shared_pool
from .safe_output import check_output_path, part_name, remove_stale_parts
from .tiling.merge import TileScan
from .tiling.tiles import check_tile_size, plan_tiles, roughness, run_tile

# Share of the progress bar for each stage, about their share of the time on a whole SRTM tile.
READ_END, BUILD_END = 0.02, 0.60
# Tiled: the plan, then the tiles, then the writer.
PLAN_END, TILES_END = 0.05, 0.75
# The tiles' part files are touched this often, so that no run's clean-up of stale part files
# (safe_output.remove_stale_parts, this run's own writer included) takes them for a killed run's.
TOUCH_SECONDS = 60.0


@dataclass(frozen=True)
class Run:
    """What run() made: the hierarchy written (for a tiled run the merged one: its levels'
    figures) and the warnings about the DEM."""

    hierarchy: object
    warnings: tuple


def build_hierarchy(z, valid=None, spacing=(1.0, 1.0), tolerances=(10.0,), options=None, **keywords):
    """The engine's build_hierarchy (engine/triangulate.py), with start vertices on nodata posts
    given heights by GDAL's fill (dem.filled_heights)."""
    keywords.setdefault("fill_heights", filled_heights)
    return triangulate.build_hierarchy(z, valid, spacing, tolerances, options, **keywords)


def run(dem, output, tolerances, options=None, *, band=1, tile_size=0, workers=1, scheduler=None, progress=None,
        is_cancelled=None, log=None, on_stage=None, on_level=None, on_warning=None, styles=None):
    """Triangulate the DEM file `dem` into `tolerances` levels and write the GeoPackage `output`.

    options: the engine's (options.Options; None: the defaults). tile_size: posts of a tile's side
    (0: the DEM in one piece); workers: processes on this machine (1: this one, 0: one per core),
    for the tiles and for binding the GeoPackage's rows; scheduler: a dask.distributed scheduler's
    address, for the tiles. Everything is checked before any work.

    progress(fraction) over the whole run, is_cancelled() (a cancel raises Cancelled, nothing
    is written), log(message) for details; on_stage(stage, **details) as each stage starts:
    "read", "level" (number, count, tolerance: untiled only), "tiles" (tile_size), "write";
    on_level(number, summary) as each level ends (untiled only; build_hierarchy's); on_warning
    (message) for each warning about the DEM, as soon as it is known."""
    progress = progress or (lambda fraction: None)
    is_cancelled = is_cancelled or (lambda: False)
    log = log or (lambda message: None)
    on_stage = on_stage or (lambda stage, **details: None)
    options = Options.given(options)
    tolerances = parse_tolerances(tolerances)
    options.caps(len(tolerances))  # a count of caps that does not fit is refused now, not after the read
    check_workers(workers)
    if tile_size:
        check_tile_size(tile_size)
    elif scheduler:
        raise InputError("scheduler: a Dask scheduler shares out tiles: expected a tile size too")
    check_output_path(output, inputs=[dem])
    job = _tiled if tile_size else _whole
    made = job(dem, output, tolerances, options, band=band, tile_size=tile_size, workers=workers,
               scheduler=scheduler, progress=progress, is_cancelled=is_cancelled, log=log, on_stage=on_stage,
               on_level=on_level, on_warning=on_warning or (lambda message: None), styles=styles)
    progress(1.0)
    return made


def _whole(path, output, tolerances, options, *, band, workers, progress, is_cancelled, log, on_stage, on_level,
           on_warning, styles, **_):
    """The DEM in one piece, triangulated in this process."""
    on_stage("read")
    dem = read_dem(path, band=band)
    for warning in dem.warnings:
        on_warning(warning)
    progress(READ_END)
    shown = [0]

    def level_progress(fraction):
        level = min(int(fraction * len(tolerances)) + 1, len(tolerances))
        if level != shown[0] and fraction < 1.0:
            shown[0] = level
            on_stage("level", number=level, count=len(tolerances), tolerance=tolerances[level - 1])
        progress(READ_END + (BUILD_END - READ_END) * fraction)

    hierarchy = build_hierarchy(dem.z, dem.valid, dem.spacing, tolerances, options, progress=level_progress,
                                is_cancelled=is_cancelled, on_level=on_level)
    on_stage("write")
    write_geopackage(output, hierarchy, dem, progress=lambda f: progress(BUILD_END + (1.0 - BUILD_END) * f),
                     is_cancelled=is_cancelled, log=log, styles=styles, workers=workers)
    return Run(hierarchy, tuple(dem.warnings))


def _tiled(path, output, tolerances, options, *, band, tile_size, workers, scheduler, progress, is_cancelled, log,
           on_stage, on_warning, styles, **_):
    """Tile by tile, the seams fixed first (tiling/); the tiles' results wait in part files beside
    the output, removed whatever happens, and are merged into one GeoPackage."""
    on_stage("tiles", tile_size=tile_size)
    plan = plan_tiles(path, tile_size, tolerances, options, band=band, is_cancelled=is_cancelled)
    progress(PLAN_END)
    folder, base = os.path.split(os.path.abspath(os.fspath(output)))
    remove_stale_parts(folder, log)
    prefix, _ = part_name(base)
    parts, warnings = {}, list(plan.dem.warnings)
    scan = TileScan(len(plan.tasks), plan.dem.shape, len(plan.tolerances))

    def keep(result):  # here, as each tile ends: the merge's scan of it, then its arrays wait on disk
        scan.add(result.index, result.arrays)
        fd, name = tempfile.mkstemp(prefix=prefix, suffix=".part.npz", dir=folder)
        parts[result.index] = name
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **result.arrays)
        warnings.extend(w for w in result.warnings if w not in warnings)
        progress(PLAN_END + (TILES_END - PLAN_END) * len(parts) / len(plan.tasks))

    touched = [time.monotonic()]

    def alive():  # asked often all along the run: the cancel, and the part files kept fresh
        if time.monotonic() - touched[0] >= TOUCH_SECONDS:
            touched[0] = time.monotonic()
            for name in parts.values():
                try:
                    os.utime(name)
                except OSError:
                    pass
        return is_cancelled()

    try:
        # Roughest first (by their seams' vertices): the last tiles to end are then small ones.
        order = sorted(plan.tasks, key=lambda task: -roughness(task))
        # The rows are bound on this machine: with a scheduler, by one process per core here, started
        # for the writer; without, by the processes that ran the tiles.
        with contextlib.nullcontext() if scheduler else shared_pool(workers):
            run_tasks(run_tile, order, workers=workers, scheduler=scheduler, is_cancelled=alive, on_result=keep)
            merged = scan.merge(functools.partial(_load_part, parts), plan.dem.spacing, plan.tolerances,
                                options.method, plan.options, plan.size, alive)
            alive()
            on_stage("write")
            write_geopackage(output, merged, plan.dem, progress=lambda f: progress(TILES_END + (1 - TILES_END) * f),
                             is_cancelled=alive, log=log, styles=styles, workers=0 if scheduler else workers)
    finally:
        for name in parts.values():
            try:
                os.remove(name)
            except OSError:
                pass
    for warning in warnings:
        on_warning(warning)
    return Run(merged, tuple(warnings))


def _load_part(parts, i):
    """Tile i's result arrays from its part file (picklable with the dict, for the writer's workers)."""
    return np.load(parts[i])
