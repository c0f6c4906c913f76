# SPDX-License-Identifier: GPL-2.0-or-later
"""Styles the layers the Processing toolbox loads into the project once the algorithm has finished."""
from qgis.core import QgsProcessingLayerPostProcessorInterface
from qgis.PyQt import sip


class StyleLoadedLayer(QgsProcessingLayerPostProcessorInterface):
    """Styles a loaded layer and sets whether it starts visible in the layer tree.

    The style is the one the core stored in the GeoPackage (written from the plugin's QML), so the
    layer looks the same as when the file is opened later; the plugin's QML file if it has none.
    """

    def __init__(self, style_path, visible):
        super().__init__()
        self.style_path = style_path
        self.visible = visible

    def postProcessLayer(self, layer, context, feedback):  # noqa: N802 - QGIS API
        message, ok = layer.loadDefaultStyle()
        if not ok and self.style_path.is_file():
            # True: read the QML file itself (without it, QGIS prefers a style stored in the GeoPackage).
            message, ok = layer.loadNamedStyle(str(self.style_path), True)
            if not ok:
                feedback.reportError(f"Could not apply the style {self.style_path.name} to {layer.name()}: {message}")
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


def style_loaded_layer(style_path, visible):
    _kept_alive[:] = [processor for processor in _kept_alive if not sip.isdeleted(processor)]
    processor = StyleLoadedLayer(style_path, visible)
    _kept_alive.append(processor)
    return processor
