# SPDX-License-Identifier: GPL-2.0-or-later
"""Render the levels of an aht GeoPackage side by side, with QGIS itself, headless.

    /usr/bin/python3 docs/render_levels.py TIN.gpkg docs/levels.png [--dem DEM.tif] [--levels 1,2,3]

Each level is drawn with its default style, the one aht stored in the GeoPackage and QGIS applies
when it opens the layer (the terrain: its triangles coloured by height); the classes' colours are
shown under the maps. --dem shades the maps with a
hillshade of the DEM, multiplied over them (QGIS does not: it is not part of the style).
Geographic data is drawn in its UTM zone so that the map is not stretched east-west. The README's
picture is made by:

    make demo
    /usr/bin/python3 docs/render_levels.py build/demo/mount_washington_tin.gpkg docs/levels.png
"""
import argparse
import os
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # before Qt starts: no display needed

from qgis.core import (  # noqa: E402 - Qt must see QT_QPA_PLATFORM first
    QgsApplication,
    QgsCoordinateReferenceSystem,
    QgsCoordinateTransform,
    QgsGraduatedSymbolRenderer,
    QgsHillshadeRenderer,
    QgsMapRendererParallelJob,
    QgsMapSettings,
    QgsPainting,
    QgsProject,
    QgsRasterDataProvider,
    QgsRasterLayer,
    QgsVectorLayer,
)
from qgis.PyQt.QtCore import QSize, Qt  # noqa: E402
from qgis.PyQt.QtGui import QColor, QFont, QImage, QPainter  # noqa: E402

LEVEL_STYLE = Path(__file__).resolve().parent.parent / "resources" / "level.qml"
TITLE_HEIGHT = 44  # pixels above each map for its caption
GAP = 12  # pixels between maps
LEGEND_HEIGHT = 44  # pixels under the maps for the colours of the height classes


def level_rows(gpkg):
    """(level, tolerance, triangles, largest error) of every level, from the `levels` table."""
    table = QgsVectorLayer(f"{gpkg}|layername=levels", "levels", "ogr")
    if not table.isValid():
        raise SystemExit(f"{gpkg}: no `levels` table: expected a GeoPackage written by aht")
    rows = [(int(f["level"]), float(f["tolerance"]), int(f["n_triangles"]), float(f["max_error"]))
            for f in table.getFeatures()]
    return sorted(rows)


def level_layer(gpkg, level):
    layer = QgsVectorLayer(f"{gpkg}|layername=level_{level}", f"level_{level}", "ogr")
    if not layer.isValid():
        raise SystemExit(f"{gpkg}: no layer level_{level}")
    _, ok = layer.loadDefaultStyle()  # the style aht stored in the GeoPackage
    if not ok and LEVEL_STYLE.is_file():
        layer.loadNamedStyle(str(LEVEL_STYLE), True)  # True: the file, not a style in the GeoPackage
    return layer


def hillshade(dem):
    layer = QgsRasterLayer(str(dem), "hillshade", "gdal")
    if not layer.isValid():
        raise SystemExit(f"{dem}: QGIS cannot open it as a raster")
    # Bilinear: reprojected with nearest neighbour, the hillshade shows a grid of blank lines.
    layer.dataProvider().setZoomedInResamplingMethod(QgsRasterDataProvider.ResamplingMethod.Bilinear)
    layer.dataProvider().setZoomedOutResamplingMethod(QgsRasterDataProvider.ResamplingMethod.Bilinear)
    renderer = QgsHillshadeRenderer(layer.dataProvider(), 1, 315.0, 45.0)
    renderer.setZFactor(1.0 / 111320.0 if layer.crs().isGeographic() else 1.0)  # degrees vs metres
    layer.setRenderer(renderer)
    layer.setOpacity(0.8)
    return layer


