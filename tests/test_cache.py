"""The reference cache: an entry is used only for its own key and layout, anything else at an
entry's path is ``corrupt`` (traced again, rewritten), and a cache that cannot be written
warns once and lets the run go on (issue 12, items 2 and 11)."""

from __future__ import annotations

import dataclasses
import errno
import json
import logging
import os
import shutil
import stat
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from helpers import SMALL_SCENE, builtin

from shadowproof.harness import cli
from shadowproof.reference import Reference, ReferenceCache, cache
from shadowproof.scenes.errors import UserError

SIZE = (48, 36)
#: Seconds a load may take before it counts as hung (a traced 48x36 frame takes far less).
HANG_TIMEOUT_S = 120.0


def _assert_same_frame(a, b):
    np.testing.assert_array_equal(a.primitive_id, b.primitive_id)
    np.testing.assert_array_equal(a.position, b.position)
    for la, lb in zip(a.lights, b.lights):
        np.testing.assert_array_equal(la.visibility, lb.visibility)
        np.testing.assert_array_equal(la.receives, lb.receives)


def _entry(path):
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k != "meta"}
        meta = json.loads(str(data["meta"]))
    return arrays, meta


def _write_entry(path, arrays, meta):
    with open(path, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)


def _leftovers(folder):
    return sorted(p.name for p in folder.rglob(f"{cache.TEMPORARY_PREFIX}*"))


@pytest.fixture
def stored(tmp_path):
    """contact_box traced and stored; returns (scene, traced frame, cache, entry path)."""
    scene = builtin("contact_box", *SIZE)
    store = ReferenceCache(tmp_path)
    frame = Reference(store).frame(scene)
    assert frame.cache["status"] == "miss"
    return scene, frame, store, store.path(frame.cache["key"])


def test_an_entry_round_trips_and_carries_its_key_and_shapes(stored):
    scene, frame, store, path = stored
    arrays, meta = _entry(path)
    assert meta["key"] == frame.cache["key"]
    assert meta["shapes"]["primitive_id"] == ["int32", [SIZE[1], SIZE[0]]]
    assert meta["shapes"]["light0_visibility"] == ["float32", [SIZE[1], SIZE[0]]]
    again = Reference(store).frame(scene)
    assert again.cache["status"] == "hit"
    _assert_same_frame(frame, again)


def test_another_scenes_entry_under_this_key_is_corrupt(tmp_path):
    """Swapping two scenes' valid entries must not score one against the other's truth."""
    store = ReferenceCache(tmp_path)
    a_scene, b_scene = builtin("contact_box", *SIZE), builtin("fence", *SIZE)
    a, b = Reference(store).frame(a_scene), Reference(store).frame(b_scene)
    a_path, b_path = store.path(a.cache["key"]), store.path(b.cache["key"])
    a_bytes, b_bytes = a_path.read_bytes(), b_path.read_bytes()
    a_path.write_bytes(b_bytes)
    b_path.write_bytes(a_bytes)
    for scene, traced in ((a_scene, a), (b_scene, b)):
        again = Reference(store).frame(scene)
        assert again.cache["status"] == "corrupt"
        _assert_same_frame(traced, again)
        assert _entry(store.path(traced.cache["key"]))[1]["key"] == traced.cache["key"]
        assert Reference(store).frame(scene).cache["status"] == "hit"  # rewritten


def test_an_entry_of_another_resolution_is_corrupt(stored):
    scene, frame, store, path = stored
    arrays, meta = _entry(path)
    half = {k: v[::2] for k, v in arrays.items()}  # a consistent, smaller frame
    meta.update(
        shapes=cache._shapes(half),
        digest=cache._digest(half),
        primary_rays=half["primitive_id"].size,
    )
    _write_entry(path, half, meta)
    assert Reference(store).frame(scene).cache["status"] == "corrupt"


@pytest.mark.parametrize("promise", ["kept", "updated"])
def test_wrong_shapes_with_a_recomputed_digest_are_corrupt(stored, promise):
    """One array cut short, the digest recomputed; with the stored shapes kept (they no
    longer match) or updated to match (they no longer make a frame)."""
    scene, frame, store, path = stored
    arrays, meta = _entry(path)
    arrays["light0_visibility"] = arrays["light0_visibility"][:-1]
    meta["digest"] = cache._digest(arrays)
    if promise == "updated":
        meta["shapes"] = cache._shapes(arrays)
    _write_entry(path, arrays, meta)
    again = Reference(store).frame(scene)
    assert again.cache["status"] == "corrupt"
    _assert_same_frame(frame, again)
    assert Reference(store).frame(scene).cache["status"] == "hit"


