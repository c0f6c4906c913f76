# SPDX-License-Identifier: GPL-2.0-or-later
"""aht:hierarchicaltin through qgis_process, on real DEMs, as a user or a script runs it."""
import importlib
import importlib.util
import json

import pytest

from plugin_env import ALGORITHM, REPO, SAMPLE_DEM, gpkg_tables, query, real_dem

PARAMETERS = ("INPUT", "BAND", "TOLERANCES", "METHOD", "SIGNIFICANCE", "PERCENT", "CENTER", "MAX_TRIANGLES",
              "START", "CELL", "FLIPS", "GUARD", "WORST_FIRST", "TILE_SIZE", "WORKERS", "OUTPUT")


def assert_written(path, levels):
    tables = gpkg_tables(path)
    for table in [f"level_{k}" for k in range(1, levels + 1)] + ["points", "levels", "header"]:
        assert table in tables, f"{table} missing from {tables}"
    assert f"level_{levels + 1}" not in tables
    assert query(path, "SELECT count(*) FROM levels") == [(levels,)]
    for k in range(1, levels + 1):
        assert query(path, f"SELECT count(*) FROM level_{k}")[0][0] >= 2


def test_list_shows_the_algorithm(qgis_process):
    done = qgis_process("list")
    assert done.returncode == 0, done.stderr
    assert "Adaptive hierarchical triangulation" in done.stdout
    assert f"{ALGORITHM}\tAdaptive hierarchical TIN from DEM" in done.stdout


def test_help_names_every_parameter_and_output_and_cites_the_paper(qgis_process):
    done = qgis_process("help", ALGORITHM)
    assert done.returncode == 0, done.stderr
    for name in PARAMETERS + ("LEVELS",):
        assert f"\n{name}: " in done.stdout, name
    for words in ("level_1", "parent_id", "max_error", "points", "Scarlatos", "Pavlidis",
                  "Adaptive hierarchical triangulation", "Auto-Carto 10"):
        assert words in done.stdout, words


@pytest.mark.parametrize("dem, tolerances, warns", [
    pytest.param(lambda crop: SAMPLE_DEM, "80,40,20,10", False, id="sample-mount-washington"),
    pytest.param(lambda crop: crop, "100,50,25", False, id="srtm-crop-with-voids"),
    pytest.param(lambda crop: real_dem("SainteHelens.dem"), "80,40,20", False, id="usgs-sainte-helens"),
    pytest.param(lambda crop: real_dem("landlab_SRTMGL3_boulder_frontrange.asc"), "400,200", True,
                 id="landlab-no-crs"),
])
def test_runs_on_real_dems(run_algorithm, srtm_crop, tmp_path, dem, tolerances, warns):
    output = tmp_path / "tin.gpkg"
    done, answer = run_algorithm(INPUT=dem(srtm_crop), TOLERANCES=tolerances, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    levels = len(tolerances.split(","))
    assert answer["results"] == {"OUTPUT": str(output), "LEVELS": levels,
                                 "FINEST": f"{output}|layername=level_{levels}"}
    info = answer["log"]["info"]
    # Each level as soon as it is done, then the summary of every level.
    assert [line.split(":")[0] for line in info if " done: " in line] == \
        [f"Level {k} of {levels} done" for k in range(1, levels + 1)]
    assert [line.split(":")[0] for line in info if line.startswith("Level ") and " done: " not in line] == \
        [f"Level {k}" for k in range(1, levels + 1)]
    warnings = answer["log"].get("warning", [])
    if warns:
        assert any("CRS" in warning for warning in warnings), warnings
    else:
        assert not warnings
    assert_written(output, levels)


def test_options_reach_the_core(run_algorithm, tmp_path):
    output = tmp_path / "percent.gpkg"
    done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="60,30", SIGNIFICANCE=1, PERCENT=50, CENTER=1,
                                 OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    (method, options), = query(output, "SELECT method, options FROM header")
    assert method == "adaptive"
    options = json.loads(options)
    assert (options["significance"], options["percent"], options["centre"]) == ("percent", 50.0, "usual")

    output = tmp_path / "defloriani.gpkg"
    done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="60,30", METHOD=1, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    assert query(output, "SELECT method FROM header") == [("defloriani",)]


def test_the_start_flips_guard_and_order_reach_the_core(run_algorithm, tmp_path):
    default = tmp_path / "default.gpkg"
    done, _ = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="60,30", OUTPUT=default)
    assert done.returncode == 0, done.stdout + done.stderr
    options = json.loads(query(default, "SELECT options FROM header")[0][0])
    assert (options["start"], options["flips"], options["guard"], options["worst_first"]) == ("grid", True, True, True)
    assert options["cell"] >= 8
    assert query(default, "SELECT count(*) FROM level_2 WHERE split = 'flipped'")[0][0] > 0

    paper = tmp_path / "paper.gpkg"
    done, _ = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="60,30", START=1, FLIPS="false", GUARD="false",
                            WORST_FIRST="false", OUTPUT=paper)
    assert done.returncode == 0, done.stdout + done.stderr
    options = json.loads(query(paper, "SELECT options FROM header")[0][0])
    assert (options["start"], options["cell"], options["flips"], options["guard"], options["worst_first"]) == \
        ("rectangle", 0, False, False, False)
    assert query(paper, "SELECT count(*) FROM level_2 WHERE split = 'flipped'") == [(0,)]

    given = tmp_path / "cell.gpkg"
    done, _ = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="60,30", CELL=20, OUTPUT=given)
    assert done.returncode == 0, done.stdout + done.stderr
    assert json.loads(query(given, "SELECT options FROM header")[0][0])["cell"] == 20


