"""The effects a scene simulates, apart from the scene model so that what lists or
parses them (``--help``, the gate's metric catalogue) imports no numpy."""

from __future__ import annotations

import enum


class Effect(enum.StrEnum):
    """What a scene simulates and a case scores (``effects`` in a scene file). Members are
    the strings a scene file and results.json spell, and compare equal to them."""

    HARD_SHADOWS = "hard_shadows"
    SOFT_SHADOWS = "soft_shadows"
    PLANAR_REFLECTIONS = "planar_reflections"


#: Every effect, in the order scene files and reports list them.
EFFECTS = tuple(e.value for e in Effect)