@pytest.mark.parametrize("meta", [[1, 2, 3], "a string", 42, None])
def test_meta_that_is_not_a_json_object_is_corrupt(stored, meta):
    scene, frame, store, path = stored
    arrays, _ = _entry(path)
    _write_entry(path, arrays, meta)
    again = Reference(store).frame(scene)
    assert again.cache["status"] == "corrupt"
    _assert_same_frame(frame, again)


@pytest.mark.parametrize(
    "field, value",
    [
        ("lights", "hard"),
        ("lights", [None, "bogus"]),
        ("shadow_rays", {"0": 1}),
        ("primary_rays", 7),
        ("mirror", 5),
    ],
)
def test_meta_with_wrong_types_is_corrupt(stored, field, value):
    scene, frame, store, path = stored
    arrays, meta = _entry(path)
    meta[field] = value
    _write_entry(path, arrays, meta)
    assert Reference(store).frame(scene).cache["status"] == "corrupt"


def _frame_within(reference, scene, timeout_s):
    """``reference.frame(scene)`` in a thread; fails the test if it does not return in time."""
    result = {}
    worker = threading.Thread(
        target=lambda: result.update(frame=reference.frame(scene)), daemon=True
    )
    worker.start()
    worker.join(timeout_s)
    assert not worker.is_alive(), f"the reference did not return within {timeout_s} s"
    return result["frame"]


def test_a_fifo_at_the_entry_path_is_corrupt_and_does_not_hang(tmp_path):
    scene = builtin("contact_box", *SIZE)
    store = ReferenceCache(tmp_path)
    path = store.path(Reference(store).frame(scene).cache["key"])
    path.unlink()
    os.mkfifo(path)
    frame = _frame_within(Reference(store), scene, HANG_TIMEOUT_S)
    assert frame.cache["status"] == "corrupt"
    assert stat.S_ISREG(os.lstat(path).st_mode)  # replaced by a real entry
    assert Reference(store).frame(scene).cache["status"] == "hit"


def test_a_symlink_at_the_entry_path_is_corrupt_even_to_a_valid_entry(stored, tmp_path):
    scene, frame, store, path = stored
    elsewhere = tmp_path / "elsewhere.npz"
    shutil.move(path, elsewhere)
    path.symlink_to(elsewhere)
    assert Reference(store).frame(scene).cache["status"] == "corrupt"
    assert not path.is_symlink() and path.is_file()
    assert elsewhere.is_file()  # the link was replaced, its target left alone
    assert Reference(store).frame(scene).cache["status"] == "hit"


def test_a_folder_at_the_entry_path_is_corrupt_and_the_run_goes_on(stored, caplog):
    scene, frame, store, path = stored
    path.unlink()
    path.mkdir()
    with caplog.at_level(logging.WARNING, logger=cache.__name__):
        again = Reference(store).frame(scene)
    assert again.cache["status"] == "corrupt"
    _assert_same_frame(frame, again)
    (record,) = caplog.records
    assert str(store.directory) in record.getMessage() and str(path) in record.getMessage()
    assert path.is_dir() and _leftovers(store.directory) == []


def _no_space(fh, meta, arrays):
    """A write that runs out of disk half-way: some bytes land, then ENOSPC."""
    fh.write(b"PK\x03\x04 half an entry")
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_full_disk_warns_once_naming_the_folder_and_the_run_goes_on(
    tmp_path, monkeypatch, caplog
):
    monkeypatch.setattr(cache, "_write_npz", _no_space)
    store = ReferenceCache(tmp_path)
    scenes = [builtin("contact_box", *SIZE), builtin("fence", *SIZE)]
    with caplog.at_level(logging.WARNING, logger=cache.__name__):
        frames = [Reference(store).frame(s) for s in scenes]
        frames.append(Reference(ReferenceCache(tmp_path)).frame(scenes[0]))  # same folder
    for scene, frame in zip(scenes + scenes[:1], frames):
        assert frame.cache["status"] == "miss"
        _assert_same_frame(frame, Reference(cache=None).frame(scene))
    (record,) = caplog.records  # once per folder, not once per entry
    message = record.getMessage()
    assert record.levelno == logging.WARNING
    assert str(store.directory) in message
    assert str(store.path(frames[0].cache["key"])) in message  # the file it could not write
    assert "No space left on device" in message
    assert _leftovers(tmp_path) == []
    assert list(store.directory.glob("*.npz")) == []


