# SPDX-License-Identifier: GPL-2.0-or-later
"""Issue 6 through qgis_process: bad input gets a clear error, faults lose nothing; what works keeps working.

Every failing case must exit non-zero with a message naming the problem and the remedy, show no
traceback, create nothing, and leave a file already at OUTPUT byte for byte as it was. What
test_qgis_process.py already runs (increasing and non-numeric tolerances, PERCENT 0, BAND 5, a
missing output folder) is not repeated. Each qgis_process run costs about 1.2 s of CPU, mostly QGIS
start-up, so the module's `runs` fixture starts them all at once, on as many processes as there are
CPUs, longest first; each test then reads its own result.

A folder that refuses root: `chattr +i` (mode 555 when not root); /proc, which os.access() says
root may write in, takes no new file.

Not tested through qgis_process: an exception inside the engine. It takes code in the QGIS process
(a sitecustomize, or a patched copy of the plugin), which would no longer be the plugin under
test; the same Processing run is faulted in process instead (`FAULT_DRIVER`), like the toolbox.
"""
import collections
import json
import os
import re
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from osgeo import gdal

from plugin_env import SAMPLE_DEM, headless_env, query, real_dem
from core.engine.inputs import BYTES_PER_POST
from odd_files import tif, vector

BOTH, EXISTING, FRESH = ("fresh", "existing"), ("existing",), ("fresh",)
Case = collections.namedtuple("Case", "parameters message variants")


def undeclared(shown, file):
    return (rf"{file}: band 1 holds {re.escape(shown)} at 1 post \(first at row 3, column 4\), "
            r"expected heights within ±1e\+06: it is probably a nodata value the file does not declare\. "
            rf"Declare it \(gdal_translate -a_nodata {re.escape(shown)} IN OUT\.tif; in QGIS: Raster > "
            r"Conversion > Translate, 'Assign a specified nodata value'\) and use the new file")


