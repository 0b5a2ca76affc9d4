"""The technique API: what a raster technique declares and returns.

Built-in techniques and plugins alike subclass :class:`Technique` and name the class in
the entry-point group ``shadowproof.techniques``::

    from shadowproof.raster.technique import Param, Technique, TechniqueResult

:mod:`shadowproof.raster.registry` finds them there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from shadowproof.scenes.errors import UserError

if TYPE_CHECKING:  # numpy is imported where a value is checked: the listing needs none
    import numpy as np

__all__ = [
    "Declaration",
    "Param",
    "Technique",
    "TechniqueError",
    "TechniqueResult",
    "VisibilityOracle",
]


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
    maximum: float | None = None
    odd: bool = False
    #: A parameter added after others' results were published: at its default it stays out
    #: of the resolved parameters, so that the case ids of runs made before it still match
    #: (a technique reads it as ``params.get(name, default)``).
    omit_default: bool = False

    def coerce(self, technique: str, value):
        """``value`` (a CLI string or a TOML value) as this parameter's type, validated."""
        import numpy as np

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
            raise TechniqueError(
                f"{where}: {value!r} is not one of {', '.join(map(str, self.choices))}"
            )
        if self.minimum is not None and value < self.minimum:
            raise TechniqueError(f"{where}: {value!r} is below the minimum {self.minimum}")
        if self.maximum is not None and value > self.maximum:
            raise TechniqueError(f"{where}: {value!r} is above the maximum {self.maximum}")
        if self.odd and value % 2 != 1:
            raise TechniqueError(f"{where}: {value!r} must be an odd number (1, 3, 5, ...)")
        return value


@dataclass(frozen=True)
class Declaration:
    """What a technique declares, apart from how it renders: what ``shadowproof
    techniques`` lists and what a run is planned from.

    Attributes
    ----------
    name : str
        The name it is registered and named by (``-t name:key=value``).
    effects : tuple of str
        The :class:`~shadowproof.scenes.model.Effect` values it renders.
    summary : str
        One line on what it is.
    params : tuple of Param
        Its parameters, in the order they are listed.
    """

    name: str
    effects: tuple[str, ...]
    summary: str
    params: tuple[Param, ...]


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
        ``technique_gpu_ms``, ``technique_cpu_ms`` (medians), their spreads, repetitions,
        ``gpu_timing_reliable`` (and ``gpu_timing_note`` when False): see
        :func:`raster.gpu_scene.timed`. GPU figures are None where no repetition's timer
        read plausibly, every figure None for an untimed render (``repetitions`` 0).
    diagnostics : dict
        Technique-specific facts worth recording per case.
    reflected_primitive_id, reflected_visibility, reflected_texel_footprint_px : (H, W) or None
        Planar reflections: the triangle (-1: none), its visibility of the light and the
        texel footprint that the technique shows *in the mirror* at each pixel whose visible
        surface is a mirror; None for techniques that draw no reflections.
    cascade_index : (H, W) int8 or None
        Techniques with several maps over the view (``csm``): the cascade each pixel read,
        -1 where nothing was drawn; None for others.
    """

    visibility: np.ndarray
    primitive_id: np.ndarray
    texel_footprint_px: np.ndarray | None
    timing: dict
    diagnostics: dict = field(default_factory=dict)
    reflected_primitive_id: np.ndarray | None = None
    reflected_visibility: np.ndarray | None = None
    reflected_texel_footprint_px: np.ndarray | None = None
    cascade_index: np.ndarray | None = None
    chart_id: np.ndarray | None = None


class VisibilityOracle(Protocol):
    """Exact visibility of a scene's lights at arbitrary surface points (a ray tracer).

    Raster techniques that precompute visibility (``lightmap``'s ``bake=raytrace``) ask
    one; ``raster`` never imports ``reference``, so the harness hands it in as
    ``GPUScene(..., oracle=...)`` (:class:`shadowproof.harness.run.oracle.ReferenceOracle`).

    Parameters of both methods
    --------------------------
    light_index : int
        Index into ``scene.lights``.
    points : (N, 3) float64
        Camera-relative surface points (the soup's frame).
    normals : (N, 3) float64
        Unit normals facing the side whose visibility is wanted.
    primitive : (N,) int or None
        The soup triangle each point lies on, so that the ray offset can follow its
        vertices' magnitude; None: the points' own magnitude.
    """

    def hard(self, light_index: int, points, normals, primitive=None):
        """(N,) float32 in {0, 1}: 1 where the point receives the hard light unoccluded."""

    def area(self, light_index: int, points, normals, primitive=None, samples: int = 16):
        """(N,) float32 in [0, 1]: the area light's unoccluded share (``samples`` light
        samples per point); 0 where the point receives nothing."""


class Technique:
    """Base class: subclasses set ``name``, ``effects``, ``params`` and ``render``.

    A subclass may instead take its name, effects, summary and parameters from a
    :class:`Declaration`, ``class ShadowMap(Technique, declared=SHADOW_MAP)``: the built-in
    techniques do (:mod:`.declarations`), so that they can be listed without importing the
    GL code their modules hold.
    """

    name: str = ""
    effects: tuple[str, ...] = ()
    params: tuple[Param, ...] = ()
    summary: str = ""
    #: Whether a run without ``-t`` (a suite naming no techniques) includes it; ``csm``,
    #: for directional lights only, is opted into by name.
    default_suite: bool = True
    #: Its shadows are precomputed for a static scene (a light map): in an animated scene it
    #: is handed frame 0's lights on every frame, so that what a bake misses when the
    #: lights move shows in the temporal metrics.
    precomputed: bool = False

    def __init_subclass__(cls, declared: Declaration | None = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if declared is not None:
            cls.name, cls.effects = declared.name, declared.effects
            cls.summary, cls.params = declared.summary, declared.params

    @classmethod
    def declaration(cls) -> Declaration:
        """What this technique declares (its name, effects, summary and parameters)."""
        return Declaration(cls.name, tuple(cls.effects), cls.summary, tuple(cls.params))

    @classmethod
    def resolve_params(cls, given: dict) -> dict:
        """Defaults overlaid with ``given``, each validated; unknown names are errors."""
        known = {p.name: p for p in cls.params}
        for key in given:
            if key not in known:
                raise TechniqueError(
                    f"technique {cls.name}: unknown parameter {key!r}; "
                    f"valid: {', '.join(known) or '(none)'}"
                )
        resolved = {p.name: p.coerce(cls.name, given.get(p.name, p.default)) for p in cls.params}
        return {
            name: value
            for name, value in resolved.items()
            if not (known[name].omit_default and value == known[name].default)
        }

    def render(
        self, ctx, gpu_scene, light_index: int, params: dict, repetitions: int
    ) -> TechniqueResult:
        """Render the light's visibility and time the technique's frame.

        ``repetitions`` is how many times the timed passes run, each inside a GL timer
        query (:func:`raster.gpu_scene.timed`, :func:`raster.light_depth.time_passes`);
        ``0`` renders untimed: every pass runs once, with no query, and the timing's figures
        are None. The images do not depend on it (the last frame drawn is read back), so a
        test that checks only what is rendered passes 0. A timer that reads implausibly
        never fails a render: the timing records it (``gpu_timing_reliable``).
        """
        raise NotImplementedError