def test_a_cache_folder_that_cannot_be_created_warns_and_the_run_goes_on(tmp_path, caplog):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the cache folder would be")
    store = ReferenceCache(blocker)
    scene = builtin("contact_box", *SIZE)
    with caplog.at_level(logging.WARNING, logger=cache.__name__):
        frame = Reference(store).frame(scene)
    assert frame.cache["status"] == "miss" and frame.lights[0].visibility.shape == SIZE[::-1]
    (record,) = caplog.records
    assert str(store.directory) in record.getMessage()
    assert blocker.read_text() == "a file where the cache folder would be"


def test_an_interrupted_store_leaves_no_temporary_file(stored, monkeypatch):
    scene, frame, store, path = stored
    path.unlink()

    def interrupted(fh, meta, arrays):
        fh.write(b"partial")
        raise KeyboardInterrupt("interrupted while writing")

    monkeypatch.setattr(cache, "_write_npz", interrupted)
    with pytest.raises(KeyboardInterrupt, match="interrupted while writing"):
        store.store(frame.cache["key"], frame)
    assert _leftovers(store.directory) == [] and not path.exists()


def test_a_read_only_cache_never_writes(tmp_path):
    store = ReferenceCache(tmp_path, read_only=True)
    frame = Reference(store).frame(builtin("contact_box", *SIZE))
    assert frame.cache["status"] == "miss"
    assert not store.directory.exists()


