# SPDX-License-Identifier: GPL-2.0-or-later
"""The GeoPackage's spatial indexes: SQLite R*trees packed in bulk.

SQLite inserts into an R*tree one entry at a time (~10 us each, most of a write); pack()
builds the tree bottom-up instead (Sort-Tile-Recursive), as the statements that fill its three
shadow tables directly in SQLite's own format, and fill() runs them. With workers, one of them
packs a table's tree into a file (PackJob) while the writer copies the rows: on the Borneo
strip the packing was 11.6 s of the 21.3 s the writer's process spent on R*trees. The file holds
numpy arrays only (.npy, read back with allow_pickle=False): nothing in it is ever run.
"""
import json
import os
from dataclasses import dataclass

import numpy as np

from ..dem import post_xy
from ..errors import Cancelled, OutputError
from .parts import triangle_boxes

JSON_PAIRS = 1 << 20
NODES_PER_STATEMENT = 1 << 11  # 2.5 MB of nodes (SQLite's hold 51 entries, 1228 bytes): a part of the tree at a time


def rtree_box(boxes):
    """(n, 4) float64 boxes rounded outwards to float32 as SQLite's rtreeValueDown / rtreeValueUp do,
    bit for bit: where float32 rounding moved a bound inwards, the double is scaled outwards by one
    float32 epsilon and rounded again."""
    towards, away = 1.0 - 2.0 ** -23, 1.0 + 2.0 ** -23
    box = np.empty((len(boxes), 4), np.float32)
    for j, down in enumerate((True, False, True, False)):
        d = boxes[:, j]
        f = d.astype(np.float32)
        inwards = f > d if down else f < d
        factor = np.where(d < 0, away, towards) if down else np.where(d < 0, towards, away)
        box[:, j] = np.where(inwards, (d * factor).astype(np.float32), f)
    return box


def node_size(con, rtree):
    """The bytes of a node of the (empty) R*tree `rtree`, which its root row has."""
    return con.execute(f'SELECT length(data) FROM "{rtree}_node" WHERE nodeno = 1').fetchone()[0]


def bulk_rtree(con, rtree, first_id, boxes):
    """Fill the empty R*tree `rtree` with the entries first_id, first_id + 1, ... and their boxes
    (minx, maxx, miny, maxy, float32 as rtree_box rounds them)."""
    fill(con, rtree, pack(boxes, node_size(con, rtree), first_id))


def fill(con, rtree, statements):
    """Run pack()'s statements into the R*tree `rtree`, emptied first; without any (no entries), the
    tree stays as SQLite made it, an empty root."""
    for i, (table, first, data) in enumerate(statements):
        if i == 0:
            for shadow in ("node", "rowid", "parent"):
                con.execute(f'DELETE FROM "{rtree}_{shadow}"')
        if table == "node":
            con.executemany(f'INSERT INTO "{rtree}_node" (nodeno, data) VALUES (?, ?)',
                            zip(range(first, first + len(data)), _blobs(data)))
        else:
            con.execute(f'INSERT INTO "{rtree}_{table}" SELECT key + ?, value FROM json_each(?)', (first, data))


