# SPDX-License-Identifier: GPL-2.0-or-later
"""Golden digests of GeoPackage content: every table's rows but the write time.

`/usr/bin/python3 tests/golden.py` prints the digest of each case in GOLDEN_CASES; the test
(tests/core/test_golden.py) compares them with the ones recorded there."""
import hashlib
import sqlite3
import sys

# Columns that hold when the file was written, not what it holds.
_TIME_COLUMNS = {"last_change", "update_time", "update_date", "created"}


def content_digest(path):
    """sha256 over every table's rows, in table-name order, rows in rowid order."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    digest = hashlib.sha256()
    try:
        tables = [n for (n,) in con.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY name")]
        for table in tables:
            columns = [c[1] for c in con.execute(f'PRAGMA table_info("{table}")')]
            kept = [c for c in columns if c not in _TIME_COLUMNS]
            digest.update(f"{table}({','.join(kept)})".encode())
            select = ", ".join(f'"{c}"' for c in kept)
            order = "rowid" if not table.endswith(("_node", "_parent", "_rowid")) else kept[0]
            for row in con.execute(f'SELECT {select} FROM "{table}" ORDER BY {order}'):
                digest.update(repr(row).encode())
    finally:
        con.close()
    return digest.hexdigest()[:16]


if __name__ == "__main__":
    for p in sys.argv[1:]:
        print(content_digest(p), p)
