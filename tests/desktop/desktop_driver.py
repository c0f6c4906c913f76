# SPDX-License-Identifier: GPL-2.0-or-later
"""Drives the QGIS desktop application as a user does, then writes what came of it as JSON and quits QGIS.

QGIS runs it at startup (`qgis --code desktop_driver.py`, see conftest.py); AHT_DESKTOP_SPEC names a JSON
file: {"report": path, "shots": folder, "work": folder, "sample_dem": path, "big_dem": path or null,
"timeout": seconds}. Once QGIS is up, each scenario opens the real Processing dialogs (the algorithm
dialog, the batch dialog, a model's dialog from the toolbox's model provider), sets the values in their
widgets, presses their buttons and waits for the run to end, then records the project's layer tree. No
scenario builds a QgsProcessingOutputLayerDefinition: the dialogs do.
"""
import faulthandler
import json
import os
import statistics
import time
import traceback
from pathlib import Path

from qgis.core import (Qgis, QgsApplication, QgsLayerTree, QgsProcessing,
                       QgsProcessingModelAlgorithm, QgsProcessingModelChildAlgorithm,
                       QgsProcessingModelChildParameterSource, QgsProcessingModelOutput, QgsProcessingModelParameter,
                       QgsProcessingParameterRasterLayer, QgsProject, QgsVectorLayer)
from qgis.PyQt.QtCore import QEventLoop, QObject, QTimer, QUrl, pyqtSlot
from qgis.PyQt.QtGui import QDesktopServices
from qgis.PyQt.QtTest import QTest
from qgis.PyQt.QtWidgets import (QApplication, QCheckBox, QComboBox, QDialogButtonBox, QLineEdit, QMessageBox,
                                 QToolButton)
from qgis.utils import iface

SPEC = json.loads(Path(os.environ["AHT_DESKTOP_SPEC"]).read_text(encoding="utf-8"))
ALGORITHM = "aht:hierarchicaltin"
OPEN_AFTER_RUNNING = "Open output file after running algorithm"
REPORT = {"scenarios": {}, "unexpected_dialogs": [], "critical_log": []}
STARTED = time.monotonic()


def pump(seconds):
    """Let QGIS work (draw, run tasks, deliver signals) for `seconds`."""
    loop = QEventLoop()
    QTimer.singleShot(int(seconds * 1000), loop.quit)
    loop.exec_()


def wait_until(condition, timeout):
    """Runs the event loop until condition() is true; False after `timeout` seconds."""
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            return False
        pump(0.05)
    return True


def processing_context():
    from processing.tools import dataobjects
    return dataobjects.createContext()


# What the project got


def describe(node):
    if QgsLayerTree.isGroup(node):
        return {"group": node.name(), "visible": node.itemVisibilityChecked(),
                "children": [describe(child) for child in node.children()]}
    layer = node.layer()
    report = {"layer": layer.name(), "source": layer.source(), "visible": node.itemVisibilityChecked(),
              "expanded": node.isExpanded(), "valid": layer.isValid()}
    if isinstance(layer, QgsVectorLayer):
        report["features"] = layer.featureCount()
        renderer = layer.renderer()
        report["renderer"] = renderer.type() if renderer is not None else None
        if renderer is not None and renderer.type() == "graduatedSymbol":
            report["attribute"] = renderer.classAttribute()
            report["classes"] = len(renderer.ranges())
    return report


def layer_tree():
    return [describe(child) for child in QgsProject.instance().layerTreeRoot().children()]


def fresh_project():
    QgsProject.instance().clear()
    pump(0.2)


# The real widgets


def find_checkbox(widget, text):
    boxes = [box for box in widget.findChildren(QCheckBox) if box.text() == text]
    return boxes[0] if boxes else None


def type_into(line_edit, text):
    """Types `text` into a line edit, key by key, as a user does."""
    line_edit.setFocus()
    line_edit.clear()
    QTest.keyClicks(line_edit, text)
    line_edit.editingFinished.emit()


def choose_temporary(output_widget):
    """[Save to temporary file]: the output widget's menu entry, triggered."""
    for button in output_widget.findChildren(QToolButton):
        menu = button.menu()
        if menu is None:
            continue
        menu.aboutToShow.emit()  # the widget fills its menu as it opens
        for action in menu.actions():
            if "temporary" in action.text().lower():
                action.trigger()
                return action.text()
    raise AssertionError("the output widget has no 'Save to temporary file' entry")


