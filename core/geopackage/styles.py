# SPDX-License-Identifier: GPL-2.0-or-later
"""The QGIS styles stored in the GeoPackage, and how QGIS and other readers name the fields.

Each level gets three styles, made from QGIS's own QML in resources/ when the file is written:

- "terrain" (level_terrain.qml), its default: a graduated renderer on the height of each triangle's
  highest corner, `z_max($geometry)` (the levels hold Polygon Z and no height column), in classes of a
  round step over the DEM's heights coloured from the template's ramp; plain fills, no outline (QGIS's
  antialiasing leaves a light hairline between the triangles, which shows them once zoomed in).
- "terrain, outlined": the same with an outline whose width is in metres on the ground, a fortieth of
  the level's mean triangle side: a faint hairline where the triangles are a few pixels wide, a line
  (at most 0.2 mm) once zoomed in where they are large.
- "error classes" (level.qml): graduated on `max_error`, its class bounds written as fractions of the
  tolerance (0, 0.25, 0.5, 0.75, 1, above) and scaled to each level's, so that the legend reads in
  heights and every level uses the same colours for the same share of its tolerance; the class above
  the tolerance only on a level the cap stopped (the levels table's `met`).

No data-defined property and no rule-based renderer: QGIS evaluates those for every triangle at every
scale, which is why the outline is not switched by the scale but drawn at a width set on the ground.
Drawing the 269,013 triangles of N44W072's 10 m level (80/40/20/10 m) at full extent, 1000 x 1000 px,
with a headless QgsMapRendererSequentialJob on a quiet machine, best and median of 6 runs: the error
classes with their 0.1 mm outlines (the default until issue 30) 2.10 and 2.26 s; the terrain 2.07 and
2.21 s; the terrain outlined 2.55 and 2.61 s; one plain colour without outline, the floor of any vector
style (reading and filling the triangles), 1.71 s best. Compared within runs on a busy machine: the
mean of the three corners' z instead of z_max costs 0.75 s more, (z_max + z_min) / 2 0.45 s; an
outline enabled by a data-defined @map_scale test 1.7 s, a rule-based renderer of two scale ranges
with a data-defined colour ramp 1.0 s; QGIS's clipping of each triangle to the map 0.15 s (the level
styles leave it to Qt). QGIS's mesh layer of the same level draws in 0.83 s.

The fields get aliases (their units in them) and a display precision in every stored style, and the
same names with descriptions in the GeoPackage's gpkg_data_columns (QGIS 3.22 with GDAL 3.6 does not
read that table; GDAL 3.7 and later take its titles as the fields' alternative names, its descriptions
as their comments).
"""
import copy
import math
import xml.etree.ElementTree as ET

TERRAIN = "terrain"
TERRAIN_OUTLINED = "terrain, outlined"
ERRORS = "error classes"

# Above the tolerance only a capped level can be: its class is labelled as such.
_ABOVE = 1.0
# Height classes: at most this many, of a step of 1, 2, 2.5 or 5 times a power of ten.
_MOST_CLASSES = 24
_STEPS = (1.0, 2.0, 2.5, 5.0, 10.0, 20.0)
# The outline's width on the ground, as a share of the level's mean triangle side.
_OUTLINE_SHARE = 1 / 40
_METRES = "RenderMetersInMapUnits"

