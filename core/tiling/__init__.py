# SPDX-License-Identifier: GPL-2.0-or-later
"""Tiled runs: the plan of tiles and their seams (tiles.py, seams.py), a tile's task, and the merge
of the tiles' hierarchies into one (merge.py). pipeline.py runs them."""
