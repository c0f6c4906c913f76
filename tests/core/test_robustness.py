# SPDX-License-Identifier: GPL-2.0-or-later
"""Issue 12, through the command line: nothing lost, nothing left behind.

Each case checks the exit status, the message, that no file and no part file is left, and that an
older output at the path is byte for byte what it was. The plugin's side is test_robustness_plugin.py.
"""
import os
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest
from osgeo import gdal, osr

from core import build_hierarchy
from core.safe_output import remove_stale_parts

import data
from invariants import check_hierarchy
from odd_files import tif
from part_files import check_look_alikes, look_alikes, part_files, run_marker, wait_for_part_file

REPO = str(data.REPO)
SAMPLE_DEM = os.path.join(REPO, "resources", "mount_washington_srtm3.tif")
BIG_DEM = data.DEM_DIR / "N44W072.hgt"  # its GeoPackage takes seconds to write: room for a signal
OLD = b"the previous result, which a failed run must leave alone\n" * 50


def cli(*args, wait=True):
    command = [sys.executable, "-m", "core", *map(str, args)]
    if not wait:
        return subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                stdin=subprocess.DEVNULL)
    return subprocess.run(command, cwd=REPO, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=600)


def old_output(folder, name="out.gpkg"):
    target = folder / name
    target.write_bytes(OLD)
    return target


def assert_left_alone(folder, *kept):
    """Only `kept` are in `folder` (no part file), and an old output still holds its bytes."""
    assert sorted(os.listdir(folder)) == sorted(p.name for p in kept), f"left behind: {os.listdir(folder)}"
    for path in kept:
        if path.suffix == ".gpkg" and path.stat().st_size == len(OLD):
            assert path.read_bytes() == OLD, f"{path} was changed"


def refused(done, message, status=2):
    said = done.stderr
    assert done.returncode == status, said
    assert message in said, said
    assert "Traceback" not in said, said


def test_input_and_output_the_same_file_is_refused_and_the_dem_kept(tmp_path):
    dem = tmp_path / "dem.gpkg"  # a DEM stored as a GeoPackage raster
    gdal.Translate(str(dem), SAMPLE_DEM, format="GPKG")
    before = dem.read_bytes()
    done = cli(dem, dem, "--tolerances", "80,40")
    refused(done, f"{dem} is the input {dem}: writing it would destroy what is being read")
    assert dem.read_bytes() == before
    link = tmp_path / "link.gpkg"
    link.symlink_to(dem)
    refused(cli(dem, link, "--tolerances", "80,40"), "writing it would destroy what is being read")
    assert dem.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["dem.gpkg", "link.gpkg"]


@pytest.mark.skipif(not BIG_DEM.is_file(), reason="needs the shared DEM N44W072.hgt")
def test_sigterm_during_the_write_cancels_cleanly_and_keeps_the_old_output(tmp_path):
    target = old_output(tmp_path)
    run = cli(BIG_DEM, target, "--tolerances", "40,20,10,5", "-q", wait=False)
    wait_for_part_file(run, tmp_path)
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 128 + signal.SIGTERM, err
    assert "cancelled: nothing was written" in err and "Traceback" not in err
    assert_left_alone(tmp_path, target)


@pytest.mark.skipif(not BIG_DEM.is_file(), reason="needs the shared DEM N44W072.hgt")
def test_after_a_sigkill_the_next_run_removes_the_stale_part_file(tmp_path):
    target = old_output(tmp_path)
    kept = look_alikes(tmp_path)
    run = cli(BIG_DEM, target, "--tolerances", "40,20,10,5", "-q", wait=False)
    wait_for_part_file(run, tmp_path)
    run.kill()
    run.communicate(timeout=60)
    left = part_files(tmp_path)
    # What a SIGKILL leaves: the old file and the run's directory, its marker naming the killed process.
    assert len(left) == 1 and target.read_bytes() == OLD
    assert run_marker(tmp_path, left[0])["pid"] == run.pid
    done = cli(SAMPLE_DEM, target, "--tolerances", "80")  # the process is gone: no need to wait
    assert done.returncode == 0, done.stderr
    assert part_files(tmp_path) == [] and "left by a run that was killed" in done.stderr
    check_look_alikes(tmp_path, kept)
    assert sorted(os.listdir(tmp_path)) == sorted(["out.gpkg", *kept])