def menu_entries(output_widget):
    """The entries of the output widget's menu (its "..." button), as it shows them."""
    for button in output_widget.findChildren(QToolButton):
        if button.menu() is not None:
            button.menu().aboutToShow.emit()
            return [action.text() for action in button.menu().actions() if not action.isSeparator()]
    return []


def set_output(output_widget, value):
    if value == QgsProcessing.TEMPORARY_OUTPUT:
        return choose_temporary(output_widget)
    type_into(output_widget.findChild(QLineEdit), value)
    return value


def run_dialog(algorithm_id, values, output_name, output, open_after=None, shot=None, timeout=300,
               more_outputs=None, fill=None):
    """Opens the algorithm's dialog as the toolbox does, fills it in, presses Run and waits for the end;
    more_outputs: other destinations, {name: value}, left with their "Open output" box as it is;
    fill(panel): sets more of the dialog's widgets itself."""
    import processing
    dialog = processing.createAlgorithmDialog(algorithm_id)
    dialog.show()
    pump(0.3)
    panel = dialog.mainWidget()
    context = processing_context()
    for name, value in values.items():
        panel.wrappers[name].setParameterValue(value, context)
    if fill is not None:
        fill(panel)
    for name, value in (more_outputs or {}).items():
        set_output(panel.wrappers[name].wrappedWidget(), value)
    output_widget = panel.wrappers[output_name].wrappedWidget()
    entries = menu_entries(output_widget)
    file_filter = dialog.algorithm().parameterDefinition(output_name).createFileFilter()
    chosen = set_output(output_widget, output)
    checkbox = find_checkbox(output_widget, OPEN_AFTER_RUNNING)
    found = {"present": checkbox is not None, "checked": checkbox is not None and checkbox.isChecked(),
             "in_output_widget": checkbox is not None and output_widget.isAncestorOf(checkbox)}
    if open_after is not None and checkbox is not None:
        checkbox.setChecked(open_after)
    pump(0.2)
    if shot:
        dialog.grab().save(str(Path(SPEC["shots"]) / shot))
    finished = []
    dialog.algorithmFinished.connect(lambda ok, results: finished.append((ok, dict(results))))
    started = time.monotonic()
    dialog.runButton().click()
    done = wait_until(lambda: finished, timeout)
    seconds = time.monotonic() - started
    pump(0.5)  # the layers' post-processing and the canvas
    ok, results = finished[0] if finished else (False, {})
    types = {p.name(): p.type() for p in dialog.algorithm().destinationParameterDefinitions()}
    dialog.close()
    dialog.deleteLater()
    pump(0.2)
    written = ok and Path(str(results.get("OUTPUT", ""))).is_file()  # now: QGIS deletes temporary files as it quits
    return {"finished": done, "ok": ok, "results": {k: str(v) for k, v in results.items()}, "written": written,
            "output_chosen": chosen, "open_checkbox": found, "menu": entries, "file_filter": file_filter,
            "seconds": round(seconds, 2), "parameter_types": types}


def run_batch(rows, load):
    """The batch interface: one row per parameters dict, "Load layers on completion" set to `load`."""
    from processing.gui.BatchAlgorithmDialog import BatchAlgorithmDialog
    algorithm = QgsApplication.processingRegistry().createAlgorithmById(ALGORITHM)
    dialog = BatchAlgorithmDialog(algorithm.create(), parent=iface.mainWindow())
    dialog.show()
    pump(0.3)
    panel = dialog.mainWidget()
    while panel.batchRowCount() < len(rows):
        panel.btnAdd.click()
    while panel.batchRowCount() > len(rows):
        panel.tblParameters.clearSelection()
        panel.tblParameters.selectRow(panel.tblParameters.rowCount() - 1)
        panel.btnRemove.click()
        if panel.batchRowCount() > len(rows):  # removeRows keeps at least one row: drop the last by hand
            panel.tblParameters.removeRow(panel.tblParameters.rowCount() - 1)
            del panel.wrappers[-1]
    context = processing_context()
    for row, values in enumerate(rows):
        for name, value in values.items():
            column = panel.parameter_to_column[name]
            if name == "OUTPUT":
                type_into(panel.tblParameters.cellWidget(row + 1, column).text, value)
            else:
                panel.wrappers[row][column].setParameterValue(value, context)
    box = panel.checkLoadLayersOnCompletion
    box.setChecked(load)
    pump(0.2)
    started = time.monotonic()
    dialog.runButton().click()  # the batch dialog runs its rows before the click returns
    seconds = time.monotonic() - started
    pump(0.5)
    dialog.close()
    dialog.deleteLater()
    pump(0.2)
    return {"rows": len(rows), "load_checkbox_text": box.text(), "seconds": round(seconds, 2)}


