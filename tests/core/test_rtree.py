# SPDX-License-Identifier: GPL-2.0-or-later
"""The R*trees packed in bulk, here or in a worker's file."""
import os
import sqlite3

import numpy as np
import pytest

from core import Cancelled
from core.geopackage import rtree
from core.geopackage.parts import Loaded
from core.safe_output import run_directory


def shadow_tables(con, name):
    return {t: con.execute(f"SELECT * FROM {name}_{t} ORDER BY 1").fetchall() for t in ("node", "rowid", "parent")}


def random_boxes(n, seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-72.0, -71.0, (n, 2))
    return np.stack([lo[:, 0], lo[:, 0] + rng.uniform(0, 0.01, n), lo[:, 1], lo[:, 1] + rng.uniform(0, 0.01, n)], 1)


@pytest.mark.parametrize("n", [1, 51, 52, 2602, 20000])
def test_bulk_rtree_answers_like_sqlite(n, monkeypatch):
    """Packed in bulk, the R*tree holds what SQLite's own inserts would, at any depth."""
    rng = np.random.default_rng(n)
    lo = rng.uniform(-72.0, -71.0, (n, 2))
    boxes = np.stack([lo[:, 0], lo[:, 0] + rng.uniform(0, 0.01, n), lo[:, 1], lo[:, 1] + rng.uniform(0, 0.01, n)], 1)
    con = sqlite3.connect(":memory:")
    con.execute("CREATE VIRTUAL TABLE bulk USING rtree(id, minx, maxx, miny, maxy)")
    con.execute("CREATE VIRTUAL TABLE slow USING rtree(id, minx, maxx, miny, maxy)")
    monkeypatch.setattr(rtree, "JSON_PAIRS", 1000)  # the entry-to-node pairs go in several statements
    monkeypatch.setattr(rtree, "NODES_PER_STATEMENT", 7)  # and so do the nodes
    rtree.bulk_rtree(con, "bulk", 100, rtree.rtree_box(boxes))
    con.executemany("INSERT INTO slow VALUES (?, ?, ?, ?, ?)", [(100 + i, *b) for i, b in enumerate(boxes.tolist())])
    assert con.execute("SELECT rtreecheck('bulk')").fetchone() == ("ok",)
    depth = int.from_bytes(con.execute("SELECT data FROM bulk_node WHERE nodeno = 1").fetchone()[0][:2], "big")
    assert depth == {1: 0, 51: 0, 52: 1, 2602: 2, 20000: 2}[n]
    rows = "SELECT * FROM {} ORDER BY id"
    assert con.execute(rows.format("bulk")).fetchall() == con.execute(rows.format("slow")).fetchall()
    for x, y in rng.uniform(-72.0, -71.0, (20, 2)):
        query = "SELECT id FROM {} WHERE maxx >= ? AND minx <= ? AND maxy >= ? AND miny <= ? ORDER BY id"
        args = (x, x + 0.05, y, y + 0.05)
        assert con.execute(query.format("bulk"), args).fetchall() == con.execute(query.format("slow"), args).fetchall()


@pytest.mark.parametrize("n", [0, 1, 2602, 20000])
def test_a_tree_packed_into_a_file_by_a_worker_is_the_tree_packed_here(n, tmp_path, monkeypatch):
    monkeypatch.setattr(rtree, "JSON_PAIRS", 1000)  # several statements of each kind go through the file
    monkeypatch.setattr(rtree, "NODES_PER_STATEMENT", 7)
    boxes = rtree.rtree_box(random_boxes(n, n))
    con = sqlite3.connect(":memory:")
    for name in ("here", "there"):
        con.execute(f"CREATE VIRTUAL TABLE {name} USING rtree(id, minx, maxx, miny, maxy)")
    rtree.bulk_rtree(con, "here", 100, boxes)
    with run_directory(tmp_path) as run:
        job = rtree.PackJob(Loaded(boxes), rtree.node_size(con, "there"), 100, run.file("tree.npy"))
        assert rtree.write_packed(job, lambda: False) == job.path
        with run.open("tree.npy") as f:
            rtree.fill(con, "there", rtree.packed(f))
    assert shadow_tables(con, "there") == shadow_tables(con, "here")
    assert con.execute("SELECT count(*) FROM there").fetchone() == (n,)


def test_a_cancelled_pack_leaves_no_file(tmp_path):
    with run_directory(tmp_path) as run:
        job = rtree.PackJob(Loaded(rtree.rtree_box(random_boxes(500, 1))), 4032, 1, run.file("tree.npy"))
        with pytest.raises(Cancelled):
            rtree.write_packed(job, lambda: True)
        assert os.listdir(run.directory) == ["aht-run"]  # the marker alone
    assert list(tmp_path.iterdir()) == []


class FakePiece:
    def __init__(self, corners):
        self.corners = corners

    def corner_xy(self):
        return self.corners, np.arange(4.0), np.arange(4.0) * 2


def test_a_tiled_levels_boxes_are_its_pieces_in_order_and_must_be_all_of_it():
    pieces = (FakePiece(np.array([[0, 1, 2]])), FakePiece(np.array([[1, 2, 3], [0, 0, 3]])))
    boxes = rtree.TileBoxes(pieces, 3)()
    assert boxes.tolist() == [[0, 2, 0, 4], [1, 3, 2, 6], [0, 3, 0, 6]]
    with pytest.raises(ValueError, match="expected 4 triangles in the tile pieces, got 3"):
        rtree.TileBoxes(pieces, 4)()
