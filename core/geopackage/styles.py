# SPDX-License-Identifier: GPL-2.0-or-later
"""The QGIS styles stored in the GeoPackage, one per layer.

resources/level.qml is QGIS's own graduated renderer on `max_error` with its class
bounds written as fractions of the tolerance (0, 0.25, 0.5, 0.75, 1, above); each
level's style is that template with the bounds in its own height units, so the
legend reads in heights and every level uses the same colours for the same share
of its tolerance. Plain fills, not colours computed by an expression per feature:
QGIS draws the 269 k triangles of N44W072's 10 m level in 1.6-1.8 s with them,
3.8 s with the expression style they replace.
"""
import xml.etree.ElementTree as ET

# Above the tolerance only a capped level can be: its class is labelled as such.
_ABOVE = 1.0


def level_style(template, tolerance):
    """The QML of a level of `tolerance` from the template's classes in fractions of it; a style
    without classes is returned as it is."""
    if "<range " not in template:
        return template
    root = ET.fromstring(template)
    for r in root.iter("range"):
        lower, upper = float(r.get("lower")), float(r.get("upper"))
        r.set("lower", repr(lower * tolerance))
        r.set("upper", repr(upper * tolerance))
        if lower >= _ABOVE:
            r.set("label", f"above {tolerance:g} (capped level)")
        else:
            r.set("label", f"{lower * tolerance:g} - {upper * tolerance:g}: up to {upper:.0%} of the tolerance")
    return ET.tostring(root, encoding="unicode")