def test_only_our_own_stale_part_files_are_removed(tmp_path):
    """Files named as the part files of old were the user's to lose: no name is proof enough now."""
    kept = look_alikes(tmp_path)
    (tmp_path / ".aht-run-abcd1234").mkdir()  # our name, without a marker: not proven ours
    remove_stale_parts(str(tmp_path))
    check_look_alikes(tmp_path, kept)
    assert sorted(os.listdir(tmp_path)) == sorted([*kept, ".aht-run-abcd1234"])


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small tmpfs needs root")
def test_a_full_disk_says_so_in_one_line_and_leaves_nothing(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        target = old_output(disk)
        done = cli(SAMPLE_DEM, target, "--tolerances", "80,40,20,10")
        assert done.returncode == 1, done.stderr
        errors = [line for line in done.stderr.splitlines() if line.startswith("error")]
        assert errors == [f"error: the disk is full at {disk}: free some space or choose another folder "
                          "(out.gpkg was not written; an existing one is kept)"], done.stderr
        assert "Traceback" not in done.stderr and "ERROR" not in done.stderr, done.stderr
        assert_left_alone(disk, target)
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_a_file_name_too_long_for_the_part_file_is_refused_before_any_work(tmp_path):
    # The DEM is far too large to triangulate: a refusal about the name comes before anything else.
    huge = tmp_path / "huge.vrt"
    huge.write_text('<VRTDataset rasterXSize="1000000" rasterYSize="1000000"><SRS>EPSG:32610</SRS>'
                    '<GeoTransform>0, 1, 0, 0, 0, -1</GeoTransform><VRTRasterBand dataType="Float32" band="1"/>'
                    '</VRTDataset>')
    name = "t" * 251 + ".gpkg"  # 256 characters: more than a file name may have (its part file has the same)
    done = cli(huge, tmp_path / name, "--tolerances", "80,40")
    refused(done, f"the file name {name} is too long (256 characters)")
    assert os.listdir(tmp_path) == ["huge.vrt"]


def test_an_output_under_a_file_is_refused(tmp_path):
    (tmp_path / "report.txt").write_text("a file")
    done = cli(SAMPLE_DEM, tmp_path / "report.txt" / "out.gpkg", "--tolerances", "80")
    refused(done, f"{tmp_path / 'report.txt'} is a file, not a folder")


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("chattr") is None, reason="chattr +i needs root")
def test_an_immutable_output_is_refused_before_the_work(tmp_path):
    target = old_output(tmp_path)
    if subprocess.run(["chattr", "+i", str(target)], capture_output=True).returncode:
        pytest.skip("this file system has no immutable flag")
    try:
        done = cli(SAMPLE_DEM, target, "--tolerances", "80,40")
        refused(done, f"cannot replace {target}: it is marked immutable (chattr)")
        assert "level 1" not in done.stdout  # refused before the work, not after it
    finally:
        subprocess.run(["chattr", "-i", str(target)], check=True)
    assert_left_alone(tmp_path, target)


@pytest.mark.parametrize("gt, message", [
    ((float("nan"), 10.0, 0.0, 4000000.0, 0.0, -10.0), "the geotransform is not finite"),
    ((500000.0, 10.0, 0.0, 4000000.0, 0.0, float("inf")), "the geotransform is not finite"),
    ((500000.0, 1e-200, 0.0, 4000000.0, 0.0, -1e-200), "expected post spacings from 1e-06 to 1e+09"),
    ((500000.0, 1e154, 0.0, 4000000.0, 0.0, -1e154), "expected post spacings from 1e-06 to 1e+09"),
], ids=["nan", "inf", "pixel-1e-200", "pixel-1e154"])
def test_odd_geotransforms_are_refused(tmp_path, gt, message):
    r, c = np.mgrid[0:20, 0:20]
    dem = tif(tmp_path / "odd.tif", 100 + r * c)
    ds = gdal.Open(str(dem), gdal.GA_Update)
    ds.SetGeoTransform(gt)
    ds = None
    target = old_output(tmp_path)
    refused(cli(dem, target, "--tolerances", "10"), message)
    assert_left_alone(tmp_path, dem, target)


