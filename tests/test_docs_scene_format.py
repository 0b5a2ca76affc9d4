"""The user's docs of the scene format and suites: their examples load, their links resolve,
they cover every key and primitive the loader accepts, and nothing points at ``../shared``.

The complete example scenes of ``docs/scene-format.md`` are the ```toml blocks right after
a line ``<!-- example: loads -->``; the example suite of ``docs/suites.md`` is the block
after ``<!-- example: suite -->``.
"""

from __future__ import annotations

import itertools
import re
import tomllib
from pathlib import Path

import pytest

from shadowproof import scenes
from shadowproof.scenes import load_scene, loader, object_transforms
from shadowproof.scenes.primitives import PRIMITIVES

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SCENE_FORMAT = DOCS / "scene-format.md"
SUITES = DOCS / "suites.md"

#: What each example scene of scene-format.md must load as: light types (with names, None
#: for none), object names and the number of frames.
EXPECTED_SCENES = {
    "my_first_scene": {
        "lights": [("directional", "sun")],
        "objects": ["floor", "box"],
        "frames": 1,
    },
    "my_sunset": {"lights": [("directional", None)], "objects": ["floor", "box"], "frames": 8},
}


def marked_blocks(path: Path, mark: str) -> list[str]:
    """The ```toml blocks that come right after a line ``<!-- example: MARK -->``."""
    pattern = re.compile(
        r"^<!-- example: " + re.escape(mark) + r" -->\n```toml\n(.*?)^```", re.MULTILINE | re.DOTALL
    )
    return pattern.findall(path.read_text(encoding="utf-8"))


def user_doc_files() -> list[Path]:
    """README.md and every text file under docs/ (pages and their scripts)."""
    files = [ROOT / "README.md"]
    files += sorted(p for p in DOCS.rglob("*") if p.is_file() and p.suffix in (".md", ".py"))
    return files


EXAMPLES = marked_blocks(SCENE_FORMAT, "loads")


def test_the_page_has_its_marked_examples():
    assert len(EXAMPLES) == len(EXPECTED_SCENES)


@pytest.mark.parametrize("text", EXAMPLES, ids=[f"example{k}" for k in range(len(EXAMPLES))])
def test_example_scene_loads(tmp_path, text):
    path = tmp_path / "example.toml"
    path.write_text(text, encoding="utf-8")
    scene = load_scene(path)
    assert scene.name in EXPECTED_SCENES, f"add {scene.name!r} to EXPECTED_SCENES"
    expected = EXPECTED_SCENES[scene.name]
    assert [(light.type, light.name) for light in scene.lights] == expected["lights"]
    assert [o.name for o in scene.objects] == expected["objects"]
    assert scene.frame_count == expected["frames"]
    assert scene.triangle_count > 0 and scene.description
    for k in range(scene.frame_count):  # every frame is a valid still scene
        frame = scene.frame(k)
        assert frame.animation is None and frame.lights[0].direction is not None


def test_first_example_is_a_plane_a_box_and_one_light(tmp_path):
    path = tmp_path / "example.toml"
    path.write_text(EXAMPLES[0], encoding="utf-8")
    scene = load_scene(path)
    assert [o.source for o in scene.objects] == ["plane", "box"]
    assert len(scene.lights) == 1 and scene.effects == ("hard_shadows",)
    assert scene.camera.resolution == (320, 240)


def test_example_suite_is_valid():
    from shadowproof.raster import registry

    (text,) = marked_blocks(SUITES, "suite")
    data = tomllib.loads(text)
    assert set(data) <= {"name", "description", "scenes", "techniques"}
    assert data["scenes"] and set(data["scenes"]) <= set(scenes.builtin_scene_names())
    configs = 0
    for entry in data["techniques"]:
        assert set(entry) <= {"name", "params"}
        technique = registry.get(entry["name"])
        params = entry.get("params", {})
        sweeps = [v if isinstance(v, list) else [v] for v in params.values()]
        for combo in itertools.product(*sweeps):
            technique.resolve_params(dict(zip(params, combo)))
            configs += 1
    assert configs == 7  # the page counts 3 x 2 + 1 configurations


@pytest.mark.parametrize("path", user_doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_user_doc_mentions_the_shared_folder(path):
    text = path.read_text(encoding="utf-8")
    assert "../shared" not in text, f"{path.name} points at ../shared, which users never have"


@pytest.mark.parametrize("page", [SCENE_FORMAT, SUITES], ids=lambda p: p.name)
def test_relative_links_and_images_resolve(page):
    text = page.read_text(encoding="utf-8")
    anchors = {heading_anchor(h) for h in re.findall(r"^#+ (.+)$", text, re.MULTILINE)}
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://", target):
            continue
        file, _, anchor = target.partition("#")
        if file:
            assert (page.parent / file).exists(), f"{page.name}: broken link {target}"
        elif anchor:
            assert anchor in anchors, f"{page.name}: no heading for #{anchor}"


def heading_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to '-'."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_every_loader_key_and_primitive_is_documented():
    text = SCENE_FORMAT.read_text(encoding="utf-8")
    keys = set(
        loader._TOP_KEYS
        + loader._CAMERA_KEYS
        + loader._OBJECT_KEYS
        + loader._MATERIAL_KEYS
        + object_transforms.TRANSFORM_KEYS
        + loader._SCORING_KEYS
        + loader._REFERENCE_KEYS
        + loader._LIGHT_COMMON_KEYS
        + loader._ANIMATION_KEYS
        + loader._CAMERA_KEYFRAME_KEYS
        + loader._LIGHT_KEYFRAME_KEYS
    )
    keys |= {k for ks in loader._LIGHT_KEYS.values() for k in ks}
    keys |= {k for ks in loader._AREA_SHAPE_KEYS.values() for k in ks}
    keys |= set(loader._LIGHT_KEYS) | set(loader._AREA_SHAPE_KEYS)
    for name, params in PRIMITIVES.items():
        keys.add(name)
        for param, spec in params.items():
            keys.add(param)
            default = spec.default
            shown = (
                f"[{', '.join(f'{x:g}' for x in default)}]"
                if isinstance(default, tuple)
                else f"{default:g}"
            )
            assert f"`{param} = {shown}`" in text, f"{name}.{param}: default {shown} not shown"
    missing = sorted(
        k
        for k in keys  # `key` or `key = value`
        if not re.search(r"`" + re.escape(k) + r"( = [^`]*)?`", text)
    )
    assert not missing, f"docs/scene-format.md does not document {missing}"
