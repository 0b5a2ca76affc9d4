"""The reference traced by threads over shared arrays: the same bits as one thread, and the
shadow casters kept apart from the rest when some objects cast no shadow."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import builtin, reference_frame

from shadowproof.reference import Reference, make_pool
from shadowproof.reference.parallel import PARALLEL_MIN_PIXELS, casters_for


def _assert_identical(a, b):
    assert np.array_equal(a.primitive_id, b.primitive_id)
    assert np.array_equal(a.position, b.position, equal_nan=True)
    assert np.array_equal(a.normal, b.normal, equal_nan=True)
    for la, lb in zip(a.lights, b.lights):
        for f in dataclasses.fields(la):
            x, y = getattr(la, f.name), getattr(lb, f.name)
            if isinstance(x, np.ndarray):
                assert np.array_equal(x, y, equal_nan=True), f.name
            else:
                assert x == y, f.name


@pytest.mark.parametrize("name", ["point_room", "soft_contact", "mirror_floor"])
def test_threads_trace_the_same_bits_as_one_thread(name):
    scene = builtin(name, 192, 144)
    assert 192 * 144 >= PARALLEL_MIN_PIXELS  # really split into bands
    pool = make_pool(3)  # more threads than cores: bands interleave
    try:
        threaded = Reference(cache=None, pool=pool).frame(scene)
    finally:
        pool.shutdown()
    single = reference_frame(scene)
    _assert_identical(single, threaded)
    if single.mirror is not None:
        assert np.array_equal(single.mirror.visibility, threaded.mirror.visibility, equal_nan=True)


def test_make_pool_gives_threads_and_none_for_one_worker():
    assert make_pool(1) is None
    pool = make_pool(2)
    try:
        assert pool._max_workers == 2
        assert pool.submit(lambda: 40 + 2).result() == 42  # a thread: no pickling needed
    finally:
        pool.shutdown()


def test_an_object_that_casts_no_shadow_is_seen_but_blocks_nothing():
    scene = builtin("contact_box", 96, 72)
    ground, cube = scene.objects
    silent = dataclasses.replace(
        scene, objects=(ground, dataclasses.replace(cube, casts_shadows=False))
    )
    soup, everything, shadow = casters_for(silent)
    assert shadow is not everything and len(shadow.triangles) == len(ground.faces)
    _, all_cast, same = casters_for(scene)
    assert all_cast is same  # every triangle casts: one caster, one BVH build
    lit = reference_frame(silent).lights[0]
    shadowed = reference_frame(scene).lights[0]
    on_ground = reference_frame(silent).primitive_id < len(ground.faces)
    assert (shadowed.visibility[on_ground & shadowed.receives] == 0).sum() > 100
    assert (lit.visibility[on_ground & lit.receives] == 0).sum() == 0
    assert np.array_equal(reference_frame(silent).primitive_id, reference_frame(scene).primitive_id)
