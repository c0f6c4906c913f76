# SPDX-License-Identifier: GPL-2.0-or-later
"""Styles the layers the Processing toolbox loads into the project once the algorithm has finished."""
from qgis.core import QgsProcessingLayerPostProcessorInterface
from qgis.PyQt import sip
from qgis.PyQt.QtXml import QDomDocument


class StyleLoadedLayer(QgsProcessingLayerPostProcessorInterface):
    """Styles a loaded layer and sets whether it starts visible in the layer tree.

    The style is the one the core stored in the GeoPackage, so the layer looks the same as when the
    file is opened later; `qml` (the same style, as text) if the file has none.
    """

    def __init__(self, qml, visible):
        super().__init__()
        self.qml = qml
        self.visible = visible

    def postProcessLayer(self, layer, context, feedback):  # noqa: N802 - QGIS API
        message, ok = layer.loadDefaultStyle()
        if not ok and self.qml:
            document = QDomDocument()
            document.setContent(self.qml)
            ok, message = layer.importNamedStyle(document)
            if not ok:
                feedback.reportError(f"Could not apply the plugin's style to {layer.name()}: {message}")
        project = context.project()
        tree_layer = project.layerTreeRoot().findLayer(layer.id()) if project is not None else None
        if tree_layer is not None:
            tree_layer.setItemVisibilityChecked(self.visible)
        layer.triggerRepaint()


# The processing context deletes each post-processor it was given (once: hence one object per
# layer, never shared), but PyQGIS would garbage-collect the Python half of it as soon as the
# algorithm returns, long before QGIS calls postProcessLayer (a known PyQGIS pitfall). So a Python
# reference is kept here until the context has deleted the C++ half.
_kept_alive = []


def kept_alive(processor):
    """`processor`, kept alive until QGIS has run and deleted it."""
    _kept_alive[:] = [kept for kept in _kept_alive if not sip.isdeleted(kept)]
    _kept_alive.append(processor)
    return processor


def style_loaded_layer(qml, visible):
    return kept_alive(StyleLoadedLayer(qml, visible))
