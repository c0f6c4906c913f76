# SPDX-License-Identifier: GPL-2.0-or-later
"""Where the project's real DEMs are: $AHT_DEM_DIR, else shared/dem beside the repository."""
import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEM_DIR = Path(os.environ.get("AHT_DEM_DIR") or REPO.parent / "shared" / "dem")
