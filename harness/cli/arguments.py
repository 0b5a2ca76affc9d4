"""Arguments and helpers several verbs share."""

from __future__ import annotations

import argparse
import math
import os
from importlib import metadata
from pathlib import Path

from shadowproof.harness.command import ENTRY_POINT_GROUP
from shadowproof.scenes import limits


def vec3(text: str) -> tuple[float, float, float]:
    """argparse type: ``X,Y,Z`` -> three finite floats."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z (three finite numbers)")
    if max(map(abs, values)) > limits.MAX_COORDINATE:
        raise argparse.ArgumentTypeError(
            f"{text!r}: each of X,Y,Z must be within "
            f"[-{limits.MAX_COORDINATE:g}, "
            f"{limits.MAX_COORDINATE:g}] scene units"
        )
    return values


#: Most processes --jobs starts: one per CPU. Each holds its own GL context and a copy of
#: the scene and reference frame, so more processes than CPUs only cost memory.
MAX_JOBS = os.cpu_count() or 1


#: Most timed repetitions per case: the median of 1000 GPU timer readings is stable far
#: below the timer's resolution, and a larger count only multiplies the run time.
MAX_REPETITIONS = 1000


def int_at_most(most: int, why: str):
    """argparse type: an integer no larger than ``most`` (lower bounds are checked later)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value > most:
            raise argparse.ArgumentTypeError(f"{value} is more than {most}, {why}")
        return value

    return parse


def scale_factor(text: str) -> float:
    """argparse type: --scale, a factor within [MIN_SCALE_FACTOR, MAX_SCALE_FACTOR]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if (
        math.isfinite(value)
        and value > 0
        and not (limits.MIN_SCALE_FACTOR <= value <= limits.MAX_SCALE_FACTOR)
    ):
        raise argparse.ArgumentTypeError(
            f"{text}: the scale must be within "
            f"[{limits.MIN_SCALE_FACTOR:g}, "
            f"{limits.MAX_SCALE_FACTOR:g}]"
        )
    return value


def add_scene_arguments(parser, transforms: bool = False) -> None:
    """Flags about reading scenes; ``transforms`` adds --translate and --scale."""
    parser.add_argument(
        "--allow-outside-paths",
        action="store_true",
        help="let scene files name meshes outside their own folder",
    )
    if transforms:
        parser.add_argument(
            "--translate",
            type=vec3,
            default=(0.0, 0.0, 0.0),
            metavar="X,Y,Z",
            help="move every scene (camera and lights too) "
            "by this offset: a stability test (default: 0,0,0)",
        )
        parser.add_argument(
            "--scale",
            type=scale_factor,
            default=1.0,
            help="scale every scene uniformly about the origin (default: 1)",
        )


def run_report_verb(folder: Path) -> None:
    """Write the report of a run folder (or the page of a ``scale`` or ``bias`` folder)
    with the ``report`` verb, found through its entry point as the CLI finds it (the
    harness never imports reports): its own parser reads ``FOLDER`` as a user's command
    line would, then the verb runs and prints what it wrote. Nothing happens where no
    ``report`` verb is installed."""
    for entry in metadata.entry_points(group=ENTRY_POINT_GROUP):
        command = entry.load()
        if getattr(command, "name", None) == "report":
            parser = argparse.ArgumentParser(prog=f"shadowproof {command.name}")
            command.add_arguments(parser)
            command().run(parser.parse_args([str(folder)]))
            return
