"""Regenerate the pictures of ``docs/metrics.md``: one shadowproof case per error class.

Each figure is a real case run through the library (``harness.run.suite.make_plan`` and
``harness.run.runner.run``, exactly what ``shadowproof run SCENE -t SPEC`` does); its
``error_classes.png`` is copied, cropped where the class covers a small area, into
``docs/images/``. One case also gets its reference and technique visibility EXRs turned
into greyscale PNGs. The measured rates of every case are printed, for the doc to quote.

Run it from the repository root with the project's environment active::

    python docs/make_figures.py                 # writes docs/images/*.png
    python docs/make_figures.py --keep /tmp/f   # also keeps the full run directories

Reference frames come from the reference cache (``$SHADOWPROOF_CACHE``, else the user
cache directory). Rates can differ slightly between OpenGL drivers.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowproof.harness.records import images
from shadowproof.harness.run import runner
from shadowproof.harness.run.suite import make_plan

IMAGES_DIR = Path(__file__).resolve().parent / "images"

#: Greyscale levels of the visibility pictures: lit, in shadow (or facing away), no hit.
#: Shadow is a dark grey rather than black so that it stays apart from missed pixels.
GREY_LIT, GREY_SHADOW, GREY_MISS = 255, 70, 0

#: Figures larger than this are flagged: the docs keep each picture small.
MAX_FIGURE_BYTES = 60_000


@dataclass(frozen=True)
class Figure:
    """One case of the doc and how to cut its picture."""

    name: str  # output file stem in docs/images/
    scene: str
    technique: str  # a -t spec
    crop: tuple[slice, slice] | None = None  # rows, columns of the camera image
    upscale: int = 1  # nearest-neighbour enlargement of the crop
    visibility: bool = False  # also write reference and technique visibility pictures


FIGURES = (
    # No bias at all on a plane lit 8 degrees above its surface: the map's own depth
    # quantisation shadows the receiver in stripes. Nothing can shadow it, so all is acne.
    Figure("acne", "grazing_plane", "shadow_map:slope_bias=0,normal_offset=0,depth_bias=0"),
    # A constant depth bias of 1 scene unit pushes the cube's shadow away from its base.
    Figure(
        "peter_panning",
        "contact_box",
        "shadow_map:depth_bias=1.0,slope_bias=0,normal_offset=0",
        crop=(slice(120, 330), slice(200, 500)),
        upscale=2,
    ),
    # A 128-texel map: every shadow edge is off by up to one large texel.
    Figure("aliasing", "mesh_on_plane", "shadow_map:resolution=128", visibility=True),
    # Culling front faces while drawing the map drops the single-sided awning panel (it
    # faces the sun), so its whole shadow is missing.
    Figure("light_leak", "fence", "shadow_map:cull=front"),
)

#: Metrics printed for each figure (and quoted in docs/metrics.md).
QUOTED = (
    "scored_pixels",
    "agreement",
    "acne_rate",
    "peter_panning_rate",
    "light_leak_rate",
    "aliasing_rate",
    "false_shadow_rate",
    "false_lit_rate",
    "peter_panning_gap",
    "iou",
    "boundary_mean_px",
    "boundary_p95_px",
    "boundary_hausdorff_px",
)


def cut(rgb: np.ndarray, figure: Figure) -> np.ndarray:
    if figure.crop is not None:
        rgb = rgb[figure.crop]
    if figure.upscale > 1:
        rgb = np.repeat(np.repeat(rgb, figure.upscale, axis=0), figure.upscale, axis=1)
    return rgb


def to_8bit(image: np.ndarray) -> np.ndarray:
    """An image read by ``images.read_image`` (floats in [0, 1]) as uint8 RGB."""
    return np.clip(np.round(image[..., :3] * 255.0), 0, 255).astype(np.uint8)


def visibility_picture(visibility: np.ndarray) -> np.ndarray:
    """Greyscale (H, W) uint8 of a visibility image; NaN (primary ray missed) is black."""
    v = visibility[..., 0]
    grey = GREY_SHADOW + np.nan_to_num(v, nan=0.0) * (GREY_LIT - GREY_SHADOW)
    grey = np.where(np.isnan(v), GREY_MISS, grey)
    return np.clip(np.round(grey), 0, 255).astype(np.uint8)


def make_figure(figure: Figure, run_dir: Path) -> dict:
    """Run the figure's case into ``run_dir``, write its pictures, return its record."""
    results = runner.run(make_plan([figure.scene], [figure.technique]), run_dir)
    (record,) = results["cases"]
    art = record["artifacts"]
    written = [IMAGES_DIR / f"{figure.name}.png"]
    images.write_png(
        written[0], cut(to_8bit(images.read_image(run_dir / art["error_classes"])), figure)
    )
    if figure.visibility:
        for key in ("reference_visibility", "technique_visibility"):
            path = IMAGES_DIR / f"{figure.name}_{key}.png"
            grey = visibility_picture(images.read_image(run_dir / art[key]))
            images.write_png(path, cut(grey, figure))
            written.append(path)
    for path in written:
        size = path.stat().st_size
        flag = "  (over the size budget: crop it)" if size > MAX_FIGURE_BYTES else ""
        print(f"wrote {path} ({size // 1024} KB){flag}")
    return record


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--keep",
        type=Path,
        default=None,
        help="directory to keep the run directories in (default: a temporary one)",
    )
    args = parser.parse_args(argv)
    IMAGES_DIR.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="shadowproof-figures-") as scratch:
        root = args.keep or Path(scratch)
        records = {f.name: make_figure(f, root / f.name) for f in FIGURES}
    print()
    for figure in FIGURES:
        record = records[figure.name]
        footprint = record["diagnostics"].get("texel_world")
        print(
            f"{figure.name}: {figure.scene} -t {figure.technique}  "
            f"(case {record['id']}, texel {footprint})"
        )
        print("  " + json.dumps({k: record["metrics"][k] for k in QUOTED}))


if __name__ == "__main__":
    main()
