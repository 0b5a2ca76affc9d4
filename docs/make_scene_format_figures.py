"""Regenerate the pictures of ``docs/scene-format.md`` from the project's own reference.

Three pictures, each from real scene files run through the command line
(``shadowproof run SCENE.toml ... -t shadow_map --no-cache -o DIR``):

- ``scene_format_example.png``: the page's first example scene (the ```toml block after
  the first ``<!-- example: loads -->`` line), as it stands in the page.
- ``scene_format_primitives.png``: one small scene per primitive, the primitive on a floor.
- ``scene_format_lights.png``: one small scene per light type, the same box and ball.

Only the reference is shown, not the technique: each pixel's grey level is the
reference's visibility of the light (``reference_visibility.exr``) times the cosine between
the surface normal and the light, plus a little ambient light; pixels whose primary ray
missed are sky blue. Normals are estimated from ``reference_position.exr`` (the world
point each pixel's ray hit), so the shading needs nothing but the run's own files.

Run it from the repository root with the project's environment::

    .venv/bin/python docs/make_scene_format_figures.py            # writes docs/images/
    .venv/bin/python docs/make_scene_format_figures.py --keep /tmp/sf   # keeps the runs

It takes about a minute on two CPU cores (llvmpipe). It traces afresh (``--no-cache``)
and leaves the user's reference cache alone.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import OpenImageIO as oiio  # noqa: E402

from shadowproof.scenes import load_scene  # noqa: E402

DOCS = Path(__file__).resolve().parent
PAGE = DOCS / "scene-format.md"
IMAGES_DIR = DOCS / "images"
#: Figures larger than this are flagged: the docs keep each picture small.
MAX_FIGURE_BYTES = 60_000
#: Display levels: ambient light on every surface, the sky's colour (RGB in [0, 1]).
AMBIENT = 0.22
SKY = np.array([0.66, 0.76, 0.88])
#: Outlines: where the normal turns by more than this angle (cosine), or a neighbour lies
#: more than OUTLINE_STEP pixel footprints off this pixel's plane, the pixel is darkened.
OUTLINE_COSINE = float(np.cos(np.radians(25.0)))
OUTLINE_STEP = 3.0
OUTLINE_LEVEL = 0.25
#: The marker line before each complete example scene of the page.
EXAMPLE_MARK = "<!-- example: loads -->"

CAMERA = """[camera]
position = {eye}
target = {target}
up = [0.0, 0.0, 1.0]
fov_y = 40
resolution = {resolution}
near = 0.1
far = 100.0
"""
SUN = """[[lights]]
type = "directional"
direction = [-0.7, -0.25, -1.0]
"""
FLOOR = """[[objects]]
name = "floor"
mesh = { primitive = "plane", size = [12.0, 12.0] }
"""

#: (title, mesh table, transform table) of each primitive's tile.
PRIMITIVE_TILES = (
    ("box", '{ primitive = "box", extents = [0.8, 0.8, 0.8] }', "{ translate = [0.0, 0.0, 0.4] }"),
    ("sphere", '{ primitive = "sphere", radius = 0.5 }', "{ translate = [0.0, 0.0, 0.5] }"),
    (
        "uv_sphere (segments 12, rings 6)",
        '{ primitive = "uv_sphere", radius = 0.5, segments = 12, rings = 6 }',
        "{ translate = [0.0, 0.0, 0.5] }",
    ),
    (
        "cylinder",
        '{ primitive = "cylinder", radius = 0.35, height = 0.9 }',
        "{ translate = [0.0, 0.0, 0.45] }",
    ),
    ("cone (base at z = 0)", '{ primitive = "cone", radius = 0.45, height = 1.0 }', "{}"),
    (
        "capsule",
        '{ primitive = "capsule", radius = 0.3, height = 0.5 }',
        "{ translate = [0.0, 0.0, 0.55] }",
    ),
    (
        "torus (tilted 70°)",
        '{ primitive = "torus", major_radius = 0.4, minor_radius = 0.12 }',
        "{ rotate = [[1.0, 0.0, 0.0, 70.0]], translate = [0.0, 0.0, 0.55] }",
    ),
    (
        "plane (tilted 60°)",
        '{ primitive = "plane", size = [0.9, 0.9] }',
        "{ rotate = [[1.0, 0.0, 0.0, 60.0]], translate = [0.0, 0.0, 0.6] }",
    ),
)

#: (title, [[lights]] section) of each light's tile.
LIGHT_TILES = (
    ("directional", 'type = "directional"\ndirection = [-0.7, -0.25, -1.0]'),
    ("point", 'type = "point"\nposition = [0.6, -0.9, 1.6]'),
    (
        "spot (cone_half_angle = 35)",
        'type = "spot"\nposition = [1.2, -1.2, 3.0]\ndirection = [-1.2, 1.4, -3.0]\n'
        "cone_half_angle = 35",
    ),
    (
        "area, shape = rect (1.5 x 1.5)",
        'type = "area"\nshape = "rect"\nposition = [0.8, -0.8, 2.2]\nu = [1.5, 0.0, 0.0]\n'
        "v = [0.0, -1.5, 0.0]",
    ),
)
LIGHT_OBJECTS = """[[objects]]
name = "box"
mesh = { primitive = "box", extents = [0.8, 0.8, 0.8] }
transform = { rotate = [[0.0, 0.0, 1.0, 20.0]], translate = [-0.7, 0.4, 0.4] }

