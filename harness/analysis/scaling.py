"""How cost grows with the work: families of scenes that vary one thing, timed and fitted.

Each :class:`Family` builds a scene (and technique parameters) for each of its sizes, and
changes nothing else between sizes. :func:`measure_family` times the reference and every
technique at each size, several repetitions each, and records the work counters the
techniques already report (volume quads, stencil fill, shadow-pass fill, rays).
:func:`fit_growth` fits ``log(cost) = a + k log(size)`` by least squares over every
repetition and gives the growth exponent ``k`` with its 95 % confidence interval.

The usual claims about shadow cost, and the exponent that would confirm each, are in
:data:`CLAIMS`; ``docs/scaling.md`` shows the measured verdicts.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import stats

from shadowproof import scenes
from shadowproof.scenes.model import Scene

#: Confidence level of the exponent's interval.
CONFIDENCE = 0.95

#: Timed repetitions per point; each gives one sample of every cost.
DEFAULT_REPETITIONS = 3


@dataclass(frozen=True)
class Growth:
    """The fitted growth ``cost ~ size ** exponent``.

    Attributes
    ----------
    exponent : float
        Slope of log cost against log size.
    low, high : float
        Its 95 % confidence interval (Student's t on the slope's standard error); equal
        to ``exponent`` when every sample lies on the line.
    points : int
        Samples fitted (sizes times repetitions).
    """

    exponent: float
    low: float
    high: float
    points: int

    @property
    def interval(self) -> str:
        """The interval as text; a dash where it is unbounded (two samples)."""
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            return "-"
        return f"{self.low:.3f} .. {self.high:.3f}"

    def to_json(self) -> dict:
        """JSON has no infinity: an unbounded interval is written as nulls."""
        finite = math.isfinite(self.low) and math.isfinite(self.high)
        return {
            "exponent": self.exponent,
            "low": self.low if finite else None,
            "high": self.high if finite else None,
            "points": self.points,
            "interval": self.interval,
        }


class FitError(ValueError):
    """Too few distinct sizes, or a cost that is not positive, to fit a power law."""


def fit_growth(sizes, costs) -> Growth:
    """Fit ``cost = c * size ** k`` on log-log axes.

    Parameters
    ----------
    sizes, costs : (N,) array_like
        One entry per sample (a size repeats once per repetition); positive.

    Raises
    ------
    FitError
        Fewer than two distinct sizes, or a size or cost that is not positive and finite.
    """
    x = np.asarray(sizes, np.float64)
    y = np.asarray(costs, np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise FitError(f"sizes and costs differ in shape: {x.shape} against {y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(x > 0) and np.all(y > 0)):
        raise FitError("every size and cost must be positive and finite to fit on log axes")
    if len(np.unique(x)) < 2:
        raise FitError("at least two distinct sizes are needed to fit a growth exponent")
    lx, ly = np.log(x), np.log(y)
    fit = stats.linregress(lx, ly)
    dof = len(x) - 2
    if dof > 0 and np.isfinite(fit.stderr):
        half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof) * fit.stderr)
    else:
        half = math.inf  # two points: a line through them, no spread to estimate
    return Growth(float(fit.slope), float(fit.slope - half), float(fit.slope + half), len(x))


# --- scene families ---------------------------------------------------------------------

_CAMERA = """
[camera]
position = [0.0, -6.5, 4.5]
target = [0.0, 0.0, 0.6]
up = [0.0, 0.0, 1.0]
fov_y = 45
resolution = [{width}, {height}]
"""

_GROUND = """
[[objects]]
name = "ground"
mesh = {{ primitive = "plane", size = [{ground}, {ground}] }}
"""

_SUN = """
[[lights]]
name = "sun{index}"
type = "directional"
direction = [{x:.6f}, {y:.6f}, -1.0]
"""

_SPHERE = """
[[objects]]
name = "sphere"
mesh = {{ primitive = "uv_sphere", radius = 1.0, segments = {segments}, rings = {rings} }}
transform = {{ translate = [0.0, 0.0, 1.3] }}
"""

_COW = """
[[objects]]
name = "cow{index}"
mesh = {{ file = "../meshes/spot.obj" }}
transform = {{ rotate = [[1.0, 0.0, 0.0, 90.0]], scale = {scale:.6f}, translate = [{x:.6f}, {y:.6f}, {z:.6f}] }}
"""

_AREA = """
[[lights]]
name = "area"
type = "area"
shape = "sphere"
position = [1.5, -1.0, 4.0]
radius = {radius:.6f}
"""

#: Spot the cow's hooves lie at y = -0.737 in its own (Y-up) frame; 1.5 units long.
_COW_FOOT = 0.737
_COW_EXTENT = 1.6


def _sun_directions(count: int) -> list[tuple[float, float]]:
    """``count`` sun directions spread round the sky at one elevation (deterministic)."""
    angles = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False) + 0.3
    return [(0.55 * math.cos(a), 0.55 * math.sin(a)) for a in angles]


def _scene_text(
    name: str, *, width=640, height=480, lights=1, objects="", area_radius=None, ground=12.0
) -> str:
    text = f'name = "{name}"\ndescription = "scaling family member"\n'
    text += _CAMERA.format(width=width, height=height)
    if area_radius is None:
        for i, (x, y) in enumerate(_sun_directions(lights)):
            text += _SUN.format(index=i, x=x, y=y)
    else:
        text += _AREA.format(radius=area_radius)
    return text + _GROUND.format(ground=ground) + objects


def _parse(text: str) -> Scene:
    import tomllib

    # Relative mesh paths resolve against the built-in scenes' folder.
    return scenes.parse_scene(
        tomllib.loads(text), scenes.BUILTIN_DIR / "scaling.toml", allow_outside=True
    )


def _sphere_scene(rings: int, **kwargs) -> Scene:
    return _parse(
        _scene_text(
            f"scale_sphere_{rings}",
            objects=_SPHERE.format(segments=2 * rings, rings=rings),
            **kwargs,
        )
    )


def _field_scene(count: int) -> Scene:
    """``count`` cows on a square grid that fills the same 6-unit square at every count."""
    side = math.ceil(math.sqrt(count))
    scale = min(1.0, 6.0 / (side * _COW_EXTENT))
    step = 6.0 / side
    cows = ""
    for i in range(count):
        row, col = divmod(i, side)
        cows += _COW.format(
            index=i,
            scale=scale,
            x=-3.0 + step * (col + 0.5),
            y=-3.0 + step * (row + 0.5),
            z=_COW_FOOT * scale,
        )
    return _parse(_scene_text(f"scale_field_{count}", objects=cows))


@dataclass(frozen=True)
class Measured:
    """One thing a family times: the reference, or a technique with fixed parameters."""

    label: str
    technique: str | None  # None: the reference
    params: dict = field(default_factory=dict)


REFERENCE = Measured("reference", None)
SHADOW_MAP = Measured("shadow_map 2048", "shadow_map", {"resolution": 2048})
SILHOUETTE_VOLUMES = Measured("shadow_volume, silhouettes", "shadow_volume", {})
TRIANGLE_VOLUMES = Measured("shadow_volume, per triangle", "shadow_volume", {"silhouette": False})


@dataclass(frozen=True)
class Family:
    """Scenes that differ in one variable only.

    Attributes
    ----------
    name : str
    variable : str
        What changes, in words (the x axis).
    sizes, large_sizes : tuple
        The family's parameter at its default sizes, and the extra ones ``--large`` adds.
    build : callable
        ``build(size) -> (scene, technique_params)``: the scene, and parameters every
        technique of this family gets at that size (the map family varies these).
    x : callable
        ``x(size, scene) -> float``: the size on the x axis (e.g. the triangle count).
    measured : tuple of Measured
    varies : str
        The one part of :func:`signature` that differs between sizes.
    """

    name: str
    variable: str
    sizes: tuple
    large_sizes: tuple
    build: Callable
    x: Callable
    measured: tuple
    varies: str

    def all_sizes(self, large: bool) -> tuple:
        return self.sizes + (self.large_sizes if large else ())


def _triangles(_size, scene: Scene) -> float:
    return float(scene.camera_relative_soup().triangles.shape[0])


FAMILIES = {
    "sphere": Family(
        "sphere",
        "triangles (a UV sphere over a plane)",
        (16, 32, 64, 128, 256),
        (512,),
        lambda rings: (_sphere_scene(rings), {}),
        _triangles,
        (REFERENCE, SHADOW_MAP, SILHOUETTE_VOLUMES, TRIANGLE_VOLUMES),
        "geometry",
    ),
    "field": Family(
        "field",
        "triangles (a field of Spot the cow)",
        (1, 4, 16, 64),
        (170,),
        lambda count: (_field_scene(count), {}),
        _triangles,
        (REFERENCE, SHADOW_MAP, SILHOUETTE_VOLUMES),
        "geometry",
    ),
    "screen": Family(
        "screen",
        "camera pixels",
        ((320, 240), (640, 480), (1280, 720), (1920, 1080)),
        ((3840, 2160),),
        lambda wh: (_sphere_scene(32, width=wh[0], height=wh[1]), {}),
        lambda wh, _scene: float(wh[0] * wh[1]),
        (REFERENCE, SHADOW_MAP, SILHOUETTE_VOLUMES),
        "resolution",
    ),
    "map": Family(
        "map",
        "shadow-map texels per side",
        (256, 512, 1024, 2048, 4096),
        (8192,),
        lambda resolution: (_sphere_scene(32), {"resolution": resolution}),
        lambda resolution, _scene: float(resolution),
        (Measured("shadow_map", "shadow_map", {}),),
        "params",
    ),
    "lights": Family(
        "lights",
        "lights",
        (1, 2, 4, 8, 16),
        (),
        lambda count: (_sphere_scene(32, lights=count), {}),
        lambda count, _scene: float(count),
        (REFERENCE, SHADOW_MAP, SILHOUETTE_VOLUMES),
        "lights",
    ),
    "area": Family(
        "area",
        "area-light radius (the penumbra width grows with it)",
        (0.05, 0.1, 0.2, 0.4, 0.8),
        (),
        lambda radius: (_sphere_scene(32, width=160, height=120, area_radius=radius), {}),
        lambda radius, _scene: float(radius),
        (REFERENCE,),
        "lights",
    ),
}


def signature(scene: Scene, params: dict) -> dict:
    """The parts a family may vary, each as a comparable value: the camera pose, the
    resolution, the lights, the geometry (a digest of the triangles) and the parameters."""
    import hashlib

    cam = scene.camera
    soup = scene.camera_relative_soup()
    return {
        "camera": (
            tuple(np.round(cam.position, 12)),
            tuple(np.round(cam.target, 12)),
            tuple(cam.up),
            cam.fov_y,
            cam.near,
            cam.far,
        ),
        "resolution": tuple(cam.resolution),
        "lights": tuple(repr(light) for light in scene.lights),
        "geometry": hashlib.sha256(np.ascontiguousarray(soup.triangles).tobytes()).hexdigest(),
        "params": tuple(sorted(params.items())),
    }


# --- measuring --------------------------------------------------------------------------


@dataclass
class Point:
    """Every sample of one measured thing at one size: cost lists, one entry a repetition."""

    size: object
    x: float
    samples: dict  # cost name -> list of floats

    def to_json(self) -> dict:
        size = list(self.size) if isinstance(self.size, tuple) else self.size
        return {"size": size, "x": self.x, "samples": self.samples}


def _reference_samples(scene: Scene, repetitions: int) -> dict:
    from shadowproof.reference import Reference

    out: dict[str, list] = {"cpu_ms": [], "rays": [], "rays_per_pixel": []}
    pixels = scene.camera.resolution[0] * scene.camera.resolution[1]
    for _ in range(repetitions):
        start = time.perf_counter()
        frame = Reference(cache=None).frame(scene)
        out["cpu_ms"].append((time.perf_counter() - start) * 1e3)
        rays = frame.primary_rays + sum(getattr(lv, "shadow_rays", 0) for lv in frame.lights if lv)
        out["rays"].append(float(rays))
        soft = [lv for lv in frame.lights if lv is not None and hasattr(lv, "samples")]
        if soft:
            receiving = sum(int(lv.receives.sum()) for lv in soft)
            out["rays_per_pixel"].append(sum(lv.shadow_rays for lv in soft) / max(receiving, 1))
        else:
            out["rays_per_pixel"].append(rays / pixels)
    return out


#: Work counters a technique reports in its diagnostics, by the name shown here.
COUNTERS = {
    "volume_quads": "volume_quads",
    "stencil_fill": "stencil_fill_fragments",
    "shadow_pass_fill": "fill_fragments_per_frame",
}


def _technique_samples(ctx, gpu_scene, what: Measured, params: dict, repetitions: int) -> dict:
    from shadowproof.raster import registry

    cls = registry.get(what.technique)
    resolved = cls.resolve_params({**what.params, **params})
    technique = cls()
    out: dict[str, list] = {"gpu_ms": [], "cpu_ms": []}
    for _ in range(repetitions):
        totals: dict[str, float | None] = {"gpu_ms": 0.0, "cpu_ms": 0.0}
        for light in range(len(gpu_scene.scene.lights)):
            result = technique.render(ctx, gpu_scene, light, resolved, 1)
            gpu_ms = result.timing["technique_gpu_ms"]  # None: the GL timer read wrong
            totals["gpu_ms"] = (
                None if gpu_ms is None or totals["gpu_ms"] is None else totals["gpu_ms"] + gpu_ms
            )
            totals["cpu_ms"] += result.timing["technique_cpu_ms"]
            for shown, key in COUNTERS.items():
                if key in result.diagnostics:
                    totals[shown] = totals.get(shown, 0.0) + float(result.diagnostics[key])
        for name, value in totals.items():
            if value is not None:  # a repetition the GL timer misread has no GPU sample
                out.setdefault(name, []).append(value)
    return out


def measure_family(
    family: Family,
    *,
    large: bool = False,
    repetitions: int = DEFAULT_REPETITIONS,
    ctx=None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Time every measured thing of ``family`` at each size.

    Returns
    -------
    dict
        ``{label: [Point, ...]}`` in size order.
    """
    from shadowproof.raster.gpu_scene import GPUScene

    results: dict[str, list[Point]] = {m.label: [] for m in family.measured}
    for size in family.all_sizes(large):
        scene, params = family.build(size)
        x = family.x(size, scene)
        gpu_scene = None
        try:
            for what in family.measured:
                if progress:
                    progress(f"{family.name} {size}: {what.label}")
                if what.technique is None:
                    samples = _reference_samples(scene, repetitions)
                else:
                    if gpu_scene is None:
                        gpu_scene = GPUScene(ctx, scene)
                    samples = _technique_samples(ctx, gpu_scene, what, params, repetitions)
                results[what.label].append(Point(size, x, samples))
        finally:
            if gpu_scene is not None:
                gpu_scene.release()
    return results


