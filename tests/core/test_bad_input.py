# SPDX-License-Identifier: GPL-2.0-or-later
"""Issue 6, through the core: bad input gets a clear error, faults lose nothing.

Only what test_dem.py, test_engine.py and test_geopackage.py do not check already: those cover a
missing file, a GeoJSON vector, a text file, a 1 x 5 raster, bands 0 and 3, a raster rotated in both
terms, a declared all-nodata raster, absurd heights through read_dem, the tolerance, percent and cap
checks of build_hierarchy, the missing or folder or .shp targets, os.access saying no, a cancel or
a failure in the middle of the write, and Ctrl-C of the command line.
"""
import os
import re
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest
from osgeo import gdal

import core
import core.engine.inputs
import core.pipeline
import core.engine.mesh
import core.engine.triangulate
from core import Cancelled, InputError, build_hierarchy, check_output_path, read_dem, write_geopackage
from core import __main__ as cli
from core.engine import compiled
from odd_files import tif, vector

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SAMPLE_DEM = os.path.join(REPO, "resources", "mount_washington_srtm3.tif")
OLD = b"the previous result, which a failed run must leave alone\n" * 50
HUGE_VRT = """<VRTDataset rasterXSize="{cols}" rasterYSize="{rows}">
  <SRS>EPSG:32610</SRS>
  <GeoTransform>500000, 1, 0, 4000000, 0, -1</GeoTransform>
  <VRTRasterBand dataType="Float32" band="1"/>
</VRTDataset>
"""


def text(path):
    path.write_text("elevation,x,y\n1,2,3\n")
    return str(path)


def huge_vrt(path, cols, rows):
    """A raster of cols x rows posts in a few bytes: a VRT band without sources."""
    path.write_text(HUGE_VRT.format(cols=cols, rows=rows))
    return str(path)


def old_output(folder):
    target = folder / "out.gpkg"
    target.write_bytes(OLD)
    return target


def assert_untouched(folder, target=None):
    """Nothing was created in `folder`; `target`, when given, still holds the old bytes."""
    if target is None:
        assert os.listdir(folder) == [], f"a failed run left {os.listdir(folder)}"
    else:
        assert os.listdir(folder) == [target.name], f"a failed run left {os.listdir(folder)}"
        assert target.read_bytes() == OLD, "a failed run changed the existing file"


def terrain(rows=30, cols=40):
    r, c = np.mgrid[0:rows, 0:cols]
    return 500 + 40 * np.sin(r / 4.0) * np.cos(c / 5.0) + 3.0 * r


# -- the DEM ----------------------------------------------------------------------------

@pytest.mark.parametrize("make_input, message", [
    (lambda d: text(d / "dem.tif"),
     r"^dem\.tif: GDAL cannot open it as a raster \(.+\): expected a DEM raster such as GeoTIFF"),
    (lambda d: vector(d / "points.gpkg", "GPKG"),
     r"^points\.gpkg is a vector file \(GPKG\), not a raster: expected a DEM raster$"),
    (lambda d: vector(d / "points.shp", "ESRI Shapefile"),
     r"^points\.shp is a vector file \(ESRI Shapefile\), not a raster: expected a DEM raster$"),
    (lambda d: tif(d / "post.tif", [[5.0]]),
     r"^post\.tif is 1 x 1 posts: no triangle can be made, expected at least 2 rows and 2 columns$"),
    (lambda d: tif(d / "column.tif", [[5.0]] * 6),
     r"^column\.tif is 1 x 6 posts: no triangle can be made"),
    (lambda d: tif(d / "shear2.tif", terrain(), gt=(500000.0, 10.0, 3.0, 4000000.0, 0.0, -10.0)),
     r"^shear2\.tif has a rotated geotransform \(terms 3, 0\): expected a north-up grid; warp it first \(gdalwarp"),
    (lambda d: tif(d / "shear4.tif", terrain(), gt=(500000.0, 10.0, 0.0, 4000000.0, -3.0, -10.0)),
     r"^shear4\.tif has a rotated geotransform \(terms 0, -3\): expected a north-up grid; warp it first"),
    (lambda d: tif(d / "nan.tif", np.full((4, 5), np.nan)),
     r"^nan\.tif: every post of band 1 is nodata: nothing to triangulate$"),
], ids=["text-named-dem.tif", "geopackage", "shapefile", "one-post", "one-column", "rotated-term-2",
        "rotated-term-4", "all-nan"])