# The scenarios


def dialog_scenario(output, open_after=None, shot=None, tolerances="80,40,20"):
    fresh_project()
    run = run_dialog(ALGORITHM, {"INPUT": SPEC["sample_dem"], "TOLERANCES": tolerances}, "OUTPUT", output,
                     open_after=open_after, shot=shot)
    run["tree"] = layer_tree()
    return run


def dialog_file():
    return dialog_scenario(str(Path(SPEC["work"]) / "dialog.gpkg"), shot="dialog.png")


def dialog_temporary():
    return dialog_scenario(QgsProcessing.TEMPORARY_OUTPUT, tolerances="80,40")


def dialog_unticked():
    return dialog_scenario(str(Path(SPEC["work"]) / "unticked.gpkg"), open_after=False, tolerances="80")


def batch_scenario(load, names):
    fresh_project()
    rows = [{"INPUT": SPEC["sample_dem"], "TOLERANCES": tolerances, "OUTPUT": str(Path(SPEC["work"]) / name)}
            for name, tolerances in names]
    run = run_batch(rows, load)
    run["tree"] = layer_tree()
    run["written"] = [(Path(SPEC["work"]) / name).is_file() for name, _ in names]
    return run


def batch_loading():
    return batch_scenario(True, [("batch_a.gpkg", "80,40"), ("batch_b.gpkg", "60")])


def batch_not_loading():
    return batch_scenario(False, [("batch_quiet.gpkg", "80,40")])


def run_and_load_results():
    import processing
    fresh_project()
    output = str(Path(SPEC["work"]) / "runandload.gpkg")
    results = processing.runAndLoadResults(ALGORITHM, {"INPUT": SPEC["sample_dem"], "TOLERANCES": "80,40",
                                                       "OUTPUT": output})
    pump(0.5)
    return {"results": {k: str(v) for k, v in (results or {}).items()}, "tree": layer_tree()}


def make_model(name, tin_is_output):
    """A model as the graphical modeler saves it: the TIN of a DEM, then the centroids of its finest level
    (FINEST), the model's output; the TIN an intermediate output, or an output of the model too."""
    from processing.modeler.ModelerUtils import ModelerUtils
    model = QgsProcessingModelAlgorithm(name, "desktop tests")
    dem = QgsProcessingModelParameter("dem")
    model.addModelParameter(QgsProcessingParameterRasterLayer("dem", "DEM"), dem)
    tin = QgsProcessingModelChildAlgorithm(ALGORITHM)
    tin.setChildId("tin")
    tin.addParameterSources("INPUT", [QgsProcessingModelChildParameterSource.fromModelParameter("dem")])
    tin.addParameterSources("BAND", [QgsProcessingModelChildParameterSource.fromStaticValue(1)])
    tin.addParameterSources("TOLERANCES", [QgsProcessingModelChildParameterSource.fromStaticValue("80,40")])
    if tin_is_output:
        hierarchy = QgsProcessingModelOutput("Hierarchy")
        hierarchy.setChildOutputName("OUTPUT")
        tin.setModelOutputs({"Hierarchy": hierarchy})
    model.addChildAlgorithm(tin)
    centroids = QgsProcessingModelChildAlgorithm("native:centroids")
    centroids.setChildId("centroids")
    centroids.addParameterSources("INPUT", [QgsProcessingModelChildParameterSource.fromChildOutput("tin", "FINEST")])
    centroids.addParameterSources("ALL_PARTS", [QgsProcessingModelChildParameterSource.fromStaticValue(False)])
    output = QgsProcessingModelOutput("Centroids")
    output.setChildOutputName("OUTPUT")
    centroids.setModelOutputs({"Centroids": output})
    model.addChildAlgorithm(centroids)
    model.updateDestinationParameters()
    path = Path(ModelerUtils.defaultModelsFolder()) / f"{name}.model3"
    assert model.toFile(str(path)), path
    QgsApplication.processingRegistry().providerById("model").refreshAlgorithms()
    return f"model:{name}"


def model_scenario(name, tin_is_output):
    fresh_project()
    model_id = make_model(name, tin_is_output)
    outputs = {}
    if tin_is_output:
        outputs["tin:Hierarchy"] = str(Path(SPEC["work"]) / "model_hierarchy.gpkg")
    run = run_dialog(model_id, {"dem": SPEC["sample_dem"]}, "centroids:Centroids", QgsProcessing.TEMPORARY_OUTPUT,
                     more_outputs=outputs)
    run["tree"] = layer_tree()
    run["model_id"] = model_id
    return run