def pack(boxes, node_size, first_id):
    """The statements that fill an R*tree of node_size-byte nodes with the entries first_id,
    first_id + 1, ... and their float32 boxes: (table, first key, data), where the table is "node"
    (data: node blobs, numbered from the key on) or "rowid" / "parent" (data: a JSON list of
    node numbers, for the keys from the first on).

    SQLite's format: node blobs of big-endian [depth (root only), cell count, cells of (i64 id,
    f32 box)], nodeno 1 the root; %_rowid maps an entry to its leaf, %_parent a node to its parent.
    """
    n = len(boxes)
    if n == 0:
        return
    per_node = (node_size - 4) // 24
    cell = np.dtype([("id", ">i8"), ("box", ">f4", 4)])
    node = np.dtype({"names": ["depth", "count", "cells"], "formats": [">u2", ">u2", (cell, per_node)],
                     "offsets": [0, 2, 4], "itemsize": node_size})

    # Bottom-up: group each tier's entries into nodes, which are the entries of the tier above. The
    # leaves' boxes are gathered in node order a part at a time, never all at once (the largest array).
    tiers = []  # leaves first: (entries as 0-based numbers within their tier, in node order; their boxes; nodes)
    box = boxes
    while True:
        entries = _str_order(box, per_node)
        nodes = -(-len(entries) // per_node)
        tiers.append((entries, box, nodes))
        if nodes == 1:
            break
        above = np.empty((nodes, 4), np.float32)
        for lo, hi, a, b in _parts(nodes, per_node, len(entries)):
            part, starts = box[entries[a:b]], np.arange(hi - lo) * per_node
            for j, reduce in enumerate((np.minimum, np.maximum, np.minimum, np.maximum)):
                above[lo:hi, j] = reduce.reduceat(part[:, j], starts)
        box = above

    # Number the nodes from the root (1) down, tier by tier.
    first, number = [0] * len(tiers), 1
    for t in range(len(tiers) - 1, -1, -1):
        first[t], number = number, number + tiers[t][2]
    for t, (entries, box, nodes) in enumerate(tiers):
        base = first_id if t == 0 else first[t - 1]  # what the entries' numbers are relative to
        owner = np.empty(len(entries), np.int32)
        for lo, hi, a, b in _parts(nodes, per_node, len(entries)):
            slot = np.arange(b - a)
            record = np.zeros(hi - lo, node)
            record["count"] = np.bincount(slot // per_node, minlength=hi - lo)
            record["cells"]["id"][slot // per_node, slot % per_node] = entries[a:b].astype(np.int64) + base
            record["cells"]["box"][slot // per_node, slot % per_node] = box[entries[a:b]]
            if t == len(tiers) - 1:
                record["depth"][0] = len(tiers) - 1
            yield "node", first[t] + lo, record.view(np.uint8).reshape(hi - lo, node_size)
            owner[entries[a:b]] = slot // per_node + lo + first[t]
        # Few statements for all the pairs: json_each() is ~4x faster than executemany(); in parts of
        # a million, so that the list and its text stay small.
        for lo in range(0, len(owner), JSON_PAIRS):
            yield "rowid" if t == 0 else "parent", base + lo, json.dumps(owner[lo:lo + JSON_PAIRS].tolist())


@dataclass(frozen=True)
class PackJob:
    """What a worker packs into the file `path` (write_packed; a safe_output.RunFile): the tree of
    source()'s boxes (float32, rtree_box) with the entries first_id, first_id + 1, ..."""

    source: object
    node_size: int
    first_id: int
    path: object


_TABLES = ("node", "rowid", "parent")


def write_packed(job, is_cancelled):
    """In a worker: pack()'s statements for the job into a new file job.path (made here, in the run's
    directory, checked to be the run's): per statement, two .npy arrays: [table number, first key]
    (int64), then the data as uint8 (the node blobs' rows, or the JSON's ASCII); returns job.path."""
    with job.path.reached() as run:
        try:
            with run.create(job.path.name) as f:
                for table, first, data in pack(job.source(), job.node_size, job.first_id):
                    if is_cancelled():
                        raise Cancelled()
                    np.lib.format.write_array(f, np.array([_TABLES.index(table), first], np.int64),
                                              allow_pickle=False)
                    if table != "node":
                        data = np.frombuffer(data.encode("ascii"), np.uint8)
                    np.lib.format.write_array(f, data, allow_pickle=False)
        except BaseException:
            run.remove(job.path.name)
            raise
    return job.path


def packed(f):
    """The statements write_packed put in the file `f` (open for reading, binary): numpy's arrays,
    read without unpickling anything, and checked to be what it writes."""
    size = os.fstat(f.fileno()).st_size
    while f.tell() < size:
        try:
            head = np.load(f, allow_pickle=False)
            data = np.load(f, allow_pickle=False)
        except ValueError as e:  # not numpy's file, or one that holds a pickle
            raise OutputError(f"the R*tree's part file is not the one the run wrote ({e}); "
                              "nothing was written") from None
        if (head.shape != (2,) or head.dtype != np.int64 or not 0 <= head[0] < len(_TABLES)
                or data.dtype != np.uint8 or data.ndim != (2 if head[0] == 0 else 1)):
            raise OutputError("the R*tree's part file is not the one the run wrote; nothing was written")
        table, first = _TABLES[int(head[0])], int(head[1])
        yield table, first, data if table == "node" else data.tobytes().decode("ascii")


def _blobs(nodes):
    """One bytes object per row of the (n, node size) uint8 array."""
    data, size = nodes.tobytes(), nodes.shape[1]
    return [data[i:i + size] for i in range(0, len(data), size)]


@dataclass(frozen=True)
class PointBoxes:
    """The boxes of the posts at row, col, made where they are packed: what travels is their rows and columns."""

    row: np.ndarray
    col: np.ndarray
    geotransform: tuple

    def __call__(self):
        boxes = np.empty((len(self.row), 4), np.float32)
        for a in range(0, len(self.row), _BOX_ROWS):
            x, y = post_xy(self.geotransform, self.row[a:a + _BOX_ROWS], self.col[a:a + _BOX_ROWS])
            boxes[a:a + len(x)] = rtree_box(np.stack([x, x, y, y], axis=1))
        return boxes


_BOX_ROWS = 1 << 18  # boxes made a part at a time: their doubles stay small


@dataclass(frozen=True)
class TileBoxes:
    """A tiled level's n boxes, made where they are packed, from its tile pieces (merge.TilePiece) in order."""

    pieces: tuple
    n: int

    def __call__(self):
        boxes, done = np.empty((self.n, 4), np.float32), 0
        for piece in self.pieces:
            corners, x, y = piece.corner_xy()
            box = rtree_box(triangle_boxes(x, y, corners))
            boxes[done:done + len(box)] = box
            done += len(box)
        if done != self.n:
            raise ValueError(f"expected {self.n} triangles in the tile pieces, got {done}")
        return boxes


def _parts(nodes, per_node, n):
    """(first node, end node, first entry, end entry) of the parts of a tier that are built at a time."""
    for lo in range(0, nodes, NODES_PER_STATEMENT):
        hi = min(lo + NODES_PER_STATEMENT, nodes)
        yield lo, hi, lo * per_node, min(hi * per_node, n)


def _str_order(box, per_node):
    """Sort-Tile-Recursive order of the boxes' centres (int32): vertical slabs by x holding whole
    nodes, each sorted by y."""
    n = len(box)
    nodes = -(-n // per_node)
    slab = -(-nodes // max(1, int(np.ceil(np.sqrt(nodes))))) * per_node  # entries per slab
    order = np.argsort((box[:, 0] + box[:, 1]) / 2, kind="stable").astype(np.int32)  # ids are 32-bit in a GeoPackage
    cy = (box[:, 2] + box[:, 3]) / 2
    for lo in range(0, n, slab):  # slab by slab, not one lexsort of all: a fraction of the memory
        members = np.sort(order[lo:lo + slab])  # by y, equal ones by their number, as a stable sort
        order[lo:lo + slab] = members[np.argsort(cy[members], kind="stable")]
    return order
