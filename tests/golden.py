# SPDX-License-Identifier: GPL-2.0-or-later
"""Golden digests of GeoPackage content: every table's rows but the write times, recorded before
the core was reorganised (issue 29); tests/core/test_golden.py runs the cases through the command
line, tests/plugin/test_golden_plugin.py some of them through qgis_process.

`/usr/bin/python3 tests/golden.py FILE.gpkg...` prints the digests of files."""
import hashlib
import sqlite3
import sys

# name -> (file, srcWin or None, command-line options)
GOLDEN_CASES = {
    "default_alps_voids": ("N47E011.hgt", (420, 300, 300, 260), []),
    "paper_alps_voids": ("N47E011.hgt", (420, 300, 300, 260), ["--paper"]),
    "defloriani_alps": ("N47E011.hgt", (420, 300, 300, 260), ["--method", "defloriani"]),
    "percent_usual_capped": ("N45E006.hgt", (300, 300, 240, 200),
                             ["--significance", "percent", "--percent", "60", "--centre", "usual",
                              "--max-triangles", "600,1500,3000,0"]),
    "rectangle_noflips": ("S17W069.hgt", (200, 360, 200, 200), ["--start", "rectangle", "--no-flips"]),
    "helens_cell12": ("SainteHelens.dem", None, ["--cell", "12"]),
    "default_N44W072": ("N44W072.hgt", None, []),
    "tiled_alps": ("N47E011.hgt", (420, 300, 300, 260), ["--tile-size", "101"]),
    "tiled_alps_2_workers": ("N47E011.hgt", (420, 300, 300, 260), ["--tile-size", "101", "--workers", "2"]),
    "tiled_paper_helens": ("SainteHelens.dem", None, ["--tile-size", "64", "--paper"]),
    "untiled_2_workers": ("N47E011.hgt", (420, 300, 300, 260), ["--workers", "2"]),
}

# The data digests, recorded on 5439de0 (= 9a70545's code, whose full digests, styles included, equal
# those of the code before the reorganisation, 9d08c25).
GOLDEN = {
    "default_N44W072": "1e22e35f2054df93",
    "default_alps_voids": "be17a75e689b0fcf",
    "defloriani_alps": "a2d591b8ad82b326",
    "helens_cell12": "021a7f9c1a294050",
    "paper_alps_voids": "ea2b8c053aba30e0",
    "percent_usual_capped": "22397505a1ce0a6f",
    "rectangle_noflips": "f13585ad093393dd",
    "tiled_alps": "59802bc5e9b3a7b7",
    "tiled_alps_2_workers": "59802bc5e9b3a7b7",
    "tiled_paper_helens": "36c45086dd0f068b",
    "untiled_2_workers": "be17a75e689b0fcf",
}


# Columns that hold when the file was written, not what it holds.
_TIME_COLUMNS = {"last_change", "update_time", "update_date", "created"}
# How QGIS shows the layers (styles, field aliases), not what they hold: the desktop issue (30) changes
# them on purpose; the digests cover the data, tests/core/test_geopackage.py the styles.
_PRESENTATION = {"layer_styles", "gpkg_data_columns", "gpkg_data_column_constraints", "gpkg_extensions"}
# Tables with a row per table (its name first): the presentation tables' rows are left out too.
_LISTS_TABLES = {"gpkg_contents", "gpkg_ogr_contents"}


def content_digest(path):
    """sha256 over every data table's rows, in table-name order, rows in rowid order."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    digest = hashlib.sha256()
    try:
        tables = [n for (n,) in con.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY name")
            if n not in _PRESENTATION]
        for table in tables:
            columns = [c[1] for c in con.execute(f'PRAGMA table_info("{table}")')]
            kept = [c for c in columns if c not in _TIME_COLUMNS]
            digest.update(f"{table}({','.join(kept)})".encode())
            select = ", ".join(f'"{c}"' for c in kept)
            order = "rowid" if not table.endswith(("_node", "_parent", "_rowid")) else kept[0]
            for row in con.execute(f'SELECT {select} FROM "{table}" ORDER BY {order}'):
                if table in _LISTS_TABLES and row[0] in _PRESENTATION:
                    continue
                digest.update(repr(row).encode())
    finally:
        con.close()
    return digest.hexdigest()[:16]


if __name__ == "__main__":
    for p in sys.argv[1:]:
        print(content_digest(p), p)
