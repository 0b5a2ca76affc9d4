"""The feasible depth-bias window of a shadow map, computed from the exact geometry.

For the projection the ``shadow_map`` technique would fit (same resolution, same faces
culled), the depth the map stores at a texel is that of the first surface the light ray
through the texel's centre hits (rasterisation samples at texel centres). Embree traces
exactly those rays. For a scored pixel ``p`` that looks up texel ``c``, let the gap be

    g(p) = z(p) - z_map(c)      (light-space linear depth, scene units)

With ``pcf = 1`` and a constant bias ``b``, the technique calls ``p`` lit iff
``z(p) - b <= z_map(c)``, that is iff ``b >= g(p)``. So:

- a pixel the reference sees **lit** shows acne for every bias ``b < g(p)``;
- a pixel the reference sees **in shadow** loses its shadow (peter-panning or a light
  leak) for every bias ``b > g(p)``.

Rates follow metrics.md: pixels within the edge tolerance ``w(p)`` of the other reference
class are aliasing whatever the bias, so they are left out; acne is counted over ``L``,
peter-panning and leaks over ``D``, split by the contact distance as the scorer splits
them. The window is the set of biases where both the acne rate and the lost-shadow rate
stay at or under ``max_rate``. The slope-scaled factor and the normal offset get the same
analysis on the gaps divided by the per-pixel term the technique multiplies them by:
``receiver_slope(n.l) * texel`` for the slope factor, and ``texel / (n.l)`` for the normal
offset in texels (the effective depth offset that moving ``k`` texels along the normal
gives on a locally planar receiver: exact for planes, an approximation elsewhere).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shadowproof.raster import light_space
from shadowproof.reference.embree import RayCaster
from shadowproof.scenes.errors import UserError

#: Default largest acceptable rate (acne over L, lost shadow over D): 0.1 % of the pixels.
DEFAULT_MAX_RATE = 1e-3

#: The shader's cap on the receiver slope tan(theta) (light_space.glsl MAX_SLOPE).
MAX_SLOPE = 10.0
#: The shader's floor on n.l in receiver_slope (light_space.glsl).
MIN_COS = 1e-4

#: Culled faces are stepped over at most this many times along one texel ray.
MAX_CULL_STEPS = 16
#: Relative step past a culled hit (float32 Embree distances carry ~1e-7 relative error).
CULL_STEP_RELATIVE = 1e-5

#: The three bias kinds: (name, unit, what the per-pixel threshold is divided by).
KINDS = ("depth_bias", "slope_bias", "normal_offset")
UNITS = {
    "depth_bias": "scene units",
    "slope_bias": "texel slopes",
    "normal_offset": "texels along the normal",
}


class BiasAnalysisError(UserError):
    """A light or parameter the bias analysis cannot take."""


@dataclass(eq=False)
class Gaps:
    """Per-pixel inputs of the window, over the scored pixels away from reference edges.

    Attributes
    ----------
    gap : (N,) float64
        ``g(p)`` in scene units; ``-inf`` where the texel ray hits nothing (the map stores
        "nothing drawn", so the pixel is lit at any bias).
    slope_term, normal_term : (N,) float64
        Scene units of bias per unit of ``slope_bias`` and of ``normal_offset``.
    lit : (N,) bool
        The reference sees the pixel lit.
    contact : (N,) bool
        Shadow pixels whose occluder lies within the contact distance (peter-panning when
        lost; the others are light leaks).
    lit_total, shadow_total : int
        ``|L|`` and ``|D|`` over every scored pixel, edges included (the rates'
        denominators, as in metrics.md).
    edge_pixels : int
        Scored pixels left out as aliasing.
    texel_world : float
        Map texel size (orthographic) or at unit depth (perspective).
    """

    gap: np.ndarray
    slope_term: np.ndarray
    normal_term: np.ndarray
    lit: np.ndarray
    contact: np.ndarray
    lit_total: int
    shadow_total: int
    edge_pixels: int
    texel_world: float

    def thresholds(self, kind: str) -> np.ndarray:
        """The per-pixel threshold in ``kind``'s own unit."""
        if kind == "depth_bias":
            return self.gap
        term = self.slope_term if kind == "slope_bias" else self.normal_term
        with np.errstate(divide="ignore", invalid="ignore"):
            t = self.gap / term
        return np.where(np.isneginf(self.gap), -np.inf, t)


