# SPDX-License-Identifier: GPL-2.0-or-later
"""The triangulation itself, numpy only: arrays and callables in, a hierarchy.Hierarchy out
(triangulate.build_hierarchy). It reads no file and imports nothing from the packages that use it."""
