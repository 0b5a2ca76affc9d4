"""The technique registry: every raster technique registers itself here by name.

Techniques from other packages register through the entry-point group
``shadowproof.techniques`` (each entry point names a Technique subclass).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import metadata

import numpy as np

from scenes.errors import UserError

ENTRY_POINT_GROUP = "shadowproof.techniques"


class TechniqueError(UserError):
    """An unknown technique or a bad technique parameter."""


@dataclass(frozen=True)
class Param:
    """One technique parameter: its type, default, allowed values and meaning."""

    name: str
    type: type  # int, float, bool or str
    default: object
    doc: str
    choices: tuple = ()
    minimum: float | None = None
    odd: bool = False

    def coerce(self, technique: str, value):
        """``value`` (a CLI string or a TOML value) as this parameter's type, validated."""
        where = f"technique {technique}: parameter {self.name}"
        if isinstance(value, str) and self.type is not str:
            value = _parse_scalar(value, self.type, where)
        if self.type is bool:
            if not isinstance(value, (bool, np.bool_)):
                raise TechniqueError(f"{where}: {value!r} is not true or false")
            value = bool(value)
        elif self.type is int:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TechniqueError(f"{where}: {value!r} is not an integer")
            value = int(value)
        elif self.type is float:
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise TechniqueError(f"{where}: {value!r} is not a number")
            value = float(value)
            if not np.isfinite(value):
                raise TechniqueError(f"{where}: {value!r} is not finite")
        elif not isinstance(value, str):
            raise TechniqueError(f"{where}: {value!r} is not a string")
        if self.choices and value not in self.choices:
            raise TechniqueError(f"{where}: {value!r} is not one of {', '.join(map(str, self.choices))}")
        if self.minimum is not None and value < self.minimum:
            raise TechniqueError(f"{where}: {value!r} is below the minimum {self.minimum}")
        if self.odd and value % 2 != 1:
            raise TechniqueError(f"{where}: {value!r} must be an odd number (1, 3, 5, ...)")
        return value


def _parse_scalar(text: str, kind: type, where: str):
    try:
        if kind is bool:
            return {"true": True, "false": False, "1": True, "0": False}[text.strip().lower()]
        return kind(text)
    except (ValueError, KeyError):
        raise TechniqueError(f"{where}: {text!r} is not a valid {kind.__name__}") from None


@dataclass(eq=False)
class TechniqueResult:
    """What a technique rendered for one light, read back to numpy (row 0 on top).

    Attributes
    ----------
    visibility : (H, W) float32
        The technique's visibility of the light in [0, 1]; 0 where the surface faces
        away or lies outside the light's domain.
    primitive_id : (H, W) int32
        Triangle seen per pixel, indexing the scene's soup; -1 where nothing was drawn.
    texel_footprint_px : (H, W) float32 or None
        Projected size, in pixels, of the technique's texel at each pixel.
    timing : dict
        ``technique_gpu_ms``, ``technique_cpu_ms`` (medians), their spreads, repetitions.
    diagnostics : dict
        Technique-specific facts worth recording per case.
    reflected_primitive_id, reflected_visibility, reflected_texel_footprint_px : (H, W) or None
        Planar reflections: the triangle (-1: none), its visibility of the light and the
        texel footprint that the technique shows *in the mirror* at each pixel whose visible
        surface is a mirror; None for techniques that draw no reflections.
    """

    visibility: np.ndarray
    primitive_id: np.ndarray
    texel_footprint_px: np.ndarray | None
    timing: dict
    diagnostics: dict = field(default_factory=dict)
    reflected_primitive_id: np.ndarray | None = None
    reflected_visibility: np.ndarray | None = None
    reflected_texel_footprint_px: np.ndarray | None = None


class Technique:
    """Base class: subclasses set ``name``, ``effects``, ``params`` and ``render``."""

    name: str = ""
    effects: tuple[str, ...] = ()
    params: tuple[Param, ...] = ()
    summary: str = ""

    @classmethod
    def resolve_params(cls, given: dict) -> dict:
        """Defaults overlaid with ``given``, each validated; unknown names are errors."""
        known = {p.name: p for p in cls.params}
        for key in given:
            if key not in known:
                raise TechniqueError(f"technique {cls.name}: unknown parameter {key!r}; "
                                     f"valid: {', '.join(known) or '(none)'}")
        return {p.name: p.coerce(cls.name, given.get(p.name, p.default)) for p in cls.params}

    def render(self, ctx, gpu_scene, light_index: int, params: dict,
               repetitions: int) -> TechniqueResult:
        raise NotImplementedError


_REGISTRY: dict[str, type[Technique]] = {}
_entry_points_loaded = False


def register(cls: type[Technique]) -> type[Technique]:
    """Class decorator: make a technique available by its ``name``."""
    _REGISTRY[cls.name] = cls
    return cls


def _load_builtin_and_plugins() -> None:
    global _entry_points_loaded
    from . import shadow_map  # noqa: F401  (registers itself)
    from . import pcss  # noqa: F401  (registers itself)
    from . import shadow_volume  # noqa: F401  (registers itself)
    from . import planar_reflection  # noqa: F401  (registers itself)
    from . import vsm  # noqa: F401  (registers itself)
    if not _entry_points_loaded:
        _entry_points_loaded = True
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            register(ep.load())


def techniques() -> dict[str, type[Technique]]:
    """Every registered technique by name, sorted."""
    _load_builtin_and_plugins()
    return dict(sorted(_REGISTRY.items()))


def get(name: str) -> type[Technique]:
    available = techniques()
    if name not in available:
        raise TechniqueError(f"unknown technique {name!r}; available: {', '.join(available)}")
    return available[name]


def parse_spec(spec: str) -> tuple[str, dict]:
    """``"shadow_map:resolution=512,depth_bias=0.05"`` -> ``("shadow_map", {...})`` (raw strings).

    A value ``a|b|c`` is a list, which a sweep expands (as a list does in a suite file).
    """
    name, _, rest = spec.partition(":")
    params = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise TechniqueError(f"technique {name}: {item!r} is not key=value")
        value = value.strip()
        params[key.strip()] = [v.strip() for v in value.split("|")] if "|" in value else value
    return name.strip(), params