# INPUT defaults to the sample DEM, TOLERANCES to 80,40, OUTPUT to {out}/tin.gpkg; {inputs} is the
# folder of the files made by make_bad_inputs, {out} the run's own output folder. A run costs about
# 1.2 s of CPU, so each case runs once, with no file at OUTPUT ("fresh") or an earlier result there
# ("existing"), alternating so that each stage that can refuse (QGIS's parameter checks, the
# algorithm's checks, the reading of the DEM, the output) is tried with both.
# How the plugin names a parameter in a core message: the dialog's label, then the parameter.
TOL, CAP = r"Tolerances \(TOLERANCES\): ", r"Maximum triangles per level \(MAX_TRIANGLES\): "
PCT = r"Percentage of the triangle's largest error \(PERCENT\): "
CASES = {
    # the DEM: refused by QGIS, which cannot load it
    "missing-file": Case({"INPUT": "{inputs}/missing.tif"},
                         r"INPUT: /\S+/missing\.tif: no such file: expected the path of a DEM raster", FRESH),
    "text-named-dem.tif": Case({"INPUT": "{inputs}/dem.tif"},
                               r"INPUT: dem\.tif: GDAL cannot open it as a raster \(.+\): expected a DEM "
                               r"raster such as GeoTIFF, DTED, SRTM \.hgt or ASCII grid", EXISTING),
    "geopackage-vector": Case({"INPUT": "{inputs}/points.gpkg"},
                              r"INPUT: points\.gpkg is a vector file \(GPKG\), not a raster: expected a DEM "
                              r"raster", FRESH),
    "shapefile": Case({"INPUT": "{inputs}/points.shp"},
                      r"INPUT: points\.shp is a vector file \(ESRI Shapefile\), not a raster: expected a DEM "
                      r"raster", EXISTING),
    # the DEM: refused by the algorithm
    "band-2-of-1": Case({"BAND": "2"}, r"BAND: band 2 does not exist; mount_washington_srtm3 has 1 band\.",
                        EXISTING),
    "rotated": Case({"INPUT": "{inputs}/rotated.tif"},
                    r"rotated\.tif has a rotated geotransform \(terms 2, -1\): expected a north-up grid; warp "
                    r"it first \(gdalwarp, or QGIS Raster > Projections > Warp\)", EXISTING),
    "all-nodata": Case({"INPUT": "{inputs}/nodata.tif"},
                       r"nodata\.tif: every post of band 1 is nodata \(-9999\): nothing to triangulate", FRESH),
    "one-post": Case({"INPUT": "{inputs}/post.tif"},
                     r"post\.tif is 1 x 1 posts: no triangle can be made, expected at least 2 rows and 2 "
                     r"columns", EXISTING),
    "one-row": Case({"INPUT": "{inputs}/row.tif"},
                    r"row\.tif is 7 x 1 posts: no triangle can be made, expected at least 2 rows and 2 columns",
                    FRESH),
    "plus-inf": Case({"INPUT": "{inputs}/plus_inf.tif"}, undeclared("inf", "plus_inf.tif"), EXISTING),
    "minus-inf": Case({"INPUT": "{inputs}/minus_inf.tif"}, undeclared("-inf", "minus_inf.tif"), FRESH),
    "1e30": Case({"INPUT": "{inputs}/big.tif"}, undeclared("1e+30", "big.tif"), EXISTING),
    "minus-3.4e38": Case({"INPUT": "{inputs}/float_min.tif"}, undeclared("-3.4e+38", "float_min.tif"), FRESH),
    "too-large-for-memory": Case({"INPUT": "{inputs}/huge.vrt"},
                                 rf"huge\.vrt: 1000000 x 1000000 posts would need about "
                                 rf"{re.escape(f'{1e12 * BYTES_PER_POST / 1e9:.1f}')} GB of memory, "
                                 r"[0-9.]+ GB is available: crop the DEM \(gdal_translate -srcwin, or QGIS "
                                 r"Raster > Extraction > Clip\) or resample it", BOTH),
    # tolerances (test_qgis_process.py runs the increasing and non-numeric ones)
    "tolerances-empty": Case({"TOLERANCES": ""},
                             TOL + r"expected one or more heights such as '80, 40, 20, 10', got nothing",
                             EXISTING),
    "tolerances-zero": Case({"TOLERANCES": "80,0"}, TOL + r"expected positive heights, got '0'", FRESH),
    "tolerances-negative": Case({"TOLERANCES": "80,-5"}, TOL + r"expected positive heights, got '-5'",
                                EXISTING),
    "tolerances-repeated": Case({"TOLERANCES": "80,40,40"},
                                TOL + r"40 appears twice \(read as 80, 40, 40\): each level needs its own "
                                r"tolerance", FRESH),
    "tolerances-17-levels": Case({"TOLERANCES": ",".join(str(10 * k) for k in range(17, 0, -1))},
                                 TOL + r"at most 16 levels, got 17", EXISTING),
    # options (test_qgis_process.py runs PERCENT 0)
    "max-triangles-negative": Case({"MAX_TRIANGLES": "-5"},
                                   CAP + r"expected whole numbers from 0 \(no cap\) to 2147483647, "
                                   r"got '-5'", EXISTING),
    # issue 12: caps below the start, not whole, too large; bands not whole; enums out of range
    "max-triangles-1": Case({"MAX_TRIANGLES": "1"},
                            CAP + r"the start has \d+ triangles \(level 1 cannot have fewer\): expected 0 "
                                  r"\(no cap\) or at least \d+, got 1", FRESH),
    "max-triangles-3": Case({"MAX_TRIANGLES": "3"}, CAP + r"the start has \d+ triangles", EXISTING),
    "max-triangles-2.5": Case({"MAX_TRIANGLES": "2.5"}, CAP + r"expected whole numbers .* got '2\.5'",
                              FRESH),
    "max-triangles-2^32+1": Case({"MAX_TRIANGLES": "4294967297"},
                                 CAP + r"expected whole numbers from 0 \(no cap\) to 2147483647, got "
                                 r"'4294967297'", EXISTING),
    "max-triangles-decreasing": Case({"MAX_TRIANGLES": "5000,1000"}, r"caps that do not decrease", FRESH),
    "band-1.5": Case({"BAND": "1.5"}, r"BAND: expected a whole number such as 1, got '1\.5'", EXISTING),
    "band-abc": Case({"BAND": "abc"}, r"BAND: expected a whole number such as 1, got 'abc'", FRESH),
    "method-7": Case({"METHOD": "7"}, r"METHOD: expected one of 0, 1 \(0: Adaptive .*; 1: De Floriani et al\. "
                                      r"1984\), got 7", EXISTING),
    "significance-2": Case({"SIGNIFICANCE": "2"}, r"SIGNIFICANCE: expected one of 0, 1 \(0: Above the level "
                                                  r"tolerance; 1: .*\), got 2", FRESH),
    "center-5": Case({"CENTER": "5"}, r"CENTER: expected one of 0, 1 \(0: Only when .*\), got 5", EXISTING),
    "nan-geotransform": Case({"INPUT": "{inputs}/nan_gt.tif"}, r"nan_gt\.tif: the geotransform is not finite",
                             FRESH),
    "pixel-1e-200": Case({"INPUT": "{inputs}/tiny_px.tif"},
                         r"tiny_px\.tif: expected post spacings from 1e-06 to 1e\+09 ground units \(metres\), "
                         r"got \(1e-200, 1e-200\)", EXISTING),
    "pixel-1e154": Case({"INPUT": "{inputs}/huge_px.tif"},
                        r"huge_px\.tif: expected post spacings from 1e-06 to 1e\+09 ground units", FRESH),
    # 256 characters, more than a file name may have (a run's part file has the same name, in its own folder)
    "name-too-long": Case({"INPUT": "{inputs}/huge.vrt", "OUTPUT": "{out}/" + "t" * 251 + ".gpkg"},
                          r"the file name t+\.gpkg is too long \(256 characters\)", FRESH),
    "output-under-a-file": Case({"OUTPUT": "{inputs}/dem.tif/tin.gpkg"},
                                r"/dem\.tif is a file, not a folder: choose an output in a folder", FRESH),
    "percent-minus-5": Case({"PERCENT": "-5"}, PCT + r"expected a number in \(0, 100\], got -5", FRESH),
    "percent-0": Case({"PERCENT": "0"}, PCT + r"expected a number in \(0, 100\], got 0", FRESH),
    "percent-150": Case({"PERCENT": "150"}, PCT + r"expected a number in \(0, 100\], got 150", EXISTING),
    # the output
    "output-is-a-folder": Case({}, r"/tin\.gpkg is a folder: expected the path of a \.gpkg file", FRESH),
    # os.access() lets root write anywhere; /proc takes no new file, even from root. With a DEM that
    # would be refused later, the message also shows that the output is checked first.
    "output-in-proc": Case({"INPUT": "{inputs}/huge.vrt", "OUTPUT": "/proc/aht_test_{pid}.gpkg"},
                           r"cannot write in the folder /proc \(.+\): choose another folder", FRESH),
    "output-folder-read-only": Case({}, r"cannot write in the folder /\S+/output-folder-read-only-\w+: choose "
                                        r"another folder", BOTH),
}
RUNS = [(name, variant) for name, case in CASES.items() for variant in case.variants]
LOCKED = {"output-folder-read-only"}