# column: (alias, description, decimals shown; None: as stored). Units in the alias.
LEVEL_FIELDS = {
    "tri_id": ("triangle", "unique in the file, numbered level after level from 1", None),
    "parent_id": ("parent triangle", "tri_id of the triangle of the level above that contains it "
                                     "(empty on level 1)", None),
    "nbr1": ("neighbour across v1-v2", "tri_id of the triangle across edge v1-v2 (empty on the border)", None),
    "nbr2": ("neighbour across v2-v3", "tri_id of the triangle across edge v2-v3 (empty on the border)", None),
    "nbr3": ("neighbour across v3-v1", "tri_id of the triangle across edge v3-v1 (empty on the border)", None),
    "v1": ("corner 1", "pt_id (points layer) of its first corner; v1, v2, v3 are counter-clockwise", None),
    "v2": ("corner 2", "pt_id (points layer) of its second corner", None),
    "v3": ("corner 3", "pt_id (points layer) of its third corner", None),
    "max_error": ("largest error (m)", "the largest |DEM - TIN| over the valid DEM posts it covers, in the "
                                       "DEM's height unit", 2),
    "sliver": ("sliveriness", "perimeter² / area in ground units, over that of an equilateral triangle: 1 is "
                              "the best shape, larger is thinner", 2),
    "split": ("made by", "the split that made it: initial, centre, edge_centre, edge, two_edges, three_edges "
                         "(the paper's Figure 2), or flipped (it took its diagonal from a flip)", None),
    "tile": ("tile", "the tile of the tiled run it belongs to, numbered row by row from 0", None),
}
POINT_FIELDS = {
    "pt_id": ("point", "unique; level L uses the points 1 .. n_points of L in the levels table", None),
    "row": ("DEM row", "row of its DEM post, 0-based from the northern edge", None),
    "col": ("DEM column", "column of its DEM post, 0-based from the western edge", None),
    "level": ("first level", "the first level that uses it", None),
    "filled": ("height filled", "1 when its DEM post is nodata and its height was filled", None),
    "z": ("height (m)", "its height, the geometry's Z, in the DEM's height unit", 2),
}
EXTRACT_FIELDS = {
    "tri_id": ("triangle", "tri_id of the triangle in the hierarchy's GeoPackage", None),
    "level": ("level", "the level of the hierarchy it comes from", None),
    "max_error": ("largest error (m)", "the largest |DEM - TIN| over the valid DEM posts it covers", 2),
}
LEVEL_DISPLAY = '"tri_id"'
POINT_DISPLAY = '"pt_id"'


def level_style(template, tolerance, met=None, z_range=None, triangle_side=None):
    """The QML of a level from a template of resources/, a style without classes as it is.

    The error classes (a graduated renderer on max_error, bounds in fractions of the tolerance) are
    scaled to `tolerance`, the class above it left out when `met` is true (the level holds its
    tolerance). The terrain (a graduated renderer on a height) gets classes over z_range = (z_min,
    z_max) and an outline of triangle_side (metres, the level's mean triangle side) / 40."""
    if "<range " not in template:
        return template
    root = ET.fromstring(template)
    renderer = root.find("renderer-v2")
    if renderer is None or renderer.find("ranges") is None:
        return template
    if renderer.get("attr") == "max_error":
        _error_classes(renderer, tolerance, met)
    elif z_range is not None:
        _height_classes(renderer, *z_range)
        if triangle_side:
            _outline_width(renderer, triangle_side * _OUTLINE_SHARE)
    else:
        return template
    return ET.tostring(root, encoding="unicode")


def extract_style(template, tolerances, triangle_sides=None):
    """The QML of a TIN extracted from a hierarchy of these `tolerances` (coarsest first): one category
    of `level` per level, coloured along the template's ramp, outlines of triangle_sides[k] / 40."""
    root = ET.fromstring(template)
    renderer = root.find("renderer-v2")
    categories = renderer.find("categories")
    symbols = renderer.find("symbols")
    prototype = symbols.find("symbol")
    ramp = _ramp(renderer)
    for old in list(categories):
        categories.remove(old)
    for old in list(symbols):
        symbols.remove(old)
    n = len(tolerances)
    for k, tolerance in enumerate(tolerances):
        symbol = _symbol(prototype, k, ramp(k / (n - 1) if n > 1 else 0.0))
        if triangle_sides is not None:
            _set_width(symbol, triangle_sides[k] * _OUTLINE_SHARE)
        symbols.append(symbol)
        ET.SubElement(categories, "category", render="true", symbol=str(k), value=str(k + 1),
                      label=f"level {k + 1} ({tolerance:g} m)")
    return with_fields(ET.tostring(root, encoding="unicode"), EXTRACT_FIELDS, LEVEL_DISPLAY)


