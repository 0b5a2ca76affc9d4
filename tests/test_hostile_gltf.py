"""Hostile glTF mesh files (issue 28): each is refused with one line naming the scene, the
glTF and its key, exit 2, before any buffer is read or any triangle built; valid files load.

Every case of tests/make_hostile_gltf.py goes through ``shadowproof export --scene`` (it
loads the scene, reading the mesh file, and traces nothing). The issue's own cases and
every case whose file is special (a FIFO, a link to /dev/zero, a 20 GB sparse file) or
whose naive read is huge (the instancing bomb, an accessor of 2^40 zeros) run in a child
process whose address space is capped (``resource.RLIMIT_AS``) and under a timeout: a
reader that waited on a FIFO or built 2^29 triangles fails the test, not the machine.
The rest run in-process.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import make_hostile_gltf as hostile
import numpy as np
import pytest

from shadowproof.harness import cli
from shadowproof.scenes import gltf_files, limits, load_scene
from shadowproof.scenes.errors import SceneError

#: The child's address-space cap: the interpreter, numpy and trimesh fit well within it;
#: the instancing bomb (13 GB of faces) and a 20 GB buffer do not.
MEMORY_CAP_BYTES = 2**30
#: Seconds a refusal may take on a loaded machine (a blocked FIFO would take forever).
TIMEOUT_S = 300
#: Cases run in a child process: the issue's own, special files, huge naive reads.
IN_A_CHILD = (
    *hostile.ISSUE_CASES,
    "buffer a symlink to /dev/zero",
    "texture a symlink to /dev/zero",
    "an accessor of 2^40 zeros (no bufferView)",
    "valid: a small buffer in a 20 GB sparse file (only byteLength read)",
)

CHILD = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({cap}, {cap}))
from shadowproof.harness import cli
sys.exit(cli.main(sys.argv[1:]))
"""


def _argv(case: hostile.GltfCase, out) -> list[str]:
    return ["export", "--scene", str(case.scene), "-o", str(out)]


def _check(case: hostile.GltfCase, code: int, out: str, err: str, out_dir) -> None:
    assert code == case.code, (case.id, err)
    if case.code == 0:
        assert err == "" and (out_dir / "hostile_gltf.gltf").is_file(), err
        return
    (line,) = err.strip().splitlines()
    where = f"{case.mesh}: {case.key}: " if case.key else f"{case.mesh}: "
    prefix = f"shadowproof: error: {case.scene}: objects[1].mesh.file: {case.mesh.name!r}: "
    assert line.startswith(prefix + where), (where, line)
    assert case.fragment in line, (case.fragment, line)
    assert "internal failure" not in err and "Traceback" not in err, err
    assert not out_dir.exists()
    for victim in case.victims:
        assert victim.read_bytes() == hostile.VICTIM_BYTES


@pytest.mark.parametrize("cid", [c for c in hostile.CASES if c not in IN_A_CHILD])
def test_hostile_gltf_in_process(tmp_path, capsys, cid):
    case = hostile.build(cid, tmp_path)
    out_dir = tmp_path / "exported"
    code = cli.main(_argv(case, out_dir))
    out, err = capsys.readouterr()
    _check(case, code, out, err, out_dir)


