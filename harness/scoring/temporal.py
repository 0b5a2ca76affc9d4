"""Temporal stability of a technique over an animated scene (metrics.md, version 1.1).

Consecutive frames ``t`` and ``t + 1`` are compared pixel by pixel through the
reference's own geometry: pixel ``p`` of frame ``t + 1`` is *paired* with pixel ``q`` of
frame ``t`` when the reference's hit point at ``p`` projects (frame ``t``'s camera) into
``q``, the reference sees the same primitive at ``q``, and the two hit points lie within
``w(p)`` pixels' worth of world distance (the footprint of one pixel at the point's depth,
times the edge tolerance). A still camera pairs every hit pixel with itself.

Over the pairs scored in both frames:

- ``flicker_rate``: the technique's lit/shadow classification changes while the
  reference's does not;
- ``shimmer_rate``: the same, over the pairs within ``w`` of a reference shadow boundary in
  either frame (edges that crawl);
- ``temporal_miss_rate``: the reference changes and the technique does not (a moving
  shadow that the technique leaves behind).

Per-frame metrics are summarised by :func:`summarise_sequence` (mean and max of each).
CPU only; no OpenGL.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from shadowproof.harness.scoring.metrics import rate
from shadowproof.scenes.model import Camera

#: Every key :func:`temporal_metrics` returns (catalogue entries in harness/scoring/catalogue.py).
TEMPORAL_METRIC_NAMES = (
    "flicker_rate",
    "shimmer_rate",
    "temporal_miss_rate",
    "temporal_pairs",
    "boundary_pairs",
    "flicker_pairs",
    "shimmer_pairs",
    "temporal_miss_pairs",
)
#: Summaries of a per-frame metric sequence, suffixed to its name in ``sequence``.
SEQUENCE_SUMMARIES = ("mean", "max")
#: Binarisation threshold of visibilities (metrics.md: ``R`` binarised at 0.5).
LIT_THRESHOLD = 0.5
#: Largest flicker count the flicker-heat image shows at full brightness.
FLICKER_HEAT_FULL = 8


@dataclass(frozen=True, eq=False)
class TemporalFrame:
    """What the temporal metrics read of one frame of one case.

    Attributes
    ----------
    camera : Camera
        The frame's camera (its position is world space).
    position : (H, W, 3) float64
        Reference hit point per pixel, world space; NaN where the primary ray missed.
    primitive_id : (H, W) int32
        Reference primitive per pixel; -1 where missed.
    reference_lit : (H, W) bool
        ``V = 1`` (the reference's classification).
    technique_lit : (H, W) bool
        ``binarise(R) = 1``.
    scored : (H, W) bool
        The pixel is in ``S`` for this frame (hit, receives, same primitive as raster).
    edge_tolerance_px : (H, W) float
        ``w(p)`` in pixels (the scene's tolerance, or the technique's texel footprint).
    """

    camera: Camera
    position: np.ndarray
    primitive_id: np.ndarray
    reference_lit: np.ndarray
    technique_lit: np.ndarray
    scored: np.ndarray
    edge_tolerance_px: np.ndarray

    @property
    def near_boundary(self) -> np.ndarray:
        """Scored pixels within ``w`` of the other reference class, (H, W) bool."""
        return self.scored & (
            boundary_distance(self.reference_lit, self.scored) <= self.edge_tolerance_px
        )


def boundary_distance(reference_lit: np.ndarray, scored: np.ndarray) -> np.ndarray:
    """``d_edge``: pixel distance from each scored pixel to the nearest scored pixel of the
    other reference class (inf when that class is empty), (H, W) float64."""
    lit, shadowed = scored & reference_lit, scored & ~reference_lit
    distance = np.full(scored.shape, np.inf)
    if lit.any() and shadowed.any():
        distance[lit] = ndimage.distance_transform_edt(~shadowed)[lit]
        distance[shadowed] = ndimage.distance_transform_edt(~lit)[shadowed]
    return distance


def project_to_pixels(camera: Camera, points: np.ndarray):
    """Pixel of ``camera`` that each world point falls in, and its depth.

    Parameters
    ----------
    points : (..., 3) float64
        World-space points (NaN allowed).

    Returns
    -------
    column, row : (...) int64
        Pixel indices by the pixel convention of scene-format.md (row 0 at the top); -1
        where the point is behind the eye, outside the image or NaN.
    depth : (...) float64
        Distance along the camera's forward axis.
    """
    f, r, u = camera.basis()
    d = np.asarray(points, np.float64) - np.asarray(camera.position, np.float64)
    depth = d @ f
    t = np.tan(np.radians(camera.fov_y) / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (d @ r) / (depth * t * camera.aspect)
        y = (d @ u) / (depth * t)
        column_f = np.floor((x + 1.0) * 0.5 * camera.width)
        row_f = np.floor((1.0 - y) * 0.5 * camera.height)
    inside = (
        np.isfinite(column_f)
        & np.isfinite(row_f)
        & (depth > 0.0)
        & (column_f >= 0)
        & (column_f < camera.width)
        & (row_f >= 0)
        & (row_f < camera.height)
    )
    column = np.where(inside, np.nan_to_num(column_f), -1).astype(np.int64)
    row = np.where(inside, np.nan_to_num(row_f), -1).astype(np.int64)
    return column, row, depth


def pixel_world_size(camera: Camera, depth: np.ndarray) -> np.ndarray:
    """World size of one pixel's footprint at ``depth`` along the view axis (vertical)."""
    return 2.0 * depth * np.tan(np.radians(camera.fov_y) / 2.0) / camera.height


def pair_pixels(previous: TemporalFrame, current: TemporalFrame) -> np.ndarray:
    """For each pixel of ``current``, the flat index of its paired pixel in ``previous``.

    Returns
    -------
    (H, W) int64
        Index into ``previous``'s flattened image; -1 where the pixel is not paired
        (missed, projects outside, another primitive, or hit points too far apart).
    """
    column, row, _ = project_to_pixels(previous.camera, current.position)
    width = previous.camera.width
    index = np.where(column >= 0, row * width + column, -1)
    valid = index >= 0
    safe = np.where(valid, index, 0)
    same_primitive = previous.primitive_id.reshape(-1)[safe] == current.primitive_id
    previous_position = previous.position.reshape(-1, 3)[safe]
    gap = np.linalg.norm(previous_position - current.position, axis=-1)
    _, _, current_depth = project_to_pixels(current.camera, current.position)
    allowed = current.edge_tolerance_px * pixel_world_size(current.camera, current_depth)
    with np.errstate(invalid="ignore"):
        close = gap <= allowed
    paired = valid & same_primitive & close & (current.primitive_id >= 0)
    return np.where(paired, index, -1)


class TemporalAccumulator:
    """The temporal metrics of a sequence, one frame at a time (only the previous frame is
    kept, so a long sequence needs the memory of two frames)."""

    def __init__(self):
        self._previous = None
        self._previous_near = None
        self.flicker_count = None
        self.pairs = self.boundary_pairs = self.flickers = self.shimmers = self.misses = 0

    def add(self, current: TemporalFrame) -> None:
        """Pair ``current`` with the frame added before it and count what changed."""
        near = current.near_boundary
        if self.flicker_count is None:
            self.flicker_count = np.zeros(current.scored.shape, np.int32)
        previous = self._previous
        if previous is not None:
            index = pair_pixels(previous, current)
            flat = np.where(index >= 0, index, 0)
            both = (index >= 0) & current.scored & previous.scored.reshape(-1)[flat]
            reference_changes = current.reference_lit != previous.reference_lit.reshape(-1)[flat]
            technique_changes = current.technique_lit != previous.technique_lit.reshape(-1)[flat]
            flicker = both & technique_changes & ~reference_changes
            boundary = both & (near | self._previous_near.reshape(-1)[flat])
            self.pairs += int(both.sum())
            self.boundary_pairs += int(boundary.sum())
            self.flickers += int(flicker.sum())
            self.shimmers += int((flicker & boundary).sum())
            self.misses += int((both & reference_changes & ~technique_changes).sum())
            self.flicker_count += flicker
        self._previous, self._previous_near = current, near

    def result(self) -> tuple[dict, np.ndarray]:
        """``(metrics, flicker_count)``, as :func:`temporal_metrics` returns them."""
        values = {
            "flicker_rate": rate(self.flickers, self.pairs),
            "shimmer_rate": rate(self.shimmers, self.boundary_pairs),
            "temporal_miss_rate": rate(self.misses, self.pairs),
            "temporal_pairs": self.pairs,
            "boundary_pairs": self.boundary_pairs,
            "flicker_pairs": self.flickers,
            "shimmer_pairs": self.shimmers,
            "temporal_miss_pairs": self.misses,
        }
        return values, self.flicker_count


def temporal_metrics(frames: list[TemporalFrame]) -> tuple[dict, np.ndarray]:
    """The temporal metrics of a sequence, and how often each pixel flickered.

    Parameters
    ----------
    frames : list of TemporalFrame
        The case's frames in order (at least one; one frame has no pairs).

    Returns
    -------
    metrics : dict
        ``flicker_rate``, ``shimmer_rate``, ``temporal_miss_rate`` (None with no pairs, or
        no pair near a boundary for ``shimmer_rate``), and the counts behind them:
        ``temporal_pairs``, ``boundary_pairs``, ``flicker_pairs``, ``shimmer_pairs``,
        ``temporal_miss_pairs``.
    flicker_count : (H, W) int32
        Per pixel of the *later* frame of each pair, how many of its pairs flickered
        (a flicker-heat image, accumulated in screen space).
    """
    accumulator = TemporalAccumulator()
    for frame in frames:
        accumulator.add(frame)
    return accumulator.result()


def summarise_sequence(per_frame: list[dict]) -> tuple[dict, dict]:
    """Per-frame metrics as sequences, and each one's mean and max.

    Parameters
    ----------
    per_frame : list of dict
        One metrics dict per frame, all with the same keys; None marks an empty
        denominator in that frame.

    Returns
    -------
    sequences : dict
        name -> list of the per-frame values (None kept).
    summary : dict
        name -> ``{"mean": ..., "max": ...}`` over the frames where the value is not None
        (both None when it is None in every frame). Lists (per-cascade rates) are
        summarised element-wise.
    """
    sequences = {name: [frame.get(name) for frame in per_frame] for name in per_frame[0]}
    summary = {}
    for name, values in sequences.items():
        summary[name] = _summary(values)
    return sequences, summary


def _summary(values: list):
    present = [v for v in values if v is not None]
    if present and isinstance(present[0], list):
        width = max(len(v) for v in present)
        columns = [[v[i] for v in present if i < len(v)] for i in range(width)]
        parts = [_summary(c) for c in columns]
        return {s: [p[s] for p in parts] for s in SEQUENCE_SUMMARIES}
    present = [float(v) for v in present if not isinstance(v, (list, bool))]
    if not present:
        return {"mean": None, "max": None}
    return {"mean": float(np.mean(present)), "max": float(np.max(present))}


def flicker_heat_image(count: np.ndarray) -> np.ndarray:
    """How often each pixel flickered, as an (H, W, 3) uint8 image: black never, rising
    through red to yellow at :data:`FLICKER_HEAT_FULL` or more.

    Parameters
    ----------
    count : (H, W) integer or float
        Per pixel, the consecutive frame pairs whose classification flickered
        (:class:`TemporalAccumulator`); any shape works, the colour is per element.
    """
    share = np.clip(count / FLICKER_HEAT_FULL, 0.0, 1.0)
    rgb = np.stack(
        [np.clip(2.0 * share, 0, 1), np.clip(2.0 * share - 1.0, 0, 1), np.zeros_like(share)],
        axis=-1,
    )
    return (255.0 * rgb + 0.5).astype(np.uint8)
