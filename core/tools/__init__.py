# SPDX-License-Identifier: GPL-2.0-or-later
"""What uses a hierarchy written by a run: open it (stored.py), extract a level or a mixed-resolution
TIN (extract.py), find heights at points (locate.py), export a level as a mesh (export.py), and
their command line (commands.py)."""
