# SPDX-License-Identifier: GPL-2.0-or-later
"""The plugin object: it only registers the Processing provider; the toolbox is the user interface."""
import os

from qgis.core import QgsApplication

from .core.engine import compiled
from .core.pipeline import warm_engine_in_background
from .provider import AhtProvider


class AhtPlugin:
    def __init__(self, iface):
        # iface is deliberately not kept: qgis_process has no interface, and nothing here needs one.
        self.provider = None

    def initProcessing(self):  # noqa: N802 - QGIS calls it (qgis_process calls only this)
        if self.provider is None:  # QGIS desktop calls initProcessing() and then initGui()
            # numba's compiled kernels (if numba is there) are cached in the profile's folder.
            compiled.set_cache_folder(os.path.join(QgsApplication.qgisSettingsDirPath(), "aht", "numba"))
            self.provider = AhtProvider()
            QgsApplication.processingRegistry().addProvider(self.provider)

    def initGui(self):  # noqa: N802 - QGIS calls it
        self.initProcessing()
        # QGIS desktop only (qgis_process calls initProcessing alone): numba's kernels, if numba is
        # there and they are not cached yet, are compiled in the background for the first large run.
        try:
            warm_engine_in_background()
        except Exception:  # no Python found, no process started: the first large run compiles them
            pass

    def unload(self):
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None
