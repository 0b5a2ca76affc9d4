"""An animated scene's frames traced in order reuse what they share (reference.sequence),
and every frame is bit-identical to tracing it alone.

Each comparison is array for array, NaN where NaN, dtype and shape included: the frame's
primitive IDs, positions and normals, and every light's visibility, receives, occluder
distance and occluder primitive, with the ray counts.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scene_texts import AREA_LIGHT, write

from shadowproof import scenes
from shadowproof.reference import Reference, SequenceTracer, make_pool
from shadowproof.reference.area import SoftLightVisibility
from shadowproof.scenes import load_scene

ANIMATED_BUILTINS = [
    name for name in scenes.builtin_scene_names() if scenes.load_builtin(name).animation is not None
]

#: A directional (0), a point (1) and a spot (2) light over a box on a ground.
SCENE = """\
name = "reuse"
[camera]
position = [6.0, -8.0, 4.0]
target = [0.0, 0.0, 0.5]
up = [0.0, 0.0, 1.0]
resolution = [48, 36]

[[lights]]
type = "directional"
direction = [-0.3, 0.4, -1.0]

[[lights]]
type = "point"
position = [1.0, 1.0, 5.0]

[[lights]]
type = "spot"
position = [0.0, 0.0, 6.0]
direction = [0.0, 0.0, -1.0]
cone_half_angle = 40

[[objects]]
name = "ground"
mesh = { primitive = "box", extents = [20.0, 20.0, 0.2] }
transform = { translate = [0.0, 0.0, -0.1] }

[[objects]]
name = "cube"
mesh = { primitive = "box" }
transform = { translate = [0.0, 0.0, 0.5] }
"""

#: Six frames, the camera still (unless TURNING or MOVING is added): light 0 moves until
#: frame 2, light 1 from frame 4 on; frame 3 equals frame 2.
ANIMATION = """
[animation]
frames = 6

[[animation.camera]]
frame = 0
position = [6.0, -8.0, 4.0]

[[animation.lights]]
light = 0
frame = 0
direction = [-0.3, 0.4, -1.0]

[[animation.lights]]
light = 0
frame = 2
direction = [0.3, 0.4, -1.0]

[[animation.lights]]
light = 1
frame = 4
position = [1.0, 1.0, 5.0]

[[animation.lights]]
light = 1
frame = 5
position = [-1.0, 2.0, 5.0]
"""

#: The camera holds its target until frame 3, then turns.
TURNING = """
[[animation.camera]]
frame = 3
target = [0.0, 0.0, 0.5]

