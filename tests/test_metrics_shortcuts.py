"""The hard-shadow metrics' shortcuts give the whole image's numbers bit for bit.

The metrics measure distances at the pixels that need them (error pixels, boundaries, the
registration band), register on a window around the band and invert texel Jacobians only
where a verdict needs LAPACK. Each shortcut is compared here, with ``==`` on float64
(never ``approx``), against the whole-image computation it replaces, written out as it
stood before (``scipy.ndimage`` over the whole image, ``numpy.linalg`` on every pixel).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from shadowproof.harness.scoring import masks as masking
from shadowproof.harness.scoring import metrics, registration, texels
from shadowproof.harness.scoring.masks import HardShadowInputs
from shadowproof.harness.scoring.texels import MAX_PIXELS_PER_TEXEL

SHAPE = (96, 128)


def _whole_image_distance(targets):
    return ndimage.distance_transform_edt(~targets)


def _whole_image_pixels_per_texel(jacobian):
    """``texels._pixels_per_texel`` before it was limited to the pixels it is asked for."""
    finite = np.isfinite(jacobian).all(axis=(-2, -1))
    safe = np.where(finite[..., None, None], jacobian, np.eye(2))
    det = np.linalg.det(safe)
    inverse = np.full_like(jacobian, np.nan)
    ok = finite & (np.abs(det) > 0.0)
    inverse[ok] = np.linalg.inv(safe[ok])
    inverse[
        np.abs(np.nan_to_num(inverse, nan=np.inf)).max(axis=(-2, -1)) > MAX_PIXELS_PER_TEXEL
    ] = np.nan
    return inverse


def _blob_masks(seed, shift=(0, 0), shape=SHAPE, blobs=3, stray=True):
    """Scored pixels with holes, ``blobs`` reference shadows and the technique's, moved by
    ``shift`` pixels (rows, columns), with stray pixels on both sides if ``stray``."""
    rng = np.random.default_rng(seed)
    rows, cols = np.indices(shape)
    scored = rng.random(shape) > 0.02
    scored[:, :6] = False  # an unscored strip: the fields are filled from the nearest
    reference = np.zeros(shape, bool)
    technique = np.zeros(shape, bool)
    for _ in range(blobs):
        r, c = rng.integers(20, shape[0] - 20), rng.integers(20, shape[1] - 20)
        radius = rng.integers(6, 14)
        reference |= (rows - r) ** 2 + (cols - c) ** 2 <= radius**2
        technique |= (rows - r - shift[0]) ** 2 + (cols - c - shift[1]) ** 2 <= radius**2
    if stray:
        technique ^= rng.random(shape) < 0.01
    return scored, reference.astype(np.float32), technique.astype(np.float32)


def _inputs(scored, reference, technique, coordinates=None):
    shape = scored.shape
    return HardShadowInputs(
        reference_visibility=np.where(reference > 0, 0.0, 1.0).astype(np.float32),
        technique_visibility=np.where(technique > 0, 0.0, 1.0).astype(np.float32),
        scored=scored,
        geometry_match=np.ones(shape, bool),
        occluder_distance=np.full(shape, 0.5, np.float32),
        edge_tolerance_px=1.5,
        contact_distance=0.1,
        light_texel_coordinates=coordinates,
    )


@pytest.mark.parametrize("seed", range(4))
def test_edge_distance_at_error_pixels_is_the_whole_images(seed):
    masks = masking._validated_masks(_inputs(*_blob_masks(seed, shift=(2, -3))))
    error = (masks.reference_lit & masks.technique_shadowed) | (
        masks.reference_shadowed & masks.technique_lit
    )
    assert np.count_nonzero(error) > 50
    edge = masking._edge_distance(masks, error)
    to_shadowed = _whole_image_distance(masks.reference_shadowed)
    to_lit = _whole_image_distance(masks.reference_lit)
    lit_errors, shadowed_errors = error & masks.reference_lit, error & masks.reference_shadowed
    assert np.array_equal(edge[lit_errors], to_shadowed[lit_errors])
    assert np.array_equal(edge[shadowed_errors], to_lit[shadowed_errors])
    assert np.all(np.isinf(edge[~error]))


def test_edge_distance_without_the_other_class_is_infinite():
    scored = np.ones(SHAPE, bool)
    masks = masking._validated_masks(
        _inputs(scored, np.zeros(SHAPE, np.float32), np.ones(SHAPE, np.float32))
    )
    edge = masking._edge_distance(masks, masks.technique_shadowed)
    assert np.all(np.isinf(edge))


@pytest.mark.parametrize("seed", range(4))
def test_boundary_distances_are_the_whole_images(seed):
    masks = masking._validated_masks(_inputs(*_blob_masks(seed, shift=(1, 2))))
    reference_boundary = masking._region_boundary(masks.reference_shadowed, masks.scored)
    technique_boundary = masking._region_boundary(masks.technique_shadowed, masks.scored)
    distances = np.concatenate(
        [
            _whole_image_distance(technique_boundary)[reference_boundary],
            _whole_image_distance(reference_boundary)[technique_boundary],
        ]
    )
    expected = (
        float(np.mean(distances)),
        float(np.percentile(distances, metrics.BOUNDARY_PERCENTILE)),
        float(np.max(distances)),
    )
    assert metrics._boundary_distances(masks) == expected


#: An image large enough that the registration window around one shadow is a part of it.
REGISTRATION_SHAPE = (200, 260)


def _registration_inputs(seed, shift):
    masks = masking._validated_masks(
        _inputs(*_blob_masks(seed, shift=shift, shape=REGISTRATION_SHAPE, blobs=1, stray=False))
    )
    reference_boundary = masking._region_boundary(masks.reference_shadowed, masks.scored)
    technique_boundary = masking._region_boundary(masks.technique_shadowed, masks.scored)
    band = masks.scored & (
        _whole_image_distance(reference_boundary | technique_boundary)
        <= registration.REGISTRATION.search_px
    )
    rows, cols = np.nonzero(band)
    k = np.ascontiguousarray(np.broadcast_to(np.eye(2), (len(rows), 2, 2)))
    _, (near_rows, near_cols) = ndimage.distance_transform_edt(~masks.scored, return_indices=True)
    reference = masks.reference_shadowed.astype(np.float64)[near_rows, near_cols]
    technique = masks.technique_shadowed.astype(np.float64)[near_rows, near_cols]
    return reference, technique, rows, cols, k, band


@pytest.mark.parametrize("seed, shift", [(0, (0, 0)), (1, (2, -1)), (2, (-3, 4))])
def test_registration_on_the_bands_window_is_the_whole_images(seed, shift):
    reference, technique, rows, cols, k, band = _registration_inputs(seed, shift)
    whole = (slice(0, REGISTRATION_SHAPE[0]), slice(0, REGISTRATION_SHAPE[1]))
    window = masking._bounding_window(band, registration.REGISTRATION_WINDOW_MARGIN_PX)
    assert window != whole  # the test exercises a true window
    on_window = registration._register(
        reference[window], technique[window], rows, cols, k, window, REGISTRATION_SHAPE
    )
    assert on_window is not None
    assert np.array_equal(
        on_window,
        registration._register(reference, technique, rows, cols, k, whole, REGISTRATION_SHAPE),
    )


def test_registration_refuses_a_window_its_samples_leave():
    """A window too tight for the smoothing kernel: no offset (the caller then registers on
    the whole image), never one computed from the window's reflected border."""
    reference, technique, rows, cols, k, band = _registration_inputs(1, (2, -1))
    tight = masking._bounding_window(band, 3)
    assert tight[0].start > 0 or tight[1].start > 0
    assert (
        registration._register(
            reference[tight], technique[tight], rows, cols, k, tight, REGISTRATION_SHAPE
        )
        is None
    )