def test_read_dem_names_the_problem(tmp_path, make_input, message):
    path = make_input(tmp_path)
    with pytest.raises(InputError, match=message):
        read_dem(path)


@pytest.mark.parametrize("value, shown", [(-np.inf, "-inf"), (1e30, "1e+30"), (-3.4e38, "-3.4e+38")])
def test_build_hierarchy_calls_absurd_heights_an_undeclared_nodata(value, shown):
    z = terrain().astype(np.float32)
    z[1, 2] = value
    shown = re.escape(shown)
    with pytest.raises(InputError, match=rf"^elevation holds {shown} at 1 post \(first at row 1, column 2\).*"
                                         r"probably a nodata value the file does not declare\. "
                                         rf"Declare it \(gdal_translate -a_nodata {shown} IN OUT\.tif"):
        build_hierarchy(z, None, (30, 30), (10,))
    valid = np.ones(z.shape, bool)
    valid[1, 2] = False  # declared, the same value is a void
    assert build_hierarchy(z, valid, (30, 30), (10,)).levels[0].n_triangles >= 2


@pytest.mark.parametrize("tolerances, kw, message", [
    ((80, 0), {}, r"^tolerances: expected positive heights, got 0 \(a decimal comma\? write decimals with a point"),
    (tuple(range(170, 0, -10)), {}, r"^tolerances: at most 16 levels, got 17$"),
    ((80, 40), {"percent": -5}, r"^percent: expected a number in \(0, 100\], got -5$"),
    ((80, 40), {"percent": 150}, r"^percent: expected a number in \(0, 100\], got 150$"),
], ids=["tolerance-zero", "17-levels", "percent-minus-5", "percent-150"])
def test_build_hierarchy_names_the_bad_option(tolerances, kw, message):
    with pytest.raises(InputError, match=message):
        build_hierarchy(terrain(), None, (30, 30), tolerances, **kw)


# -- the output ---------------------------------------------------------------------------

@pytest.fixture
def unwritable_folder(tmp_path):
    """A folder nobody can create a file in, root included: `chattr +i` (root), mode 555 (others).

    Yields (folder, existing file in it)."""
    folder = tmp_path / "locked"
    folder.mkdir()
    target = old_output(folder)
    locked = subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0
    if not locked and os.geteuid() != 0:
        os.chmod(folder, 0o555)
    try:
        try:
            (folder / "probe").write_bytes(b"")
        except OSError:
            pass
        else:
            os.remove(folder / "probe")
            pytest.skip("cannot make a folder unwritable here (no chattr +i on this filesystem)")
        yield folder, target
    finally:
        if locked:
            subprocess.run(["chattr", "-i", str(folder)], check=True)
        os.chmod(folder, 0o755)


