# SPDX-License-Identifier: GPL-2.0-or-later
"""Files the plugin ships: aht/resources (the repository's resources/ folder, copied by `make package`) and
the algorithms' help pages in aht/help."""
from pathlib import Path

RESOURCES = Path(__file__).resolve().parent / "resources"
HELP = Path(__file__).resolve().parent / "README.md"  # the project's README, shipped in the plugin
HELP_PAGES = Path(__file__).resolve().parent / "help"  # <algorithm name>.html, the help panel's text
ICON = RESOURCES / "aht.svg"
LEVEL_STYLE = RESOURCES / "level.qml"
POINTS_STYLE = RESOURCES / "points.qml"
