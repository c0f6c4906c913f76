# SPDX-License-Identifier: GPL-2.0-or-later
"""Render a TIN extracted by area (aht:extracttin, or python3 -m core extract) with QGIS, headless:
its triangles coloured by the level they come from, the areas outlined, over a hillshade.

    /usr/bin/python3 docs/render_extract.py TIN.gpkg AREAS docs/extract.png [--dem DEM.tif]

The README's picture is made by:

    make demo
    /usr/bin/python3 -m core extract build/demo/mount_washington_tin.gpkg build/demo/summit.gpkg \\
        --areas docs/summit_area.geojson --tolerance-field tolerance
    /usr/bin/python3 docs/render_extract.py build/demo/summit.gpkg docs/summit_area.geojson docs/extract.png \\
        --dem resources/mount_washington_srtm3.tif
"""
import argparse
import os
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # before Qt starts: no display needed

from qgis.core import (  # noqa: E402 - Qt must see QT_QPA_PLATFORM first
    QgsApplication,
    QgsCategorizedSymbolRenderer,
    QgsCoordinateTransform,
    QgsFillSymbol,
    QgsProject,
    QgsRendererCategory,
    QgsVectorLayer,
)
from qgis.PyQt.QtCore import Qt  # noqa: E402
from qgis.PyQt.QtGui import QColor, QFont, QImage, QPainter  # noqa: E402

from render_levels import hillshade, map_crs, render  # noqa: E402 - the same map making as the levels picture

LEVEL_COLOURS = ["#fef0d9", "#fdcc8a", "#fc8d59", "#d7301f", "#7f0000", "#4d0000"]
TITLE_HEIGHT = 44


def tin_layer(path):
    layer = QgsVectorLayer(str(path), "tin", "ogr")
    if not layer.isValid() or layer.fields().indexOf("level") < 0:
        raise SystemExit(f"{path}: expected a TIN extracted by aht (a layer with a level field)")
    levels = sorted({int(f["level"]) for f in layer.getFeatures()})
    categories = []
    for level in levels:
        symbol = QgsFillSymbol.createSimple({"color": LEVEL_COLOURS[(level - 1) % len(LEVEL_COLOURS)],
                                             "outline_color": "#303030", "outline_width": "0.1"})
        count = sum(1 for f in layer.getFeatures() if f["level"] == level)
        categories.append(QgsRendererCategory(level, symbol, f"level {level}: {count}"))
    layer.setRenderer(QgsCategorizedSymbolRenderer("level", categories))
    layer.setOpacity(0.7)
    return layer, categories


def areas_layer(path):
    layer = QgsVectorLayer(str(path), "areas", "ogr")
    if not layer.isValid():
        raise SystemExit(f"{path}: QGIS cannot open it as a vector layer")
    layer.renderer().setSymbol(QgsFillSymbol.createSimple({"style": "no", "outline_color": "#0050c8",
                                                           "outline_width": "0.7", "outline_style": "dash"}))
    return layer


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("tin", type=Path)
    parser.add_argument("areas", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--dem", type=Path, help="draw over a hillshade of this DEM")
    parser.add_argument("--width", type=int, default=480, help="width of the map in pixels")
    args = parser.parse_args()

    app = QgsApplication([], True)
    app.initQgis()
    try:
        tin, categories = tin_layer(args.tin)
        layers = [areas_layer(args.areas), tin] + ([hillshade(args.dem)] if args.dem else [])
        crs = map_crs(tin)
        extent = QgsCoordinateTransform(tin.crs(), crs, QgsProject.instance()).transformBoundingBox(tin.extent())
        extent.scale(1.02)
        image = render(layers, crs, extent, args.width)

        sheet = QImage(args.width, TITLE_HEIGHT + image.height(), QImage.Format_ARGB32)
        sheet.fill(QColor("white"))
        painter = QPainter(sheet)
        painter.setRenderHint(QPainter.Antialiasing)
        painter.setFont(QFont("DejaVu Sans", 11, QFont.Bold))
        painter.drawText(0, 4, args.width, 20, Qt.AlignHCenter,
                         f"one TIN, crack-free: {tin.featureCount()} triangles")
        painter.setFont(QFont("DejaVu Sans", 9))
        painter.drawText(0, 23, args.width, 18, Qt.AlignHCenter,
                         ", ".join(c.label() for c in categories) + "; dashed: the areas")
        painter.drawImage(0, TITLE_HEIGHT, image)
        painter.end()
        if not sheet.convertToFormat(QImage.Format_RGB32).save(str(args.png), "PNG", 0):
            raise SystemExit(f"could not write {args.png}")
        print(f"{args.png}: {sheet.width()} x {sheet.height()} pixels")
    finally:
        QgsProject.instance().clear()
        app.exitQgis()


if __name__ == "__main__":
    main()