def test_a_folder_that_refuses_files_is_refused_before_any_work(make, unwritable_folder):
    folder, target = unwritable_folder
    h = make.grid()
    for path in (folder / "new.gpkg", target):
        with pytest.raises(InputError, match=f"^cannot write in the folder {folder}.*: choose another folder$"):
            check_output_path(path)
        with pytest.raises(InputError, match=f"^cannot write in the folder {folder}"):
            write_geopackage(path, h, make.dem(np.zeros(h.shape)))
    assert_untouched(folder, target)


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux /proc")
def test_proc_is_refused_before_any_work_even_as_root(tmp_path, monkeypatch, capsys):
    """/proc takes no new file, even from root, for whom os.access() says yes."""
    target = "/proc/aht_test_output.gpkg"
    with pytest.raises(InputError, match=r"^cannot write in the folder /proc\b.*: choose another folder$"):
        check_output_path(target)

    def read_dem_too_early(*args, **kwargs):
        raise AssertionError("the DEM was read before the output was checked")
    monkeypatch.setattr(core.pipeline, "read_dem", read_dem_too_early)
    assert cli.main([SAMPLE_DEM, target, "--tolerances", "80,40", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot write in the folder /proc") and len(err.strip().splitlines()) == 1, err
    assert not os.path.exists(target)


# -- a DEM too large for memory -----------------------------------------------------------

def test_read_dem_states_the_estimate_before_reading_the_band(tmp_path, monkeypatch):
    path = huge_vrt(tmp_path / "big.vrt", cols=3000, rows=2000)
    monkeypatch.setattr(core.engine.inputs, "available_memory", lambda: 1.0e9)

    def too_early(*args, **kwargs):
        raise AssertionError("the band was read before the memory check")
    monkeypatch.setattr(gdal.Band, "ReadAsArray", too_early)
    need = re.escape(f"{3000 * 2000 * core.engine.inputs.BYTES_PER_POST / 1e9:.1f}")
    with pytest.raises(InputError, match=rf"^big\.vrt: 3000 x 2000 posts would need about {need} GB of memory, "
                                         r"1\.0 GB is available: crop the DEM \(gdal_translate -srcwin.*\) or "
                                         r"resample it to coarser posts \(gdalwarp -tr\) and run again$"):
        read_dem(path)


def test_a_dem_larger_than_any_memory_is_refused_without_help(tmp_path):
    need = re.escape(f"{1e12 * core.engine.inputs.BYTES_PER_POST / 1e9:.1f}")
    with pytest.raises(InputError, match=rf"^huge\.vrt: 1000000 x 1000000 posts would need about {need} GB "
                                         r"of memory, [0-9.]+ GB is available: crop the DEM"):
        read_dem(huge_vrt(tmp_path / "huge.vrt", cols=1_000_000, rows=1_000_000))


def test_build_hierarchy_refuses_before_allocating(monkeypatch):
    monkeypatch.setattr(core.engine.inputs, "available_memory", lambda: 1.0e9)

    def too_early(*args, **kwargs):
        raise AssertionError("the grid was built before the memory check")
    monkeypatch.setattr(core.engine.triangulate, "Grid", too_early)
    z = np.broadcast_to(np.float32(100.0), (3000, 3000))  # 9 M posts in no memory: a stride-0 view
    tracemalloc.start()
    try:
        need = re.escape(f"{9e6 * core.engine.inputs.BYTES_PER_POST / 1e9:.1f}")
        with pytest.raises(InputError, match=rf"^elevation: 3000 x 3000 posts would need about {need} GB of "
                                             r"memory, 1\.0 GB is available: crop the DEM"):
            build_hierarchy(z, None, (30, 30), (10,))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6, f"{peak / 1e6:.0f} MB allocated before the refusal"


def test_cli_memory_refusal_is_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(core.engine.inputs, "available_memory", lambda: 1.0e5)
    target = old_output(tmp_path)
    assert cli.main([SAMPLE_DEM, str(target), "--tolerances", "80,40", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: mount_washington_srtm3.tif: 200 x 200 posts would need about") and "GB" in err
    assert len(err.splitlines()) == 1, err
    assert_untouched(tmp_path, target)


# -- faults: a cancel or an exception in the middle of a level ---------------------------

def run_like_the_cli(target, is_cancelled=None, progress=None):
    """What `python3 -m core` does: read, triangulate, write."""
    dem = read_dem(SAMPLE_DEM)
    h = build_hierarchy(dem.z, dem.valid, dem.spacing, (80, 40, 20), is_cancelled=is_cancelled, progress=progress)
    write_geopackage(target, h, dem, is_cancelled=is_cancelled)


def calls_into_level_2():
    """How many is_cancelled() calls a run makes before it is well into its second of three levels."""
    calls, fraction = [], [0.0]

    def count():
        calls.append(fraction[0])
        return False
    dem = read_dem(SAMPLE_DEM)
    build_hierarchy(dem.z, dem.valid, dem.spacing, (80, 40, 20), is_cancelled=count,
                    progress=lambda f: fraction.__setitem__(0, f))
    n = next(i for i, f in enumerate(calls) if f > 0.45)
    assert calls[n] < 0.6, "no is_cancelled() call in the middle of level 2"
    return n


@pytest.mark.parametrize("existing", [False, True], ids=["no-file", "existing-file"])
def test_cancel_in_the_middle_of_a_level_writes_nothing(tmp_path, existing):
    n = calls_into_level_2()
    target = old_output(tmp_path) if existing else tmp_path / "out.gpkg"
    calls, seen = [], []

    def cancel_after_n():
        calls.append(1)
        return len(calls) > n
    with pytest.raises(Cancelled):
        run_like_the_cli(target, is_cancelled=cancel_after_n, progress=seen.append)
    assert len(calls) == n + 1, "the run went on after is_cancelled() said yes"
    assert 1 / 3 < seen[-1] < 2 / 3, f"cancelled at {seen[-1]:.3f}, not in the middle of level 2"
    assert_untouched(tmp_path, target if existing else None)


def test_cli_cancel_in_the_middle_of_a_level_leaves_the_existing_file(tmp_path, monkeypatch, capsys):
    n = calls_into_level_2()
    target = old_output(tmp_path)
    calls = []

    def cancel_after_n(self):
        calls.append(1)
        return len(calls) > n
    monkeypatch.setattr(cli._CtrlC, "__call__", cancel_after_n)
    assert cli.main([SAMPLE_DEM, str(target), "--tolerances", "80,40,20", "-q"]) == 130
    # The series as read, said as the work started, then one line for the cancel.
    assert capsys.readouterr().err.strip().splitlines() == ["Tolerances read as 80, 40, 20 m: 3 levels",
                                                            compiled.describe(), "cancelled: nothing was written"]
    assert len(calls) == n + 1
    assert_untouched(tmp_path, target)


@pytest.fixture
def engine_fails(monkeypatch):
    """triangle_stats raises RuntimeError on its 3rd call; returns the list of calls."""
    real = core.engine.raster_stats.triangle_stats
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("injected engine failure")
        return real(*args, **kwargs)
    monkeypatch.setattr(core.engine.raster_stats, "triangle_stats", failing)
    monkeypatch.setattr(core.engine.mesh, "triangle_stats", failing)  # raising=True: fails if mesh stops using it
    return calls


@pytest.mark.parametrize("existing", [False, True], ids=["no-file", "existing-file"])
def test_an_exception_inside_the_engine_writes_nothing(tmp_path, engine_fails, existing):
    target = old_output(tmp_path) if existing else tmp_path / "out.gpkg"
    with pytest.raises(RuntimeError, match="injected engine failure"):
        run_like_the_cli(target)
    assert len(engine_fails) == 3
    assert_untouched(tmp_path, target if existing else None)


# `python3 -m core` in a process of its own, with triangle_stats failing on its 3rd call.
FAILING_CLI = """
import runpy, sys
import core.engine.mesh
real, calls = core.engine.mesh.triangle_stats, []
def failing(*args, **kwargs):
    calls.append(1)
    if len(calls) == 3:
        raise RuntimeError("injected engine failure")
    return real(*args, **kwargs)
core.engine.mesh.triangle_stats = failing
sys.argv[0] = "core"
runpy.run_module("core", run_name="__main__", alter_sys=True)
"""


def run_failing_cli(target):
    return subprocess.run([sys.executable, "-c", FAILING_CLI, SAMPLE_DEM, str(target), "--tolerances", "80,40,20"],
                          capture_output=True, text=True, cwd=REPO, timeout=120, stdin=subprocess.DEVNULL,
                          env=dict(os.environ, GDAL_PAM_ENABLED="NO"))


@pytest.mark.parametrize("existing", [False, True], ids=["no-file", "existing-file"])
def test_cli_engine_exception_exits_non_zero_and_writes_nothing(tmp_path, existing):
    target = old_output(tmp_path) if existing else tmp_path / "out.gpkg"
    done = run_failing_cli(target)
    assert done.returncode != 0, done.stdout + done.stderr
    assert "injected engine failure" in done.stderr
    assert "wrote" not in done.stdout
    assert_untouched(tmp_path, target if existing else None)


def test_cli_engine_exception_is_one_line(tmp_path):
    done = run_failing_cli(tmp_path / "out.gpkg")
    said = done.stderr.strip().splitlines()
    # The work had started: the series as read, and which path the engine runs.
    assert said[0].startswith("Tolerances read as ") and said[1].startswith("engine: "), said
    err = "\n".join(said[2:])
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and "injected engine failure" in err
