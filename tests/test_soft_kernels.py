"""The soft reference's kernels (reference/area_kernels.py) against its numpy functions.

The numpy functions of ``reference/area.py`` are the definition of the estimator
(``trace_area_light(oracle=True)``); the kernels must give the same visibility, standard
error, sample counts and ray counts, bit for bit, on every light shape, far from the
origin and at small scale, sampled adaptively or uniformly, in row bands and with a round
cut into pieces that several threads draw.
"""

from __future__ import annotations

import functools
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from helpers import EmbreexCaster, builtin
from numba import njit

from shadowproof.reference import area, area_convergence, area_kernels, area_rounds, area_sampling
from shadowproof.reference import frame as frame_module
from shadowproof.reference.area import SoftLightVisibility, SoftSettings
from shadowproof.reference.frame import merge_bands, trace_frame
from shadowproof.reference.parallel import casters_for, trace_parallel
from shadowproof.reference.rays import offset_origins, primary_rays, surface_points, triangle_table
from shadowproof.scenes import parse_scene
from shadowproof.scenes.transform import transformed

SIZE = (64, 48)
SOFT_SCENES = ("soft_contact", "soft_sphere_light", "soft_wide_penumbra")
RECORD_ARRAYS = ("visibility", "stderr", "samples", "receives")


def _two_lights_scene(casts_shadows: bool = True):
    """A rect and a sphere light over a plane with a tilted box and a sphere above it."""
    return parse_scene(
        {
            "name": "two_area_lights",
            "effects": ["soft_shadows"],
            "camera": {
                "position": [0.5, -4.0, 3.0],
                "target": [0.0, 0.0, 0.3],
                "up": [0.0, 0.0, 1.0],
                "resolution": list(SIZE),
            },
            "lights": [
                {
                    "type": "area",
                    "shape": "rect",
                    "position": [0.6, 0.3, 2.2],
                    "u": [1.2, 0.3, 0.0],
                    "v": [-0.2, -0.9, 0.1],
                },
                {"type": "area", "shape": "sphere", "position": [-0.8, 0.5, 1.6], "radius": 0.35},
            ],
            "objects": [
                {
                    "name": "ground",
                    "mesh": {"primitive": "plane", "size": [8.0, 8.0]},
                    "casts_shadows": casts_shadows,
                },
                {
                    "name": "box",
                    "mesh": {"primitive": "box", "extents": [0.6, 0.5, 0.8]},
                    "transform": {"rotate": [[0.0, 0.0, 1.0, 25.0]], "translate": [0.1, 0.2, 0.4]},
                    "casts_shadows": casts_shadows,
                },
                {
                    "name": "ball",
                    "mesh": {"primitive": "sphere", "radius": 0.3},
                    "transform": {"translate": [-0.5, -0.3, 0.9]},
                    "casts_shadows": casts_shadows,
                },
            ],
        },
        "two_area_lights.toml",
    )


def _scenes():
    cases = {name: builtin(name, *SIZE) for name in SOFT_SCENES}
    contact = cases["soft_contact"]
    cases["soft_contact moved by 1e6"] = transformed(contact, offset=(1e6, -2e6, 5e5))
    cases["soft_contact at 1e-3 scale"] = transformed(contact, scale=1e-3)
    cases["rect and sphere"] = _two_lights_scene()
    return cases


SCENES = _scenes()
#: Traced through trace_area_light itself (reference.frame.trace_rows builds the shadow
#: casters' Embree scene even when it has no triangle, and Embree refuses that).
NO_CASTERS = _two_lights_scene(casts_shadows=False)
SETTINGS = {
    "adaptive": SoftSettings(),
    "uniform 64": SoftSettings(initial_samples=64, max_samples=64),
    "target 0, cap 256, seed 5": SoftSettings(target_stderr=0.0, max_samples=256, seed=5),
    "target 0.03": SoftSettings(target_stderr=0.03),
}


