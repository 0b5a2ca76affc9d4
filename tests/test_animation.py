"""Animated scenes (scene-format.md 1.1): [animation] parsing, interpolation, bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scene_texts import write

from shadowproof.harness import cli
from shadowproof.scenes import SceneError, load_scene
from shadowproof.scenes.model import slerp

#: A still scene with a directional light (0), a point light (1) and a spot light (2).
BASE = """\
name = "anim"
[camera]
position = [8.0, -10.0, 4.0]
target = [0.0, 0.0, 0.5]
up = [0.0, 0.0, 1.0]
resolution = [32, 24]

[[lights]]
type = "directional"
direction = [0.0, 0.0, -1.0]

[[lights]]
type = "point"
position = [0.0, 0.0, 5.0]

[[lights]]
type = "spot"
position = [0.0, 0.0, 6.0]
direction = [0.0, 0.0, -1.0]
cone_half_angle = 30

[[lights]]
type = "area"
shape = "sphere"
position = [0.0, 0.0, 7.0]
radius = 0.5

[[objects]]
name = "ground"
mesh = { primitive = "box", extents = [20.0, 20.0, 0.2] }
"""

ANIMATION = """
[animation]
frames = 11

[[animation.camera]]
frame = 0
position = [8.0, -10.0, 4.0]
target = [0.0, 0.0, 0.5]

[[animation.camera]]
frame = 10
position = [-2.0, -10.0, 4.0]
target = [0.0, 0.0, 0.5]

[[animation.lights]]
light = 0
frame = 2
direction = [1.0, 0.0, -1.0]

[[animation.lights]]
light = 0
frame = 8
direction = [-1.0, 0.0, -1.0]

[[animation.lights]]
light = 1
frame = 4
position = [0.0, 0.0, 5.0]

