"""Helpers shared by the tests: built-in scenes at test size, tracing, rendering, agreement."""

from __future__ import annotations

import dataclasses
import os
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from shadowproof import scenes
from shadowproof.harness.run.oracle import ReferenceOracle
from shadowproof.raster import registry
from shadowproof.raster.gpu_scene import GPUScene
from shadowproof.reference import Reference
from shadowproof.scenes.model import Light, unit


def with_resolution(scene, width, height):
    return dataclasses.replace(
        scene, camera=dataclasses.replace(scene.camera, resolution=(width, height))
    )


def builtin(name, width=None, height=None):
    scene = scenes.load_builtin(name)
    return with_resolution(scene, width, height) if width else scene


class EmbreexCaster:
    """embreex's own loop over the same triangles: one ``rtcIntersect1`` or
    ``rtcOccluded1`` per ray (its only queries), the single-ray oracle of the reference's
    16-ray packets (:class:`shadowproof.reference.embree.RayCaster`)."""

    def __init__(self, triangles):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self.scene, np.ascontiguousarray(triangles, np.float32))

    @staticmethod
    def _rays(origins, directions, tfar):
        return (
            np.ascontiguousarray(origins, np.float32),
            np.ascontiguousarray(directions, np.float32),
            np.ascontiguousarray(np.broadcast_to(tfar, (len(origins),)), np.float32),
        )

    def intersect(self, origins, directions, tfar) -> dict:
        """``primID`` (-1: missed), ``tfar``, ``u``, ``v`` per ray."""
        o, d, t = self._rays(origins, directions, tfar)
        return self.scene.run(o, d, dists=t, output=1)

    def occluded(self, origins, directions, tfar) -> np.ndarray:
        o, d, t = self._rays(origins, directions, tfar)
        return self.scene.run(o, d, dists=t, query="OCCLUDED") >= 0


def reference_frame(scene):
    """The reference frame traced in this process, no cache."""
    return Reference(cache=None, pool=None).frame(scene)


def render(ctx, scene, technique="shadow_map", light=0, repetitions=0, gpu_scene=None, **params):
    """Render one technique for one light; returns the TechniqueResult. Untimed unless
    ``repetitions`` is given (0: every pass once, no timer query), so that what a test
    checks of a render never depends on a timer reading."""
    cls = registry.get(technique)
    own = gpu_scene is None
    gpu_scene = gpu_scene or GPUScene(ctx, scene, oracle=ReferenceOracle(scene))
    try:
        return cls().render(ctx, gpu_scene, light, cls.resolve_params(params), repetitions)
    finally:
        if own:
            gpu_scene.release()


def agreement(frame, result, light=0):
    """Share of scored pixels (same primitive, receiving) where binarised visibility agrees."""
    lv = frame.lights[light]
    scored = frame.hit & lv.receives & (result.primitive_id == frame.primitive_id)
    return float(np.mean((result.visibility[scored] >= 0.5) == (lv.visibility[scored] == 1.0)))


LIGHT_DIRECTIONAL = 'type = "directional"\ndirection = [0.9, 0.35, -0.7]'
LIGHT_POINT = 'type = "point"\nposition = [-1.2, -0.9, 2.2]'
LIGHT_SPOT = (
    'type = "spot"\nposition = [-1.5, -1.0, 3.0]\ndirection = [0.4, 0.3, -1.0]\n'
    "cone_half_angle = 35"
)


def cube_scene_toml(
    name: str,
    *,
    description: str = "a cube on a ground slab",
    resolution=(96, 72),
    lights=(LIGHT_DIRECTIONAL,),
    ground_size: float = 20.0,
    ground_name: str = "ground",
) -> str:
    """A small scene file's text: a unit cube resting on a ground slab (the contact box)."""
    light_tables = "".join(f"[[lights]]\n{light}\n" for light in lights)
    return f'''name = "{name}"
description = "{description}"
[camera]
position = [3.2, -3.6, 2.4]
target = [0.7, 0.2, 0.2]
up = [0.0, 0.0, 1.0]
resolution = [{resolution[0]}, {resolution[1]}]
{light_tables}[[objects]]
name = "{ground_name}"
mesh = {{ primitive = "box", extents = [{ground_size}, {ground_size}, 0.2] }}
transform = {{ translate = [0.0, 0.0, -0.1] }}
[[objects]]
name = "cube"
mesh = {{ primitive = "box" }}
transform = {{ translate = [0.0, 0.0, 0.5] }}
'''