def sample_crop(rows=80, cols=80):
    ds = gdal.Open(str(SAMPLE_DEM))
    return ds.GetRasterBand(1).ReadAsArray(60, 60, cols, rows).astype(np.float32)


def make_bad_inputs(folder):
    terrain = sample_crop(20, 20)
    (folder / "dem.tif").write_text("elevation\n1200\n1210\n")
    vector(folder / "points.gpkg", "GPKG")
    vector(folder / "points.shp", "ESRI Shapefile")
    tif(folder / "rotated.tif", terrain, gt=(500000.0, 10.0, 2.0, 4000000.0, -1.0, -10.0))
    tif(folder / "nodata.tif", np.full((6, 5), -9999.0), nodata=-9999.0)
    tif(folder / "post.tif", [[1234.0]])
    tif(folder / "row.tif", [np.arange(7.0)])
    for name, value in (("plus_inf", np.inf), ("minus_inf", -np.inf), ("big", 1e30), ("float_min", -3.4e38)):
        z = terrain.copy()
        z[3, 4] = value
        tif(folder / f"{name}.tif", z)
    r, c = np.mgrid[0:20, 0:20]
    for name, gt in (("nan_gt", (float("nan"), 10.0, 0.0, 4000000.0, 0.0, -10.0)),
                     ("tiny_px", (500000.0, 1e-200, 0.0, 4000000.0, 0.0, -1e-200)),
                     ("huge_px", (500000.0, 1e154, 0.0, 4000000.0, 0.0, -1e154))):
        tif(folder / f"{name}.tif", 100.0 + r * c, gt=gt)
    # A million posts square in a few bytes: a VRT band without sources.
    (folder / "huge.vrt").write_text(
        '<VRTDataset rasterXSize="1000000" rasterYSize="1000000"><SRS>EPSG:32610</SRS>'
        '<GeoTransform>500000, 1, 0, 4000000, 0, -1</GeoTransform>'
        '<VRTRasterBand dataType="Float32" band="1"/></VRTDataset>\n')