[[animation.lights]]
light = 1
frame = 6
position = [2.0, 4.0, 5.0]
"""


def load(tmp_path, text):
    return load_scene(write(tmp_path / "anim.toml", text))


def test_still_scene_is_one_frame(tmp_path):
    scene = load(tmp_path, BASE)
    assert scene.animation is None and scene.frame_count == 1
    assert scene.frame(0) is scene
    with pytest.raises(IndexError, match="frame 1 of 1"):
        scene.frame(1)


def test_camera_position_interpolates_linearly(tmp_path):
    scene = load(tmp_path, BASE + ANIMATION)
    assert scene.frame_count == 11
    for k in range(11):
        frame = scene.frame(k)
        assert frame.animation is None
        np.testing.assert_allclose(frame.camera.position, [8.0 - k, -10.0, 4.0], atol=1e-12)
        np.testing.assert_array_equal(frame.camera.target, [0.0, 0.0, 0.5])
        np.testing.assert_array_equal(frame.camera.up, scene.camera.up)
        assert frame.camera.resolution == (32, 24)
    with pytest.raises(IndexError, match="frame 11 of 11"):
        scene.frame(11)


def test_direction_slerps_and_holds_before_and_after_keyframes(tmp_path):
    scene = load(tmp_path, BASE + ANIMATION)
    first = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)
    last = np.array([-1.0, 0.0, -1.0]) / np.sqrt(2.0)
    for k in (0, 1, 2):  # holds before the first keyframe (frame 2)
        np.testing.assert_array_equal(scene.frame(k).lights[0].direction, first)
    for k in (8, 9, 10):  # holds after the last one (frame 8)
        np.testing.assert_array_equal(scene.frame(k).lights[0].direction, last)
    # 90 degrees between the keys over 6 frames: 15 degrees a frame, unit length throughout.
    for k in range(2, 9):
        d = scene.frame(k).lights[0].direction
        assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-15)
        angle = np.degrees(np.arctan2(np.linalg.norm(np.cross(first, d)), first @ d))
        assert angle == pytest.approx(15.0 * (k - 2), abs=1e-9)
    # Halfway: straight down, exactly between the two keys.
    np.testing.assert_allclose(scene.frame(5).lights[0].direction, [0.0, 0.0, -1.0], atol=1e-15)


def test_point_position_lerps_between_keys_and_holds_outside(tmp_path):
    scene = load(tmp_path, BASE + ANIMATION)
    positions = [scene.frame(k).lights[1].position for k in range(11)]
    for k in range(5):  # holds before the first keyframe (frame 4)
        np.testing.assert_array_equal(positions[k], [0.0, 0.0, 5.0])
    np.testing.assert_allclose(positions[5], [1.0, 2.0, 5.0], atol=1e-15)
    for k in range(6, 11):
        np.testing.assert_array_equal(positions[k], [2.0, 4.0, 5.0])
    # Unanimated lights are the [[lights]] values in every frame.
    np.testing.assert_array_equal(scene.frame(7).lights[2].position, [0.0, 0.0, 6.0])


def test_slerp_endpoints_are_exact_and_unit():
    a = np.array([0.0, 0.6, -0.8])
    b = np.array([0.8, 0.0, -0.6])
    np.testing.assert_array_equal(slerp(a, b, 0.0), a)
    np.testing.assert_array_equal(slerp(a, b, 1.0), b)
    mid = slerp(a, b, 0.5)
    assert np.linalg.norm(mid) == pytest.approx(1.0, abs=1e-15)
    assert mid @ a == pytest.approx(mid @ b, abs=1e-15)  # equal angles to both ends
    same = slerp(a, a, 0.3)  # identical keys: the chord fallback
    np.testing.assert_allclose(same, a, atol=1e-15)


def test_each_frame_has_its_own_reference_key(tmp_path):
    scene = load(tmp_path, BASE + ANIMATION)
    hashes = {scene.frame(k).content_hash() for k in range(11)}
    assert len(hashes) == 11  # the camera moves every frame
    assert scene.frame(3).content_hash() == load(tmp_path, BASE + ANIMATION).frame(3).content_hash()


def _keys(frames=11, camera="", lights=""):
    text = f"\n[animation]\nframes = {frames}\n"
    if camera is not None:
        text += camera or ("\n[[animation.camera]]\nframe = 0\nposition = [8.0, -10.0, 4.0]\n")
    return BASE + text + lights


def _light_key(light, frame, **values):
    body = "".join(f"{k} = {v}\n" for k, v in values.items())
    return f"\n[[animation.lights]]\nlight = {light}\nframe = {frame}\n{body}"


#: (text, key path named, fragment of the message) for every bad [animation] input.
BAD_ANIMATION = [
    (_keys(frames=1), "animation.frames", "expected an integer in [2, 1000]"),
    (_keys(frames=1001), "animation.frames", "expected an integer in [2, 1000]"),
    (_keys(frames='"12"'), "animation.frames", "expected an integer"),
    (BASE + "\n[animation]\nframes = 4\nfps = 30\n", "animation.fps", "unknown key"),
    (BASE + "\n[animation]\ncamera = []\n", "animation.frames", "missing required key"),
    (BASE + "\n[animation]\nframes = 4\n", "animation", "an animation without keyframes"),
    (
        _keys(camera="\n[[animation.camera]]\nframe = 11\nposition = [1.0, 2.0, 3.0]\n"),
        "animation.camera[0].frame",
        "expected a frame in 0..10",
    ),
    (
        _keys(camera="\n[[animation.camera]]\nframe = -1\nposition = [1.0, 2.0, 3.0]\n"),
        "animation.camera[0].frame",
        "expected a frame in 0..10",
    ),
    (
        _keys(camera="\n[[animation.camera]]\nframe = 3\nposition = [1.0, 2.0, 3.0]\n"),
        "animation.camera[0].frame",
        "expected one at frame 0",
    ),
    (
        _keys(
            camera="\n[[animation.camera]]\nframe = 0\nposition = [1.0, 2.0, 3.0]\n"
            "\n[[animation.camera]]\nframe = 0\ntarget = [1.0, 2.0, 3.0]\n"
        ),
        "animation.camera[1].frame",
        "the frame of animation.camera[0] too",
    ),
    (
        _keys(camera="\n[[animation.camera]]\nframe = 0\n"),
        "animation.camera[0]",
        "expected position or target",
    ),
    (
        _keys(camera="\n[[animation.camera]]\nframe = 0\nup = [0.0, 1.0, 0.0]\n"),
        "animation.camera[0].up",
        "unknown key",
    ),
    (
        _keys(camera="\n[[animation.camera]]\nframe = 0\nposition = [1.0, 2.0]\n"),
        "animation.camera[0].position",
        "expected an array of 3 finite numbers",
    ),
    (
        _keys(
            camera="\n[[animation.camera]]\nframe = 0\n"
            "\n[[animation.camera]]\nframe = 10\nposition = [0.0, 0.0, 9.0]\n"
            "target = [0.0, 0.0, 0.5]\n"
        ),
        "animation.camera[0]",
        "expected position or target",
    ),
    (
        _keys(camera="\n[[animation.camera]]\nframe = 0\nposition = [0.0, 0.0, 4.0]\n"),
        "animation.camera",
        "parallel to camera.up",
    ),
    (
        _keys(lights=_light_key(4, 0, direction="[0.0, 0.0, -1.0]")),
        "animation.lights[0].light",
        "expected the index of a light in [[lights]], 0 to 3",
    ),
    (
        _keys(lights=_light_key(-1, 0, direction="[0.0, 0.0, -1.0]")),
        "animation.lights[0].light",
        "0 to 3",
    ),
    (
        _keys(lights=_light_key(1, 0, direction="[0.0, 0.0, -1.0]")),
        "animation.lights[0].direction",
        "light 1 is a point light; its keyframes animate position",
    ),
    (
        _keys(lights=_light_key(0, 0, position="[0.0, 0.0, 1.0]")),
        "animation.lights[0].position",
        "light 0 is a directional light",
    ),
    (
        _keys(lights=_light_key(3, 0, position="[0.0, 0.0, 1.0]")),
        "animation.lights[0].position",
        "area lights do not animate",
    ),
    (_keys(lights=_light_key(0, 0)), "animation.lights[0]", "expected direction for light 0"),
    (
        _keys(lights=_light_key(0, 12, direction="[0.0, 0.0, -1.0]")),
        "animation.lights[0].frame",
        "expected a frame in 0..10",
    ),
    (
        _keys(
            lights=_light_key(0, 3, direction="[0.0, 0.0, -1.0]")
            + _light_key(0, 3, direction="[0.0, 1.0, -1.0]")
        ),
        "animation.lights[1].frame",
        "the frame of animation.lights[0] too",
    ),
    (
        _keys(
            lights=_light_key(0, 3, direction="[0.0, 0.0, -1.0]")
            + _light_key(0, 7, direction="[0.0, 0.0, 1.0]")
        ),
        "animation.lights[1].direction",
        "opposite",
    ),
    (
        _keys(lights=_light_key(0, 3, direction="[0.0, 0.0, 0.0]")),
        "animation.lights[0].direction",
        "non-zero",
    ),
    (
        _keys(lights=_light_key(0, 3, direction="[0.0, 0.0, -1.0]", colour="[1, 1, 1]")),
        "animation.lights[0].colour",
        "unknown key",
    ),
    (
        BASE + "\n[animation]\nframes = 4\nlights = 3\n",
        "animation.lights",
        "expected an array of tables",
    ),
]


@pytest.mark.parametrize("text, key, fragment", BAD_ANIMATION)
def test_bad_animation_is_one_error_naming_the_key(tmp_path, text, key, fragment):
    path = write(tmp_path / "anim.toml", text)
    with pytest.raises(SceneError, match=re.escape(fragment)) as info:
        load_scene(path)
    assert info.value.key == key


def test_two_lights_may_key_the_same_frame(tmp_path):
    scene = load(
        tmp_path,
        _keys(
            lights=_light_key(0, 3, direction="[0.0, 1.0, -1.0]")
            + _light_key(2, 3, position="[1.0, 0.0, 6.0]")
        ),
    )
    np.testing.assert_array_equal(scene.frame(0).lights[2].position, [1.0, 0.0, 6.0])
    np.testing.assert_array_equal(scene.frame(0).lights[2].direction, [0.0, 0.0, -1.0])


@pytest.mark.parametrize("text, key, fragment", BAD_ANIMATION[:6] + BAD_ANIMATION[15:20])
def test_bad_animation_through_run_exits_2_with_one_line(capsys, tmp_path, text, key, fragment):
    path = write(tmp_path / "anim.toml", text)
    out = tmp_path / "out"
    code = cli.main(["run", str(path), "-o", str(out)])
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err
    assert re.search(re.escape(f"{path}: {key}: ") + ".*" + re.escape(fragment), lines[0])
    assert not out.exists()