#: The "tail" exponent fits only the largest sizes: where a cost that has a fixed part
#: (a camera pass, a BVH build) is dominated by the part that grows.
TAIL_SIZES = 3


def _fit_points(points: list, cost: str) -> Growth:
    xs = [p.x for p in points for _ in p.samples.get(cost, ())]
    ys = [v for p in points for v in p.samples.get(cost, ())]
    return fit_growth(xs, ys)


def _median_or_none(samples) -> float | None:
    """The median of a size's samples, None where it has none (every GPU reading of that
    size was implausible)."""
    return float(np.median(samples)) if samples else None


def growth_table(family: Family, results: dict) -> list[dict]:
    """One row per measured thing and cost: the exponent over every size and over the
    largest :data:`TAIL_SIZES`, with their intervals."""
    rows = []
    for label, points in results.items():
        costs = sorted({name for p in points for name in p.samples})
        for cost in costs:
            try:
                growth = _fit_points(points, cost)
            except FitError:
                continue  # a counter that is zero (e.g. no fill) has no exponent
            tail = _fit_points(points[-TAIL_SIZES:], cost) if len(points) > TAIL_SIZES else growth
            rows.append(
                {
                    "family": family.name,
                    "measured": label,
                    "cost": cost,
                    "growth": growth,
                    "tail": tail,
                    "first": _median_or_none(points[0].samples.get(cost)),
                    "last": _median_or_none(points[-1].samples.get(cost)),
                }
            )
    return rows


