# SPDX-License-Identifier: GPL-2.0-or-later
import sqlite3

import pytest

from core.gpkg_rows import ROWS_PER_INSERT, bind_rows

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
