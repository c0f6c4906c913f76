# SPDX-License-Identifier: GPL-2.0-or-later
"""Issue 12 through qgis_process: input = output, signals mid-write, a full disk, an immutable
output, undeclared voids, per-level caps; and issue 31's: the run's private directory (a killed
run's removed by the next run, a live one's kept, the user's files that look like part files never
touched, by any algorithm). The single-run refusals (odd geotransforms, long names, caps, bands,
enums) are cases of test_bad_input_plugin.py; the command line's side is tests/core/test_robustness.py
and tests/core/test_part_files.py."""
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from osgeo import gdal, osr

from part_files import check_look_alikes, look_alikes, part_files, run_marker, wait_for_part_file
from plugin_env import ALGORITHM, DEM_DIR, QGIS_PROCESS, SAMPLE_DEM, headless_env, query

REPO = Path(__file__).resolve().parents[2]
BIG_DEM = DEM_DIR / "N44W072.hgt"
OLD = b"the previous result, which a failed run must leave alone\n" * 50


def old_output(folder, name="tin.gpkg"):
    target = folder / name
    target.write_bytes(OLD)
    return target


def start(profile, **parameters):
    return subprocess.Popen([QGIS_PROCESS, "--json", "run", ALGORITHM, "--",
                             *(f"{name}={value}" for name, value in parameters.items())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
                            env=headless_env(profile))


def test_input_and_output_the_same_file_is_refused(run_algorithm, tmp_path):
    dem = tmp_path / "dem.gpkg"
    gdal.Translate(str(dem), str(SAMPLE_DEM), format="GPKG")
    before = dem.read_bytes()
    done, answer = run_algorithm(INPUT=dem, TOLERANCES="80,40", OUTPUT=dem)
    said = done.stdout + done.stderr
    assert done.returncode != 0 and answer is None, said
    assert f"{dem} is the input {dem}: writing it would destroy what is being read" in said, said
    assert "Traceback" not in said
    assert dem.read_bytes() == before and os.listdir(tmp_path) == ["dem.gpkg"]


@pytest.mark.skipif(not BIG_DEM.is_file(), reason="needs the shared DEM N44W072.hgt")
def test_sigterm_during_the_write_cancels_cleanly(profile, tmp_path):
    target = old_output(tmp_path)
    run = start(profile, INPUT=BIG_DEM, TOLERANCES="40,20,10,5", OUTPUT=target)
    wait_for_part_file(run, tmp_path)
    run.send_signal(signal.SIGTERM)
    out, err = run.communicate(timeout=120)
    assert run.returncode != 0, out + err
    assert "Cancelled: nothing was written" in out + err and "Traceback" not in out + err
    assert os.listdir(tmp_path) == ["tin.gpkg"] and target.read_bytes() == OLD


@pytest.mark.skipif(not BIG_DEM.is_file(), reason="needs the shared DEM N44W072.hgt")
def test_after_a_sigkill_the_next_run_removes_the_stale_part_file(profile, run_algorithm, tmp_path):
    """What a SIGKILL leaves is the run's directory, marked with its process: the next run removes it
    (the process is gone), not another live run's, and no file of the user's, whatever its name."""
    target = old_output(tmp_path)
    kept = look_alikes(tmp_path)
    run = start(profile, INPUT=BIG_DEM, TOLERANCES="40,20,10,5", OUTPUT=target)
    wait_for_part_file(run, tmp_path)
    run.kill()
    run.communicate(timeout=60)
    left = part_files(tmp_path)
    assert len(left) == 1 and target.read_bytes() == OLD
    assert run_marker(tmp_path, left[0])["pid"] == run.pid
    live = LiveRunDirectory(tmp_path)
    try:
        done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80", OUTPUT=target)
        assert done.returncode == 0, done.stdout + done.stderr
        assert part_files(tmp_path) == [os.path.basename(live.directory)]
    finally:
        live.process.kill()
        live.process.wait()
    check_look_alikes(tmp_path, kept)
    assert sorted(os.listdir(tmp_path)) == sorted(["tin.gpkg", os.path.basename(live.directory), *kept])


class LiveRunDirectory:
    """A process that holds a run's directory in `folder` as a run that goes on does."""

    def __init__(self, folder):
        code = ("import sys, time; sys.path.insert(0, sys.argv[1]); from core.safe_output import RunDirectory; "
                "print(RunDirectory.made(sys.argv[2]).directory, flush=True); time.sleep(600)")
        self.process = subprocess.Popen([sys.executable, "-c", code, str(REPO), str(folder)], stdout=subprocess.PIPE,
                                        text=True)
        self.directory = self.process.stdout.readline().strip()


@pytest.mark.parametrize("algorithm", ["hierarchicaltin", "hierarchicaltin tiled", "extracttin", "sampleheights",
                                       "exportmesh"])
def test_the_users_look_alike_files_survive_every_algorithm(qgis_process, algorithm, tmp_path):
    hierarchy = tmp_path / "in" / "h.gpkg"
    hierarchy.parent.mkdir()
    done = qgis_process("--json", "run", ALGORITHM, "--", f"INPUT={SAMPLE_DEM}", "TOLERANCES=80,40",
                        f"OUTPUT={hierarchy}")
    assert done.returncode == 0, done.stdout + done.stderr
    points = tmp_path / "in" / "points.geojson"
    point = {"type": "Feature", "properties": {"name": "a"},
             "geometry": {"type": "Point", "coordinates": [-71.3, 44.27]}}
    points.write_text(json.dumps({"type": "FeatureCollection", "features": [point]}))
    out = tmp_path / "out"
    out.mkdir()
    kept = look_alikes(out)
    parameters, output = {
        "hierarchicaltin": (dict(INPUT=SAMPLE_DEM, TOLERANCES="80,40", OUTPUT=out / "o.gpkg"), "o.gpkg"),
        "hierarchicaltin tiled": (dict(INPUT=SAMPLE_DEM, TOLERANCES="80,40", TILE_SIZE=64, WORKERS=2,
                                       OUTPUT=out / "o.gpkg"), "o.gpkg"),
        "extracttin": (dict(HIERARCHY=hierarchy, LEVEL=2, OUTPUT=out / "o.gpkg"), "o.gpkg"),
        "sampleheights": (dict(HIERARCHY=hierarchy, INPUT=points, OUTPUT=out / "o.gpkg"), "o.gpkg"),
        "exportmesh": (dict(HIERARCHY=hierarchy, LEVEL=2, OUTPUT=out / "o.2dm"), "o.2dm"),
    }[algorithm]
    done = qgis_process("--json", "run", f"aht:{algorithm.split()[0]}", "--",
                        *(f"{name}={value}" for name, value in parameters.items()))
    assert done.returncode == 0, done.stdout + done.stderr
    check_look_alikes(out, kept)
    assert sorted(os.listdir(out)) == sorted([output, *kept])


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small tmpfs needs root")
def test_a_full_disk_says_so_in_one_line(run_algorithm, tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        target = old_output(disk)
        done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40,20,10", OUTPUT=target)
        said = done.stdout + done.stderr
        assert done.returncode != 0 and answer is None, said
        assert (f"the disk is full at {disk}: free some space or choose another folder (tin.gpkg was not "
                "written; an existing one is kept)") in said, said
        assert "Traceback" not in said and "OperationalError" not in said, said
        assert os.listdir(disk) == ["tin.gpkg"] and target.read_bytes() == OLD
    finally:
        subprocess.run(["umount", str(disk)], check=True)


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("chattr") is None, reason="chattr +i needs root")
def test_an_immutable_output_is_refused_before_the_work(run_algorithm, tmp_path):
    target = old_output(tmp_path)
    if subprocess.run(["chattr", "+i", str(target)], capture_output=True).returncode:
        pytest.skip("this file system has no immutable flag")
    try:
        done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40", OUTPUT=target)
    finally:
        subprocess.run(["chattr", "-i", str(target)], check=True)
    said = done.stdout + done.stderr
    assert done.returncode != 0 and f"cannot replace {target}: it is marked immutable" in said, said
    assert "Level 1 of 2 done" not in said, "refused after the work, not before it"
    assert os.listdir(tmp_path) == ["tin.gpkg"] and target.read_bytes() == OLD


def test_undeclared_srtm_voids_get_a_warning(run_algorithm, tmp_path):
    r, c = np.mgrid[0:40, 0:40]
    z = (300 + r + c).astype(np.int16)
    z[5:8, 5:9] = -32768
    path = tmp_path / "srtm_like.tif"
    ds = gdal.GetDriverByName("GTiff").Create(str(path), 40, 40, 1, gdal.GDT_Int16)
    ds.SetGeoTransform((500000.0, 30.0, 0.0, 4000000.0, 0.0, -30.0))
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(32610)
    ds.SetProjection(srs.ExportToWkt())
    ds.GetRasterBand(1).WriteArray(z)
    ds = None
    done, answer = run_algorithm(INPUT=path, TOLERANCES="50", OUTPUT=tmp_path / "out.gpkg")
    assert done.returncode == 0, done.stdout + done.stderr
    assert any("holds -32768 at 12 posts and declares no nodata value" in w and "gdal_translate -a_nodata -32768" in w
               for w in answer["log"]["warning"]), answer["log"]


def test_per_level_caps_and_a_capped_level_is_never_worse(run_algorithm, tmp_path):
    output = tmp_path / "capped.gpkg"
    done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="80,40,20,10", MAX_TRIANGLES="800,1500,2500,4000",
                                 OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = query(output, "SELECT level, n_triangles, max_error, tolerance, met FROM levels ORDER BY level")
    errors = [row[2] for row in rows]
    assert errors == sorted(errors, reverse=True), rows
    assert all(n <= cap for (_, n, _, _, _), cap in zip(rows, (800, 1500, 2500, 4000))), rows
    assert [met for *_, met in rows][-1] == 0
    said = answer["log"]["info"]
    assert any("capped at 4,000 triangles: the tolerance is missed by" in line for line in said), said
    assert json.loads(query(output, "SELECT options FROM header")[0][0])["max_triangles"] == [800, 1500, 2500, 4000]