def receiver_slope(n_dot_l: np.ndarray) -> np.ndarray:
    """tan(theta) as the shader computes it (capped at :data:`MAX_SLOPE`)."""
    c = np.clip(n_dot_l, MIN_COS, 1.0)
    return np.minimum(np.sqrt(1.0 - c * c) / c, MAX_SLOPE)


def _face_of(directions: np.ndarray) -> np.ndarray:
    """The cube face whose axis is each direction's major axis (shader's ``cube_face``)."""
    a = np.abs(directions)
    x_major = (a[:, 0] >= a[:, 1]) & (a[:, 0] >= a[:, 2])
    y_major = ~x_major & (a[:, 1] >= a[:, 2])
    face = np.where(directions[:, 2] >= 0, 4, 5)
    face = np.where(y_major, np.where(directions[:, 1] >= 0, 2, 3), face)
    return np.where(x_major, np.where(directions[:, 0] >= 0, 0, 1), face)


def _first_drawn_hit(caster: RayCaster, origins, directions, front_of, cull: str):
    """Distance to the first surface the map would draw along each ray, NaN for none.

    ``front_of(primitive, directions) -> bool`` says whether a triangle faces the light
    (its winding normal points back along the ray); ``cull`` drops those faces
    (``front``), the others (``back``) or none.
    """
    origins = origins.astype(np.float64).copy()
    total = np.zeros(len(origins))
    result = np.full(len(origins), np.nan)
    pending = np.arange(len(origins))
    for _ in range(MAX_CULL_STEPS):
        if not len(pending):
            break
        hits = caster.intersect(
            origins[pending].astype(np.float32),
            directions[pending].astype(np.float32),
            np.full(len(pending), np.inf, np.float32),
        )
        hit = hits.hit
        t = np.asarray(hits.distance, np.float64)
        keep = hit.copy()
        if cull != "none":
            facing = np.zeros(len(pending), bool)
            facing[hit] = front_of(np.asarray(hits.primitive)[hit], directions[pending][hit])
            culled = facing if cull == "front" else ~facing
            keep &= ~culled
        done = pending[keep]
        result[done] = total[done] + t[keep]
        step_on = hit & ~keep
        again = pending[step_on]
        step = t[step_on] * (1.0 + CULL_STEP_RELATIVE) + CULL_STEP_RELATIVE
        origins[again] += directions[again] * step[:, None]
        total[again] += step
        pending = again
    return result


#: :meth:`LightSpace.texel_keys` of a NaN texel coordinate: no texel, nothing stored.
NO_TEXEL = -1


def _clip_uv(view_pos: np.ndarray, projection: np.ndarray) -> np.ndarray:
    """``clip.xy / clip.w * 0.5 + 0.5`` of ``clip = projection @ view_pos`` ((N, 4) each).

    A shadow map's projection (``light_space.orthographic``, ``.perspective``) has one
    non-zero entry in each of its rows x, y and w, so each of those clip coordinates is
    one product plus exact zeros (for finite ``view_pos``): the same bits whatever order a
    matrix product sums in. They are computed as that product, without the threads a
    BLAS product starts for an (N, 4) matrix (which spin for most of its time on a busy
    machine); a projection of another shape gets the matrix product.
    """
    rows = projection[[0, 1, 3]]
    columns = [np.flatnonzero(row) for row in rows]
    if any(len(c) != 1 for c in columns):
        clip = view_pos @ projection.T
        return (clip[:, :2] / clip[:, 3:4]) * 0.5 + 0.5
    x, y, w = (view_pos[:, c[0]] * row[c[0]] for row, c in zip(rows, columns))
    return (np.stack([x, y], axis=1) / w[:, None]) * 0.5 + 0.5


def _sorted_unique(keys: np.ndarray) -> np.ndarray:
    """``np.unique(keys)`` by a sort (numpy's hashed unique is several times slower on
    millions of mostly distinct integers)."""
    keys = np.sort(keys)
    return keys[np.r_[True, keys[1:] != keys[:-1]]] if len(keys) else keys


