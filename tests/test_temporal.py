"""Temporal metrics (metrics.md 1.1) on hand-built sequences whose answer is known.

The frames look straight down at the plane z = 0 from height 10 with a 90-degree field of
view on 8 x 8 pixels, so one pixel covers exactly 2.5 x 2.5 scene units; hit points are
computed from the camera's own rays, and each ground "primitive" is the 2.5-unit world
cell a point lies in, so the primitive follows the world, not the screen.
"""

from __future__ import annotations

import numpy as np
import pytest

from shadowproof.harness.scoring.temporal import (
    TemporalFrame,
    pair_pixels,
    summarise_sequence,
    temporal_metrics,
)
from shadowproof.scenes.model import Camera

SIDE = 8
PIXEL = 2.5  # world units per pixel at depth 10 (2 * 10 * tan(45 deg) / 8)


def camera(x=0.0):
    return Camera(
        position=np.array([x, 0.0, 10.0]),
        target=np.array([x, 0.0, 0.0]),
        up=np.array([0.0, 1.0, 0.0]),
        fov_y=90.0,
        resolution=(SIDE, SIDE),
    )


def frame(cam, reference_lit=None, technique_lit=None, tolerance=1.5):
    d = cam.ray_directions()
    s = -cam.position[2] / d[..., 2]
    position = cam.position + s[..., None] * d
    cell = np.floor(position[..., :2] / PIXEL + 1e-9).astype(np.int64)
    primitive = ((cell[..., 0] + 100) * 1000 + cell[..., 1] + 100).astype(np.int32)
    full = np.ones((SIDE, SIDE), bool)
    return TemporalFrame(
        camera=cam,
        position=position,
        primitive_id=primitive,
        reference_lit=full.copy() if reference_lit is None else reference_lit,
        technique_lit=full.copy() if technique_lit is None else technique_lit,
        scored=full,
        edge_tolerance_px=np.full((SIDE, SIDE), tolerance),
    )


def test_still_camera_pairs_every_pixel_with_itself():
    a, b = frame(camera()), frame(camera())
    index = pair_pixels(a, b)
    np.testing.assert_array_equal(index, np.arange(SIDE * SIDE).reshape(SIDE, SIDE))


def test_translated_camera_pairs_by_reprojection():
    """The camera moves one pixel (2.5 units) along +x (image right): the point pixel
    (row j, column i) sees in the second frame was seen by (j, i + 1) in the first."""
    a, b = frame(camera(0.0)), frame(camera(PIXEL))
    index = pair_pixels(a, b)
    rows, columns = np.mgrid[0:SIDE, 0:SIDE]
    expected = np.where(columns < SIDE - 1, rows * SIDE + columns + 1, -1)
    np.testing.assert_array_equal(index, expected)  # the last column is new: unpaired


def test_pairing_rejects_another_primitive():
    a, b = frame(camera()), frame(camera())
    primitive = b.primitive_id.copy()
    primitive[2, 3] += 1
    b = TemporalFrame(**{**vars(b), "primitive_id": primitive})
    index = pair_pixels(a, b)
    assert index[2, 3] == -1 and (index >= 0).sum() == SIDE * SIDE - 1


def test_still_sequence_with_a_still_technique_never_flickers():
    frames = [frame(camera()) for _ in range(4)]
    values, heat = temporal_metrics(frames)
    assert values["temporal_pairs"] == 3 * SIDE * SIDE
    assert values["flicker_rate"] == 0.0 and values["temporal_miss_rate"] == 0.0
    assert values["shimmer_rate"] is None  # no reference boundary: no boundary pairs
    assert heat.sum() == 0