def test_a_capped_level_is_reported(run_algorithm, tmp_path):
    output = tmp_path / "capped.gpkg"
    done, answer = run_algorithm(INPUT=SAMPLE_DEM, TOLERANCES="40,5", MAX_TRIANGLES=1000, OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    assert any("capped at 1,000 triangles" in line for line in answer["log"]["info"]), answer["log"]
    assert (0,) in query(output, "SELECT met FROM levels")


@pytest.mark.parametrize("parameters, problem", [
    ({"TOLERANCES": "10,20"}, "toleranc"),
    ({"TOLERANCES": "abc"}, "toleranc"),
    ({"TOLERANCES": ""}, "toleranc"),
    ({"MAX_TRIANGLES": "-5"}, "max_triangles"),
    ({"PERCENT": "0"}, "percent"),
    ({"PERCENT": "150"}, "percent"),
    ({"BAND": "5"}, "band"),
    ({"CELL": "1"}, "cell"),
    ({"OUTPUT": "{tmp}/no/such/folder/tin.gpkg"}, "does not exist"),
    ({"OUTPUT": "{tmp}/tin.shp"}, ".gpkg"),
], ids=["increasing", "not-numbers", "empty", "negative-cap", "percent-0", "percent-150", "band-5", "cell-1",
        "missing-folder", "not-gpkg"])
def test_bad_parameters_fail_cleanly(run_algorithm, tmp_path, parameters, problem):
    given = {"INPUT": SAMPLE_DEM, "TOLERANCES": "80,40", "OUTPUT": tmp_path / "tin.gpkg"}
    given.update({name: str(value).format(tmp=tmp_path) for name, value in parameters.items()})
    done, answer = run_algorithm(**given)
    said = done.stdout + done.stderr
    assert done.returncode != 0, said
    assert answer is None  # qgis_process writes no JSON for a failed run
    assert problem in said.lower(), said
    assert "Traceback" not in said, said
    assert list(tmp_path.iterdir()) == [], "a failed run left files behind"


def test_a_missing_dem_is_refused(run_algorithm, tmp_path):
    done, _ = run_algorithm(INPUT=tmp_path / "missing.tif", TOLERANCES="80,40", OUTPUT=tmp_path / "tin.gpkg")
    said = done.stdout + done.stderr
    assert done.returncode != 0 and "INPUT" in said and "Traceback" not in said, said


@pytest.mark.parametrize("given, said", [
    (None, "Automatic tolerances from the DEM's relief (1588 m, heights in steps of 1 m): 128, 64, 32, 16, 8, 4, 2 m"),
    ("auto-terrain", "Automatic terrain tolerances (the geometric errors of terrain zooms) from the DEM's relief "
                     "(1588 m, heights in steps of 1 m): 150.522, 75.2611, 37.6305, 18.8153, 9.40763, 4.70382, "
                     "2.35191 m"),
], ids=["default-auto", "auto-terrain"])
def test_automatic_tolerances_are_said_and_built(run_algorithm, tmp_path, given, said):
    output = tmp_path / "tin.gpkg"
    parameters = {"INPUT": SAMPLE_DEM, "OUTPUT": output, **({"TOLERANCES": given} if given else {})}
    done, _ = run_algorithm(**parameters)
    assert done.returncode == 0 and said in done.stdout, done.stdout + done.stderr
    assert_written(output, 7)


def load_invariants():
    path = REPO / "tests" / "invariants.py"
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location("aht_invariants", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# The deeper guarantees (every post within tolerance, no gap or overlap, parents) are checked by the
# lead's independent checker, on the file the plugin wrote, read back by the core.
@pytest.mark.parametrize("dem", [pytest.param(lambda crop: SAMPLE_DEM, id="sample"),
                                 pytest.param(lambda crop: crop, id="srtm-crop-with-voids")])
def test_written_hierarchy_keeps_the_core_guarantees(run_algorithm, srtm_crop, tmp_path, dem):
    invariants = load_invariants()
    if invariants is None:
        pytest.skip("tests/invariants.py (check_hierarchy) is not written yet")
    core_dem = importlib.import_module("core.dem")
    core_geopackage = importlib.import_module("core.geopackage")
    source = dem(srtm_crop)
    output = tmp_path / "tin.gpkg"
    done, _ = run_algorithm(INPUT=source, TOLERANCES="80,40,20", OUTPUT=output)
    assert done.returncode == 0, done.stdout + done.stderr
    grid = core_dem.read_dem(source)
    invariants.check_hierarchy(core_geopackage.read_geopackage(output), grid.z, grid.valid)