def _trace(scene, settings, oracle: bool, monkeypatch, rows=None):
    """``trace_frame`` of ``scene`` (whole, or merged from the row bands ``rows``), its
    area lights drawn by the numpy oracle or by the kernels."""
    monkeypatch.setattr(
        frame_module, "trace_area_light", functools.partial(area.trace_area_light, oracle=oracle)
    )
    soup, everything, shadow = casters_for(scene)
    if rows is None:
        return trace_frame(scene, everything, shadow, soup, soft=settings)
    return merge_bands(
        [trace_frame(scene, everything, shadow, soup, rows=r, soft=settings) for r in rows]
    )


def _assert_same_soft_records(expected, actual):
    records = [
        (e, a) for e, a in zip(expected.lights, actual.lights) if isinstance(e, SoftLightVisibility)
    ]
    assert records
    for e, a in records:
        for name in RECORD_ARRAYS:
            np.testing.assert_array_equal(getattr(a, name), getattr(e, name), err_msg=name)
        assert (a.shadow_rays, a.area_light_samples) == (e.shadow_rays, e.area_light_samples)
        assert a.settings == e.settings


@pytest.mark.parametrize("settings", SETTINGS.values(), ids=SETTINGS.keys())
@pytest.mark.parametrize("scene", SCENES.values(), ids=SCENES.keys())
def test_kernels_match_the_numpy_oracle_bit_for_bit(scene, settings, monkeypatch):
    oracle = _trace(scene, settings, True, monkeypatch)
    kernel = _trace(scene, settings, False, monkeypatch)
    _assert_same_soft_records(oracle, kernel)
    lv = kernel.lights[0]
    if settings.uniform:
        assert set(np.unique(lv.samples[lv.receives]).tolist()) == {64}
    # The comparison covers sampling that branches: penumbra pixels, and (adaptive) pixels
    # with different sample counts.
    assert ((lv.visibility > 0) & (lv.visibility < 1)).sum() > 0
    if not settings.uniform:
        assert len(np.unique(lv.samples[lv.receives])) >= 2


def _surface(scene):
    """The scene's primary hits, as ``trace_frame`` reconstructs them."""
    soup, everything, shadow = casters_for(scene)
    origins, directions, tfar = primary_rays(scene.camera)
    hits = everything.intersect(origins, directions, tfar)
    seen = surface_points(triangle_table(soup), hits, hits.hit, directions[hits.hit])
    return soup, shadow, hits.hit, seen


@pytest.mark.parametrize("settings", SETTINGS.values(), ids=SETTINGS.keys())
def test_nothing_casting_shadows_leaves_every_light_fully_visible(settings):
    """With no shadow caster the kernels trace no Embree scene: V = 1 and s = 0 at every
    receiving pixel, and the rays, samples and sums are the oracle's."""
    soup, shadow, hit, seen = _surface(NO_CASTERS)
    assert len(shadow.triangles) == 0
    for k, light in enumerate(NO_CASTERS.lights):
        records = [
            area.trace_area_light(
                light,
                k,
                seen.points,
                seen.normals,
                seen.magnitude,
                hit,
                shadow,
                soup.origin,
                SIZE[::-1],
                settings,
                oracle=oracle,
            )
            for oracle in (True, False)
        ]
        for name in RECORD_ARRAYS:
            np.testing.assert_array_equal(getattr(records[1], name), getattr(records[0], name))
        assert records[1].shadow_rays == records[0].shadow_rays > 0
        lv = records[1]
        assert np.all(lv.visibility[lv.receives] == 1.0)
        assert np.all(lv.stderr[lv.receives] == 0.0)


def test_row_bands_give_the_oracles_whole_frame(monkeypatch):
    scene = SCENES["soft_contact"]
    oracle = _trace(scene, SoftSettings(), True, monkeypatch)
    bands = _trace(scene, SoftSettings(), False, monkeypatch, rows=((0, 7), (7, 30), (30, 48)))
    _assert_same_soft_records(oracle, bands)


