# SPDX-License-Identifier: GPL-2.0-or-later
"""Checks of the user's options shared by the command line and the plugin."""
import math
import re

from .errors import InputError

MAX_LEVELS = 16


def parse_tolerances(text):
    """'80, 40, 20, 10' (or a sequence of numbers) -> (80.0, 40.0, 20.0, 10.0), coarsest level first.

    Items are separated by commas, semicolons or spaces.
    """
    if isinstance(text, str):
        items = [item for item in re.split(r"[,;\s]+", text.strip()) if item]
    else:
        items = list(text)
    if not items:
        raise InputError("tolerances: expected one or more heights such as '80, 40, 20, 10', got nothing")
    values = []
    for item in items:
        try:
            value = float(item)
        except (TypeError, ValueError):
            raise InputError(f"tolerances: expected numbers such as '80, 40, 20, 10', got {item!r}") from None
        if not math.isfinite(value) or value <= 0:
            raise InputError(f"tolerances: expected positive heights, got {item!r}")
        values.append(value)
    for i, value in enumerate(values):
        if value in values[:i]:
            raise InputError(f"tolerances: {value:g} appears twice: each level needs its own tolerance")
    for coarse, fine in zip(values, values[1:]):
        if fine >= coarse:
            raise InputError(f"tolerances: expected them to decrease from the coarsest level to the finest, "
                             f"got {coarse:g} then {fine:g}")
    if len(values) > MAX_LEVELS:
        raise InputError(f"tolerances: at most {MAX_LEVELS} levels, got {len(values)}")
    return tuple(values)