[[objects]]
name = "ball"
mesh = { primitive = "sphere", radius = 0.4 }
transform = { translate = [0.8, 0.1, 0.4] }
"""


def example_scene_text() -> str:
    """The first complete example scene of docs/scene-format.md."""
    match = re.search(
        re.escape(EXAMPLE_MARK) + r"\s*```toml\n(.*?)```", PAGE.read_text(), re.DOTALL
    )
    if match is None:
        raise SystemExit(f"{PAGE}: no ```toml block after {EXAMPLE_MARK!r}")
    return match.group(1)


def scene_files(folder: Path) -> dict[str, list[Path]]:
    """Write every figure's scene files into ``folder``; figure name -> its scene files."""
    figures = {"example": [], "primitives": [], "lights": []}
    path = folder / "example.toml"
    path.write_text(example_scene_text())
    figures["example"].append(path)
    for k, (title, mesh, transform) in enumerate(PRIMITIVE_TILES):
        name = f"primitive_{k}"
        text = (
            f'name = "{name}"\ndescription = "{title}"\n\n'
            + CAMERA.format(
                eye="[2.3, -3.1, 2.0]", target="[0.0, 0.0, 0.42]", resolution="[200, 150]"
            )
            + "\n"
            + SUN
            + "\n"
            + FLOOR
            + f'\n[[objects]]\nname = "shape"\nmesh = {mesh}\ntransform = {transform}\n'
        )
        path = folder / f"{name}.toml"
        path.write_text(text)
        figures["primitives"].append(path)
    for k, (title, light) in enumerate(LIGHT_TILES):
        name = f"light_{k}"
        text = (
            f'name = "{name}"\ndescription = "{title}"\n\n'
            + CAMERA.format(
                eye="[3.4, -4.6, 3.2]", target="[0.0, 0.0, 0.3]", resolution="[240, 180]"
            )
            + f"\n[[lights]]\n{light}\n\n"
            + FLOOR
            + "\n"
            + LIGHT_OBJECTS
        )
        path = folder / f"{name}.toml"
        path.write_text(text)
        figures["lights"].append(path)
    return figures


def shadowproof_command() -> str:
    """The ``shadowproof`` console script of this environment."""
    beside = Path(sys.executable).with_name("shadowproof")
    found = str(beside) if beside.exists() else shutil.which("shadowproof")
    if found is None:
        raise SystemExit("the shadowproof command is not installed in this environment")
    return found


def run(scenes: list[Path], out: Path) -> dict[str, dict]:
    """``shadowproof run`` every scene with the shadow map; scene name -> its light-0 case."""
    subprocess.run(
        [
            shadowproof_command(),
            "run",
            *map(str, scenes),
            "-t",
            "shadow_map",
            "--no-cache",
            "-o",
            str(out),
        ],
        check=True,
    )
    cases = json.loads((out / "results.json").read_text())["cases"]
    return {c["scene"]: c for c in cases if c["light"] == 0}


def read_exr(path: Path) -> np.ndarray:
    image = oiio.ImageBuf(str(path))
    if image.has_error:
        raise SystemExit(f"{path}: {image.geterror()}")
    return np.asarray(image.get_pixels(oiio.FLOAT), np.float64)