def _jacobians(rng, n):
    """Texel Jacobians of every kind: ordinary, exactly singular, non-finite, and scaled so
    that their inverse's largest entry lies within a few rounding units of the cap."""
    j = rng.normal(size=(n, 2, 2)) * rng.choice([1e-3, 0.1, 1.0, 30.0], size=(n, 1, 1))
    j[: n // 10, 1] = j[: n // 10, 0] * 2.0  # singular
    j[n // 10 : n // 5, 0, 0] = np.nan
    near = slice(n // 5, n // 2)
    largest = np.abs(np.linalg.inv(j[near])).max(axis=(-2, -1))
    j[near] *= (largest / MAX_PIXELS_PER_TEXEL)[:, None, None]
    j[near] *= (1.0 + rng.integers(-4, 5, size=len(largest)) * np.finfo(float).eps)[:, None, None]
    return j


@pytest.mark.parametrize("seed", range(3))
def test_known_texels_are_lapacks(seed):
    rng = np.random.default_rng(seed)
    jacobian = _jacobians(rng, 40_000).reshape(200, 200, 2, 2)
    where = rng.random((200, 200)) > 0.1
    expected = np.isfinite(_whole_image_pixels_per_texel(jacobian)).all(axis=(-2, -1)) & where
    known = texels._known_texels(jacobian, where)
    assert np.array_equal(known, expected)
    assert 0 < np.count_nonzero(known) < np.count_nonzero(where)


@pytest.mark.parametrize("seed", range(2))
def test_pixels_per_texel_where_asked_are_the_whole_images(seed):
    rng = np.random.default_rng(seed)
    jacobian = _jacobians(rng, 10_000).reshape(100, 100, 2, 2)
    where = rng.random((100, 100)) > 0.5
    whole = _whole_image_pixels_per_texel(jacobian)
    asked = texels._pixels_per_texel(jacobian, where)
    assert np.array_equal(asked[where], whole[where], equal_nan=True)
    assert np.all(np.isnan(asked[~where]))


def _texel_coordinates():
    """Texel coordinates of a tilted receiver with a step (a second surface) in it."""
    rows, cols = np.indices(SHAPE, dtype=np.float64)
    u = 3.1 * cols + 0.4 * rows
    v = -0.7 * cols + 2.3 * rows
    v[:, 70:] += 40.0  # an outline: the derivatives there are unknown
    return np.stack([u, v], axis=-1)


@pytest.mark.parametrize("seed, shift", [(0, (1, 1)), (3, (-2, 2))])
def test_shadow_offset_and_shift_are_the_whole_images(seed, shift):
    """The offset, and the per-pixel shift a misregistration check reads, with texel
    coordinates: the same as filling every pixel's inverse Jacobian from the whole image."""
    inp = _inputs(*_blob_masks(seed, shift=shift), coordinates=_texel_coordinates())
    masks = masking._validated_masks(inp)
    offset, shift_of = registration._shadow_offset(masks, inp.light_texel_coordinates)
    per_texel = _whole_image_pixels_per_texel(texels._texel_jacobian(inp.light_texel_coordinates))
    known = np.isfinite(per_texel).all(axis=(-2, -1)) & masks.scored
    _, (rows, cols) = ndimage.distance_transform_edt(~known, return_indices=True)
    expected_field = np.einsum(
        "hwij,j->hwi", per_texel[rows, cols], np.array([offset.du_texels, offset.dv_texels])
    )
    assert np.array_equal(shift_of(), expected_field)
    reference_boundary = masking._region_boundary(masks.reference_shadowed, masks.scored)
    dx, dy = np.median(expected_field[reference_boundary], axis=0)
    assert (offset.dx_px, offset.dy_px) == (float(dx), float(dy))


def _smooth_derivative_with_norm(tc, axis):
    """``texels._smooth_derivative`` as it stood, lengths from ``numpy.linalg.norm``."""
    forward, backward = np.full_like(tc, np.nan), np.full_like(tc, np.nan)
    ahead, behind = [slice(None)] * 3, [slice(None)] * 3
    ahead[axis], behind[axis] = slice(1, None), slice(None, -1)
    step = tc[tuple(ahead)] - tc[tuple(behind)]
    forward[tuple(behind)] = step
    backward[tuple(ahead)] = step
    f, b = np.linalg.norm(forward, axis=-1), np.linalg.norm(backward, axis=-1)
    with np.errstate(invalid="ignore"):
        agree = (f <= texels.MAX_DERIVATIVE_RATIO * b) & (b <= texels.MAX_DERIVATIVE_RATIO * f)
        use_forward = ~agree & (np.nan_to_num(f, nan=np.inf) < np.nan_to_num(b, nan=np.inf))
    return np.where(
        agree[..., None],
        0.5 * (forward + backward),
        np.where(use_forward[..., None], forward, backward),
    )


@pytest.mark.parametrize("axis", [0, 1])
def test_smooth_derivative_is_the_one_with_numpys_norm(axis):
    tc = _texel_coordinates()
    tc += np.random.default_rng(axis).normal(scale=0.3, size=tc.shape)
    tc[40:44, 20:30] = np.nan  # a miss
    assert np.array_equal(
        texels._smooth_derivative(tc, axis), _smooth_derivative_with_norm(tc, axis), equal_nan=True
    )