def map_crs(layer):
    """The layer's CRS, or for degrees the UTM zone of its centre, so the map keeps its shape."""
    crs = layer.crs()
    if not crs.isValid() or not crs.isGeographic():
        return crs
    centre = layer.extent().center()
    zone = int((centre.x() + 180) // 6) % 60 + 1
    return QgsCoordinateReferenceSystem(f"EPSG:{(32600 if centre.y() >= 0 else 32700) + zone}")


def render(layers, crs, extent, width):
    settings = QgsMapSettings()
    settings.setLayers(layers)  # top first
    settings.setDestinationCrs(crs)
    settings.setBackgroundColor(QColor("white"))
    settings.setOutputSize(QSize(width, max(1, round(width * extent.height() / extent.width()))))
    settings.setExtent(extent)
    job = QgsMapRendererParallelJob(settings)
    job.start()
    job.waitForFinished()
    return job.renderedImage()


def draw_legend(painter, renderer, top, width):
    """The renderer's classes as a bar of their colours across the sheet, their bounds under it."""
    ranges = renderer.ranges()
    left, bar = width // 6, width * 2 // 3
    step = bar / len(ranges)
    painter.setFont(QFont("DejaVu Sans", 9))
    title = "the classes of the default style: height of each triangle's highest corner, m"
    if renderer.classAttribute() != "z_max($geometry)":
        title = f"the classes of the default style: {renderer.classAttribute()}"
    painter.drawText(left, top + 2, bar, 16, Qt.AlignHCenter, title)
    every = max(1, round(len(ranges) * 34 / bar))  # a label at least 34 pixels from the next
    for i, r in enumerate(ranges):
        x = left + round(i * step)
        painter.fillRect(x, top + 19, left + round((i + 1) * step) - x, 10, r.symbol().color())
        if i % every == 0:
            painter.drawText(x - 30, top + 30, 60, 14, Qt.AlignHCenter, f"{r.lowerValue():g}")
    painter.setPen(QColor(120, 120, 120))
    painter.drawRect(left, top + 19, bar, 10)
    painter.setPen(QColor("black"))
    if len(ranges) % every == 0:
        painter.drawText(left + bar - 30, top + 30, 60, 14, Qt.AlignHCenter, f"{ranges[-1].upperValue():g}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("gpkg", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--dem", type=Path, help="shade the maps with a hillshade of this DEM (multiplied)")
    parser.add_argument("--levels", help="comma-separated level numbers (default: all)")
    parser.add_argument("--width", type=int, default=380, help="width of each map in pixels")
    args = parser.parse_args()

    app = QgsApplication([], True)
    app.initQgis()
    try:
        rows = level_rows(args.gpkg)
        if args.levels:
            wanted = {int(k) for k in args.levels.split(",")}
            rows = [row for row in rows if row[0] in wanted]
        layers = [level_layer(args.gpkg, row[0]) for row in rows]
        shading = []
        if args.dem:
            shading = [hillshade(args.dem)]
            shading[0].setBlendMode(QgsPainting.getCompositionMode(QgsPainting.BlendMultiply))
        crs = map_crs(layers[0])
        extent = QgsCoordinateTransform(layers[0].crs(), crs, QgsProject.instance()).transformBoundingBox(
            layers[0].extent())
        extent.scale(1.02)
        maps = [render(shading + [layer], crs, extent, args.width) for layer in layers]

        legend = LEGEND_HEIGHT if isinstance(layers[-1].renderer(), QgsGraduatedSymbolRenderer) else 0
        height = TITLE_HEIGHT + max(image.height() for image in maps) + legend
        sheet = QImage(len(maps) * args.width + (len(maps) - 1) * GAP, height, QImage.Format_ARGB32)
        sheet.fill(QColor("white"))
        painter = QPainter(sheet)
        painter.setRenderHint(QPainter.Antialiasing)
        for i, ((level, tolerance, triangles, error), image) in enumerate(zip(rows, maps)):
            left = i * (args.width + GAP)
            painter.setFont(QFont("DejaVu Sans", 11, QFont.Bold))
            painter.drawText(left, 4, args.width, 20, Qt.AlignHCenter, f"level {level}: tolerance {tolerance:g} m")
            painter.setFont(QFont("DejaVu Sans", 9))
            painter.drawText(left, 23, args.width, 18, Qt.AlignHCenter,
                             f"{triangles} triangles, largest error {error:.1f} m")
            painter.drawImage(left, TITLE_HEIGHT, image)
        if legend:
            draw_legend(painter, layers[-1].renderer(), height - legend, sheet.width())
        painter.end()
        # Opaque RGB and the strongest PNG compression (quality 0): a smaller file for the repository.
        if not sheet.convertToFormat(QImage.Format_RGB32).save(str(args.png), "PNG", 0):
            raise SystemExit(f"could not write {args.png}")
        print(f"{args.png}: {len(maps)} levels, {sheet.width()} x {sheet.height()} pixels")
    finally:
        QgsProject.instance().clear()
        app.exitQgis()


if __name__ == "__main__":
    main()