[[animation.camera]]
frame = 5
target = [1.0, 0.5, 0.5]
"""

#: The camera moves from frame 0 to frame 5.
MOVING = """
[[animation.camera]]
frame = 5
position = [5.0, -8.0, 4.0]
"""


def assert_same_frame(reused, alone):
    """Every array and counter of two reference frames equal, bit for bit."""
    for name in ("primitive_id", "position", "normal"):
        assert_same_array(getattr(reused, name), getattr(alone, name), name)
    assert reused.primary_rays == alone.primary_rays
    assert reused.shadow_rays == alone.shadow_rays
    assert (reused.mirror is None) == (alone.mirror is None)
    assert len(reused.lights) == len(alone.lights)
    for k, (a, b) in enumerate(zip(reused.lights, alone.lights)):
        assert type(a) is type(b), f"light {k}"
        if a is None:
            continue
        for f in dataclasses.fields(a):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if isinstance(x, np.ndarray):
                assert_same_array(x, y, f"light {k} {f.name}")
            else:
                assert x == y, f"light {k} {f.name}"


def assert_same_array(a, b, label):
    assert a.dtype == b.dtype and a.shape == b.shape, label
    assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), label


@pytest.fixture(scope="module")
def pool():
    executor = make_pool(2)
    yield executor
    executor.shutdown()


@pytest.mark.parametrize("name", ANIMATED_BUILTINS)
def test_every_frame_of_a_builtin_animated_scene_equals_the_frame_traced_alone(name, pool):
    scene = scenes.load_builtin(name)
    reference = Reference(cache=None, pool=pool)
    tracer = SequenceTracer()
    reused = list(reference.sequence(scene, tracer))
    assert len(reused) == scene.frame_count
    for k, frame in enumerate(reused):
        assert_same_frame(frame, reference.frame(scene.frame(k)))
    if name == "anim_sunset":  # the camera holds: one geometry, one primary trace
        assert (tracer.work.builds, tracer.work.whole) == (1, 1)
        assert tracer.work.lights_only == scene.frame_count - 1


def test_what_each_frame_reuses_and_that_it_changes_nothing(tmp_path):
    """Traced without a pool and at a size below the bands' threshold: the reused frames
    against frames traced alone by the same single-thread path."""
    scene = load_scene(write(tmp_path / "reuse.toml", SCENE + ANIMATION + TURNING))
    reference = Reference(cache=None)
    tracer = SequenceTracer()
    reused = list(reference.sequence(scene, tracer))
    for k, frame in enumerate(reused):
        assert_same_frame(frame, reference.frame(scene.frame(k)))
    work = tracer.work
    # One geometry; frames 0, 4 and 5 traced whole (the camera turns after frame 3);
    # frames 1 and 2 trace light 0 again, frame 3 nothing.
    assert (work.builds, work.whole, work.lights_only, work.moved_lights) == (1, 3, 3, 2)
    assert reused[3].lights[0] is reused[2].lights[0]
    assert reused[1].lights[1] is reused[0].lights[1]
    assert not reused[1].position.flags.writeable  # shared with frame 0: read-only


def test_a_moving_camera_rebuilds_the_soup_and_the_frames_stay_exact(tmp_path):
    """The soup is camera-relative: a camera that moves makes every frame's soup anew."""
    scene = load_scene(write(tmp_path / "moving.toml", SCENE + ANIMATION + MOVING))
    reference = Reference(cache=None)
    tracer = SequenceTracer()
    for k, frame in enumerate(reference.sequence(scene, tracer)):
        assert_same_frame(frame, reference.frame(scene.frame(k)))
    assert (tracer.work.builds, tracer.work.whole, tracer.work.lights_only) == (6, 6, 0)


def test_area_lights_reuse_the_geometry_and_trace_each_frame_whole(tmp_path):
    text = (
        SCENE.replace('name = "reuse"', 'name = "soft_reuse"\neffects = ["soft_shadows"]')
        + AREA_LIGHT
        + "\n[reference]\nsamples = 16\n"
        + ANIMATION
    )
    scene = load_scene(write(tmp_path / "soft.toml", text))
    reference = Reference(cache=None)
    tracer = SequenceTracer()
    reused = list(reference.sequence(scene, tracer))
    assert isinstance(reused[0].lights[3], SoftLightVisibility)
    for k, frame in enumerate(reused):
        assert_same_frame(frame, reference.frame(scene.frame(k)))
    assert (tracer.work.builds, tracer.work.whole, tracer.work.lights_only) == (1, 6, 0)


def test_cached_frames_are_read_and_the_rest_traced_reusing(tmp_path, pool):
    from shadowproof.reference import ReferenceCache

    scene = scenes.load_builtin("anim_sunset")
    cache = ReferenceCache(tmp_path / "cache")
    reference = Reference(cache, pool)
    for k in (0, 5):
        reference.frame(scene.frame(k))
    tracer = SequenceTracer()
    frames = list(reference.sequence(scene, tracer))
    statuses = [f.cache["status"] for f in frames]
    assert statuses == ["hit" if k in (0, 5) else "miss" for k in range(scene.frame_count)]
    # Frame 1 traced whole; every other miss from its hits (frame 5 read, not traced).
    assert (tracer.work.whole, tracer.work.lights_only) == (1, scene.frame_count - 3)
    for k in (3, 9):
        assert_same_frame(frames[k], Reference(cache=None, pool=pool).frame(scene.frame(k)))
