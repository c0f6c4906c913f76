# SPDX-License-Identifier: GPL-2.0-or-later
"""Runs aht:hierarchicaltin as Python and the Processing framework do, then prints what the project got, as JSON.

test_toolbox.py runs it in a process of its own: PYTHONPATH holds the unpacked plugin (the folder
with aht/ in it) and QGIS's own Python plugins (for `processing`), QGIS_CUSTOM_CONFIG_PATH a
throwaway profile.

    toolbox_run.py SPEC

SPEC is JSON: {"parameters": {...}, "cancel": false, "cancel_at": percent,
"via": "run" | "processing.run" | "processing.runAndLoadResults",
"algorithm": "aht:hierarchicaltin" (the default) or another of the provider's,
"project_crs": the project's CRS before the run, e.g. "EPSG:4326" (a project opened on a DEM tile)}.
"run" is algorithm.run() then Processing's post-processing (what loads on completion, loaded), with the
parameters as given; processing.runAndLoadResults() asks for the output to be loaded itself, as QGIS's
own algorithms' outputs are. What the desktop's dialogs and batch interface load is the desktop tier's
(tests/desktop), which drives the real ones.
"""
import json
import sys

from qgis.core import (QgsApplication, QgsCoordinateReferenceSystem, QgsMeshDatasetIndex, QgsMeshLayer,
                       QgsProcessingContext, QgsProcessingFeedback, QgsProject, QgsRenderContext)


class RecordingFeedback(QgsProcessingFeedback):
    def __init__(self):
        super().__init__()
        self.messages = {"info": [], "warning": [], "error": [], "progress_text": []}
        self.progress = []
        self.progressChanged.connect(self.progress.append)

    def pushInfo(self, info):  # noqa: N802 - QGIS API
        self.messages["info"].append(info)
        super().pushInfo(info)

    def pushWarning(self, warning):  # noqa: N802 - QGIS API
        self.messages["warning"].append(warning)
        super().pushWarning(warning)

    def reportError(self, error, fatalError=False):  # noqa: N802,N803 - QGIS API
        self.messages["error"].append(error)
        super().reportError(error, fatalError)

    def setProgressText(self, text):  # noqa: N802 - QGIS API
        self.messages["progress_text"].append(text)
        super().setProgressText(text)


def describe(tree_layer):
    layer = tree_layer.layer()
    if isinstance(layer, QgsMeshLayer):
        return describe_mesh(layer)
    report = {"name": layer.name(), "source": layer.source(), "visible": tree_layer.itemVisibilityChecked(),
              "features": layer.featureCount(), "renderer": None, "ranges": []}
    renderer = layer.renderer() if hasattr(layer, "renderer") else None
    if renderer is not None:
        report["renderer"] = renderer.type()
        if renderer.type() == "graduatedSymbol":
            report["attribute"] = renderer.classAttribute()
            report["ranges"] = [(r.lowerValue(), r.upperValue(), r.label()) for r in renderer.ranges()]
        symbol_layers = [symbol_layer for symbol in renderer.symbols(QgsRenderContext())
                         for symbol_layer in symbol.symbolLayers()]
        report["expressions"] = [symbol_layer.dataDefinedProperties().property(key).expressionString()
                                 for symbol_layer in symbol_layers
                                 for key in symbol_layer.dataDefinedProperties().propertyKeys()
                                 if symbol_layer.dataDefinedProperties().property(key).isActive()]
    return report


def describe_mesh(layer):
    provider = layer.dataProvider()
    groups = [layer.datasetGroupMetadata(QgsMeshDatasetIndex(i)).name() for i in range(layer.datasetGroupCount())]
    return {"name": layer.name(), "source": layer.source(), "mesh": True, "valid": layer.isValid(),
            "vertices": provider.vertexCount(), "faces": provider.faceCount(), "dataset_groups": groups,
            "crs": layer.crs().authid(), "renderer_3d": layer.renderer3D().type() if layer.renderer3D() else None}


def main(spec):
    app = QgsApplication([], True)
    app.initQgis()
    from processing.core.Processing import Processing
    from processing.gui.Postprocessing import handleAlgorithmResults
    Processing.initialize()

    import aht
    plugin = aht.classFactory(None)
    plugin.initProcessing()
    algorithm_id = spec.get("algorithm", "aht:hierarchicaltin")
    algorithm = QgsApplication.processingRegistry().createAlgorithmById(algorithm_id)

    project = QgsProject.instance()
    if spec.get("project_crs"):
        project.setCrs(QgsCoordinateReferenceSystem(spec["project_crs"]))
    context = QgsProcessingContext()
    context.setProject(project)
    feedback = RecordingFeedback()
    if spec.get("cancel"):
        feedback.cancel()
    if spec.get("cancel_at"):  # cancel mid-run, once the bar reaches this percentage
        feedback.progressChanged.connect(lambda percent: percent >= spec["cancel_at"] and feedback.cancel())
    parameters = dict(spec["parameters"])
    if spec.get("via") in ("processing.run", "processing.runAndLoadResults"):
        import processing
        call = processing.run if spec["via"] == "processing.run" else processing.runAndLoadResults
        try:
            results, ok = call(algorithm_id, parameters, context=context, feedback=feedback), True
        except Exception as error:  # broad on purpose: whatever fails, the report says what
            results, ok = {}, False
            feedback.messages["error"].append(str(error))
    else:
        results, ok = algorithm.run(parameters, context, feedback)
        if ok:
            handleAlgorithmResults(algorithm, context, feedback, False, parameters)

    report = {"ok": ok, "results": {key: value for key, value in (results or {}).items()},
              "messages": feedback.messages, "progress": feedback.progress,
              "layers": [describe(node) for node in project.layerTreeRoot().findLayers()],
              "project_crs": project.crs().authid(),
              "tags": algorithm.tags(), "help_url": algorithm.helpUrl(), "group": algorithm.group(),
              "short_description": algorithm.shortDescription(),
              "outputs": [output.name() for output in algorithm.outputDefinitions()]}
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
    main(json.loads(sys.argv[1]))