SHARED = {"dted-sea-and-voids": "n00_e006_3arc_v2.dt1", "usgs-skewed-nodata": "SainteHelens.dem"}


def make_good_inputs(folder):
    """{name: (DEM, tolerances)} of DEMs that must triangulate."""
    z = sample_crop()
    z[20:31, 40:55] = np.nan  # a void
    z[::9, ::7] = np.nan      # and scattered ones
    z[0, 0] = np.nan          # one at a corner, whose vertex is then filled
    good = {
        "float32-nan-voids": (tif(folder / "nan_voids.tif", z), "40,20,10"),
        "two-by-two": (tif(folder / "two.tif", [[1.0, 2.0], [3.0, 5.0]]), "10,1,0.5"),
        "no-crs": (tif(folder / "no_crs.tif", sample_crop(40, 50), crs=False), "40,20"),
        "constant": (tif(folder / "constant.tif", np.full((30, 40), 1234.5)), "80,40,20,10"),
    }
    try:
        sea = folder / "sao_tome_crop.tif"  # the window of test_engine.py: island, sea, voids
        subprocess.run(["gdal_translate", "-q", "-srcwin", "480", "720", "160", "160",
                        str(real_dem(SHARED["dted-sea-and-voids"])), str(sea)],
                       check=True, stdin=subprocess.DEVNULL, env=dict(os.environ, GDAL_PAM_ENABLED="NO"))
        good["dted-sea-and-voids"] = (sea, "80,40,20")
        good["usgs-skewed-nodata"] = (real_dem(SHARED["usgs-skewed-nodata"]), "80,40,20")
    except pytest.skip.Exception:
        pass  # the shared DEMs are not here: the tests needing them skip
    return good


def lock(folder):
    """Make `folder` refuse new files, root included (chattr +i), else chmod 555; True if it does."""
    locked = subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0
    if not locked and os.geteuid() != 0:
        os.chmod(folder, 0o555)
    try:
        (folder / ".probe").write_bytes(b"")
    except OSError:
        return True
    os.remove(folder / ".probe")
    return False


def unlock(folder):
    subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
    os.chmod(folder, 0o755)


def snapshot(folder):
    """{relative path: bytes (None for a folder)} of everything under `folder`."""
    return {str(p.relative_to(folder)): None if p.is_dir() else p.read_bytes() for p in sorted(folder.rglob("*"))}