def model_intermediate():
    return model_scenario("tin_centroids", False)


def model_final():
    return model_scenario("tin_and_centroids", True)


def terrain_dialog():
    """Export hierarchy as Cesium terrain from its dialog: the hierarchy a loaded level of it, picked in the
    layer box, the tiles typed in as a new folder."""
    import processing
    fresh_project()
    hierarchy = str(Path(SPEC["work"]) / "terrain_hierarchy.gpkg")
    processing.run(ALGORITHM, {"INPUT": SPEC["sample_dem"], "TOLERANCES": "80,40", "OUTPUT": hierarchy})
    level = QgsVectorLayer(f"{hierarchy}|layername=level_2", "terrain level 2", "ogr")
    QgsProject.instance().addMapLayer(level)
    picked = []

    def pick_level(panel):
        # The layer box (a QgsMapLayerComboBox, which the Python API of 3.22 shows as a QComboBox): its entry.
        box = panel.wrappers["HIERARCHY"].wrappedWidget().findChild(QComboBox)
        entries = [box.itemText(i) for i in range(box.count())]
        box.setCurrentIndex(next(i for i, text in enumerate(entries) if text.startswith(level.name())))
        pump(0.2)
        picked.append({"entries": entries, "chosen": box.currentText(),
                       "value": str(panel.wrappers["HIERARCHY"].parameterValue())})
    folder = str(Path(SPEC["work"]) / "terrain_tiles")
    run = run_dialog("aht:exportterrain", {}, "OUTPUT", folder, fill=pick_level)
    run["picked"] = picked
    run["level_id"] = level.id()
    tiles = Path(folder)
    run["layer_json"] = (tiles / "layer.json").is_file()
    run["terrain_files"] = len(list(tiles.rglob("*.terrain")))
    run["tree"] = layer_tree()
    return run


class UrlCatcher(QObject):
    """Stands in for the desktop's browser: QDesktopServices.openUrl() hands it the URL."""

    def __init__(self):
        super().__init__()
        self.urls = []

    @pyqtSlot(QUrl)
    def open(self, url):  # noqa: A003 - the slot QDesktopServices calls
        self.urls.append(url.toString())


def help_button():
    import processing
    dialog = processing.createAlgorithmDialog(ALGORITHM)
    dialog.show()
    pump(0.3)
    catcher = UrlCatcher()
    for scheme in ("file", "http", "https"):
        QDesktopServices.setUrlHandler(scheme, catcher, "open")
    try:
        button = dialog.buttonBox().button(QDialogButtonBox.Help)
        button.click()
        pump(0.3)
    finally:
        for scheme in ("file", "http", "https"):
            QDesktopServices.unsetUrlHandler(scheme)
    report = {"button": button is not None and button.isVisible(), "opened": catcher.urls,
              "help_url": dialog.algorithm().helpUrl()}
    dialog.close()
    dialog.deleteLater()
    pump(0.2)
    return report


def render_seconds(canvas, repeats=3):
    """Canvas drawing times: each a whole redraw with the layers' caches emptied."""
    times = []
    for _ in range(repeats):
        marks = {}
        canvas.renderStarting.connect(lambda: marks.setdefault("start", time.perf_counter()))
        canvas.mapCanvasRefreshed.connect(lambda: marks.setdefault("end", time.perf_counter()))
        canvas.clearCache()
        canvas.refreshAllLayers()
        wait_until(lambda: "end" in marks, 300)
        canvas.renderStarting.disconnect()
        canvas.mapCanvasRefreshed.disconnect()
        if "start" in marks and "end" in marks:
            times.append(round(marks["end"] - marks["start"], 3))
        pump(0.2)
    return times


def drawing_time():
    """The finest level of a whole SRTM tile, loaded by the dialog, drawn at full extent."""
    if not SPEC.get("big_dem"):
        return {"skipped": "no big DEM"}
    fresh_project()
    output = str(Path(SPEC["work"]) / "N44W072_tin.gpkg")
    run = run_dialog(ALGORITHM, {"INPUT": SPEC["big_dem"], "TOLERANCES": "80,40,20,10"}, "OUTPUT", output,
                     timeout=900)
    run["tree"] = layer_tree()
    tidy_for_screenshot()
    canvas = iface.mapCanvas()
    visible = [layer for layer in canvas.layers()]
    canvas.zoomToFullExtent()
    wait_until(lambda: not canvas.isDrawing(), 120)
    pump(0.5)
    run["visible_layers"] = [layer.name() for layer in visible]
    run["features"] = {layer.name(): layer.featureCount() for layer in visible if isinstance(layer, QgsVectorLayer)}
    run["canvas_pixels"] = [canvas.width(), canvas.height()]
    run["render_seconds"] = render_seconds(canvas)
    run["render_median"] = statistics.median(run["render_seconds"]) if run["render_seconds"] else None
    pump(0.5)
    iface.mainWindow().grab().save(str(Path(SPEC["shots"]) / "desktop_levels.png"))
    return run