def _gap(z: np.ndarray, z_map: np.ndarray) -> np.ndarray:
    """``z - z_map``, ``-inf`` where the map stores nothing (``z_map`` NaN)."""
    return np.where(np.isnan(z_map), -np.inf, z - z_map)


class LightSpace:
    """The analysed pixels of one scene light in the shadow map's projection, and the
    texel rays through it: everything :func:`gaps_for` and the normal-offset trace need.

    Parameters are those of :func:`gaps_for`.
    """

    def __init__(self, scene, frame, light_index: int, *, resolution: int, cull: str):
        light = scene.lights[light_index]
        if light.is_area or light.type not in ("directional", "spot", "point"):
            raise BiasAnalysisError(
                f"bias: light {light_index} of {scene.name} is an "
                f"{light.type} light; the window is for hard lights"
            )
        self.light = light
        self.resolution, self.cull = resolution, cull
        lv = frame.lights[light_index]
        soup = scene.camera_relative_soup()
        tri = soup.triangles.reshape(-1, 3).astype(np.float64)
        bounds = np.stack([tri.min(axis=0), tri.max(axis=0)])
        self.proj = proj = light_space.fit(
            light, soup.caster_triangles, bounds, soup.origin, resolution
        )
        self.scored = scored = frame.hit & lv.receives
        vis = lv.visibility
        self.lit_all, self.shadow_all = scored & (vis == 1), scored & (vis == 0)
        self.p = p = (frame.position - soup.origin)[scored]  # camera-relative, float64
        self.n = n = frame.normal[scored].astype(np.float64)
        if light.type == "directional":
            to_light = np.broadcast_to(-np.asarray(light.direction, np.float64), p.shape)
            self.light_position = None
        else:
            self.light_position = lp = np.asarray(light.position, np.float64) - soup.origin
            to_light = (lp - p) / np.linalg.norm(lp - p, axis=1, keepdims=True)
        self.n_dot_l = np.einsum("ij,ij->i", n, to_light)
        z, _, _ = self._project(p)
        self.texel = proj.texel_world * (z if proj.perspective else np.ones(len(p)))
        self.caster_normals = soup.normals[soup.casts_shadows].astype(np.float64)
        self.caster = RayCaster(soup.caster_triangles)
        self.occluder_distance = lv.occluder_distance[scored]
        self.lit = vis[scored] == 1

    def _faces(self, points: np.ndarray) -> np.ndarray:
        if self.light.type == "point":
            return _face_of(points - self.light_position)
        return np.zeros(len(points), int)

    def _project(self, points: np.ndarray):
        """Light-space linear depth, texel coordinates and face of each point."""
        faces = self._faces(points)
        hom = np.concatenate([points, np.ones((len(points), 1))], axis=1)
        view_pos = np.einsum("nij,nj->ni", self.proj.views[faces], hom)
        uv = _clip_uv(view_pos, self.proj.projection)
        return -view_pos[:, 2], uv * self.resolution, faces

    def texel_keys(self, texel_coords: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """The texel holding each texel coordinate (clamped to the map), as one integer a
        texel, ``(face * resolution + row) * resolution + column``; :data:`NO_TEXEL` where
        a coordinate is NaN."""
        res = self.resolution
        finite = ~np.isnan(texel_coords).any(axis=1)
        index = np.clip(np.floor(np.where(finite[:, None], texel_coords, 0.0)), 0, res - 1)
        keys = (faces.astype(np.int64) * res + index[:, 1].astype(np.int64)) * res
        return np.where(finite, keys + index[:, 0].astype(np.int64), NO_TEXEL)

    def stored_depth(self, texels: np.ndarray) -> np.ndarray:
        """The depth the map stores in each texel of ``texels`` (:meth:`texel_keys`): the
        first drawn surface along the ray through the texel's centre; NaN where none.
        Each texel is traced once however often it appears."""
        unique, which = np.unique(texels, return_inverse=True)
        return self.texel_depth(unique)[which.reshape(-1)]

    def texel_depth(self, texels: np.ndarray) -> np.ndarray:
        """:meth:`stored_depth` of each texel of ``texels``, one ray a texel. Every ray is
        made and traced on its own (element-wise arithmetic, one Embree query a ray), so
        a texel's depth is the same bits in whatever set of texels it is traced."""
        drawn = texels != NO_TEXEL
        if drawn.all():
            return self._texel_ray_depth(texels)
        depth = np.full(len(texels), np.nan)
        depth[drawn] = self._texel_ray_depth(texels[drawn])
        return depth

    def _texel_ray_depth(self, texels: np.ndarray) -> np.ndarray:
        proj, count, res = self.proj, len(texels), self.resolution
        faces = texels // (res * res)
        index = np.stack([texels % res, (texels // res) % res], axis=1).astype(np.float64)
        centre_ndc = (index + 0.5) / res * 2.0 - 1.0
        inv_views = np.linalg.inv(proj.views)[faces]
        if proj.perspective:
            d_view = np.stack(
                [
                    centre_ndc[:, 0] / proj.projection[0, 0],
                    centre_ndc[:, 1] / proj.projection[1, 1],
                    -np.ones(count),
                ],
                axis=1,
            )
            origins = np.broadcast_to(self.light_position, (count, 3))
            dirs = np.einsum("nij,nj->ni", inv_views[:, :3, :3], d_view)
            depth_per_unit = 1.0 / np.linalg.norm(dirs, axis=1)
            dirs = dirs * depth_per_unit[:, None]
            start_depth = 0.0
        else:
            half = 1.0 / proj.projection[0, 0]
            start = np.stack(
                [centre_ndc[:, 0] * half, centre_ndc[:, 1] * half, np.full(count, -proj.near)],
                axis=1,
            )
            origins = np.einsum("nij,nj->ni", inv_views[:, :3, :], np.c_[start, np.ones(count)])
            dirs = np.broadcast_to(-inv_views[:, :3, 2], (count, 3))
            depth_per_unit, start_depth = np.ones(count), proj.near

        def front_of(primitive, directions):
            return np.einsum("ij,ij->i", self.caster_normals[primitive], directions) < 0.0

        t = _first_drawn_hit(self.caster, origins, np.ascontiguousarray(dirs), front_of, self.cull)
        return start_depth + t * depth_per_unit

    def gap(self, normal_offset_texels: float = 0.0) -> np.ndarray:
        """``z(p') - z_map(c(p'))`` at each pixel's lookup point ``p' = p + k texel n``
        (the shader's normal offset); ``-inf`` where the map stores nothing there."""
        z, texels = self.lookup(normal_offset_texels)
        return _gap(z, self.stored_depth(texels))

    def lookup(self, normal_offset_texels: float, where: np.ndarray | None = None):
        """Each pixel's lookup point's depth ``z(p')`` and texel (:meth:`texel_keys`), at
        the analysed pixels ``where`` ((N,) bool; all by default): each pixel's on its own,
        the same bits as on every pixel."""
        at = slice(None) if where is None else where
        offset = (normal_offset_texels * self.texel[at])[:, None]
        z, tc, faces = self._project(self.p[at] + self.n[at] * offset)
        return z, self.texel_keys(tc, faces)


def gaps_for(
    scene,
    frame,
    light_index: int,
    *,
    resolution: int,
    cull: str = "none",
    space: LightSpace | None = None,
) -> Gaps:
    """The per-pixel gaps of ``scene``'s light ``light_index`` for a ``shadow_map`` of
    ``resolution`` texels a side with ``cull`` faces culled.

    Parameters
    ----------
    frame : ReferenceFrame
        The scene's reference (positions, normals, visibility, occluder distances).
    space : LightSpace or None
        Reuse one already built for these arguments.

    Raises
    ------
    BiasAnalysisError
        The light is not a hard light a shadow map can take.
    """
    space = space or LightSpace(scene, frame, light_index, resolution=resolution, cull=cull)
    gap = space.gap(0.0)
    # Pixels within the edge tolerance of the other reference class are aliasing.
    d_edge = _edge_distance(space.lit_all, space.shadow_all)[space.scored]
    _, tc, _ = space._project(space.p)
    tolerance = np.maximum(scene.scoring.edge_tolerance_px, _texel_footprint_px(tc, space.scored))
    away = d_edge > tolerance
    space.away = away
    contact = np.nan_to_num(space.occluder_distance, nan=np.inf) <= scene.contact_distance
    slope_term = receiver_slope(space.n_dot_l) * space.texel
    normal_term = space.texel / np.clip(space.n_dot_l, MIN_COS, 1.0)
    return Gaps(
        gap=gap[away],
        slope_term=slope_term[away],
        normal_term=normal_term[away],
        lit=space.lit[away],
        contact=contact[away],
        lit_total=int(space.lit_all.sum()),
        shadow_total=int(space.shadow_all.sum()),
        edge_pixels=int((~away).sum()),
        texel_world=float(space.proj.texel_world),
    )


def _edge_distance(lit: np.ndarray, shadow: np.ndarray) -> np.ndarray:
    """metrics.md's ``d_edge``: pixels from each lit pixel to the nearest shadowed one and
    back (``inf`` where the other class is empty)."""
    from scipy import ndimage

    out = np.full(lit.shape, np.inf)
    for here, other in ((lit, shadow), (shadow, lit)):
        if other.any():
            out[here] = ndimage.distance_transform_edt(~other)[here]
    return out


def _texel_footprint_px(texel_coords: np.ndarray, scored: np.ndarray) -> np.ndarray:
    """Projected texel size in pixels at each scored pixel: 1 / sigma_min of the screen
    Jacobian of the texel coordinates (the shader's ``texel_footprint_px``), from
    differences to the next pixel right and below (or left and above at the border)."""
    h, w = scored.shape
    tc = np.full((h, w, 2), np.nan)
    tc[scored] = texel_coords
    dx = np.diff(tc, axis=1, append=np.nan)
    dx[:, -1] = tc[:, -1] - tc[:, -2] if w > 1 else 0.0
    dy = np.diff(tc, axis=0, append=np.nan)
    dy[-1] = tc[-1] - tc[-2] if h > 1 else 0.0
    # Image rows run downwards; the sign does not change sigma_min.
    a = np.sum(dx * dx, axis=2)
    b = np.sum(dx * dy, axis=2)
    c = np.sum(dy * dy, axis=2)
    sigma_sq = 0.5 * (a + c - np.sqrt(np.maximum((a - c) ** 2 + 4.0 * b * b, 0.0)))
    footprint = np.minimum(1.0 / np.sqrt(np.maximum(sigma_sq, 1e-12)), 64.0)
    return np.nan_to_num(footprint, nan=0.0)[scored]


@dataclass(frozen=True)
class Window:
    """Where both rates stay at or under ``max_rate``, for one bias kind.

    Attributes
    ----------
    kind : str
    low, high : float or None
        The window ``[low, high]``; None when it is empty.
    unsatisfiable : int
        Fewest pixels wrong (acne plus lost shadow) at any value: 0 when some value makes
        every analysed pixel right.
    best : float
        A value where that fewest count is reached.
    acne_edge, lost_edge : float
        The smallest value that keeps acne down and the largest that keeps the shadow
        (``inf`` where no shadow pixel limits it): the window when ``acne_edge <=
        lost_edge``.
    """

    kind: str
    low: float | None
    high: float | None
    unsatisfiable: int
    best: float
    acne_edge: float
    lost_edge: float

    @property
    def empty(self) -> bool:
        return self.low is None


def window(gaps: Gaps, kind: str, max_rate: float = DEFAULT_MAX_RATE) -> Window:
    """The window of ``kind`` values (all >= 0) keeping both rates <= ``max_rate``."""
    t = gaps.thresholds(kind)
    lit_t = np.sort(t[gaps.lit])  # acne at values below each
    shadow_t = np.sort(t[~gaps.lit])  # shadow lost at values above each
    allowed_acne = int(math.floor(max_rate * gaps.lit_total + 1e-9))
    allowed_lost = int(math.floor(max_rate * gaps.shadow_total + 1e-9))
    # Smallest value with at most `allowed_acne` lit thresholds above it.
    k = len(lit_t) - 1 - allowed_acne
    low = max(float(lit_t[k]), 0.0) if k >= 0 else 0.0
    # Largest value with at most `allowed_lost` shadow thresholds at or below it (the
    # window is open there: values just under it).
    high = float(shadow_t[allowed_lost]) if allowed_lost < len(shadow_t) else math.inf
    # Fewest wrong pixels over every value: evaluate at 0 and at each threshold.
    candidates = np.unique(np.concatenate([[0.0], t[np.isfinite(t) & (t >= 0)]]))
    acne = len(lit_t) - np.searchsorted(lit_t, candidates, side="right")  # t > b
    lost = np.searchsorted(shadow_t, candidates, side="right")  # t <= b
    wrong = acne + lost
    best = int(np.argmin(wrong))
    if low > high:
        return Window(kind, None, None, int(wrong[best]), float(candidates[best]), low, high)
    return Window(kind, low, high, int(wrong[best]), float(candidates[best]), low, high)


def rates(gaps: Gaps, kind: str, values) -> dict:
    """Predicted ``acne_rate``, ``peter_panning_rate``, ``light_leak_rate`` at each value."""
    t = gaps.thresholds(kind)
    values = np.asarray(values, np.float64)
    lit_t, shadow = t[gaps.lit], ~gaps.lit
    acne = np.array([np.count_nonzero(lit_t > b) for b in values])
    pp = np.array([np.count_nonzero(shadow & gaps.contact & (t <= b)) for b in values])
    leak = np.array([np.count_nonzero(shadow & ~gaps.contact & (t <= b)) for b in values])
    lt, st = max(gaps.lit_total, 1), max(gaps.shadow_total, 1)
    return {
        "acne_rate": (acne / lt).tolist(),
        "peter_panning_rate": (pp / st).tolist(),
        "light_leak_rate": (leak / st).tolist(),
        "lost_shadow_rate": ((pp + leak) / st).tolist(),
    }


#: A sweep runs from 0 to this multiple of the farther window edge.
SWEEP_REACH = 1.5


def sweep_values(w: Window, steps: int = 16) -> np.ndarray:
    """``steps`` evenly spaced values from 0 past both window edges (the acne edge alone
    where no shadow pixel limits the bias)."""
    edges = [e for e in (w.acne_edge, w.lost_edge) if math.isfinite(e) and e > 0]
    top = SWEEP_REACH * max(edges) if edges else 1.0
    return np.linspace(0.0, top, steps)


# --- one scene light, predicted and measured ------------------------------------------


def analyse(
    scene,
    frame,
    light_index: int,
    params: dict,
    *,
    max_rate: float = DEFAULT_MAX_RATE,
    steps: int = 16,
) -> dict:
    """The windows and predicted curves of one scene light, as a JSON-able record.

    ``params`` are resolved ``shadow_map`` parameters: ``resolution`` and ``cull`` fix the
    projection; the analysis is that of ``pcf = 1`` (see docs/bias.md for wider kernels).
    Constant and slope-scaled bias are exact for every value (the window's edges are
    thresholds of single pixels). Normal offset also moves the lookup across the map, so
    its curve is traced at each of the ``steps`` values (each texel any of them looks up
    once) and its window is known to one step.
    """
    space = LightSpace(
        scene, frame, light_index, resolution=params["resolution"], cull=params["cull"]
    )
    gaps = gaps_for(
        scene, frame, light_index, resolution=params["resolution"], cull=params["cull"], space=space
    )
    kinds = {}
    for kind in KINDS:
        w = window(gaps, kind, max_rate)
        values = sweep_values(w, steps)
        if kind == "normal_offset":
            predicted = traced_normal_offset_rates(space, gaps, values)
            w = grid_window(kind, values, predicted, gaps, max_rate)
        else:
            predicted = rates(gaps, kind, values)
        kinds[kind] = {
            "unit": UNITS[kind],
            "window": None if w.empty else [w.low, _finite(w.high)],
            "unsatisfiable_pixels": w.unsatisfiable,
            "best": w.best,
            "exact": kind != "normal_offset",
            "values": values.tolist(),
            "predicted": predicted,
        }
    return {
        "scene": scene.name,
        "light": light_index,
        "light_type": scene.lights[light_index].type,
        "resolution": params["resolution"],
        "cull": params["cull"],
        "max_rate": max_rate,
        "analysed_pixels": int(len(gaps.gap)),
        "edge_pixels": gaps.edge_pixels,
        "lit_pixels": gaps.lit_total,
        "shadow_pixels": gaps.shadow_total,
        "texel_world": gaps.texel_world,
        "kinds": kinds,
    }


def _rates_from_gaps(gaps: Gaps, gap_at_value: np.ndarray) -> tuple[int, int, int]:
    """Acne, peter-panning and leak counts when each analysed pixel's gap (bias applied)
    is ``gap_at_value``: lit iff it is <= 0."""
    lit_by_map = gap_at_value <= 0.0
    shadow = ~gaps.lit
    return (
        int(np.count_nonzero(gaps.lit & ~lit_by_map)),
        int(np.count_nonzero(shadow & gaps.contact & lit_by_map)),
        int(np.count_nonzero(shadow & ~gaps.contact & lit_by_map)),
    )


def traced_normal_offset_rates(space: LightSpace, gaps: Gaps, values) -> dict:
    """Predicted rates at each normal offset, tracing the moved lookups' texel rays.

    Neighbouring pixels and neighbouring offsets look up the same texels again and
    again: each texel any value looks up is traced once, for all the values (a texel's
    depth is the same bits in any set, :meth:`LightSpace.texel_depth`).
    """
    looks = {}
    for k in map(float, values):
        if k != 0.0 and k not in looks:  # the gaps hold the lookups at 0
            z, texels = space.lookup(k, space.away)
            looks[k] = (z, *np.unique(texels, return_inverse=True))
    uniques = [unique for _, unique, _ in looks.values()]
    traced = _sorted_unique(np.concatenate(uniques)) if uniques else np.zeros(0, np.int64)
    depth = space.texel_depth(traced)
    lt, st = max(gaps.lit_total, 1), max(gaps.shadow_total, 1)
    out = {"acne_rate": [], "peter_panning_rate": [], "light_leak_rate": [], "lost_shadow_rate": []}
    for k in map(float, values):
        if k == 0.0:
            gap = gaps.gap
        else:
            z, unique, which = looks[k]
            gap = _gap(z, depth[np.searchsorted(traced, unique)][which.reshape(-1)])
        acne, pp, leak = _rates_from_gaps(gaps, gap)
        out["acne_rate"].append(acne / lt)
        out["peter_panning_rate"].append(pp / st)
        out["light_leak_rate"].append(leak / st)
        out["lost_shadow_rate"].append((pp + leak) / st)
    return out


def grid_window(kind: str, values, predicted: dict, gaps: Gaps, max_rate: float) -> Window:
    """The window on a grid of values: the first run of values where both predicted rates
    stay at or under ``max_rate``."""
    values = np.asarray(values, np.float64)
    acne = np.asarray(predicted["acne_rate"])
    lost = np.asarray(predicted["lost_shadow_rate"])
    ok = (acne <= max_rate) & (lost <= max_rate)
    wrong = acne * gaps.lit_total + lost * gaps.shadow_total
    best = int(np.argmin(wrong))
    first_acne_ok = int(np.argmax(acne <= max_rate)) if (acne <= max_rate).any() else len(values)
    acne_edge = float(values[first_acne_ok]) if first_acne_ok < len(values) else math.inf
    lost_bad = np.nonzero(lost > max_rate)[0]
    lost_edge = (
        float(values[lost_bad[0] - 1])
        if len(lost_bad) and lost_bad[0] > 0
        else (-math.inf if len(lost_bad) else math.inf)
    )
    if not ok.any():
        return Window(
            kind, None, None, int(round(wrong[best])), float(values[best]), acne_edge, lost_edge
        )
    first = int(np.argmax(ok))
    last = first
    while last + 1 < len(values) and ok[last + 1]:
        last += 1
    high = math.inf if last == len(values) - 1 and not len(lost_bad) else float(values[last])
    return Window(
        kind,
        float(values[first]),
        high,
        int(round(wrong[best])),
        float(values[best]),
        acne_edge,
        lost_edge,
    )


def _finite(value: float):
    """JSON has no infinity: an unbounded window edge is null."""
    return value if math.isfinite(value) else None
