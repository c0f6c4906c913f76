# SPDX-License-Identifier: GPL-2.0-or-later
"""Issue 31's hostile-file suite: extract, sample and export on every tampered copy of one real
hierarchy (tests/hostile.py makes them) either refuse it with one line (InputError) or write what
the independent checker accepts. `/usr/bin/python3 tests/hostile.py` prints the table of outcomes."""
import contextlib
import signal
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

import hostile
from core.tools.commands import run

# The cases issue 31 names, and what they must now be told (the other cases: refused or checked).
REFUSED = {
    "header crs not WKT": "header.crs: expected the WKT of a CRS",
    "level_2.max_error text": "level_2.max_error: expected a finite number, got 'garbage'",
    "level_2.v1 text": "level_2.v1: expected an integer, got 'garbage'",
    "header.n_levels NULL": "header.n_levels: expected an integer, got None",
    "header.n_levels text": "header.n_levels: expected an integer, got 'garbage'",
    "header n_levels 0": "header.n_levels: expected 1..2147483647, got 0",
    "header n_levels -1": "header.n_levels: expected 1..2147483647, got -1",
    "header options bad JSON": "header.options: expected JSON, got '{\"start\": '",
    "points.geom NULL": "points.geom: expected a geometry blob, got None",
    "points geom garbage of the right length": "points.geom of point 8: expected a GeoPackage POINT Z",
    "points geom truncated": "points.geom of point 8: expected a GeoPackage POINT Z, got 20 bytes",
    "points.row NULL": "points.row: expected an integer, got None",
    "points.row text": "points.row: expected an integer, got 'garbage'",
    "points empty": "points: expected 1172 rows (levels.n_points of the finest level), got 0",
    "level_1 v1 99999": "level_1.v1..v3: expected references to the points of the level, 1..105, got 99999",
    "level_1 v1 0": "level_1.v1..v3: expected references to the points of the level, 1..105, got 0",
    "levels n_points 0 (level 2)": "levels.n_points of level 2: expected 3..2147483647, got 0",
    "points row changed by one": "the points' positions do not fit one grid",
    "header a view over an endless recursive query": "header: expected a table, got a view",
    "points a view of 3e9 rows": "points: expected a table, got a view",
}
# Values nothing reads, and values read as they are: the tools' results change, and are checked.
ACCEPTED = ("header.origin_x huge", "header.z_min text", "header.source NULL", "levels.mean_sliver NULL",
            "level_2.geom NULL", "level_2.max_error changed (a number)", "points geom big-endian (valid)",
            "points geom z changed (and z with it)")


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    """(the hierarchy, the points to sample, the areas to extract by, the finest level's area)."""
    folder = tmp_path_factory.mktemp("hostile")
    path = hostile.build(folder)
    areas = folder / "areas.geojson"
    areas.write_text(hostile.area_of_interest(path))
    return path, hostile.sample_points(path, folder / "asked.gpkg"), areas, hostile.level_area(path, 4)


@contextlib.contextmanager
def at_most(seconds):
    """A case that hangs fails after `seconds` instead of holding the suite."""
    def expire(*_):
        raise TimeoutError(f"still running after {seconds} s")
    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_the_original_passes_every_tool_and_the_checker(original, tmp_path):
    path, asked, areas, area = original
    (tmp_path / "copy").mkdir()
    con = sqlite3.connect(path)
    try:
        levels = [row[0] for row in con.execute("SELECT n_triangles FROM levels ORDER BY level")]
    finally:
        con.close()
    assert len(levels) == 4 and levels[0] > 50 and area > 0, levels
    results = hostile.run_case(path, "untouched (the original)", tmp_path / "copy", asked, areas, area)
    assert results == {tool: ("accepted", "checked") for tool in hostile.TOOLS}


@pytest.mark.parametrize("name", list(hostile.cases()))
def test_a_tampered_file_is_refused_in_one_line_or_its_result_checked(original, tmp_path, name):
    path, asked, areas, area = original
    with at_most(120):
        results = hostile.run_case(path, name, tmp_path, asked, areas, area)
    if name in REFUSED:
        for tool, (outcome, message) in results.items():
            assert outcome == "refused" and REFUSED[name] in message, (tool, message)
    if name in ACCEPTED:
        assert results == {tool: ("accepted", "checked") for tool in hostile.TOOLS}


@pytest.mark.parametrize("name", ["header a view over an endless recursive query", "points a view of 3e9 rows",
                                  "header crs not WKT", "level_1 v1 99999"])
@pytest.mark.parametrize("tool", hostile.TOOLS)
def test_the_command_line_says_one_line_and_exits_2(original, tmp_path, name, tool):
    path, asked, areas, _ = original
    tampered = hostile.tamper(path, name, tmp_path)
    argv = {"extract": ["extract", tampered, tmp_path / "t.gpkg", "--level", "2"],
            "sample": ["sample", tampered, asked, tmp_path / "s.gpkg"],
            "export": ["export", tampered, tmp_path / "m.ply"]}[tool]
    done = subprocess.run([sys.executable, "-m", "core", *map(str, argv)], capture_output=True, text=True,
                          timeout=120, cwd=hostile.REPO, stdin=subprocess.DEVNULL)
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.startswith("error: ") and done.stderr.count("\n") == 1, done.stderr
    assert REFUSED[name] in done.stderr and "unexpected" not in done.stderr
    assert {p.name for p in tmp_path.iterdir()} == {"tampered.gpkg"}