def test_usual_void_values_that_are_not_declared_get_a_warning(tmp_path):
    r, c = np.mgrid[0:40, 0:40]
    z = (300 + r + c).astype(np.int16)
    z[5:8, 5:9] = -32768  # SRTM's void value, undeclared
    path = tmp_path / "srtm_like.tif"
    ds = gdal.GetDriverByName("GTiff").Create(str(path), 40, 40, 1, gdal.GDT_Int16)
    ds.SetGeoTransform((500000.0, 30.0, 0.0, 4000000.0, 0.0, -30.0))
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(32610)
    ds.SetProjection(srs.ExportToWkt())
    ds.GetRasterBand(1).WriteArray(z)
    ds = None
    done = cli(path, tmp_path / "out.gpkg", "--tolerances", "50")
    assert done.returncode == 0, done.stderr
    assert ("warning: srtm_like.tif: band 1 holds -32768 at 12 posts and declares no nodata value, so they are "
            "taken as heights; if they are voids, declare it (gdal_translate -a_nodata -32768") in done.stderr


@pytest.mark.parametrize("caps, message", [
    ("1", "the start has"), ("3", "the start has"), ("2.5", "got '2.5'"), ("4294967297", "got '4294967297'"),
    ("-5", "got '-5'"), ("abc", "got 'abc'"), ("900,300", "caps that do not decrease"),
    ("300,1000,3000", "one cap for every level or one per level (2)"),
])
def test_bad_caps_are_refused(tmp_path, caps, message):
    target = old_output(tmp_path)
    refused(cli(SAMPLE_DEM, target, "--tolerances", "80,40", "--max-triangles", caps), message)
    assert_left_alone(tmp_path, target)


def test_a_cap_below_the_start_names_the_start_triangles():
    z = np.add.outer(np.arange(200.0), np.arange(200.0)) ** 1.3
    from core import InputError
    with pytest.raises(InputError, match=r"max_triangles: the start has (\d+) triangles .* at least \1, got 3"):
        build_hierarchy(z, None, (30, 30), (20, 10), cell=20, max_triangles=3)


def test_percent_is_shown_as_given(tmp_path):
    done = cli(SAMPLE_DEM, tmp_path / "out.gpkg", "--tolerances", "80", "--significance", "percent",
               "--percent", "100.0001")
    refused(done, "expected a number in (0, 100], got 100.0001")


# -- the polygon cap -----------------------------------------------------------------------

def rugged():
    from core import read_dem
    d = read_dem(f"{data.DEM_DIR}/N45E006.hgt")
    return d.z[660:735, 345:420], d.valid[660:735, 345:420], d.spacing


@pytest.mark.parametrize("caps", [300, 1000, (150, 400, 1000, 2000), 120])
@pytest.mark.parametrize("config", [{}, dict(start="rectangle", flips=False, guard=False, worst_first=False)])
def test_a_capped_level_is_never_worse_than_the_level_above(caps, config):
    z, valid, spacing = rugged()
    h = build_hierarchy(z, valid, spacing, (80, 40, 20, 10), max_triangles=caps, **config)
    check_hierarchy(h, z, valid)
    errors = [level.error for level in h.levels]
    assert errors == sorted(errors, reverse=True), errors
    limits = caps if isinstance(caps, tuple) else (caps,) * 4
    for level, cap in zip(h.levels, limits):
        assert level.n_triangles <= cap
        assert level.met == (level.error <= level.tolerance)
    assert not all(level.met for level in h.levels)


def test_the_log_says_by_how_much_a_capped_level_missed(tmp_path):
    done = cli(SAMPLE_DEM, tmp_path / "out.gpkg", "--tolerances", "40,10", "--max-triangles", "3000,5000")
    assert done.returncode == 0, done.stderr
    line = next(line for line in done.stdout.splitlines() if line.split()[0] == "2")
    assert "no: capped at 5,000 triangles, missed by" in line, line