def height_classes(z_min, z_max):
    """[(lower, upper)] of equal classes of a round step (1, 2, 2.5 or 5 times a power of ten), at most
    24, that cover z_min .. z_max."""
    z_min, z_max = float(z_min), float(z_max)
    span = z_max - z_min
    if not (math.isfinite(span) and span > 0):
        lower = math.floor(z_min) if math.isfinite(z_min) else 0.0
        return [(float(lower), float(lower) + 1.0)]
    power = 10.0 ** math.floor(math.log10(span / _MOST_CLASSES))
    for step in (m * power for m in _STEPS):
        first = math.floor(round(z_min / step, 9))  # rounded: 3 / 0.05 is 60.00000000000001
        count = max(1, math.ceil(round(z_max / step, 9)) - first)
        if count <= _MOST_CLASSES:
            break
    return [(_round((first + i) * step), _round((first + i + 1) * step)) for i in range(count)]


def mean_triangle_side(n_triangles, area):
    """The side of an equilateral triangle of the mean area when `n_triangles` cover `area`."""
    if n_triangles <= 0 or not area > 0:
        return None
    return math.sqrt(4 * area / n_triangles / math.sqrt(3))


def triangle_sides(h):
    """The mean triangle side of each level of the hierarchy `h`, in ground units (metres), over the DEM's
    rectangle (its rows x cols posts at its spacing)."""
    area = max(h.shape[0] - 1, 1) * abs(h.spacing[1]) * max(h.shape[1] - 1, 1) * abs(h.spacing[0])
    return [mean_triangle_side(level.n_triangles, area) for level in h.levels]


def with_fields(qml, fields, display=None):
    """The QML with the aliases, display precision and display expression of `fields` (a dict as
    LEVEL_FIELDS); text that is not a QGIS style is returned as it is."""
    if "<qgis" not in qml:
        return qml
    root = ET.fromstring(qml)
    for tag in ("fieldConfiguration", "aliases", "previewExpression"):
        for old in root.findall(tag):
            root.remove(old)
    configuration = ET.SubElement(root, "fieldConfiguration")
    aliases = ET.SubElement(root, "aliases")
    for index, (name, (alias, _, decimals)) in enumerate(fields.items()):
        field = ET.SubElement(configuration, "field", name=name, configurationFlags="None")
        if decimals is not None:  # the Range widget's precision is how QGIS shows a real number
            widget = ET.SubElement(ET.SubElement(field, "editWidget", type="Range"), "config")
            options = ET.SubElement(widget, "Option", type="Map")
            for key, kind, value in (("AllowNull", "bool", "true"), ("Max", "double", "1.7976931348623157e+308"),
                                     ("Min", "double", "-1.7976931348623157e+308"),
                                     ("Precision", "int", str(decimals)), ("Step", "double", f"{10.0 ** -decimals:g}"),
                                     ("Style", "QString", "SpinBox")):
                ET.SubElement(options, "Option", name=key, type=kind, value=value)
        ET.SubElement(aliases, "alias", field=name, index=str(index), name=alias)
    if display:
        ET.SubElement(root, "previewExpression").text = display
    categories = [c for c in (root.get("styleCategories") or "").split("|") if c]
    for category in ("LayerConfiguration", "Fields", "Forms"):
        if category not in categories and "AllStyleCategories" not in categories:
            categories.append(category)
    root.set("styleCategories", "|".join(categories))
    return ET.tostring(root, encoding="unicode")


def with_outline(qml):
    """The style with the outline of its fills on (solid), where the template has it off."""
    if "<renderer-v2" not in qml:
        return qml
    root = ET.fromstring(qml)
    for layer in root.iter("layer"):
        if layer.get("class") == "SimpleFill":
            _set(layer, "outline_style", "solid")
    return ET.tostring(root, encoding="unicode")


def data_columns(table, fields):
    """Rows (table_name, column_name, name, title, description) of gpkg_data_columns for `fields`."""
    return [(table, name, name, alias, description) for name, (alias, description, _) in fields.items()]