@pytest.mark.parametrize("cid", IN_A_CHILD)
def test_hostile_gltf_in_a_child_process(tmp_path, cid):
    """Under a 1 GB address-space cap and a timeout: never blocks, never allocates."""
    case = hostile.build(cid, tmp_path)
    out_dir = tmp_path / "exported"
    done = subprocess.run(
        [sys.executable, "-c", CHILD.format(cap=MEMORY_CAP_BYTES), *_argv(case, out_dir)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env={**os.environ, "SHADOWPROOF_CACHE": str(tmp_path / "cache")},
    )
    _check(case, done.returncode, done.stdout, done.stderr, out_dir)


def test_the_issues_cases_are_all_refused():
    assert len(hostile.ISSUE_CASES) == 5
    assert all(row[2] == 2 for row in hostile.TABLE[:5])
    assert {row[2] for row in hostile.TABLE} == {0, 2}


@pytest.mark.parametrize(
    "cid",
    ["valid: a data: URI buffer and 4 instances", "valid: a tree of nodes, a URI with %20"],
)
def test_the_count_after_instancing_is_what_trimesh_builds(tmp_path, cid):
    case = hostile.build(cid, tmp_path)
    layout = gltf_files.read_layout(case.mesh, folder=case.mesh.parent)
    mesh = gltf_files.load_mesh(layout)
    assert layout.triangles == len(mesh.faces) > 8  # instanced, not the mesh once
    assert layout.vertices == len(mesh.vertices)


def test_the_checked_path_loads_what_trimesh_loads_by_itself(tmp_path):
    """An exported built-in scene's glTF: the same vertices and faces, bit for bit, as
    ``trimesh.load`` of the file gives (the loader's path before issue 28)."""
    import trimesh
    from helpers import builtin

    from shadowproof.harness.interop.export import export_scene

    paths = export_scene(builtin("contact_box"), tmp_path / "export")
    gltf = next(p for p in paths.values() if p.suffix == ".gltf")
    layout = gltf_files.read_layout(gltf, folder=gltf.parent)
    checked = gltf_files.load_mesh(layout)
    plain = trimesh.load(gltf, force="mesh", process=False)
    np.testing.assert_array_equal(checked.vertices, plain.vertices)
    np.testing.assert_array_equal(checked.faces, plain.faces)
    assert layout.triangles == len(plain.faces)


def test_an_export_named_by_relative_paths_reads_and_one_outside_is_still_refused(
    tmp_path, monkeypatch
):
    """``examples/pyrender_score.py exported/`` (external_renderers.md): the glTF and its
    folder given relative to the working directory, as a user types them."""
    from helpers import builtin

    from shadowproof.harness.interop.export import export_scene

    export_scene(builtin("contact_box"), tmp_path / "exported")
    monkeypatch.chdir(tmp_path)
    gltf = Path("exported", "contact_box.gltf")
    layout = gltf_files.read_layout(gltf, folder=Path("exported"))
    assert layout.triangles == len(gltf_files.load_mesh(layout).faces) > 0
    (tmp_path / "inner").mkdir()
    with pytest.raises(
        gltf_files.GltfError, match=r"buffers\[0\]\.uri: .*outside the scene's folder"
    ):
        gltf_files.read_layout(gltf, folder=Path("inner"))


def test_a_buffer_outside_is_read_only_when_allowed_and_never_a_device(tmp_path):
    case = hostile.build("buffer a symlink out of the folder", tmp_path)
    (case.victims[0]).write_bytes((case.scene.parent / "mesh.bin").read_bytes())
    with pytest.raises(SceneError, match="outside the scene's folder"):
        load_scene(case.scene)
    assert load_scene(case.scene, allow_outside=True).objects[1].faces.shape == (2, 3)
    device = hostile.build("buffer a symlink to /dev/zero", tmp_path / "device")
    with pytest.raises(SceneError, match="a character device, not a regular file"):
        load_scene(device.scene, allow_outside=True)


def test_triangles_after_instancing_count_against_the_scenes_budget(tmp_path, monkeypatch):
    """Four instances of 8 triangles are 32 triangles of the scene's budget: a budget of
    31 refuses the file before a buffer is read, naming the count and the instancing."""
    case = hostile.build("valid: a data: URI buffer and 4 instances", tmp_path)
    ground = 12  # the scene's slab, a box, comes first
    scene = load_scene(case.scene)
    assert sum(len(o.faces) for o in scene.objects) == ground + 32
    monkeypatch.setattr(limits, "MAX_TRIANGLES", ground + 31)
    with pytest.raises(SceneError, match="4 node.s. instance meshes.0. .8 triangles each."):
        load_scene(case.scene)
