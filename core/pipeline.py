# SPDX-License-Identifier: GPL-2.0-or-later
"""The whole job: a DEM file in, a hierarchy GeoPackage out, in one piece or in tiles, in this
process, in worker processes or on a Dask cluster.

The command line (core/__main__.py) and the QGIS algorithm (aht_qgis/hierarchicaltin.py) call
run() and only translate their arguments and their feedback.
"""
import contextlib
import functools
import os
import subprocess
from dataclasses import dataclass

import numpy as np

from .dem import filled_heights, read_dem, relief
from .engine import compiled, triangulate
from .engine.inputs import BYTES_PER_POST, available_memory
from .errors import InputError, OutputError
from .geopackage import write_geopackage
from .geopackage.writer import PART_ROWS
from .options import AUTOMATIC_TERRAIN, Options, automatic_tolerances, is_automatic, parse_tolerances
from .parallel.pool import check_workers, pool_size, python_executable, run_tasks, shared_pool
from .safe_output import RunDirectory, check_output_path
from .tiling.merge import TileScan
from .tiling.tiles import check_tile_size, plan_tiles, roughness, run_tile

# Share of the progress bar for each stage, about their share of the time on a whole SRTM tile.
READ_END, BUILD_END = 0.02, 0.60
# Tiled: the plan, then the tiles, then the writer.
PLAN_END, TILES_END = 0.05, 0.75
# Memory a worker process takes: Python, NumPy and GDAL (91 MB with tiles of 101 posts on N44W072),
# then a tile's posts as a whole run takes them; or a part of the GeoPackage writer's.
WORKER_BYTES, WRITER_WORKER_BYTES = 90 << 20, 200 << 20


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
        is_cancelled=None, log=None, on_info=None, on_stage=None, on_level=None, on_warning=None, styles=None):
    """Triangulate the DEM file `dem` into `tolerances` levels and write the GeoPackage `output`.

    tolerances: one per level, coarsest first, as numbers or text ("80, 40, 20"), or "auto": a
    series from the DEM's relief (options.automatic_tolerances), said through on_info.

    options: the engine's (options.Options; None: the defaults). tile_size: posts of a tile's side
    (0: the DEM in one piece); workers: processes on this machine (1: this one, 0: one per core),
    for the tiles and for binding the GeoPackage's rows; scheduler: a dask.distributed scheduler's
    address, for the tiles. Everything is checked before any work.

    progress(fraction) over the whole run, is_cancelled() (a cancel raises Cancelled, nothing
    is written), log(message) for details, on_info(message) for what the user should read (the
    tolerances as read, before any work); on_stage(stage, **details) as each stage starts: "read",
    "level" (number, count, tolerance: untiled only, each after the level above ended), "tiles"
    (tile_size), "write"; on_level(number, summary) as each level ends (untiled only;
    build_hierarchy's summary and the count of levels); on_warning(message) for each warning about
    the DEM as soon as it is known, and at the end for each level that adds nothing (level_warnings)."""
    progress = progress or (lambda fraction: None)
    is_cancelled = is_cancelled or (lambda: False)
    log = log or (lambda message: None)
    on_info = on_info or (lambda message: None)
    on_stage = on_stage or (lambda stage, **details: None)
    on_warning = on_warning or (lambda message: None)
    options = Options.given(options)
    automatic = is_automatic(tolerances)
    if not automatic:
        tolerances = parse_tolerances(tolerances)
        options.caps(len(tolerances))  # a count of caps that does not fit is refused now, not after the read
    check_workers(workers)
    if tile_size:
        check_tile_size(tile_size)
    elif scheduler:
        raise InputError("scheduler: a Dask scheduler shares out tiles: expected a tile size too")
    check_output_path(output, inputs=[dem])
    if tile_size and scheduler:
        from .parallel.cluster import check_scheduler  # Dask is imported only for a cluster run
        check_scheduler(scheduler)
    if automatic:
        read_dem(dem, band, header_only=True)  # the file's own problems first, said as for any run
        heights = relief(dem, band)
        kind = tolerances.strip().lower()
        tolerances = automatic_tolerances(heights.height, heights.step, kind)
        options.caps(len(tolerances))
        which = "terrain tolerances (the geometric errors of terrain zooms)" if kind == AUTOMATIC_TERRAIN else \
            "tolerances"
        read = (f"Automatic {which} from the DEM's relief ({heights.height:g} m, heights in steps of "
                f"{heights.step:g} m): {_listed(tolerances)}")
    else:
        read = f"Tolerances read as {_listed(tolerances)}"
    job = _tiled if tile_size else _whole
    # Said once the DEM is read, as the work starts: a refusal before it stays one line. Then which
    # path the engine runs (numba's kernels or numpy: engine/compiled.py), choosing it.
    with compiled.for_run() as engine_path:
        made = job(dem, output, tolerances, options, band=band, tile_size=tile_size, workers=workers,
                   scheduler=scheduler, progress=progress, is_cancelled=is_cancelled, log=log, on_info=on_info,
                   on_stage=on_stage, on_level=on_level, on_warning=on_warning, styles=styles,
                   on_read=lambda posts: (on_info(read), on_info(engine_path(posts))))
    for warning in level_warnings(made.hierarchy):
        on_warning(warning)
    progress(1.0)
    return made


