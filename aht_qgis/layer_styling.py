# SPDX-License-Identifier: GPL-2.0-or-later
"""Styles the layers the Processing toolbox loads into the project once the algorithm has finished, and
puts them in a group of their own."""
import uuid

from qgis.core import QgsLayerTree, QgsLayerTreeRegistryBridge, QgsProcessingLayerPostProcessorInterface
from qgis.PyQt import sip
from qgis.PyQt.QtXml import QDomDocument

RUN = "aht/run"  # the layer tree nodes' custom properties: which run loaded the layer, its place in the run
ORDER = "aht/order"


class LoadedRun:
    """The layers one run loads: their group's name, and a token that tells them from another run's in
    that group (a second run on the same DEM goes in the same group, above the first).

    QGIS 3.22 cannot put a loaded layer in a group (newer QGIS can: LayerDetails.groupName), so each
    layer's post-processor moves it there: into the group `name` beside where QGIS put the layer (the
    top of the layer tree, or the Processing results group when the user has set one), made if need be.
    Layers added after it (another algorithm's results, say) go above the group, not into it.
    """

    def __init__(self, name):
        self.name = name
        self.token = uuid.uuid4().hex

    def place(self, node, order, project):
        """Moves the layer tree node `node` of `project` to its place in the group, after the run's layers
        of lower `order`; returns the node now in the tree (a moved node is a copy: the original is gone)."""
        parent = node.parent()
        if parent is None:
            return node
        if QgsLayerTree.isGroup(parent) and parent.name() == self.name and parent.parent() is not None:
            group = parent  # newer QGIS put it in the group already: only its place among the others counts
        else:
            group = next((child for child in parent.children()
                          if QgsLayerTree.isGroup(child) and child.name() == self.name), None)
            if group is None:
                group = parent.insertGroup(index_of(node, parent.children()), self.name)
        children = group.children()
        ours = [i for i, child in enumerate(children) if child.customProperty(RUN) == self.token]
        after = [i for i in ours if int(children[i].customProperty(ORDER)) > order]
        index = after[0] if after else ours[-1] + 1 if ours else 0
        moved = node.clone()
        moved.setCustomProperty(RUN, self.token)
        moved.setCustomProperty(ORDER, order)
        # Insert the copy before removing the original: a layer that leaves the tree leaves the project.
        group.insertChildNode(index, moved)
        parent.removeChildNode(node)
        # The desktop puts new layers where the current layer is: after the move, inside the group.
        above = group.parent()
        project.layerTreeRegistryBridge().setLayerInsertionPoint(
            QgsLayerTreeRegistryBridge.InsertionPoint(above, index_of(group, above.children())))
        return moved


def index_of(node, nodes):
    """Where the layer tree node `node` is in the list `nodes`, by the C++ object (not the Python wrapper)."""
    address = sip.unwrapinstance(node)
    return next(i for i, other in enumerate(nodes) if sip.unwrapinstance(other) == address)


def loaded_run(name):
    """The run whose layers go into the group `name`."""
    return LoadedRun(name)


class StyleLoadedLayer(QgsProcessingLayerPostProcessorInterface):
    """Styles a loaded layer, puts it in its run's group and sets whether it starts visible (and its
    legend expanded).

    The style is the one the core stored in the GeoPackage, so the layer looks the same as when the
    file is opened later; `qml` (the same style, as text) if the file has none.
    """

    def __init__(self, qml, visible, run=None, order=0):
        super().__init__()
        self.qml = qml
        self.visible = visible
        self.run = run
        self.order = order

    def postProcessLayer(self, layer, context, feedback):  # noqa: N802 - QGIS API
        message, ok = layer.loadDefaultStyle()
        if not ok and self.qml:
            document = QDomDocument()
            document.setContent(self.qml)
            ok, message = layer.importNamedStyle(document)
            if not ok:
                feedback.reportError(f"Could not apply the plugin's style to {layer.name()}: {message}")
        project = layer.project() or context.project()
        tree_layer = project.layerTreeRoot().findLayer(layer.id()) if project is not None else None
        if tree_layer is not None:
            if self.run is not None:
                tree_layer = self.run.place(tree_layer, self.order, project)
            tree_layer.setItemVisibilityChecked(self.visible)
            tree_layer.setExpanded(self.visible)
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


def style_loaded_layer(qml, visible, run=None, order=0):
    return kept_alive(StyleLoadedLayer(qml, visible, run, order))
