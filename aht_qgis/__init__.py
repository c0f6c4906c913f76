# SPDX-License-Identifier: GPL-2.0-or-later
"""QGIS plugin "aht": QGIS desktop and qgis_process both start it through classFactory()."""
# The plugin imports the core as `.core`: it exists only in the packaged layout (aht/core, see `make package`).


def classFactory(iface):  # noqa: N802 - the name QGIS looks up
    from .plugin import AhtPlugin  # here, so that importing aht.core alone needs no QGIS
    return AhtPlugin(iface)