@pytest.mark.parametrize("piece_samples", [16, 48, 1000])
def test_rounds_cut_into_pieces_on_threads_give_the_oracles_numbers(piece_samples, monkeypatch):
    """Rounds cut into pieces of (about) 16, 48 and 1000 samples, drawn by the sampling
    threads while two band threads do the same: the numbers of the oracle traced whole."""
    scene = SCENES["rect and sphere"]
    oracle = _trace(scene, SoftSettings(), True, monkeypatch)
    monkeypatch.setattr(frame_module, "trace_area_light", area.trace_area_light)
    monkeypatch.setattr(area_rounds, "ROUND_PIECE_SAMPLES", piece_samples)
    monkeypatch.setattr("shadowproof.reference.parallel.PARALLEL_MIN_PIXELS", 1)
    with ThreadPoolExecutor(max_workers=2) as pool:
        threaded = trace_parallel(scene, pool, 2, SoftSettings())
    _assert_same_soft_records(oracle, threaded)


def test_a_failing_piece_raises_in_the_thread_that_waits():
    calls = []
    lock = threading.Lock()

    def work(piece):
        with lock:
            calls.append(piece)
        if piece == 3:
            raise ValueError("piece 3 failed")
        return piece

    pieces = area_rounds._Pieces(list(range(8)), work)
    with ThreadPoolExecutor(max_workers=2) as pool:
        for _ in range(2):
            pool.submit(pieces.take_all)
        with pytest.raises(ValueError, match="piece 3 failed"):
            pieces.take_all_and_wait()
    assert sorted(calls) == list(range(8))  # every piece was taken, once


def test_pieces_add_up_what_every_piece_returns():
    pieces = area_rounds._Pieces(list(range(100)), lambda piece: piece * piece)
    with ThreadPoolExecutor(max_workers=3) as pool:
        for _ in range(3):
            pool.submit(pieces.take_all)
        assert pieces.take_all_and_wait() == sum(k * k for k in range(100))


# --- the kernels' arithmetic against numpy's, one operation at a time -------------------


@njit(cache=False)
def _rows(a, b, out_einsum, out_blas):
    for i in range(a.shape[0]):
        out_einsum[i] = area_kernels.einsum_dot3(
            a[i, 0], a[i, 1], a[i, 2], b[i, 0], b[i, 1], b[i, 2]
        )
        out_blas[i] = area_kernels.blas_dot3(a[i, 0], a[i, 1], a[i, 2], b[0, 0], b[0, 1], b[0, 2])


@njit(cache=False)
def _samples(keys, j, u1, u2, x, y):
    for i in range(keys.shape[0]):
        u1[i], u2[i] = area_kernels.stratified_sample(keys[i], j[i])
        r, phi = area_kernels.concentric_polar(u1[i], u2[i])
        x[i], y[i] = r * np.cos(phi), r * np.sin(phi)


def test_dot_products_round_as_numpys_einsum_and_matmul():
    """``einsum_dot3`` is ``np.einsum("ij,ij->i")`` and ``blas_dot3`` is ``a @ n`` on every
    row of 200,000 random ones (both orders differ from a plain left-to-right sum on about
    a third of them, so this pins the order, not luck). A failure here means numpy on this
    CPU sums in another order than the one the kernels reproduce (reference/area_kernels.py)
    and explains a failure of the oracle comparisons above."""
    rng = np.random.default_rng(13)
    a = rng.normal(size=(200_000, 3))
    b = rng.normal(size=(200_000, 3))
    einsum, blas = np.empty(len(a)), np.empty(len(a))
    _rows(a, b, einsum, blas)
    np.testing.assert_array_equal(einsum, np.einsum("ij,ij->i", a, b))
    np.testing.assert_array_equal(blas, a @ b[0])
    plain = (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]) + a[:, 2] * b[:, 2]
    assert np.count_nonzero(plain != einsum) > 0.1 * len(a)