# Runs the algorithm as the toolbox does (a project, a feedback), faulted: cancelled before it starts
# (as test_toolbox.py does) or once progress reaches a percentage, or with the engine's
# triangle_stats raising on its 3rd call.
FAULT_DRIVER = r"""
import json, sys
from qgis.core import QgsApplication, QgsProcessingContext, QgsProcessingFeedback, QgsProject

class Feedback(QgsProcessingFeedback):
    def __init__(self, cancel_at):
        super().__init__()
        self.cancel_at, self.cancelled_at, self.highest, self.errors = cancel_at, None, 0.0, []
        self.progressChanged.connect(self.progressed)
        if cancel_at == 0:
            self.cancelled_at = 0.0
            self.cancel()

    def progressed(self, progress):
        self.highest = max(self.highest, progress)
        if self.cancel_at is not None and self.cancelled_at is None and progress >= self.cancel_at:
            self.cancelled_at = progress
            self.cancel()

    def reportError(self, error, fatalError=False):
        self.errors.append(error)
        super().reportError(error, fatalError)

app = QgsApplication([], False)
app.initQgis()
import aht
import aht.core.engine.mesh
plugin = aht.classFactory(None)
plugin.initProcessing()
real, calls = aht.core.engine.mesh.triangle_stats, []

def failing(*args, **kwargs):
    calls.append(1)
    if len(calls) == 3:
        raise RuntimeError("injected engine failure")
    return real(*args, **kwargs)

reports = []
for scenario in json.loads(sys.argv[1]):
    calls.clear()
    aht.core.engine.mesh.triangle_stats = failing if scenario["fail"] else real
    algorithm = QgsApplication.processingRegistry().createAlgorithmById("aht:hierarchicaltin")
    context = QgsProcessingContext()
    context.setProject(QgsProject.instance())
    feedback = Feedback(scenario["cancel_at"])
    results, ok = algorithm.run({"INPUT": scenario["dem"], "TOLERANCES": "80,40,20",
                                 "OUTPUT": scenario["output"]}, context, feedback)
    reports.append({"ok": ok, "results": dict(results or {}), "errors": feedback.errors, "calls": len(calls),
                    "cancelled_at": feedback.cancelled_at, "highest": feedback.highest})
    del context, algorithm
print(json.dumps(reports))
sys.stdout.flush()
plugin.unload()
QgsProject.instance().clear()
app.exitQgis()
"""
# READ_END, BUILD_END of the algorithm: 5 %, 90 %; with three levels the second runs from 33.3 to 61.7 %.
LEVEL_2 = (5 + 85 / 3, 5 + 2 * 85 / 3)
FAULTS = [("cancel", variant) for variant in BOTH] + [("engine-exception", variant) for variant in BOTH] \
    + [("cancel-before-start", "existing")]  # test_toolbox.py cancels before the start without a file
CANCEL_AT = {"cancel": 45.0, "cancel-before-start": 0.0}


def run_faults(profile, folder, old):
    scenarios = []
    for fault, variant in FAULTS:
        out = folder / f"{fault}-{variant}"
        out.mkdir()
        if variant == "existing":
            (out / "tin.gpkg").write_bytes(old)
        scenarios.append({"dem": str(SAMPLE_DEM), "output": str(out / "tin.gpkg"),
                          "cancel_at": CANCEL_AT.get(fault), "fail": fault == "engine-exception"})
    plugins = profile / "profiles" / "default" / "python" / "plugins"
    done = subprocess.run(["/usr/bin/python3", "-c", FAULT_DRIVER, json.dumps(scenarios)], capture_output=True,
                          text=True, timeout=900, stdin=subprocess.DEVNULL,
                          env=headless_env(profile, PYTHONPATH=str(plugins)))
    assert done.returncode == 0, done.stdout + done.stderr
    reports = json.loads(done.stdout.strip().splitlines()[-1])
    return done.stderr, {fault: (report, Path(scenario["output"]).parent)
                         for fault, report, scenario in zip(FAULTS, reports, scenarios)}


