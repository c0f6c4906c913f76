# SPDX-License-Identifier: GPL-2.0-or-later
import sqlite3

import numpy as np
import pytest

from core.geopackage.parts import (PAGE_SIZE, ROWS_PER_INSERT, Loaded, PartJob, bind_rows, create_part, point_rows,
                                   write_part)
from core.safe_output import run_directory

COLUMNS = ("tri_id", "parent_id", "split", "tile")


def table():
    con = sqlite3.connect(":memory:")
    con.execute("CREATE TABLE t (fid INTEGER PRIMARY KEY, geom BLOB, tri_id INTEGER, parent_id INTEGER, "
                "split TEXT, tile INTEGER)")
    return con


@pytest.mark.parametrize("n", [0, 1, ROWS_PER_INSERT - 1, ROWS_PER_INSERT, ROWS_PER_INSERT + 1,
                               3 * ROWS_PER_INSERT + 5])
@pytest.mark.parametrize("tile", ["one value", "a list"])
def test_rows_bound_as_the_plain_inserts_would(n, tile):
    fid = list(range(10, 10 + n))
    geom = [bytes([i % 256]) * 3 for i in range(n)]
    parent = [None if i % 7 == 0 else i // 2 for i in range(n)]
    split = [("edge", "centre", "none")[i % 3] for i in range(n)]
    con = table()
    bind_rows(con, "t", COLUMNS, [fid, geom, parent, split, 4 if tile == "one value" else [4] * n], n)
    expected = table()
    expected.executemany("INSERT INTO t VALUES (?, ?, ?, ?, ?, ?)", zip(fid, geom, fid, parent, split, [4] * n))
    query = "SELECT fid, geom, tri_id, parent_id, split, tile, typeof(tile), typeof(parent_id) FROM t ORDER BY fid"
    assert con.execute(query).fetchall() == expected.execute(query).fetchall()
    assert len(con.execute(query).fetchall()) == n


def test_a_column_of_other_than_n_values_is_refused():
    with pytest.raises(ValueError):
        bind_rows(table(), "t", COLUMNS, [[1, 2], [b"a", b"b"], [None], ["edge", "edge"], 0], 2)


def test_a_part_file_has_the_geopackages_page_size_and_its_rows(tmp_path):
    con = sqlite3.connect(":memory:")
    con.execute('CREATE TABLE "points" (fid INTEGER PRIMARY KEY, geom BLOB, pt_id INTEGER, row INTEGER, '
                'col INTEGER, level INTEGER, filled INTEGER, z REAL)')
    n = 25
    points = {"row": np.arange(n), "col": np.arange(n) % 5, "level": np.ones(n, np.int16),
              "filled": np.zeros(n, bool), "z": np.linspace(0, 1, n)}
    x, y = np.arange(n, dtype=float), -np.arange(n, dtype=float)
    with run_directory(tmp_path) as run:
        job = PartJob(point_rows, Loaded((points, x, y)), (0, 4326), ("pt_id", "row", "col", "level", "filled", "z"),
                      create_part(con, "points"), run.file("part.sqlite"))
        write_part(job, lambda: False)
        part = sqlite3.connect(run.path("part.sqlite"))
        assert part.execute("PRAGMA page_size").fetchone() == (PAGE_SIZE,)
        assert part.execute("SELECT count(*), min(fid), max(fid) FROM rows").fetchone() == (n, 1, n)
        assert part.execute("SELECT * FROM extent").fetchone() == (n, 0.0, n - 1.0, 1.0 - n, 0.0)
        part.close()
