"""`shadowproof run` on animated scenes: every frame scored, the sequence recorded, the
references cached per frame, and the temporal metrics end to end."""

from __future__ import annotations

import json
import re
import shutil
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scene_texts import CONTACT_BOX_LIGHT_AND_OBJECTS, write

from shadowproof.harness import cli
from shadowproof.harness.records.results import read_results
from shadowproof.scenes import load_builtin

#: scene-format.md's contact box, small, animated over three frames.
SCENE = (
    """\
name = "tiny_anim"
[camera]
position = [4.0, -5.0, 3.0]
target = [0.0, 0.0, 0.4]
up = [0.0, 0.0, 1.0]
resolution = [48, 36]
near = 0.5
far = 100.0
"""
    + CONTACT_BOX_LIGHT_AND_OBJECTS
    + """
[animation]
frames = 3
"""
)

MOVING = (
    SCENE
    + """
[[animation.camera]]
frame = 0
position = [4.0, -5.0, 3.0]

[[animation.camera]]
frame = 2
position = [3.0, -5.5, 3.0]
"""
)

#: Camera and light keyed but never moving: every frame is the same v1 scene.
STILL = (
    SCENE
    + """
[[animation.camera]]
frame = 0
position = [4.0, -5.0, 3.0]

[[animation.lights]]
light = 0
frame = 2
direction = [-0.4, 0.6, -1.0]
"""
)


def _run(tmp_path, text, *techniques, name="run"):
    path = write(tmp_path / "tiny_anim.toml", text)
    out = tmp_path / name
    argv = [
        "run",
        str(path),
        "-o",
        str(out),
        "--repetitions",
        "1",
        "--cache-dir",
        str(tmp_path / "cache"),
    ]
    for t in techniques:
        argv += ["-t", t]
    assert cli.main(argv) == 0
    return out, read_results(out)


def test_every_frame_is_scored_and_the_sequence_recorded(tmp_path, capsys):
    out, results = _run(tmp_path, MOVING, "shadow_map:resolution=512", "csm:resolution=256")
    cases = {c["technique"]: c for c in results["cases"]}
    for case in cases.values():
        seq = case["sequence"]
        assert seq["frames"] == 3 and case["diagnostics"]["frames"] == 3
        aliasing = seq["metrics"]["aliasing_rate"]
        assert len(aliasing) == 3
        assert case["metrics"]["aliasing_rate"] == pytest.approx(np.mean(aliasing))
        assert seq["summary"]["aliasing_rate"]["max"] == pytest.approx(max(aliasing))
        assert isinstance(case["metrics"]["scored_pixels"], int)
        assert case["metrics"]["temporal_pairs"] > 0
        assert 0.0 <= case["metrics"]["flicker_rate"] <= 1.0
        assert len(case["artifacts"]["frames"]["error_classes"]) == 3
        assert (out / case["artifacts"]["flicker_heat"]).is_file()
    csm = cases["csm"]
    assert len(csm["artifacts"]["frames"]["cascade_index"]) == 3
    assert len(csm["metrics"]["cascade_error_rate"]) == 4
    assert len(csm["sequence"]["metrics"]["cascade_error_rate"]) == 3
    assert len(csm["diagnostics"]["cascade_splits"]) == 5
    json.dumps(results, allow_nan=False)  # nothing NaN in results.json


def test_frame_references_are_cached_per_frame(tmp_path, capsys):
    _run(tmp_path, MOVING, "shadow_map", name="first")
    _, results = _run(tmp_path, MOVING, "shadow_map", name="second")
    assert results["scenes"]["tiny_anim"]["reference_cache"] == "hit"
    # One entry per frame: the camera moves every frame, so three distinct scenes.
    assert len(list((tmp_path / "cache" / "reference").glob("*.npz"))) == 3


def test_a_still_sequence_never_flickers(tmp_path, capsys):
    _, results = _run(tmp_path, STILL, "shadow_map:resolution=512", "shadow_volume")
    for case in results["cases"]:
        m = case["metrics"]
        assert m["temporal_pairs"] == 2 * m["scored_pixels"]  # every pixel with itself
        assert m["flicker_rate"] == 0.0 and m["temporal_miss_rate"] == 0.0


def test_shadow_volume_does_not_flicker_on_a_moving_camera(tmp_path, capsys):
    _, results = _run(tmp_path, MOVING, "shadow_volume")
    (case,) = results["cases"]
    assert case["metrics"]["agreement"] == 1.0
    assert case["metrics"]["flicker_rate"] == 0.0
    assert case["metrics"]["temporal_miss_rate"] == 0.0