def moving_camera_cube_toml(name: str) -> str:
    """The contact cube at 64x48 with its camera moving over three frames (the report's
    animated case pages)."""
    return (
        cube_scene_toml(name, resolution=(64, 48))
        + """
[animation]
frames = 3
[[animation.camera]]
frame = 0
position = [3.2, -3.6, 2.4]
[[animation.camera]]
frame = 2
position = [3.0, -3.8, 2.4]
"""
    )


#: The two-light cube scene of the CLI tests.
SMALL_SCENE = cube_scene_toml(
    "small_box", description="test", lights=(LIGHT_DIRECTIONAL, LIGHT_POINT)
)

#: A cube on a slab lit by a directional and a spot light (the outside-renderer tests).
OUTSIDE_SCENE = cube_scene_toml(
    "outside_box",
    description="a cube on a slab; lit by a directional and a spot light",
    resolution=(128, 96),
    lights=(LIGHT_DIRECTIONAL, LIGHT_SPOT),
    ground_size=6.0,
)

#: The contact cube's lights, one of each hard kind.
CONTACT_LIGHTS = {
    "directional": Light("directional", direction=unit([0.9, 0.35, -0.7])),
    "spot": Light(
        "spot",
        position=np.array([-1.5, -1.2, 3.5]),
        direction=unit([0.5, 0.4, -1.0]),
        cone_half_angle=40.0,
    ),
    "point": Light("point", position=np.array([-1.2, -0.9, 2.2])),
}


def assert_agreement(frame, result, minimum: float, out_dir, label: str, light: int = 0) -> float:
    """``agreement(frame, result, light) >= minimum``, else write the reference, technique
    and error images into ``out_dir`` (pytest's ``tmp_path``) and fail naming their paths.

    The error image is white where the binarised visibilities agree on a scored pixel, red
    where the technique is lit and the reference shadowed, blue the other way round, black
    where the pixel is not scored (Mitsuba 3's render tests write theirs the same way).
    Returns the agreement.
    """
    from pathlib import Path

    import OpenImageIO as oiio

    share = agreement(frame, result, light)
    if share >= minimum:
        return share
    lv = frame.lights[light]
    scored = frame.hit & lv.receives & (result.primitive_id == frame.primitive_id)
    technique_lit = np.nan_to_num(result.visibility) >= 0.5
    reference_lit = lv.visibility == 1.0
    error = np.zeros(scored.shape + (3,), np.float32)
    error[scored & (technique_lit == reference_lit)] = (1.0, 1.0, 1.0)
    error[scored & technique_lit & ~reference_lit] = (1.0, 0.0, 0.0)
    error[scored & ~technique_lit & reference_lit] = (0.0, 0.0, 1.0)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    images = {
        "reference": np.nan_to_num(lv.visibility).astype(np.float32),
        "technique": np.clip(np.nan_to_num(result.visibility), 0, 1).astype(np.float32),
        "error": error,
    }
    paths = []
    for kind, image in images.items():
        path = out_dir / f"{label}-{kind}.png"
        if not oiio.ImageBuf(np.ascontiguousarray(image)).write(str(path), oiio.UINT8):
            raise OSError(f"cannot write {path}")
        paths.append(str(path))
    print("failing image test wrote:", *paths, sep="\n  ")
    raise AssertionError(
        f"{label}: agreement {share:.5f} below {minimum}; images: " + ", ".join(paths)
    )


def as_in_a_terminal() -> None:
    """The child's Ctrl-C as in a terminal's foreground job: a test run started in the
    background of a non-interactive shell (``cmd &``, nohup, some CI runners) inherits
    SIGINT ignored, and a Python started so keeps ignoring it, as POSIX job control
    intends; the Ctrl-C tests would then test nothing but that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def session_processes(sid: int) -> list[int]:
    """Processes of session ``sid`` still alive (zombies not counted: a container's init
    may never reap an orphan)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[3]) == sid:  # state, ..., session
            pids.append(int(entry.name))
    return pids


#: The repository's root, whose README.md and docs/ the docs tests read.
REPOSITORY = Path(__file__).resolve().parents[1]
#: The console script of the interpreter running the tests (the project's venv).
CONSOLE_SCRIPT = Path(sys.executable).with_name("shadowproof")