def test_samples_and_the_concentric_map_match_the_numpy_functions():
    rng = np.random.default_rng(5)
    keys = area_sampling.pixel_keys(3, 1, rng.integers(0, 1 << 22, 100_000))
    j = rng.integers(0, 4096, len(keys))
    u1, u2, x, y = (np.empty(len(keys)) for _ in range(4))
    _samples(keys, j, u1, u2, x, y)
    expected_u1, expected_u2 = area_sampling.stratified_unit_square(keys, j)
    np.testing.assert_array_equal(u1, expected_u1)
    np.testing.assert_array_equal(u2, expected_u2)
    expected_x, expected_y = area_sampling._concentric_disk(u1, u2)
    np.testing.assert_array_equal(x, expected_x)
    np.testing.assert_array_equal(y, expected_y)
    # The map's centre and its diagonals, where its branches meet.
    corners = np.array([0.5, 0.25, 0.75, 0.0])
    cu1, cu2 = np.meshgrid(corners, corners)
    cx, cy = (np.empty(cu1.size) for _ in range(2))
    for k, (p, q) in enumerate(zip(cu1.ravel(), cu2.ravel())):
        r, phi = area_kernels.concentric_polar(p, q)
        cx[k], cy[k] = r * np.cos(phi), r * np.sin(phi)
    ex, ey = area_sampling._concentric_disk(cu1.ravel(), cu2.ravel())
    np.testing.assert_array_equal(cx, ex)
    np.testing.assert_array_equal(cy, ey)


@pytest.mark.parametrize("name", ["soft_contact", "rect and sphere"])
def test_uniform_error_curve_from_the_kernels_is_the_oracles(name, monkeypatch):
    """``uniform_error_curve`` (the benchmark's and the adaptive-vs-uniform test's
    brute force) from the kernels' per-sample weights and visibilities equals the numpy
    oracle's: every count, error and image, for every light of the scene."""
    scene = SCENES[name]
    frame = _trace(scene, SoftSettings(), False, monkeypatch)
    for k in range(len(scene.lights)):
        expected = area_convergence.uniform_error_curve(scene, frame, k, 256, seed=4, oracle=True)
        actual = area_convergence.uniform_error_curve(scene, frame, k, 256, seed=4)
        for field in (
            "samples_per_pixel",
            "max_stderr",
            "shadow_rays",
            "area_light_samples",
            "visibility",
            "stderr",
            "receives",
        ):
            np.testing.assert_array_equal(
                getattr(actual, field), getattr(expected, field), err_msg=field
            )
        assert actual.shadow_rays[-1] > 0


@pytest.mark.parametrize("name", ["soft_contact", "soft_contact moved by 1e6", "rect and sphere"])
def test_every_samples_packet_query_answers_as_single_ray_queries(name):
    """The kernels trace a block's 16 shadow rays as one Embree packet (rtcOccluded16);
    per sample, weight and visibility equal the numpy functions' with one any-hit query
    per ray (embreex's own loop, rtcOccluded1), 128 samples at every receiving pixel."""
    scene = SCENES[name]
    soup, shadow, hit, seen = _surface(scene)
    single_ray = EmbreexCaster(shadow.triangles)
    checked = 0
    for k, light in enumerate(scene.lights):
        receives = area_sampling.receives_area_light(light, seen.points, seen.normals, soup.origin)
        o = offset_origins(seen.points[receives], seen.normals[receives], seen.magnitude[receives])
        normals = np.ascontiguousarray(seen.normals[receives])
        keys = area_sampling.pixel_keys(0, k, np.flatnonzero(hit)[receives])
        m, n = len(o), 128
        pixel, j = np.repeat(np.arange(m), n), np.tile(np.arange(n), m)
        u1, u2 = area_sampling.stratified_unit_square(keys[pixel], j)
        d, distance, weight = area_sampling.sample_light(
            light, o[pixel], normals[pixel], soup.origin, u1, u2
        )
        live = weight > 0.0
        visible = np.zeros(len(pixel), bool)
        visible[live] = ~single_ray.occluded(
            o[pixel][live], d[live], distance[live] * (1.0 - area_sampling.LIGHT_END_SHARE)
        )
        kernel_weight, kernel_visible = np.empty(m * n), np.empty(m * n, bool)
        area_rounds._draw_round(
            area_rounds._kernel_light(light, shadow, soup.origin),
            area_sampling._Sums(m),
            np.arange(m),
            np.full(m, n),
            o,
            normals,
            keys,
            kernel_weight,
            kernel_visible,
        )
        np.testing.assert_array_equal(kernel_weight, weight)
        np.testing.assert_array_equal(kernel_visible, visible)
        assert 0 < visible[live].sum() < live.sum()  # some rays blocked, some not
        checked += int(live.sum())
    assert checked > 100_000