def surface_normals(position: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Unit normals (H, W, 3) from the hit points, turned towards the camera.

    Each derivative is the smaller of the forward and backward difference, so a pixel at
    an object's silhouette takes its neighbour on the same surface.
    """

    def derivative(axis: int) -> np.ndarray:
        forward = np.roll(position, -1, axis) - position
        backward = position - np.roll(position, 1, axis)
        size_f = np.nan_to_num(np.linalg.norm(forward, axis=-1), nan=np.inf)
        size_b = np.nan_to_num(np.linalg.norm(backward, axis=-1), nan=np.inf)
        return np.where((size_f <= size_b)[..., None], forward, backward)

    n = np.cross(derivative(1), derivative(0))
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    flip = np.einsum("hwc,hwc->hw", n, eye - position) < 0
    return np.where(flip[..., None], -n, n)


def outlines(position: np.ndarray, normals: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels at a crease, an occluding edge or the silhouette against the sky."""
    hit = np.isfinite(position).all(axis=-1)
    edge = np.zeros(hit.shape, bool)
    for axis in (0, 1):
        nb = [slice(None)] * 2
        here = [slice(None)] * 2
        nb[axis], here[axis] = slice(1, None), slice(None, -1)
        nb, here = tuple(nb), tuple(here)
        both = hit[here] & hit[nb]
        with np.errstate(invalid="ignore"):
            turn = np.einsum("hwc,hwc->hw", normals[here], normals[nb]) < OUTLINE_COSINE
            off_plane = np.abs(
                np.einsum("hwc,hwc->hw", normals[here], position[nb] - position[here])
            )
            step = off_plane > OUTLINE_STEP * footprint[here]
        mark = (both & (turn | step)) | (hit[here] != hit[nb])
        edge[here] |= mark & hit[here]
        edge[nb] |= mark & hit[nb]
    return edge


def picture(scene_file: Path, case: dict, out: Path) -> np.ndarray:
    """The shaded RGB picture (H, W, 3) in [0, 1] of one case's reference."""
    scene = load_scene(scene_file)
    light = scene.lights[0]
    position = read_exr(out / case["artifacts"]["reference_position"])[..., :3]
    visibility = read_exr(out / case["artifacts"]["reference_visibility"])[..., 0]
    eye = np.asarray(scene.camera.position, np.float64)
    normals = surface_normals(position, eye)
    if light.type == "directional":
        to_light = np.broadcast_to(-light.direction, position.shape)
    else:  # point, spot, area: towards the light's position (an area light's centre)
        to_light = light.position - position
        to_light = to_light / np.linalg.norm(to_light, axis=-1, keepdims=True)
    cosine = np.clip(np.einsum("hwc,hwc->hw", normals, to_light), 0.0, 1.0)
    grey = AMBIENT + (1.0 - AMBIENT) * np.nan_to_num(visibility) * np.nan_to_num(cosine)
    cam = scene.camera
    footprint = (
        np.linalg.norm(position - eye, axis=-1)
        * 2.0
        * np.tan(np.radians(cam.fov_y) / 2.0)
        / cam.height
    )
    grey = np.where(outlines(position, normals, footprint), OUTLINE_LEVEL, grey * 0.95)
    rgb = np.repeat(grey[..., None], 3, axis=-1)
    missed = ~np.isfinite(position).all(axis=-1)
    rgb[missed] = SKY
    return np.clip(rgb, 0.0, 1.0)


def save_single(path: Path, rgb: np.ndarray) -> None:
    height, width = rgb.shape[:2]
    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    fig.add_axes([0, 0, 1, 1]).imshow(rgb, interpolation="nearest")
    fig.axes[0].axis("off")
    fig.savefig(path, dpi=100, pil_kwargs={"optimize": True})
    plt.close(fig)


def save_montage(path: Path, tiles: list[np.ndarray], titles: list[str], columns: int) -> None:
    """Tiles in a grid, each with its title above it (titles in monospace)."""
    height, width = tiles[0].shape[:2]
    title_px, gap = 18, 4
    rows = -(-len(tiles) // columns)
    fig_w = columns * width + (columns - 1) * gap
    fig_h = rows * (height + title_px) + (rows - 1) * gap
    fig = plt.figure(figsize=(fig_w / 100, fig_h / 100), dpi=100)
    for k, (tile, title) in enumerate(zip(tiles, titles)):
        row, col = divmod(k, columns)
        left = col * (width + gap) / fig_w
        bottom = 1.0 - (row * (height + title_px + gap) + title_px + height) / fig_h
        ax = fig.add_axes([left, bottom, width / fig_w, height / fig_h])
        ax.imshow(tile, interpolation="nearest")
        ax.axis("off")
        fig.text(
            left + 0.5 * width / fig_w,
            bottom + (height + 3) / fig_h,
            title,
            ha="center",
            va="bottom",
            fontsize=8.5,
            family="monospace",
        )
    fig.savefig(path, dpi=100, pil_kwargs={"optimize": True})
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--keep",
        type=Path,
        default=None,
        help="folder to keep the scene files and the run in (default: a temporary one)",
    )
    args = parser.parse_args(argv)
    IMAGES_DIR.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="shadowproof-scene-figures-") as scratch:
        root = args.keep or Path(scratch)
        root.mkdir(parents=True, exist_ok=True)
        figures = scene_files(root)
        every = [p for paths in figures.values() for p in paths]
        out = root / "run"
        cases = run(every, out)

        def shaded(path: Path) -> np.ndarray:
            return picture(path, cases[load_scene(path).name], out)

        written = [
            IMAGES_DIR / "scene_format_example.png",
            IMAGES_DIR / "scene_format_primitives.png",
            IMAGES_DIR / "scene_format_lights.png",
        ]
        save_single(written[0], shaded(figures["example"][0]))
        save_montage(
            written[1],
            [shaded(p) for p in figures["primitives"]],
            [t[0] for t in PRIMITIVE_TILES],
            columns=4,
        )
        save_montage(
            written[2],
            [shaded(p) for p in figures["lights"]],
            [t[0] for t in LIGHT_TILES],
            columns=2,
        )
    for path in written:
        size = path.stat().st_size
        flag = "  (over the size budget: make it smaller)" if size > MAX_FIGURE_BYTES else ""
        print(f"wrote {path} ({size // 1024} kB){flag}")


if __name__ == "__main__":
    main()