def test_moving_an_animated_scene_is_refused(tmp_path, capsys):
    path = write(tmp_path / "tiny_anim.toml", MOVING)
    code = cli.main(
        [
            "run",
            str(path),
            "-o",
            str(tmp_path / "out"),
            "--translate",
            "1,0,0",
            "--cache-dir",
            str(tmp_path / "cache"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if line.startswith("shadowproof: error: ")]
    assert code == 2 and len(errors) == 1 and "Traceback" not in "\n".join(err)
    assert f"{path}: animation: --translate and --scale move still scenes only" in errors[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["anim_flyover", "anim_sunset", "anim_dolly"])
def test_builtin_animated_scenes_load(name):
    scene = load_builtin(name)
    assert scene.frame_count >= 16 and scene.lights[0].type == "directional"
    cameras = {tuple(scene.frame(k).camera.position) for k in range(scene.frame_count)}
    directions = {tuple(scene.frame(k).lights[0].direction) for k in range(scene.frame_count)}
    # The sunset moves the light only; the fly-over and dolly move the camera only.
    assert (len(cameras), len(directions) > 1) == (
        (1, True) if name == "anim_sunset" else (scene.frame_count, False)
    )


def test_worker_processes_give_the_same_metrics(tmp_path, capsys):
    _, inline = _run(tmp_path, MOVING, "shadow_map:resolution=512", name="inline")
    path = tmp_path / "tiny_anim.toml"
    out = tmp_path / "jobs"
    assert (
        cli.main(
            [
                "run",
                str(path),
                "-o",
                str(out),
                "--repetitions",
                "1",
                "--jobs",
                "2",
                "-t",
                "shadow_map:resolution=512",
                "--cache-dir",
                str(tmp_path / "cache"),
            ]
        )
        == 0
    )
    (a,), (b,) = inline["cases"], read_results(out)["cases"]
    assert a["metrics"] == b["metrics"] and a["sequence"] == b["sequence"]


def test_a_case_shows_its_worst_frame_and_that_frames_reference(tmp_path, capsys):
    """Issue 26: an animated case's big picture and cut-outs were frame 0's wherever the
    sequence was worst. The case's own images are now of the frame with the most error
    pixels (the first of equals), its reference images that frame's too (anim_sunset: the
    sun moves, so each frame's reference visibility and shading differ), written in the
    case's folder; the scene's shared reference images stay frame 0's."""
    from shadowproof.harness.records.images import read_image
    from shadowproof.harness.records.results import lambert_shading
    from shadowproof.reference import Reference, ReferenceCache
    from shadowproof.scenes import load_scene

    text = (resources.files("shadowproof.scenes") / "builtin" / "anim_sunset.toml").read_text()
    path = write(
        tmp_path / "anim_sunset.toml",
        re.sub(r"(?m)^resolution = .*$", "resolution = [96, 72]", text),
    )
    out = tmp_path / "run"
    argv = ["run", str(path), "-o", str(out), "--repetitions", "1"]
    argv += ["--cache-dir", str(tmp_path / "cache"), "-t", "shadow_map:resolution=256|512"]
    assert cli.main([*argv, "-t", "csm:resolution=256"]) == 0
    results = read_results(out)
    scene = load_scene(path)
    reference = Reference(ReferenceCache(tmp_path / "cache"))
    frame0 = reference.frame(scene.frame(0)).lights[0].visibility.astype(np.float32)
    shown_frames = []
    for case in results["cases"]:
        counts = case["sequence"]["metrics"]["error_pixels"]
        shown = case["sequence"]["shown_frame"]
        assert shown == counts.index(max(counts))
        assert case["sequence"]["shown_because"] == "error_pixels"
        shown_frames.append(shown)
        arts = case["artifacts"]
        frames = arts["frames"]["error_classes"]
        assert (out / arts["error_classes"]).read_bytes() == (out / frames[shown]).read_bytes()
        frame, still = reference.frame(scene.frame(shown)), scene.frame(shown)
        visibility = read_image(out / arts["reference_visibility"])[..., 0]
        np.testing.assert_array_equal(visibility, frame.lights[0].visibility.astype(np.float32))
        shading = read_image(out / arts["reference_shading"])[..., 0]
        expected = lambert_shading(frame, still.lights[0]).astype(np.float32)
        np.testing.assert_array_equal(shading, expected)
        # The scene light's shared images, beside the case's folder, are frame 0's.
        shared = Path(arts["technique_visibility"]).parent.parent / "reference_visibility.exr"
        np.testing.assert_array_equal(read_image(out / shared)[..., 0], frame0)
        assert (arts["reference_visibility"] == str(shared)) == (shown == 0)
    assert any(shown_frames), "every case's worst frame is frame 0: the test shows nothing"

    # A baseline whose first case shows another frame: that case gets no baseline layer.
    base = tmp_path / "base"
    shutil.copytree(out, base)
    edited = json.loads((base / "results.json").read_text())
    other = (shown_frames[0] + 1) % 16
    edited["cases"][0]["sequence"]["shown_frame"] = other
    (base / "results.json").write_text(json.dumps(edited))
    assert cli.main(["report", str(out), "--baseline", str(base)]) == 0
    for n, shown in enumerate(shown_frames):
        page = (out / "report" / "cases" / f"{n}.html").read_text()
        assert f'data-shown-frame="{shown}">frame {shown} of 16: the frame with the most' in page
        assert f'value="{shown}" data-frame-slider' in page
        left_out = f"the baseline's case shows frame {other}, so its layer is left out"
        assert (left_out in page) == (n == 0)
        assert ('data-layer="baseline"' in page) == (n != 0)
        # Values as users write them (issue 26, item 8): parameters as typed, figures short.
        facts = page[page.index("<dt>parameters</dt>") : page.index("<dt>agreement</dt>")]
        assert "=True" not in facts and "=False" not in facts and "=0.0<" not in facts
        table = page[page.index("Counters and diagnostics") :]
        assert not re.search(r"\d\.\d{6,}", table)
    csm = (out / "report" / "cases" / "2.html").read_text()
    assert "<code>stabilize=false</code>" in csm
    assert re.search(r"<code>cascade_splits</code></td><td[^>]*>\[0\.5, [\d.]{1,6}, ", csm)


#: mirror_floor's sun turning over four frames (its mirror's reflected shadows move).
MIRROR_ANIMATION = """
[animation]
frames = 4

[[animation.lights]]
light = 0
frame = 0
direction = [0.3, 0.9, -0.8]

[[animation.lights]]
light = 0
frame = 3
direction = [0.5, 0.9, -0.6]
"""


def test_a_mirror_case_shows_the_frame_with_the_most_reflected_error_pixels(tmp_path, capsys):
    """A planar-reflection case picks its shown frame by ``reflected_error_pixels`` and
    writes that frame's reflected reference visibility in its folder, beside the others."""
    from shadowproof.harness.records.images import read_image
    from shadowproof.reference import Reference, ReferenceCache
    from shadowproof.scenes import load_scene

    text = (resources.files("shadowproof.scenes") / "builtin" / "mirror_floor.toml").read_text()
    text = re.sub(r"(?m)^resolution = .*$", "resolution = [96, 72]", text) + MIRROR_ANIMATION
    path = write(tmp_path / "mirror_anim.toml", text)
    out = tmp_path / "run"
    argv = ["run", str(path), "-o", str(out), "--repetitions", "1"]
    argv += ["-t", "planar_reflection:shadow_resolution=64"]  # coarse: its reflected shadows err
    assert cli.main([*argv, "--cache-dir", str(tmp_path / "cache")]) == 0
    (case,) = read_results(out)["cases"]
    counts = case["sequence"]["metrics"]["reflected_error_pixels"]
    shown = case["sequence"]["shown_frame"]
    assert shown == counts.index(max(counts)) and shown != 0, counts
    assert case["sequence"]["shown_because"] == "reflected_error_pixels"
    scene = load_scene(path)
    frame = Reference(ReferenceCache(tmp_path / "cache")).frame(scene.frame(shown))
    arts = case["artifacts"]
    assert Path(arts["reference_reflected_visibility"]).parent.name == f"frame_{shown:04d}"
    reflected = read_image(out / arts["reference_reflected_visibility"])
    np.testing.assert_array_equal(
        reflected.reshape(frame.mirror.light(0).visibility.shape),
        frame.mirror.light(0).visibility.astype(np.float32),
    )
    assert cli.main(["report", str(out)]) == 0
    page = (out / "report" / "cases" / "0.html").read_text()
    assert f"frame {shown} of 4: the frame with the most error pixels ({max(counts)})" in page