@pytest.fixture(scope="module")
def old_gpkg(tmp_path_factory):
    """The bytes of a real aht GeoPackage: what a previous run left at OUTPUT."""
    import core
    path = tmp_path_factory.mktemp("old") / "previous.gpkg"
    dem = core.read_dem(SAMPLE_DEM)
    h = core.build_hierarchy(dem.z[:40, :40], dem.valid[:40, :40], dem.spacing, (80, 40))
    core.write_geopackage(path, h, core.Dem(**{**dem.__dict__, "z": dem.z[:40, :40], "valid": dem.valid[:40, :40]}))
    return path.read_bytes()


@pytest.fixture(scope="module")
def runs(run_algorithm, profile, old_gpkg, tmp_path_factory):
    """Every qgis_process run of this module, and the in-process faults, started at once: futures by key."""
    base = tmp_path_factory.mktemp("bad-input")
    inputs, good = base / "inputs", base / "good"
    inputs.mkdir()
    good.mkdir()
    make_bad_inputs(inputs)
    good_inputs = make_good_inputs(good)
    pool = ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 1))
    futures, locked = {}, []

    def failing_run(out, parameters, before):
        done, answer = run_algorithm(**parameters)
        return done, answer, out, parameters, before

    try:
        # The longest first, so that the pool ends sooner.
        (base / "faults").mkdir()
        futures["faults"] = pool.submit(run_faults, profile, base / "faults", old_gpkg)
        for name, (dem, tolerances) in good_inputs.items():
            output = good / f"{name}.gpkg"
            futures["good", name] = pool.submit(
                lambda dem=dem, tolerances=tolerances, output=output:
                (run_algorithm(INPUT=dem, TOLERANCES=tolerances, OUTPUT=output), dem, output))
        for name, variant in RUNS:
            case = CASES[name]
            out = base / f"{name}-{variant}"
            out.mkdir()
            if variant == "existing":
                (out / "tin.gpkg").write_bytes(old_gpkg)
            if name == "output-is-a-folder":
                (out / "tin.gpkg").mkdir()
                (out / "tin.gpkg" / "keep.txt").write_bytes(old_gpkg)
            if name in LOCKED:
                if not lock(out):
                    unlock(out)
                    futures[name, variant] = None  # this filesystem cannot refuse root
                    continue
                locked.append(out)
            parameters = {"INPUT": SAMPLE_DEM, "TOLERANCES": "80,40", "OUTPUT": "{out}/tin.gpkg", **case.parameters}
            parameters = {k: str(v).format(inputs=inputs, out=out, pid=os.getpid()) for k, v in parameters.items()}
            futures[name, variant] = pool.submit(failing_run, out, parameters, snapshot(out))
        yield futures
    finally:
        pool.shutdown(wait=True)
        for folder in locked:
            unlock(folder)


# -- bad input ------------------------------------------------------------------------------

@pytest.mark.parametrize("name, variant", RUNS, ids=[f"{name}-{variant}" for name, variant in RUNS])
def test_bad_input_fails_cleanly_and_writes_nothing(runs, name, variant):
    future = runs[name, variant]
    if future is None:
        pytest.skip("cannot make a folder that refuses root here (chattr +i failed)")
    done, answer, out, parameters, before = future.result()
    said = done.stdout + done.stderr
    assert done.returncode != 0, said
    assert answer is None, said  # qgis_process prints no results for a failed run
    assert re.search(CASES[name].message, said), f"expected /{CASES[name].message}/ in:\n{said}"
    assert "Traceback" not in said, said
    assert snapshot(out) == before, "the failed run created or changed files in the output folder"
    if not parameters["OUTPUT"].startswith(str(out)):
        assert not os.path.exists(parameters["OUTPUT"])


# -- what works keeps working ----------------------------------------------------------------

GOOD = ["float32-nan-voids", "two-by-two", "no-crs", "constant", "dted-sea-and-voids", "usgs-skewed-nodata"]


