# SPDX-License-Identifier: GPL-2.0-or-later
"""Where the project's real DEMs are: $AHT_DEM_DIR, else shared/dem beside the repository, else
the workplace's own copy (for a clone made elsewhere, e.g. in a temporary folder)."""
import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_CANDIDATES = [REPO.parent / "shared" / "dem", Path("/work/shared/dem")]
DEM_DIR = Path(os.environ.get("AHT_DEM_DIR") or next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0]))