def tidy_for_screenshot():
    """The layers panel wide enough for the layer names; the dock the batch runs opened closed."""
    from qgis.PyQt.QtCore import Qt
    from qgis.PyQt.QtWidgets import QDockWidget
    window = iface.mainWindow()
    for dock in window.findChildren(QDockWidget):
        if dock.objectName() in ("ResultsViewer", "Browser") or dock.windowTitle() in ("Results Viewer", "Browser"):
            dock.close()
    layers = window.findChild(QDockWidget, "Layers")
    if layers is not None:
        window.resizeDocks([layers], [430], Qt.Horizontal)
    iface.messageBar().clearWidgets()
    pump(0.3)


def sample_screenshot():
    """The main window after a dialog run on the sample DEM, the group and the finest level showing."""
    fresh_project()
    run = run_dialog(ALGORITHM, {"INPUT": SPEC["sample_dem"], "TOLERANCES": "80,40,20,10"}, "OUTPUT",
                     str(Path(SPEC["work"]) / "mount_washington_tin.gpkg"))
    tidy_for_screenshot()
    iface.mapCanvas().zoomToFullExtent()
    wait_until(lambda: not iface.mapCanvas().isDrawing(), 60)
    pump(1)
    iface.mainWindow().grab().save(str(Path(SPEC["shots"]) / "desktop_sample.png"))
    return {"ok": run["ok"]}


SCENARIOS = [dialog_file, dialog_temporary, dialog_unticked, batch_loading, batch_not_loading,
             run_and_load_results, model_intermediate, model_final, terrain_dialog, help_button, sample_screenshot,
             drawing_time]


# Guards: no dialog may block the run, and QGIS's own error reports are kept


def close_unexpected_dialogs():
    widget = QApplication.activeModalWidget()
    if widget is None or widget.metaObject().className().startswith("QgsProcessing"):
        return  # Processing's own progress dialog (a model runs under one) is part of the run
    text = widget.text() if isinstance(widget, QMessageBox) else ""
    REPORT["unexpected_dialogs"].append({"class": widget.metaObject().className(), "title": widget.windowTitle(),
                                         "text": text})
    widget.reject() if hasattr(widget, "reject") else widget.close()


def keep_critical(message, tag, level):
    if level >= Qgis.Critical and tag in ("Python error", "Processing", "aht"):
        REPORT["critical_log"].append({"tag": tag, "message": message[:2000]})


def write_report():
    REPORT["seconds"] = round(time.monotonic() - STARTED, 1)
    Path(SPEC["report"]).write_text(json.dumps(REPORT, indent=1), encoding="utf-8")


def quit_qgis():
    write_report()
    QgsProject.instance().clear()
    QgsProject.instance().setDirty(False)
    iface.actionExit().trigger()


def main():
    iface.mainWindow().setGeometry(0, 0, 1600, 1000)  # no window manager under Xvfb: maximizing does nothing
    pump(1)
    REPORT["qgis_version"] = Qgis.QGIS_VERSION
    REPORT["providers"] = [provider.id() for provider in QgsApplication.processingRegistry().providers()]
    stacks = open(SPEC["stacks"], "w")
    for scenario in SCENARIOS:
        if time.monotonic() - STARTED > SPEC["timeout"]:
            REPORT["scenarios"][scenario.__name__] = {"error": "not run: out of time"}
            continue
        REPORT["current"] = scenario.__name__
        write_report()
        # A scenario that hangs leaves where it hung: conftest.py shows the stacks when it stops QGIS.
        faulthandler.dump_traceback_later(SPEC["stall"], file=stacks)
        try:
            REPORT["scenarios"][scenario.__name__] = scenario()
        except Exception:  # broad on purpose: the report says what failed, the other scenarios still run
            REPORT["scenarios"][scenario.__name__] = {"error": traceback.format_exc()}
        faulthandler.cancel_dump_traceback_later()
    REPORT["current"] = None
    stacks.close()
    quit_qgis()


_guard = QTimer()
_guard.timeout.connect(close_unexpected_dialogs)
_guard.start(500)
QgsApplication.messageLog().messageReceived.connect(keep_critical)
QTimer.singleShot(1000, main)