@pytest.mark.parametrize("name", GOOD)
def test_odd_but_valid_dems_triangulate(runs, name):
    if ("good", name) not in runs:
        real_dem(SHARED[name])  # skips, naming the missing file
    import core
    import invariants
    (done, answer), dem_path, output = runs["good", name].result()
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Traceback" not in done.stdout + done.stderr
    dem = core.read_dem(dem_path)
    h = core.read_geopackage(output)
    invariants.check_hierarchy(h, dem.z, dem.valid)
    warnings = answer["log"].get("warning", [])
    levels = query(output, "SELECT n_triangles, max_error, met FROM levels ORDER BY level")
    if name == "no-crs":
        assert len(warnings) == 1 and warnings[0].startswith("no CRS: output will have no CRS"), warnings
        assert query(output, "SELECT DISTINCT srs_id FROM gpkg_geometry_columns") == [(-1,)]
        assert query(output, "SELECT crs FROM header") == [("",)]
    elif name in ("two-by-two", "constant"):  # nothing to split: each level is told to add nothing
        assert [w.split(" (")[0] for w in warnings] == [f"level {k}" for k in range(1, len(levels) + 1)], warnings
        assert "no more triangles than the start" in warnings[0] and "adds nothing" in warnings[-1], warnings
    else:
        assert warnings == [], warnings
        assert query(output, "SELECT crs FROM header")[0][0] != ""
    if name == "two-by-two":
        assert [n for n, _, _ in levels] == [2, 2, 2]
    if name == "constant":
        assert levels == [(2, 0.0, 1)] * 4
    if name == "float32-nan-voids":
        nan = np.isnan(gdal.Open(str(dem_path)).ReadAsArray())
        assert dem.nodata is None and nan.sum() > 200 and ((~dem.valid) == nan).all()  # NaN alone marks them
        assert h.point_filled.any(), "the NaN corner should carry a filled vertex"
    if name == "dted-sea-and-voids":
        assert (~dem.valid).any() and (dem.z[dem.valid] == 0).sum() > 1000, "the crop should hold voids and sea"
    if name == "usgs-skewed-nodata":
        assert (~dem.valid).sum() == 4151


# -- faults -----------------------------------------------------------------------------------

@pytest.mark.parametrize("variant", BOTH)
def test_a_cancel_in_the_middle_of_a_level_writes_nothing(runs, variant, old_gpkg):
    _, reports = runs["faults"].result()
    report, out = reports["cancel", variant]
    assert not report["ok"] and report["results"] == {}
    assert report["errors"] == ["Cancelled: nothing was written."], report["errors"]
    assert LEVEL_2[0] < report["cancelled_at"] < LEVEL_2[1], report
    assert report["highest"] < LEVEL_2[1], "the run went on after the cancel"
    assert snapshot(out) == ({"tin.gpkg": old_gpkg} if variant == "existing" else {})


@pytest.mark.parametrize("variant", BOTH)
def test_an_exception_inside_the_engine_writes_nothing(runs, variant, old_gpkg):
    stderr, reports = runs["faults"].result()
    report, out = reports["engine-exception", variant]
    assert report["calls"] == 3, "the injected failure did not fire"
    assert not report["ok"] and report["results"] == {}
    assert "injected engine failure" in stderr  # QGIS logs the bug with its traceback, as it should
    assert snapshot(out) == ({"tin.gpkg": old_gpkg} if variant == "existing" else {})


def test_a_cancel_before_the_start_leaves_an_existing_file_untouched(runs, old_gpkg):
    _, reports = runs["faults"].result()
    report, out = reports["cancel-before-start", "existing"]
    assert not report["ok"] and report["results"] == {}
    assert report["errors"] == ["Cancelled: nothing was written."], report["errors"]
    assert snapshot(out) == {"tin.gpkg": old_gpkg}


def test_engine_exception_through_qgis_process():
    pytest.skip("no clean way: injecting a fault into qgis_process takes a sitecustomize or a patched plugin "
                "copy; test_an_exception_inside_the_engine_writes_nothing faults the same Processing run in process")
