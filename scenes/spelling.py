"""Values as users write them: in a scene's TOML and in ``-t name:key=value``.

What a run records is Python's (``True``, ``8.0``, ``[0.5, 4.858441821208479]``); what a
user reads in a summary, a label or a report is what they would type: ``true``, ``8``, a
list of a few digits each. :func:`value_text` spells a parameter so that typing it back
gives the same value; :func:`figure_text` spells a recorded figure to read.
"""

from __future__ import annotations

import math


def value_text(value) -> str:
    """A parameter's value as it is typed: ``true``/``false``, ``8`` for a whole float,
    else the shortest text that reads back as the same float (``0.75``); strings as
    they are."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return f"{value:.0f}" if abs(value) < 1e16 else repr(value)
    return str(value)


def figure_text(value, digits: int = 4) -> str:
    """A recorded figure to read: floats to ``digits`` significant digits, booleans as
    TOML spells them, lists and tables item by item (``[0.5, 4.858, 11.14]``,
    ``kind=cascades, size=[4096, 1024]``), anything else as it is."""
    if isinstance(value, bool):
        return value_text(value)
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(figure_text(v, digits) for v in value) + "]"
    if isinstance(value, dict):
        return ", ".join(f"{k}={figure_text(v, digits)}" for k, v in value.items())
    return "none" if value is None else str(value)
