"""Hostile images given to ``score`` (issue 28): each is refused with one line naming the
file and the bound, exit 2, within a time and memory bound, before anything is decoded.

Each case runs ``shadowproof score`` in a child process whose address space is capped
(``resource.RLIMIT_AS``) and under a timeout: a reader that decoded a 30000 x 30000 header,
read a 3 GB sparse file or waited on a FIFO would fail the test instead of the machine.
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
from helpers import SMALL_SCENE

#: The child's address-space cap: the interpreter, numpy, OpenImageIO and Embree fit well
#: within it; decoding 30000^2 RGBA pixels as float32 (14 GB) does not.
MEMORY_CAP_BYTES = 4 * 2**30
#: Seconds a refusal may take on a loaded machine (a blocked FIFO would take forever).
TIMEOUT_S = 300

CHILD = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({cap}, {cap}))
from shadowproof.harness import cli
sys.exit(cli.main(sys.argv[1:]))
"""


def _png_header(width: int, height: int) -> bytes:
    """A PNG whose IHDR declares ``width x height`` RGBA pixels, with one tiny IDAT."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\x00" * 64))
        + chunk(b"IEND", b"")
    )


def _score(tmp_path, image: Path) -> subprocess.CompletedProcess:
    scene = tmp_path / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    return subprocess.run(
        [
            sys.executable,
            "-c",
            CHILD.format(cap=MEMORY_CAP_BYTES),
            "score",
            "--scene",
            str(scene),
            "--visibility",
            str(image),
            "-o",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env={**os.environ, "SHADOWPROOF_CACHE": str(tmp_path / "cache")},
    )


def _refused(done, image, words):
    # libpng writes its own "libpng error: ..." line to stderr before OpenImageIO reports
    # (a C library's chatter); shadowproof's own message is one line.
    (line,) = [s for s in done.stderr.strip().splitlines() if not s.startswith("libpng ")]
    assert done.returncode == 2, done.stderr
    assert line.startswith(f"shadowproof: error: {image}: ") and words in line, line
    assert "Traceback" not in done.stderr


def test_a_huge_png_header_is_refused_before_decoding(tmp_path):
    image = tmp_path / "huge.png"
    image.write_bytes(_png_header(30000, 30000))
    done = _score(tmp_path, image)
    _refused(done, image, "")
    # Refused by its header, by our bound or by the decoder's own guard, never decoded.
    assert "30000x30000" in done.stderr or "malicious header" in done.stderr


def test_a_huge_sparse_file_is_refused_unread(tmp_path):
    image = tmp_path / "sparse.exr"
    with open(image, "wb") as fh:
        fh.truncate(3 * 2**30)
    _refused(_score(tmp_path, image), image, "bytes, more than any image")


@pytest.mark.parametrize("kind", ["fifo", "dev_zero"])
def test_a_fifo_or_a_device_is_refused_without_blocking(tmp_path, kind):
    image = tmp_path / f"{kind}.png"
    if kind == "fifo":
        os.mkfifo(image)
    else:
        image.symlink_to("/dev/zero")
    _refused(_score(tmp_path, image), image, "not a regular file")


def test_a_corrupt_image_names_the_file_and_what_to_do(tmp_path):
    image = tmp_path / "corrupt.png"
    image.write_bytes(_png_header(64, 48)[:40])  # cut inside IDAT
    done = _score(tmp_path, image)
    _refused(done, image, "cannot read image")
    assert "write it again as a PNG or an OpenEXR file" in done.stderr


def test_a_plan_too_large_for_this_machine_is_refused_before_any_work(
    tmp_path, capsys, monkeypatch
):
    """64 lights at 4096x4096 are within every single bound but need about 15 GB: refused
    (exit 2) naming the product, before anything is traced or written."""
    from helpers import LIGHT_DIRECTIONAL, cube_scene_toml

    from shadowproof.harness import cli
    from shadowproof.scenes import limits

    scene = tmp_path / "huge.toml"
    scene.write_text(
        cube_scene_toml("huge", resolution=(4096, 4096), lights=(LIGHT_DIRECTIONAL,) * 64)
    )
    out = tmp_path / "out"
    monkeypatch.setattr(limits, "physical_memory_bytes", lambda: 24 * 2**30)  # CI's machine
    assert cli.main(["run", str(scene), "-t", "shadow_map", "-o", str(out)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "camera.resolution: 4096x4096 pixels x 64 light(s) need about" in line
    assert "GB for the reference frame" in line and not out.exists()


def test_the_memory_bound_is_a_share_of_the_machine():
    from helpers import builtin

    from shadowproof.scenes import limits
    from shadowproof.scenes.errors import SceneError

    scene = builtin("contact_box")  # 640x480, one light: about 24 MB
    need = limits.frame_bytes(scene)
    limits.require_memory(scene, available=int(need / limits.MEMORY_SHARE) + 1)
    with pytest.raises(SceneError, match="need about 0.0 GB for the reference frame"):
        limits.require_memory(scene, available=need)