#: The usual claims about shadow cost, and the exponent range each measurement would confirm it with.
CLAIMS = [
    {
        "claim": "Embree reference time is sub-linear in triangle count",
        "family": "sphere",
        "measured": "reference",
        "cost": "cpu_ms",
        "below": 0.5,
    },
    {
        "claim": "silhouette extraction: volume quads grow like the square root of triangles",
        "family": "sphere",
        "measured": "shadow_volume, silhouettes",
        "cost": "volume_quads",
        "between": (0.4, 0.6),
    },
    {
        "claim": "per-triangle shadow volumes: quads grow linearly with triangles",
        "family": "sphere",
        "measured": "shadow_volume, per triangle",
        "cost": "volume_quads",
        "between": (0.9, 1.1),
    },
    {
        "claim": "shadow maps: constant cost regardless of complexity",
        "family": "sphere",
        "measured": "shadow_map 2048",
        "cost": "gpu_ms",
        "below": 0.25,
    },
    {
        "claim": "shadow-map time grows with its texels (near 2 per side once fill dominates)",
        "family": "map",
        "measured": "shadow_map",
        "cost": "gpu_ms",
        "tail": True,
        "between": (1.5, 2.2),
    },
    {
        "claim": "shadow-map fill grows as texels per side squared",
        "family": "map",
        "measured": "shadow_map",
        "cost": "shadow_pass_fill",
        "between": (1.9, 2.1),
    },
    {
        "claim": "adaptive soft reference: rays per pixel grow with the penumbra width",
        "family": "area",
        "measured": "reference",
        "cost": "rays_per_pixel",
        "between": (0.3, 1.5),
    },
]


