# SPDX-License-Identifier: GPL-2.0-or-later
"""Runs aht:hierarchicaltin the way the Processing toolbox does, then prints what the project got, as JSON.

test_toolbox.py runs it in a process of its own: PYTHONPATH holds the unpacked plugin (the folder
with aht/ in it) and QGIS's own Python plugins (for `processing`), QGIS_CUSTOM_CONFIG_PATH a
throwaway profile.

    toolbox_run.py DEM OUTPUT TOLERANCES [--cancel]
"""
import json
import sys

from qgis.core import QgsApplication, QgsProcessingContext, QgsProcessingFeedback, QgsProject, QgsRenderContext


class RecordingFeedback(QgsProcessingFeedback):
    def __init__(self):
        super().__init__()
        self.messages = {"info": [], "warning": [], "error": []}

    def pushInfo(self, info):  # noqa: N802 - QGIS API
        self.messages["info"].append(info)
        super().pushInfo(info)

    def pushWarning(self, warning):  # noqa: N802 - QGIS API
        self.messages["warning"].append(warning)
        super().pushWarning(warning)

    def reportError(self, error, fatalError=False):  # noqa: N802,N803 - QGIS API
        self.messages["error"].append(error)
        super().reportError(error, fatalError)


def describe(tree_layer):
    layer = tree_layer.layer()
    renderer = layer.renderer()
    symbol_layers = [symbol_layer for symbol in renderer.symbols(QgsRenderContext())
                     for symbol_layer in symbol.symbolLayers()]
    expressions = []
    for symbol_layer in symbol_layers:
        properties = symbol_layer.dataDefinedProperties()
        expressions += [properties.property(key).expressionString() for key in properties.propertyKeys()
                        if properties.property(key).isActive()]
    return {"name": layer.name(), "source": layer.source(), "visible": tree_layer.itemVisibilityChecked(),
            "features": layer.featureCount(), "renderer": renderer.type(), "expressions": expressions}


def main(dem, output, tolerances, cancel):
    app = QgsApplication([], True)
    app.initQgis()
    from processing.core.Processing import Processing
    from processing.gui.Postprocessing import handleAlgorithmResults
    Processing.initialize()

    import aht
    plugin = aht.classFactory(None)
    plugin.initProcessing()
    algorithm = QgsApplication.processingRegistry().createAlgorithmById("aht:hierarchicaltin")

    project = QgsProject.instance()
    context = QgsProcessingContext()
    context.setProject(project)
    feedback = RecordingFeedback()
    if cancel:
        feedback.cancel()
    parameters = {"INPUT": dem, "TOLERANCES": tolerances, "OUTPUT": output}
    results, ok = algorithm.run(parameters, context, feedback)
    if ok:
        handleAlgorithmResults(algorithm, context, feedback, False, parameters)

    report = {"ok": ok, "results": {key: value for key, value in (results or {}).items()},
              "messages": feedback.messages,
              "layers": [describe(node) for node in project.layerTreeRoot().findLayers()]}
    plugin.unload()
    report["provider_after_unload"] = QgsApplication.processingRegistry().providerById("aht") is not None
    print(json.dumps(report))
    sys.stdout.flush()
    # QGIS objects must go before QGIS itself, or the interpreter's exit crashes.
    project.clear()
    del context, algorithm
    Processing.deinitialize()
    app.exitQgis()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], "--cancel" in sys.argv[4:])