def docs_block(page: str, marker: str, fence: str) -> str:
    """The fenced block (```` ```sh ````, ```` ```toml ````; ``""`` for a plain one) right
    after ``marker`` in ``page`` (a path from the repository's root)."""
    rest = (REPOSITORY / page).read_text().split(marker, 1)[1]
    match = re.search(rf"```{fence}\n(.*?)```", rest, re.S)
    assert match, f"{page}: no ```{fence} block after {marker}"
    return match.group(1)


def docs_block_starting(page: str, first_line: str) -> str:
    """The fenced block (```` ```python ````, ```` ```toml ````, ```` ```sh ````) of ``page``
    whose first line is ``first_line``: a file the page has the user save."""
    text = (REPOSITORY / page).read_text()
    blocks = re.findall(r"```(?:python|toml|sh)\n(.*?)```", text, re.S)
    (block,) = [b for b in blocks if b.startswith(first_line)]
    return block


def run_docs_commands(block: str, cwd: Path, timeout: float = 900) -> list:
    """Run each ``shadowproof`` line of ``block`` in ``cwd`` as a user types it (the
    console script), and check its exit code: 1 where its comment says ``exit 1``, else 0.
    Returns the completed processes."""
    done = []
    for line in block.splitlines():
        command, _, comment = line.partition("#")
        if not command.strip().startswith("shadowproof"):
            continue
        proc = subprocess.run(
            [str(CONSOLE_SCRIPT), *shlex.split(command)[1:]],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        expected = 1 if "exit 1" in comment else 0
        assert proc.returncode == expected, (line, proc.stdout[-2000:], proc.stderr[-2000:])
        done.append(proc)
    return done


def page_shell_lines(page: str, fences=("sh", "bash")) -> list[tuple[int, str]]:
    """Every line a user types from the shell blocks (```` ```sh ````, ```` ```bash ````:
    ``fences``) of ``page``, in order, as (line number, line): comments and blank lines
    left out, a line continued with ``\\`` joined to the next."""
    lines, found, in_shell = (REPOSITORY / page).read_text().splitlines(), [], False
    k = 0
    while k < len(lines):
        line, number = lines[k], k + 1
        k += 1
        if line.startswith("```"):
            in_shell = line.strip()[3:] in fences
            continue
        if not in_shell or not line.strip() or line.lstrip().startswith("#"):
            continue
        command = line.strip()
        while command.endswith("\\") and k < len(lines):
            command, k = command[:-1].rstrip() + " " + lines[k].strip(), k + 1
        found.append((number, command))
    return found


def run_page(page: str, cwd: Path, not_run: dict[str, str], before=None, timeout: float = 900):
    """Run the shell lines of ``page`` top to bottom in ``cwd``, through bash, as a user
    types them from a checkout (``python`` and ``shadowproof`` are the test's interpreter
    and console script; ``examples/`` is the repository's), and check each exit code: 1
    where the line's comment says ``exit 1``, else 0.

    A line that starts with a key of ``not_run`` is left out (the value says why); a line
    that starts with a key of ``before`` (a callable taking ``cwd``) has it called first,
    for what the page's prose has the user do there; what it returns (a dict, or None) is
    set in the environment of the lines after it. Every key must match a line, so a
    renamed line cannot quietly go unrun. Returns [(line, completed process)], in order."""
    before = before or {}
    env = {**os.environ, "PATH": f"{CONSOLE_SCRIPT.parent}{os.pathsep}{os.environ['PATH']}"}
    if not (cwd / "examples").exists():
        (cwd / "examples").symlink_to(REPOSITORY / "examples")
    shell_lines = page_shell_lines(page)
    for start in [*not_run, *before]:
        assert any(line.startswith(start) for _, line in shell_lines), f"{page}: no line {start!r}"
    done = []
    for number, line in shell_lines:
        if any(line.startswith(start) for start in not_run):
            continue
        for start, step in before.items():
            if line.startswith(start):
                env.update(step(cwd) or {})
        proc = subprocess.run(
            ["bash", "-c", line], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
        )
        expected = 1 if "exit 1" in line.partition("  #")[2] else 0
        where = f"{page}:{number}: {line}"
        assert proc.returncode == expected, (where, proc.stdout[-2000:], proc.stderr[-2000:])
        done.append((line, proc))
    return done