def test_flicker_and_shimmer_count_technique_changes_the_reference_does_not_make():
    """Reference: columns 0-3 shadowed, 4-7 lit, still. The technique toggles pixel (0, 0)
    (far from the edge) every frame and pixel (5, 4) (on the edge) once."""
    reference = np.zeros((SIDE, SIDE), bool)
    reference[:, 4:] = True
    techniques = [reference.copy() for _ in range(3)]
    techniques[1][0, 0] = True
    techniques[1][5, 4] = False
    frames = [frame(camera(), reference, t) for t in techniques]
    values, heat = temporal_metrics(frames)
    pairs = 2 * SIDE * SIDE
    # Boundary pixels within 1.5 px of the other class: columns 3 and 4 (distance 1).
    boundary = 2 * (2 * SIDE)
    assert values["temporal_pairs"] == pairs and values["boundary_pairs"] == boundary
    assert values["flicker_pairs"] == 4  # (0, 0) and (5, 4) change in both pairs
    assert values["flicker_rate"] == pytest.approx(4 / pairs)
    assert values["shimmer_pairs"] == 2
    assert values["shimmer_rate"] == pytest.approx(2 / boundary)
    assert values["temporal_miss_rate"] == 0.0
    assert heat[0, 0] == 2 and heat[5, 4] == 2 and heat.sum() == 4


def test_temporal_miss_counts_a_moving_reference_shadow_the_technique_keeps():
    """The reference shadow grows by one column each frame; the technique stays put."""
    refs = []
    for k in range(3):
        r = np.ones((SIDE, SIDE), bool)
        r[:, : 2 + k] = False
        refs.append(r)
    frames = [frame(camera(), r, refs[0].copy()) for r in refs]
    values, _ = temporal_metrics(frames)
    assert values["temporal_miss_pairs"] == 2 * SIDE  # one column of 8 per pair
    assert values["temporal_miss_rate"] == pytest.approx(2 * SIDE / (2 * SIDE * SIDE))
    assert values["flicker_rate"] == 0.0  # the technique never changed


def test_translated_camera_with_world_fixed_shadows_does_not_flicker():
    """A shadow fixed in the world (x < 0) seen by a moving camera: both classifications
    move across the screen together, so pairing by reprojection finds no change."""
    frames = []
    for k in range(3):
        cam = camera(k * PIXEL)
        lit = frame(cam).position[..., 0] > 0.0
        frames.append(frame(cam, lit, lit.copy()))
    values, _ = temporal_metrics(frames)
    assert values["temporal_pairs"] == 2 * SIDE * (SIDE - 1)
    assert values["flicker_rate"] == 0.0 and values["temporal_miss_rate"] == 0.0
    # Paired by screen position instead, the shadow edge would have moved a column.
    same_pixel = [TemporalFrame(**{**vars(f), "camera": camera()}) for f in frames]
    assert temporal_metrics(same_pixel)[0]["temporal_pairs"] < values["temporal_pairs"]


def test_sequence_summary_is_mean_and_max_skipping_nulls():
    per_frame = [
        {"aliasing_rate": 0.1, "iou": None, "cascade_error_rate": [0.0, 0.2]},
        {"aliasing_rate": 0.3, "iou": None, "cascade_error_rate": [0.1, 0.4]},
        {"aliasing_rate": 0.2, "iou": None, "cascade_error_rate": [0.2]},
    ]
    sequences, summary = summarise_sequence(per_frame)
    assert sequences["aliasing_rate"] == [0.1, 0.3, 0.2]
    assert summary["aliasing_rate"]["mean"] == pytest.approx(0.2)
    assert summary["aliasing_rate"]["max"] == pytest.approx(0.3)
    assert summary["iou"] == {"mean": None, "max": None}
    assert summary["cascade_error_rate"]["mean"] == pytest.approx([0.1, 0.3])
    assert summary["cascade_error_rate"]["max"] == pytest.approx([0.2, 0.4])


def test_the_returned_keys_are_the_catalogued_names():
    from shadowproof.harness.scoring import catalogue
    from shadowproof.harness.scoring.temporal import TEMPORAL_METRIC_NAMES

    values, _ = temporal_metrics([frame(camera()), frame(camera())])
    assert tuple(values) == TEMPORAL_METRIC_NAMES
    assert all(catalogue.get(name) is not None for name in values)
