# SPDX-License-Identifier: GPL-2.0-or-later
"""Files the plugin ships: aht/resources (the repository's resources/ folder, copied by `make package`) and
the algorithms' help in aht/help, which `make package` builds from help/<algorithm name>.md."""
from pathlib import Path

RESOURCES = Path(__file__).resolve().parent / "resources"
HELP_PAGES = Path(__file__).resolve().parent / "help"
ICON = RESOURCES / "aht.svg"
LEVEL_STYLE = RESOURCES / "level.qml"
POINTS_STYLE = RESOURCES / "points.qml"


def help_page(name):
    """The page the algorithm `name`'s Help button opens (help/<name>.html, built by `make package`)."""
    return HELP_PAGES / f"{name}.html"


def short_help(name):
    """The help panel's text of the algorithm `name` (help/<name>.short.html, built by `make package`)."""
    return HELP_PAGES / f"{name}.short.html"


def help_source(name):
    """The Markdown both are built from: there in the source tree, not in the package."""
    return HELP_PAGES / f"{name}.md"