def verdicts(rows: list[dict]) -> list[dict]:
    """Each claim of :data:`CLAIMS` measured: the exponent found and whether it holds."""
    by_key = {(r["family"], r["measured"], r["cost"]): r for r in rows}
    out = []
    for claim in CLAIMS:
        row = by_key.get((claim["family"], claim["measured"], claim["cost"]))
        growth = None if row is None else row["tail" if claim.get("tail") else "growth"]
        if growth is None:
            continue
        if "below" in claim:
            holds = growth.exponent < claim["below"]
            expected = f"< {claim['below']}"
        else:
            lo, hi = claim["between"]
            holds = lo <= growth.exponent <= hi
            expected = f"{lo} to {hi}"
        out.append(
            {
                **claim,
                "tail": bool(claim.get("tail")),
                "growth": growth,
                "expected": expected,
                "holds": bool(holds),
            }
        )
    return out


def document(results_by_family: dict, *, repetitions: int, large: bool, environment: dict) -> dict:
    """The JSON document ``shadowproof scale`` writes (``scaling.json``)."""
    families, table = [], []
    for name, results in results_by_family.items():
        family = FAMILIES[name]
        rows = growth_table(family, results)
        table += rows
        families.append(
            {
                "name": name,
                "variable": family.variable,
                "measured": {
                    label: [p.to_json() for p in points] for label, points in results.items()
                },
            }
        )
    return {
        "schema_version": 1,
        "kind": "scaling",
        "repetitions": repetitions,
        "large": large,
        "environment": environment,
        "families": families,
        "exponents": [
            {**r, "growth": r["growth"].to_json(), "tail": r["tail"].to_json()} for r in table
        ],
        "verdicts": [
            {
                **v,
                "growth": v["growth"].to_json(),
                "between": list(v["between"]) if "between" in v else None,
            }
            for v in verdicts(table)
        ],
    }