def warm_engine_in_background(python=None):
    """Compile numba's kernels (engine/compiled.py) into their cache in a process of its own (the
    interpreter `python`, by default the one worker processes run), at low priority, where they
    are not cached yet: the plugin calls it as QGIS desktop starts, so that the first large run
    finds them compiled (that takes ~7 s, once per numba and aht version). Returns the process,
    or None where there is nothing to do."""
    if not compiled.cold():
        return None
    # The folder holding the top package: the plugins folder (aht.core.engine) or a clone (core.engine).
    root = os.path.abspath(compiled.__file__)
    for _ in compiled.__package__.split("."):
        root = os.path.dirname(root)
    code = f"import os\nos.nice(10)\nfrom {compiled.__package__} import compiled\ncompiled.describe()"
    return subprocess.Popen([python or python_executable(), "-c", code], cwd=os.path.dirname(root),
                            env={**os.environ, "AHT_NUMBA": "1"}, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _listed(tolerances):
    return (f"{', '.join(f'{t:g}' for t in tolerances)} m: {len(tolerances)} level"
            + ("" if len(tolerances) == 1 else "s"))


def level_warnings(hierarchy):
    """A warning for each level that adds nothing: level 1 no more triangles than the start (its
    tolerance is above the DEM's relief nearly everywhere), or a level no more than the level above."""
    said = []
    levels = hierarchy.levels
    start = hierarchy.initial_triangles
    if levels and start and levels[0].n_triangles <= start:
        said.append(f"level 1 ({levels[0].tolerance:g} m) has no more triangles than the start ({start:,}): its "
                    "tolerance is above the DEM's relief nearly everywhere; choose smaller tolerances, or auto "
                    "(from the DEM's relief)")
    for k in range(1, len(levels)):
        if levels[k].n_triangles <= levels[k - 1].n_triangles:
            said.append(f"level {k + 1} ({levels[k].tolerance:g} m) adds nothing to level {k} "
                        f"({levels[k - 1].tolerance:g} m): {levels[k].n_triangles:,} triangles in both; choose "
                        "tolerances further apart")
    return said


def _whole(path, output, tolerances, options, *, band, workers, progress, is_cancelled, log, on_info, on_read, on_stage,
           on_level, on_warning, styles, **_):
    """The DEM in one piece, triangulated in this process."""
    on_stage("read")
    dem = read_dem(path, band=band)
    on_read(dem.z.size)
    for warning in dem.warnings:
        on_warning(warning)
    progress(READ_END)
    count = len(tolerances)

    def level_ended(number, summary):  # then, and only then, the next level's stage
        if on_level is not None:
            on_level(number, dict(summary, count=count))
        if number < count:
            on_stage("level", number=number + 1, count=count, tolerance=tolerances[number])

    on_stage("level", number=1, count=count, tolerance=tolerances[0])
    hierarchy = build_hierarchy(dem.z, dem.valid, dem.spacing, tolerances, options,
                                progress=lambda f: progress(READ_END + (BUILD_END - READ_END) * f),
                                is_cancelled=is_cancelled, on_level=level_ended)
    on_stage("write")
    workers = pool_size(workers, _writer_jobs(hierarchy), WRITER_WORKER_BYTES, "parts of the GeoPackage", on_info,
                        available_memory())
    write_geopackage(output, hierarchy, dem, progress=lambda f: progress(BUILD_END + (1.0 - BUILD_END) * f),
                     is_cancelled=is_cancelled, log=log, styles=styles, workers=workers)
    return Run(hierarchy, tuple(dem.warnings))


def _tiled(path, output, tolerances, options, *, band, tile_size, workers, scheduler, progress, is_cancelled, log,
           on_info, on_read, on_stage, on_warning, styles, **_):
    """Tile by tile, the seams fixed first (tiling/); the tiles' results wait in part files in the run's
    private directory beside the output (safe_output.RunDirectory, the writer's too), removed whatever
    happens, and are merged into one GeoPackage."""
    on_stage("tiles", tile_size=tile_size)
    header = read_dem(path, band, header_only=True)
    on_read(header.z.size)
    plan = plan_tiles(path, tile_size, tolerances, options, band=band, is_cancelled=is_cancelled)
    progress(PLAN_END)
    if not scheduler:  # no more processes than tiles, nor than memory holds
        posts = min(tile_size, plan.dem.shape[0]) * min(tile_size, plan.dem.shape[1])
        workers = pool_size(workers, len(plan.tasks), WORKER_BYTES + BYTES_PER_POST * posts, "tiles", on_info,
                            available_memory())
    parts, warnings = {}, list(plan.dem.warnings)
    scan = TileScan(len(plan.tasks), plan.dem.shape, len(plan.tolerances))

    def keep(result):  # here, as each tile ends: the merge's scan of it, then its arrays wait on disk
        scan.add(result.index, result.arrays)
        name = f"tile-{result.index}.npz"
        with run.create(name) as f:
            np.savez(f, **result.arrays)
        parts[result.index] = run.file(name)
        warnings.extend(w for w in result.warnings if w not in warnings)
        progress(PLAN_END + (TILES_END - PLAN_END) * len(parts) / len(plan.tasks))

    def alive():  # asked often all along the run: the cancel
        return is_cancelled()

    run = RunDirectory.made(os.path.dirname(os.path.abspath(os.fspath(output))), log)
    try:
        # Roughest first (by their seams' vertices): the last tiles to end are then small ones.
        order = sorted(plan.tasks, key=lambda task: -roughness(task))
        # The rows are bound on this machine: with a scheduler, by one process per core here, started
        # for the writer; without, by the processes that ran the tiles.
        with contextlib.nullcontext() if scheduler else shared_pool(workers):
            run_tasks(run_tile, order, workers=workers, scheduler=scheduler, is_cancelled=alive, on_result=keep,
                      say=on_info)
            merged = scan.merge(functools.partial(_load_part, parts), plan.dem.spacing, plan.tolerances,
                                options.method, plan.options, plan.size, alive)
            alive()
            on_stage("write")
            write_geopackage(output, merged, plan.dem, progress=lambda f: progress(TILES_END + (1 - TILES_END) * f),
                             is_cancelled=alive, log=log, styles=styles, workers=0 if scheduler else workers,
                             run=run)
    finally:
        run.close()
    for warning in warnings:
        on_warning(warning)
    return Run(merged, tuple(warnings))


def _writer_jobs(hierarchy):
    """The jobs the GeoPackage writer shares out to its workers: per table (the levels', the points'),
    its R*tree, then its rows in parts."""
    rows = [level.n_triangles for level in hierarchy.levels] + [hierarchy.n_points]
    return sum(1 + -(-n // PART_ROWS) for n in rows)


def _load_part(parts, i):
    """Tile i's result arrays from its part file, a safe_output.RunFile (picklable with the dict, for the
    writer's workers): read as they are asked for, never unpickled."""
    return _TileResults(parts[i].open(), own_fid=True, allow_pickle=False)


class _TileResults(np.lib.npyio.NpzFile):
    """A tile's part file: an array that is not there or not numbers (no pickle is ever loaded) fails the
    run as its output's."""

    def __getitem__(self, key):
        try:
            return super().__getitem__(key)
        except (KeyError, ValueError) as e:
            raise OutputError(f"a tile's results in the run's folder are not those the run wrote ({e}); "
                              "nothing was written") from None