#: What the user runs, with the entry write failing as on a full disk.
FULL_DISK_RUN = """
import errno, os, sys
from shadowproof.harness import cli
from shadowproof.reference import cache
def no_space(fh, meta, arrays):
    fh.write(b"half")
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
cache._write_npz = no_space
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_the_cli_shows_a_full_disk_as_one_warning_line_and_exits_0(tmp_path):
    scene = tmp_path / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    folder = tmp_path / "cache"
    out = tmp_path / "out"
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            FULL_DISK_RUN,
            "run",
            str(scene),
            "-o",
            str(out),
            "--cache-dir",
            str(folder),
            "-t",
            "shadow_map",
            "--repetitions",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if "could not write" in line]
    assert len(warnings) == 1, done.stderr
    assert warnings[0].startswith(f"warning: reference cache {folder / 'reference'}: ")
    assert "No space left on device" in warnings[0] and "Traceback" not in done.stderr
    results = json.loads((out / "results.json").read_text())
    assert results["cases"] and results["cases"][0]["metrics"]["scored_pixels"] > 0
    assert _leftovers(folder) == []


def test_the_cli_runs_with_a_cache_that_cannot_be_written(capsys, tmp_path, monkeypatch):
    """In-process: the run completes and scores the same as with a working cache."""
    scene = tmp_path / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    args = ["run", str(scene), "-t", "shadow_map", "--repetitions", "1"]
    assert cli.main(args + ["-o", str(tmp_path / "a"), "--cache-dir", str(tmp_path / "c1")]) == 0
    monkeypatch.setattr(cache, "_write_npz", _no_space)
    assert cli.main(args + ["-o", str(tmp_path / "b"), "--cache-dir", str(tmp_path / "c2")]) == 0
    capsys.readouterr()
    a, b = (json.loads((tmp_path / r / "results.json").read_text()) for r in "ab")
    assert a["cases"][0]["metrics"] == b["cases"][0]["metrics"]
    assert _leftovers(tmp_path) == []


# --- the size bound and leftovers (issue 28) ------------------------------------------------


def test_the_cache_keeps_within_its_bound_evicting_the_least_recently_used(stored, tmp_path):
    """Three whole entries in a cache bounded at two and a half: storing the third evicts
    the one used longest ago; a read counts as a use. (Three frames of one size whose
    positions differ: none shares another's primary hits, so each entry is whole.)"""
    scene, traced, _, first = stored
    size = first.stat().st_size
    store = ReferenceCache(tmp_path / "bounded", max_bytes=int(2.5 * size))
    keys = ["a" * 64, "b" * 64, "c" * 64]
    frames = [dataclasses.replace(traced, position=traced.position + k) for k in range(3)]
    for k, key in enumerate(keys[:2]):
        store.store(key, frames[k])
        os.utime(store.path(key), (1000.0 + k, 1000.0 + k))  # a used before b
    assert store.load(keys[0], (scene.camera.width, scene.camera.height))[1] == "hit"
    store.store(keys[2], frames[2])  # a was read last: b is the least recently used
    present = sorted(p.stem for p in store.directory.glob("*.npz"))
    assert present == [keys[0], keys[2]]
    assert sum(p.stat().st_size for p in store.directory.glob("*.npz")) <= 2.5 * size


def test_a_dead_processs_temporary_entry_is_removed_by_a_later_store(stored, tmp_path):
    _, frame, store, _ = stored
    old = store.directory / f"{cache.TEMPORARY_PREFIX}dead.tmp"
    new = store.directory / f"{cache.TEMPORARY_PREFIX}writing.tmp"
    for path in (old, new):
        path.write_bytes(b"half an entry")
    stale = time.time() - cache.STALE_TEMPORARY_S - 60
    os.utime(old, (stale, stale))
    store.store("d" * 64, frame)
    assert not old.exists() and new.exists()  # another process may be writing that one


@pytest.mark.parametrize("text", ["0", "-1", "lots", "inf"])
def test_a_bad_cache_bound_is_one_line(monkeypatch, text):
    monkeypatch.setenv(cache.MAX_SIZE_ENV, text)
    with pytest.raises(UserError, match="is not a positive number of gigabytes") as info:
        ReferenceCache()
    assert f"${cache.MAX_SIZE_ENV}: {text!r} is not a positive number" in str(info.value)


# --- an entry that decompresses beyond its arrays (issue 28) --------------------------------

#: The cap on a child's address space: the cache and numpy fit well within it; the bombs'
#: 4.9 GB and 2 GB arrays do not.
BOMB_MEMORY_CAP_BYTES = 2**30
#: A bomb's whole run: tracing and rendering (numba, Embree, GL) map more address space.
BOMB_RUN_MEMORY_CAP_BYTES = 2 * 2**30

BOMB_LOAD = """
import logging, resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({cap}, {cap}))
logging.basicConfig(format="%(message)s")
from shadowproof.reference import ReferenceCache
frame, status = ReferenceCache(sys.argv[1]).load(sys.argv[2], (int(sys.argv[3]), int(sys.argv[4])))
print(status, frame is None)
"""

#: (member replaced, its declared dtype and shape, what the warning says)
BOMBS = {
    "array": ("primitive_id", "<i4", (35000, 35000), "primitive_id.npy decompresses to 4900000128"),
    "meta": ("meta", "<U536870911", (), "meta.npy decompresses to 2147483772"),
    "header": ("position", "<f8", (35000, 35000, 3), "position.npy declares a float64 array of shape [35000, 35000, 3] (29400000000 bytes)"),
}  # fmt: skip


def _bomb(stored, kind: str):
    import make_cache_bomb

    scene, _, store, path = stored
    member, dtype, shape, _ = BOMBS[kind]
    arrays, meta = _entry(path)
    make_cache_bomb.write_bomb_entry(
        path, arrays, meta, member, shape, dtype, header_only=kind == "header"
    )
    assert path.stat().st_size < 6 * 2**20  # a few megabytes on disk
    return scene, store, path


@pytest.mark.parametrize("kind", sorted(BOMBS))
def test_an_entry_that_decompresses_beyond_its_arrays_is_corrupt_unread(stored, kind):
    """4.9 GB (or 2 GB) of deflated zeros in a 5 MB entry: found from the ZIP directory and
    the member's header, before anything is allocated or inflated; one warning line names
    the entry and the sizes. In a child capped at 1 GB, under a timeout."""
    scene, store, path = _bomb(stored, kind)
    done = subprocess.run(
        [sys.executable, "-c", BOMB_LOAD.format(cap=BOMB_MEMORY_CAP_BYTES)]
        + [
            str(store.directory.parent),
            path.stem,
            str(scene.camera.width),
            str(scene.camera.height),
        ],
        capture_output=True,
        text=True,
        timeout=HANG_TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["corrupt", "True"]
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"warning: reference cache {store.directory}: {path} is corrupt (")
    assert BOMBS[kind][3] in line and line.endswith("its frame is traced again")


def test_a_bomb_entry_is_traced_again_and_rewritten(stored, caplog):
    scene, store, path = _bomb(stored, "array")
    with caplog.at_level(logging.WARNING, logger=cache.__name__):
        again = Reference(store).frame(scene)
    assert again.cache["status"] == "corrupt" and len(caplog.records) == 1
    assert path.stat().st_size < 2**20  # the real entry again
    assert Reference(store).frame(scene).cache["status"] == "hit"


@pytest.mark.parametrize("member", ["light0_visibility", "normal"])
def test_a_deflated_member_of_the_right_size_is_read(stored, member):
    """Deflate itself is no fault: a member compressed to its own, right, size is a hit."""
    import make_cache_bomb

    scene, _, store, path = stored
    arrays, meta = _entry(path)
    arrays[member] = np.zeros_like(arrays[member])  # what the deflated member holds
    meta["digest"] = cache._digest(arrays)
    dtype, shape = arrays[member].dtype.str, arrays[member].shape
    make_cache_bomb.write_bomb_entry(path, arrays, meta, member, shape, dtype)
    frame, status = store.load(path.stem, (scene.camera.width, scene.camera.height))
    assert status == "hit"
    read = frame.normal if member == "normal" else frame.lights[0].visibility
    np.testing.assert_array_equal(read, arrays[member])


#: What the user runs, in a child whose address space is capped.
BOMB_RUN = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({cap}, {cap}))
from shadowproof.harness import cli
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_a_run_with_a_bomb_entry_warns_once_and_completes(tmp_path):
    """Through the CLI in a child capped at 2 GB (before: `internal failure (MemoryError)`,
    exit 4; uncapped, 4.8 GB and a minute): one warning line, the frame traced again."""
    import make_cache_bomb

    scene = tmp_path / "small_box.toml"
    scene.write_text(SMALL_SCENE)
    folder = tmp_path / "cache"
    args = ["run", str(scene), "-t", "shadow_map", "--repetitions", "1", "--cache-dir", str(folder)]
    assert cli.main(args + ["-o", str(tmp_path / "first")]) == 0
    (path,) = (folder / "reference").glob("*.npz")
    make_cache_bomb.write_bomb_entry(path, *_entry(path))
    done = subprocess.run(
        [sys.executable, "-c", BOMB_RUN.format(cap=BOMB_RUN_MEMORY_CAP_BYTES)]
        + args
        + ["-o", str(tmp_path / "second")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "decompresses to 4900000128 bytes" in warnings[0], done.stderr
    assert "Traceback" not in done.stderr
    results = json.loads((tmp_path / "second" / "results.json").read_text())
    assert results["scenes"]["small_box"]["reference_cache"] == "corrupt"


# --- a sequence's shared primary hits, stored once (issue 27) --------------------------------


@pytest.fixture
def sunset(tmp_path):
    """anim_sunset (the sun moves, the camera holds still) traced into a cache; returns
    (scene, traced frames, cache folder)."""
    scene = builtin("anim_sunset", *SIZE)
    frames = list(Reference(ReferenceCache(tmp_path)).sequence(scene))
    assert {f.cache["status"] for f in frames} == {"miss"}
    return scene, frames, tmp_path


def _primary_bytes(frame):
    return sum(getattr(frame, n).nbytes for n in ("primitive_id", "position", "normal"))


def test_a_sequence_stores_the_primary_hits_its_frames_share_once(sunset):
    """Frame 0's entry is whole; the 15 after it hold their lights only and name it. The
    cache's bytes are those of one whole frame and 15 without their primary hits, and
    every frame read back is the traced one, bit for bit."""
    scene, frames, folder = sunset
    store = ReferenceCache(folder)
    paths = [store.path(f.cache["key"]) for f in frames]
    metas = [_entry(p)[1] for p in paths]
    assert metas[0]["primary"] is None and "position" in _entry(paths[0])[0]
    first_key = frames[0].cache["key"]
    for arrays, meta in (_entry(p) for p in paths[1:]):
        assert meta["primary"]["key"] == first_key
        assert not {"primitive_id", "position", "normal"} & set(arrays)
    whole = paths[0].stat().st_size
    total = sum(p.stat().st_size for p in paths)
    assert total <= whole + 15 * (whole - _primary_bytes(frames[0]) + 4096)
    assert total < 0.35 * 16 * whole  # 29 % at 48x36 as at 320x240
    again = list(Reference(ReferenceCache(folder)).sequence(scene))
    assert {f.cache["status"] for f in again} == {"hit"}
    for a, b in zip(frames, again):
        _assert_same_frame(a, b)
        for name in ("primitive_id", "position", "normal"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes()


def test_a_frame_whose_primary_entry_is_gone_is_a_miss_and_traced_again(sunset):
    scene, frames, folder = sunset
    store = ReferenceCache(folder)
    store.path(frames[0].cache["key"]).unlink()  # evicted
    size = (scene.camera.width, scene.camera.height)
    assert ReferenceCache(folder).load(frames[3].cache["key"], size) == (None, "miss")
    again = list(Reference(ReferenceCache(folder)).sequence(scene))
    assert [f.cache["status"] for f in again] == ["miss"] + ["hit"] * 15
    for a, b in zip(frames, again):
        _assert_same_frame(a, b)


def _tampered_primary(folder, frames, primary):
    """Frame 3's entry naming ``primary`` (its digest recomputed to match)."""
    path = ReferenceCache(folder).path(frames[3].cache["key"])
    arrays, meta = _entry(path)
    meta["primary"] = primary
    digest = primary.get("digest") if isinstance(primary, dict) else None
    meta["digest"] = cache._digest(arrays, digest if isinstance(digest, str) else None)
    _write_entry(path, arrays, meta)


@pytest.mark.parametrize(
    "how", ["other hits", "outside the folder", "a dependent", "not a table", "another key"]
)
def test_a_frame_naming_primary_hits_it_cannot_have_is_corrupt(sunset, how, tmp_path):
    """The entry named holds other hits (a scene whose camera moved, stored under that
    key with its own digest), lies outside the folder, holds none itself, or the name is
    not a key and a digest: the frame is corrupt, traced again and rewritten whole."""
    scene, frames, folder = sunset
    store = ReferenceCache(folder)
    digest = _entry(store.path(frames[1].cache["key"]))[1]["primary"]["digest"]  # frame 0's
    if how == "other hits":  # frame 0's entry replaced by a consistent one of moved hits
        arrays, meta = _entry(store.path(frames[0].cache["key"]))
        arrays["position"] = arrays["position"] + 1.0
        meta["digest"] = cache._digest(arrays)
        _write_entry(store.path(frames[0].cache["key"]), arrays, meta)
    elif how == "outside the folder":
        _tampered_primary(folder, frames, {"key": "../../elsewhere", "digest": digest})
    elif how == "a dependent":
        _tampered_primary(folder, frames, {"key": frames[1].cache["key"], "digest": digest})
    elif how == "not a table":
        _tampered_primary(folder, frames, ["key", digest])
    else:  # a key whose entry holds another scene's frame
        other = Reference(ReferenceCache(tmp_path / "other")).frame(builtin("fence", *SIZE))
        src = ReferenceCache(tmp_path / "other").path(other.cache["key"])
        shutil.copyfile(src, store.path(other.cache["key"]))
        _tampered_primary(folder, frames, {"key": other.cache["key"], "digest": digest})
    size = (scene.camera.width, scene.camera.height)
    frame, status = ReferenceCache(folder).load(frames[3].cache["key"], size)
    assert (frame, status) == (None, "corrupt")
    again = Reference(ReferenceCache(folder)).frame(scene.frame(3))
    assert again.cache["status"] == "corrupt"
    _assert_same_frame(frames[3], again)
    assert Reference(ReferenceCache(folder)).frame(scene.frame(3)).cache["status"] == "hit"


def test_a_frame_stored_again_under_its_own_key_stays_whole(stored, tmp_path):
    """Storing a frame under the key of the whole entry just stored (a sequence with two
    identical frames, a retried store) must not make that entry name itself: it stays
    whole, and a fresh process reads it."""
    scene, frame, store, path = stored
    store.store(frame.cache["key"], frame)
    arrays, meta = _entry(path)
    assert meta["primary"] is None and "position" in arrays
    size = (scene.camera.width, scene.camera.height)
    assert ReferenceCache(store.directory.parent).load(frame.cache["key"], size)[1] == "hit"


def test_an_entry_stored_without_its_hits_reads_without_a_resolution(sunset):
    """``cache._read_entry`` with no resolution takes a frame's size from its arrays: an
    entry stored without its primary hits has no primitive_id to read it from."""
    _, frames, folder = sunset
    arrays, meta = cache._read_entry(ReferenceCache(folder).path(frames[2].cache["key"]))
    assert meta["primary"]["key"] == frames[0].cache["key"]
    assert arrays["light0_visibility"].shape == (SIZE[1], SIZE[0])