# A checker that cannot fail checks nothing: each of its parts, shown a wrong result.

def test_the_checker_sees_a_face_on_no_vertex(tmp_path):
    obj = tmp_path / "m.obj"
    obj.write_text("# m\no aht\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
    with pytest.raises(AssertionError, match="a face on no vertex"):
        hostile.read_obj_strictly(obj)
    obj.write_text("# m\nv 0 0 0\nx\nv 1 0 0\n")
    with pytest.raises(AssertionError, match="line 3"):
        hostile.read_obj_strictly(obj)


def test_the_checker_sees_a_mesh_or_a_tin_other_than_the_file_says(original, tmp_path):
    path, asked, areas, area = original
    for tool, argv in (("export", ["export", str(path), str(tmp_path / "mesh.obj"), "--level", "2"]),
                       ("extract", ["extract", str(path), str(tmp_path / "tin.gpkg"), "--areas", str(areas),
                                    "--tolerance-field", "tol"]),
                       ("sample", ["sample", str(path), str(asked), str(tmp_path / "sampled.gpkg")])):
        run(argv)
    other = hostile.tamper(path, "level_2 v1 another vertex of the level", tmp_path)
    with pytest.raises(AssertionError, match="export: faces"):
        hostile.check_export(other, tmp_path / "mesh.obj", 2)
    with pytest.raises(AssertionError, match="extract: covers"):
        hostile.check_extract(path, tmp_path / "tin.gpkg", area * 1.001)
    moved = hostile.tamper(path, "points geom z changed (and z with it)", tmp_path)
    with pytest.raises(AssertionError, match="sample: z_tin"):
        hostile.check_sample(moved, tmp_path / "sampled.gpkg", 4)
    off = hostile.tamper(path, "points row changed by one", tmp_path)
    with pytest.raises(AssertionError, match="not on one grid"):
        hostile.check_sample(off, tmp_path / "sampled.gpkg", 4)
    assert np.isfinite(area)


# The terrain export reads the file its own way (each worker its piece, through the R*tree, checked as
# read): the same cases, and what it must be told where it reads the tampered value.
TERRAIN_REFUSED = {
    "header crs not WKT": "header.crs: expected the WKT of a CRS",
    "header crs empty (no CRS)": "hierarchy: expected a CRS to place it on the globe",
    "header a view over an endless recursive query": "header: expected a table, got a view",
    "points a view of 3e9 rows": "points: expected a table, got none or a view",
    "points.geom NULL": "points.geom of fid 8: expected a geometry blob, got NULL",
    "points geom truncated": "points.geom of point",
    "points one row missing": "points: expected a row of fid 8",
    "level_1 v1 99999": "level_1.v1..v3: expected the points of the level, 1..105, got 99999",
    "level_2 nbr1 its own tri_id": "level_2.nbr1..nbr3, rtree_level_2_geom: expected each triangle's neighbours",
    "level_2 v1 another vertex of the level": "expected each triangle's neighbours around it",
    "level_2 tri_id duplicated": "level_2.tri_id: expected 179..627, its fid",
    "level_2 one row missing": "rtree_level_2_geom: expected the fids of level_2's rows, got 1 that are none",
    "levels n_triangles one more (level 2)": "rtree_level_2_geom: expected a box for each of level 2's 450",
    "level_3 a virtual table": "level_3: expected a table, got none or a view",
}
TERRAIN_ACCEPTED = ("level_2.max_error text", "level_2.split unknown", "points geom big-endian (valid)",
                    "points geom x moved by a post (and col not)", "points row changed by one")


@pytest.mark.parametrize("name", list(hostile.cases()))
def test_terrain_refuses_a_tampered_file_in_one_line_or_writes_what_the_checker_accepts(original, tmp_path, name):
    from core import InputError
    from core.tools.terrain import write_terrain

    tampered = hostile.tamper(original[0], name, tmp_path)
    out = tmp_path / "tiles"
    with at_most(120):
        try:
            write_terrain(tampered, out, workers=1)
        except InputError as e:
            message = str(e)
            assert "\n" not in message and "unexpected" not in message, message
            assert name not in TERRAIN_ACCEPTED, message
            assert TERRAIN_REFUSED.get(name, "") in message, message
            assert {p.name for p in tmp_path.iterdir()} == {"tampered.gpkg"}
            return
    assert name not in TERRAIN_REFUSED
    hostile.check_terrain(tampered, out)


def test_the_checker_sees_a_pyramid_other_than_the_file_says(original, tmp_path):
    from core.tools.terrain import write_terrain

    path = original[0]
    out = tmp_path / "tiles"
    write_terrain(path, out, workers=1)
    hostile.check_terrain(path, out)
    smaller = hostile.tamper(path, "untouched (the original)", tmp_path)
    con = sqlite3.connect(smaller)
    con.execute("DELETE FROM level_4 WHERE fid = (SELECT max(fid) FROM level_4)")
    con.commit()
    con.close()
    with pytest.raises(AssertionError, match="terrain: the finest zoom covers"):
        hostile.check_terrain(smaller, out)
    tile = sorted(out.glob("*/*/*.terrain"))[-1]
    tile.unlink()
    with pytest.raises(AssertionError, match="terrain: layer.json lists"):
        hostile.check_terrain(path, out)