def _error_classes(renderer, tolerance, met):
    ranges = renderer.find("ranges")
    for r in list(ranges):
        lower, upper = float(r.get("lower")), float(r.get("upper"))
        if lower >= _ABOVE and met:
            ranges.remove(r)
            _drop_symbol(renderer, r.get("symbol"))
            continue
        r.set("lower", repr(lower * tolerance))
        r.set("upper", repr(upper * tolerance))
        if lower >= _ABOVE:
            r.set("label", f"above {tolerance:g} m (capped level)")
        else:
            r.set("label", f"{lower * tolerance:g} - {upper * tolerance:g} m: up to {upper:.0%} of the tolerance")


def _height_classes(renderer, z_min, z_max):
    ranges = renderer.find("ranges")
    symbols = renderer.find("symbols")
    pattern = ranges.find("range")
    prototype = next(s for s in symbols if s.get("name") == pattern.get("symbol"))
    ramp = _ramp(renderer)
    span = float(z_max) - float(z_min)
    for old in list(ranges):
        ranges.remove(old)
    for old in list(symbols):
        symbols.remove(old)
    for i, (lower, upper) in enumerate(height_classes(z_min, z_max)):
        middle = ((lower + upper) / 2 - float(z_min)) / span if span > 0 else 0.0
        symbols.append(_symbol(prototype, i, ramp(min(max(middle, 0.0), 1.0))))
        r = copy.deepcopy(pattern)
        r.set("lower", repr(lower))
        r.set("upper", repr(upper))
        r.set("symbol", str(i))
        r.set("render", "true")
        r.set("label", f"{lower:g} - {upper:g} m")
        ranges.append(r)


def _outline_width(renderer, metres):
    for symbol in renderer.find("symbols"):
        _set_width(symbol, metres)


def _set_width(symbol, metres):
    """The outline width of the symbol's layers whose width is in metres on the ground."""
    for layer in symbol.iter("layer"):
        if _get(layer, "outline_width_unit") == _METRES:
            _set(layer, "outline_width", f"{metres:.3g}")


def _symbol(prototype, index, color):
    symbol = copy.deepcopy(prototype)
    symbol.set("name", str(index))
    if color is not None:
        for layer in symbol.iter("layer"):
            _set(layer, "color", color)
    return symbol


def _drop_symbol(renderer, name):
    symbols = renderer.find("symbols")
    for symbol in list(symbols):
        if symbol.get("name") == name:
            symbols.remove(symbol)


def _ramp(renderer):
    """t in 0..1 -> 'r,g,b,a' along the renderer's gradient colour ramp (None without one)."""
    element = renderer.find("colorramp")
    if element is None or element.get("type") != "gradient":
        return lambda t: None
    stops = [(0.0, _rgba(_get(element, "color1")))]
    for stop in filter(None, (_get(element, "stops") or "").split(":")):
        offset, color = stop.split(";")[:2]
        stops.append((float(offset), _rgba(color)))
    stops.append((1.0, _rgba(_get(element, "color2"))))

    def at(t):
        for (t0, c0), (t1, c1) in zip(stops, stops[1:]):
            if t <= t1:
                u = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
                return ",".join(str(round(a + (b - a) * u)) for a, b in zip(c0, c1))
        return ",".join(map(str, stops[-1][1]))
    return at


def _rgba(text):
    values = [int(v) for v in text.split(",")[:4]]
    return values + [255] * (4 - len(values))


def _get(element, key):
    """A symbol layer's or colour ramp's property: the <Option> map of QGIS 3, else the older <prop>."""
    for option in element.iter("Option"):
        if option.get("name") == key:
            return option.get("value")
    for prop in element.iter("prop"):
        if prop.get("k") == key:
            return prop.get("v")
    return None


def _set(element, key, value):
    """Sets a symbol layer's property in both the <Option> map and the <prop> list QGIS writes."""
    for option in element.iter("Option"):
        if option.get("name") == key and option.get("type") == "QString":
            option.set("value", value)
    for prop in element.iter("prop"):
        if prop.get("k") == key:
            prop.set("v", value)


def _round(value):
    return float(f"{value:.12g}")
