"""On-disk cache of reference frames, keyed by everything that affects them.

An entry is one ``.npz`` file named by the key. Its ``meta`` carries the key it was stored
under, the name, dtype and shape of every array it holds, and a SHA-256 of those arrays.
An entry is used only when all of that holds: it is a regular file (not a FIFO, folder or
symlink, which are never opened for reading), its meta is a JSON object, its key is the
key asked for (another scene's entry copied under this name is refused), its arrays have
exactly the promised names, dtypes and shapes, those shapes are the layout of a frame at
the scene's resolution, and the digest matches. Anything else is ``corrupt``: the frame is
traced again and the entry rewritten. The sizes are checked before anything is read: the
meta first (at most :data:`MAX_META_BYTES`), then each member's size in the ZIP directory
and its ``.npy`` header against the frame's layout, so an entry that would decompress
beyond its arrays (a 5 MB entry of 4.9 GB, issue 28) is corrupt unread, with one warning.

A frame of a sequence whose primary hits (``primitive_id``, ``position``, ``normal``) are
bit for bit those of the last whole entry stored or read before it (an animated scene whose
camera holds still while its lights move) is stored without them: its meta's ``primary``
names the entry that holds them (``key``, always a whole entry) and their SHA-256 (``digest``, part of the
entry's own digest too). Loading it reads that entry (once for a whole sequence: the
cache keeps the last one's arrays) and checks both; where that entry is gone (evicted) the
frame is a ``miss``, where it holds other arrays ``corrupt``. ``anim_sunset``'s 16 frames
take 29 % of the bytes they took stored whole (19.1 MB, not 65.2).

Entries are written to a temporary file (``shadowproof-cache-*.tmp``, removed on any
failure) and renamed into place, so an interrupted run never leaves a half-written entry
behind; the temporary file of a process killed while storing is removed by a later store
once it is an hour old. The cache has a size bound (:data:`DEFAULT_MAX_BYTES`, or
``$SHADOWPROOF_CACHE_MAX_GB``): after each store the least recently used entries (by the
time they were last stored or read) are removed until it fits. The cache is an optimisation: when an entry cannot be written (a full disk, a
read-only folder) the cache logs one warning per folder, naming the folder and the file,
and the run goes on with the traced frame.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import re
import stat
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np

from shadowproof.scenes import limits
from shadowproof.scenes.files import replacing
from shadowproof.scenes.model import Scene

from .area import SoftLightVisibility, SoftSettings
from .frame import ReferenceFrame
from .hard import LightVisibility
from .mirror import MirrorReflection

#: Bump when the reference's output changes for the same scene (new offsets, new fields).
#: 2: area lights traced (soft records), soft settings in the key.
#: 3: mirror rays (planar reflections) stored with the frame.
#: 5: an entry carries its key and the dtype and shape of each array.
REFERENCE_VERSION = 5
#: Prefix of the temporary file an entry is written to before it is renamed into place.
TEMPORARY_PREFIX = "shadowproof-cache-"
#: The cache's size bound, in bytes (``$SHADOWPROOF_CACHE_MAX_GB`` overrides it): after an
#: entry is stored, the least recently used entries are removed until the cache fits. A
#: 640x480 frame of one light is about 20 MB, so the default holds hundreds of scenes.
DEFAULT_MAX_BYTES = 20 * 2**30
#: Environment variable that sets the bound, in gigabytes (a positive number).
MAX_SIZE_ENV = "SHADOWPROOF_CACHE_MAX_GB"
#: A temporary entry older than this (seconds) is a dead process's leftover: a store takes
#: seconds; a process killed while storing leaves its temporary file behind.
STALE_TEMPORARY_S = 3600

_LIGHT_FIELDS = ("visibility", "receives", "occluder_distance", "occluder_primitive")
#: A frame's primary hits: what the frames of a sequence whose camera holds still share.
_PRIMARY_FIELDS = ("primitive_id", "position", "normal")
#: A cache key: the hex SHA-256 :func:`cache_key` gives (and nothing that leaves the folder).
_KEY = re.compile(r"[0-9a-f]{64}")
_SOFT_FIELDS = ("visibility", "stderr", "samples", "receives")
#: dtype and trailing shape (after (H, W)) of every array a frame is stored as; "L" stands
#: for the number of scene lights.
_FRAME_LAYOUT = {
    "primitive_id": ("int32", ()),
    "position": ("float64", (3,)),
    "normal": ("float32", (3,)),
}
_LIGHT_LAYOUT = {
    "visibility": ("float32", ()),
    "receives": ("bool", ()),
    "occluder_distance": ("float32", ()),
    "occluder_primitive": ("int32", ()),
}
_SOFT_LAYOUT = {
    "visibility": ("float32", ()),
    "stderr": ("float32", ()),
    "samples": ("int32", ()),
    "receives": ("bool", ()),
}
_MIRROR_LAYOUT = {
    "is_mirror": ("bool", ()),
    "primitive_id": ("int32", ()),
    "position": ("float64", (3,)),
    "normal": ("float32", (3,)),
    "bounces": ("int8", ()),
    "visibility": ("float32", ("L",)),
    "receives": ("bool", ("L",)),
    "occluder_distance": ("float32", ("L",)),
}

#: Most bytes of an entry's meta as stored (a 0-d unicode array, 4 bytes a character):
#: the meta of a frame of 64 soft lights is a few kilobytes of JSON.
MAX_META_BYTES = 2**20
#: Most bytes of one ``.npy`` member's header: numpy writes 128 (a multiple of 64) and
#: refuses to parse one of more than 10000.
MAX_NPY_HEADER_BYTES = 10_000

log = logging.getLogger(__name__)
#: Cache folders a write failure has already been reported for (once per folder and process).
_warned_folders: set = set()


class CorruptEntry(ValueError):
    """A cache entry that cannot be used (see the module docstring)."""


class _PrimaryGone(LookupError):
    """The entry holding a frame's primary hits is not in the cache (evicted): the frame
    is a miss, not corrupt."""


class OversizedEntry(CorruptEntry):
    """An entry member whose declared size is not that of the array the frame's layout
    puts there (a decompression bomb, or a header promising a huge array): found from the
    ZIP directory and the ``.npy`` header, before the member is read."""


def default_max_bytes() -> int:
    """The cache's size bound: ``$SHADOWPROOF_CACHE_MAX_GB`` gigabytes, else
    :data:`DEFAULT_MAX_BYTES`."""
    text = os.environ.get(MAX_SIZE_ENV)
    if not text:
        return DEFAULT_MAX_BYTES
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        from shadowproof.scenes.errors import UserError

        raise UserError(f"${MAX_SIZE_ENV}: {text!r} is not a positive number of gigabytes")
    return int(value * 2**30)


def default_cache_dir() -> Path:
    env = os.environ.get("SHADOWPROOF_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "shadowproof"


def cache_key(scene: Scene, soft: SoftSettings | None = None) -> str:
    """The key of ``scene``'s frame; ``soft`` overrides its area-light sampling settings."""
    h = hashlib.sha256(f"reference-v{REFERENCE_VERSION}".encode())
    h.update(scene.content_hash().encode())
    if soft is not None:
        h.update(json.dumps(soft.as_dict(), sort_keys=True).encode())
    return h.hexdigest()


def _digest(arrays: dict, primary: str | None = None) -> str:
    """SHA-256 of ``arrays`` (and of the ``primary`` digest of the hits they leave out)."""
    h = hashlib.sha256()
    if primary is not None:
        h.update(f"primary {primary}".encode())
    for name in sorted(arrays):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


class ReferenceCache:
    """Reference frames stored under ``directory/reference/<key>.npz``.

    Parameters
    ----------
    directory : Path or None
        The cache root (default :func:`default_cache_dir`).
    read_only : bool
        Never write entries (case workers read what the reference pass stored).
    """

    def __init__(
        self,
        directory: Path | None = None,
        *,
        read_only: bool = False,
        max_bytes: int | None = None,
    ):
        self.directory = Path(directory or default_cache_dir()) / "reference"
        self.read_only = read_only
        self.max_bytes = max_bytes if max_bytes is not None else default_max_bytes()
        # The primary hits of the last whole entry stored or read: (its key, the arrays,
        # their digest or None until a frame that shares them needs it).
        self._primary: tuple[str, dict, str | None] | None = None

    def path(self, key: str) -> Path:
        return self.directory / f"{key}.npz"

    def load(
        self, key: str, resolution: tuple[int, int] | None = None
    ) -> tuple[ReferenceFrame | None, str]:
        """The cached frame and ``"hit"``; or ``None`` and ``"miss"`` / ``"corrupt"``.

        Parameters
        ----------
        resolution : (width, height) or None
            The scene camera's resolution; an entry of another size is corrupt.
        """
        path = self.path(key)
        try:
            mode = os.lstat(path).st_mode
        except (FileNotFoundError, NotADirectoryError):  # no entry (or no folder) there
            return None, "miss"
        except OSError:
            return None, "corrupt"
        if not stat.S_ISREG(mode):  # a FIFO would block the reader; never open one
            return None, "corrupt"
        try:
            arrays, meta = _read_entry(path, key, resolution)
            if meta.get("primary") is None:
                frame = _frame_from_entry(arrays, meta, key, resolution)
                self._primary = (key, _shared_arrays(arrays), None)
            else:
                hits = self._shared_hits(meta["primary"], resolution)
                frame = _frame_from_entry(arrays, meta, key, resolution, hits)
                with contextlib.suppress(OSError):  # used with it: evicted no sooner
                    os.utime(self.path(meta["primary"]["key"]))
            with contextlib.suppress(OSError):  # recently used: the last to be evicted
                os.utime(path)
            return frame, "hit"
        except _PrimaryGone:
            return None, "miss"
        except OversizedEntry as exc:
            log.warning(
                "warning: reference cache %s: %s is corrupt (%s); its frame is traced again",
                self.directory,
                path,
                exc,
            )
            return None, "corrupt"
        except (
            CorruptEntry,
            OSError,
            ValueError,
            KeyError,
            TypeError,
            IndexError,
            zipfile.BadZipFile,
            zlib.error,
            EOFError,
            NotImplementedError,  # a compression method zipfile lacks
            RuntimeError,  # an encrypted member
        ):
            return None, "corrupt"

    def store(self, key: str, frame: ReferenceFrame) -> None:
        """Write ``frame`` under ``key``; on a write error, warn (once per folder) and go on.

        A frame whose primary hits are bit for bit those of the last whole entry stored or
        read is stored without them, naming that entry (the module docstring)."""
        if self.read_only:
            return
        hits = {name: getattr(frame, name) for name in _PRIMARY_FIELDS}
        shared = self._sharing(key, hits)
        arrays, meta = _entry_of(key, frame, shared)
        path = self.path(key)
        try:
            with replacing(path, prefix=TEMPORARY_PREFIX) as tmp, open(tmp, "wb") as fh:
                _write_npz(fh, meta, arrays)
        except OSError as exc:
            self._warn_write_failed(path, exc)
            return
        if shared is None:
            self._primary = (key, hits, None)
        keep = {path} if shared is None else {path, self.path(shared["key"])}
        self.tidy(keep=keep)

    def _sharing(self, key: str, hits: dict) -> dict | None:
        """``{"key", "digest"}`` of the last whole entry when ``hits`` are its primary hits
        bit for bit (and it is still there), else None; never the entry ``key`` itself
        (a frame stored again under its own key stays whole)."""
        if self._primary is None or self._primary[0] == key:
            return None
        owner, theirs, _ = self._primary
        if not all(_same_bits(hits[n], theirs[n]) for n in _PRIMARY_FIELDS):
            return None
        if not self.path(owner).is_file():  # evicted, or never written (a full disk)
            return None
        return {"key": owner, "digest": self._primary_digest()}

    def _primary_digest(self) -> str:
        """The SHA-256 of the remembered entry's primary hits, computed once."""
        owner, hits, digest = self._primary
        if digest is None:
            digest = _digest(hits)
            self._primary = (owner, hits, digest)
        return digest

    def _shared_hits(self, primary, resolution) -> dict:
        """The primary hits a frame stored without them names (``primary``: its meta's
        ``{"key", "digest"}``), read from that whole entry and checked against the digest.

        Raises
        ------
        _PrimaryGone
            That entry is not in the cache.
        CorruptEntry
            ``primary`` is not a key and a digest, that entry is not a whole, valid entry,
            or its hits are not those of the digest.
        """
        if (
            not isinstance(primary, dict)
            or not isinstance(primary.get("key"), str)
            or not _KEY.fullmatch(primary["key"])
            or not isinstance(primary.get("digest"), str)
        ):
            raise CorruptEntry(f"primary: {primary!r} is not a key and a digest")
        owner = primary["key"]
        if self._primary is None or self._primary[0] != owner:
            try:  # read without following a link, a regular file only (_read_entry)
                arrays, meta = _read_entry(self.path(owner), owner, resolution)
            except (FileNotFoundError, NotADirectoryError):
                raise _PrimaryGone(owner) from None
            if meta.get("primary") is not None:
                raise CorruptEntry(f"the primary hits' entry {owner} holds none itself")
            _frame_from_entry(arrays, meta, owner, resolution)  # a whole, valid entry
            self._primary = (owner, _shared_arrays(arrays), None)
        if self._primary_digest() != primary["digest"]:
            raise CorruptEntry(f"the primary hits of entry {owner} are not those it names")
        return self._primary[1]

    def tidy(self, keep: set[Path] = frozenset()) -> None:
        """Remove dead processes' temporary files and, while the cache is larger than its
        bound, its least recently used entries (never those in ``keep``: the one just
        stored and the entry holding its primary hits)."""
        try:
            listing = list(os.scandir(self.directory))
        except OSError:
            return
        now = time.time()
        entries = []
        for item in listing:
            try:
                info = item.stat(follow_symlinks=False)
            except OSError:
                continue
            if not stat.S_ISREG(info.st_mode):
                continue
            if item.name.startswith(TEMPORARY_PREFIX):
                if now - info.st_mtime > STALE_TEMPORARY_S:
                    with contextlib.suppress(OSError):
                        os.unlink(item.path)
            elif item.name.endswith(".npz"):
                entries.append((info.st_mtime, info.st_size, item.path))
        total = sum(size for _, size, _ in entries)
        for _, size, entry in sorted(entries):  # oldest use first
            if total <= self.max_bytes:
                break
            if Path(entry) in keep:
                continue
            with contextlib.suppress(OSError):
                os.unlink(entry)
                total -= size

    def _warn_write_failed(self, path: Path, exc: OSError) -> None:
        folder = str(self.directory)
        if folder in _warned_folders:
            return
        _warned_folders.add(folder)
        reason = exc.strerror or str(exc)
        log.warning(
            "warning: reference cache %s: could not write %s (%s); the run goes on, "
            "traced frames are not cached",
            folder,
            path,
            reason,
        )


def _write_npz(fh, meta: dict, arrays: dict) -> None:
    """Write one entry's arrays and meta to the open binary file ``fh``."""
    np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)


def _read_entry(
    path: Path, key: str | None = None, resolution: tuple[int, int] | None = None
) -> tuple[dict, dict]:
    """The arrays and meta of the regular file at ``path`` (read without following links
    and without blocking, so nothing but a regular file is ever read).

    The meta is read first (bounded by :data:`MAX_META_BYTES`); from it and
    ``resolution`` comes the layout of the frame the entry must hold, and every member's
    size in the ZIP directory and its ``.npy`` header are checked against it before any
    array is read: an entry that decompresses beyond its declared arrays is found
    (:class:`OversizedEntry`) without allocating or inflating them.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            raise CorruptEntry(f"{path}: not a regular file")
        with zipfile.ZipFile(fh) as archive:
            members = {info.filename: info for info in archive.infolist()}
            if "meta.npy" not in members:
                raise CorruptEntry("no meta")
            meta = _read_meta(archive, members["meta.npy"])
            if key is not None and meta.get("key") != key:
                raise CorruptEntry(f"stored under key {meta.get('key')!r}, not {key!r}")
            layout = _declared_layout(meta, resolution)
            if set(members) != {f"{name}.npy" for name in layout} | {"meta.npy"}:
                raise CorruptEntry("members differ from the layout of a frame")
            arrays = {
                name: _read_member(archive, members[f"{name}.npy"], dtype, shape)
                for name, (dtype, shape) in layout.items()
            }
    return arrays, meta


def _member_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo, nbytes: int):
    """The open member ``info`` positioned at its data, and its ``.npy`` header's
    ``(shape, fortran_order, dtype)``, after checking the ZIP directory declares at most
    ``nbytes`` of data for it."""
    if info.file_size > nbytes + MAX_NPY_HEADER_BYTES:
        raise OversizedEntry(
            f"{info.filename} decompresses to {info.file_size} bytes; its array holds {nbytes}"
        )
    member = archive.open(info)
    try:
        version = np.lib.format.read_magic(member)
        if version == (1, 0):
            header = np.lib.format.read_array_header_1_0(member)
        elif version == (2, 0):
            header = np.lib.format.read_array_header_2_0(member)
        else:
            raise CorruptEntry(f"{info.filename}: .npy version {version}")
    except BaseException:
        member.close()
        raise
    return member, header


def _read_into(member, array: np.ndarray, name: str) -> np.ndarray:
    view, done = memoryview(array.reshape(-1).view(np.uint8)), 0
    while done < len(view):
        got = member.readinto(view[done:])
        if not got:
            raise CorruptEntry(f"{name}: {done} of {len(view)} bytes")
        done += got
    return array


def _read_member(archive, info, dtype: str, shape: list) -> np.ndarray:
    """The array of member ``info``, which must be ``dtype`` and ``shape`` (the frame's
    layout): its header is checked before its data are read, into an array of that size."""
    expected = np.dtype(dtype)
    nbytes = math.prod(shape) * expected.itemsize
    member, (declared, fortran, found) = _member_header(archive, info, nbytes)
    with member:
        if list(declared) != list(shape) or found != expected or fortran:
            size = math.prod(declared) * found.itemsize
            kind = OversizedEntry if size > nbytes else CorruptEntry
            raise kind(
                f"{info.filename} declares a {found} array of shape {list(declared)} "
                f"({size} bytes); the frame's is {dtype} {shape} ({nbytes} bytes)"
            )
        return _read_into(member, np.empty(shape, expected), info.filename)


def _read_meta(archive, info) -> dict:
    """The entry's meta: a 0-d unicode array of at most :data:`MAX_META_BYTES`, JSON."""
    member, (shape, _, dtype) = _member_header(archive, info, MAX_META_BYTES)
    with member:
        if shape != () or dtype.kind != "U" or dtype.itemsize > MAX_META_BYTES:
            size = math.prod(shape) * dtype.itemsize
            kind = OversizedEntry if size > MAX_META_BYTES else CorruptEntry
            raise kind(
                f"meta.npy declares a {dtype} array of shape {list(shape)} ({size} bytes); "
                f"a meta is one string of at most {MAX_META_BYTES} bytes"
            )
        text = str(_read_into(member, np.empty((), dtype), "meta.npy"))
    meta = json.loads(text)
    if not isinstance(meta, dict):
        raise CorruptEntry(f"meta is a JSON {type(meta).__name__}, not an object")
    return meta


def _declared_layout(meta: dict, resolution: tuple[int, int] | None) -> dict:
    """The dtype and shape of every array the entry must hold: the layout of a frame at
    ``resolution`` (else at the size the entry promises, at most MAX_PIXELS) with the
    meta's lights (at most MAX_LIGHTS) and mirror."""
    if resolution is not None:
        width, height = resolution
    else:
        shapes = meta.get("shapes")
        # An entry stored without its primary hits: its first array's (H, W) instead.
        name = "primitive_id" if meta.get("primary") is None else min(shapes or {}, default="")
        promised = shapes.get(name) if isinstance(shapes, dict) else None
        promised = promised[1][:2] if isinstance(promised, list) and len(promised) == 2 else None
        if (
            not isinstance(promised, list)
            or len(promised) != 2
            or not all(isinstance(n, int) and n > 0 for n in promised)
        ):
            raise CorruptEntry(f"{name} shape {promised!r} is not (H, W)")
        height, width = promised
    if width * height > limits.MAX_PIXELS:
        raise OversizedEntry(f"{width}x{height} pixels; a frame holds at most {limits.MAX_PIXELS}")
    if not isinstance(meta.get("lights"), list) or len(meta["lights"]) > limits.MAX_LIGHTS:
        raise CorruptEntry("lights: not a list of at most MAX_LIGHTS kinds")
    return {name: tuple(spec) for name, spec in _layout(meta, height, width, stored=True).items()}


def _shapes(arrays: dict) -> dict:
    return {name: [str(a.dtype), list(a.shape)] for name, a in sorted(arrays.items())}


def _shared_arrays(arrays: dict) -> dict:
    """An entry's primary hits, marked read-only: the frames stored without them share
    them (as :mod:`reference.sequence` marks the hits its frames share)."""
    hits = {name: arrays[name] for name in _PRIMARY_FIELDS}
    for a in hits.values():
        a.setflags(write=False)
    return hits


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two arrays hold the same dtype, shape and bytes (NaN positions included)."""
    if a is b:
        return True
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    return np.array_equal(
        np.ascontiguousarray(a).reshape(-1).view(np.uint8),
        np.ascontiguousarray(b).reshape(-1).view(np.uint8),
    )


def _entry_of(key: str, frame: ReferenceFrame, shared: dict | None = None) -> tuple[dict, dict]:
    """The arrays and meta that store ``frame`` under ``key``; with ``shared`` (the
    ``{"key", "digest"}`` of the entry holding its primary hits) without them."""
    arrays = {} if shared is not None else {n: getattr(frame, n) for n in _PRIMARY_FIELDS}
    kinds, soft = [], {}
    for k, lv in enumerate(frame.lights):
        soft_record = isinstance(lv, SoftLightVisibility)
        kinds.append(None if lv is None else "soft" if soft_record else "hard")
        if lv is not None:
            for name in _SOFT_FIELDS if soft_record else _LIGHT_FIELDS:
                arrays[f"light{k}_{name}"] = getattr(lv, name)
        if soft_record:
            soft[str(k)] = {"area_light_samples": lv.area_light_samples, "settings": lv.settings}
    mirror = frame.mirror
    if mirror is not None:
        for name in MirrorReflection.ARRAY_FIELDS:
            arrays[f"mirror_{name}"] = getattr(mirror, name)
    meta = {
        "key": key,
        "shapes": _shapes(arrays),
        "mirror": None
        if mirror is None
        else {"reflection_rays": mirror.reflection_rays, "shadow_rays": mirror.shadow_rays},
        "digest": _digest(arrays, None if shared is None else shared["digest"]),
        "primary": shared,
        "primary_rays": frame.primary_rays,
        "reference_ms": frame.reference_ms,
        "lights": kinds,
        "soft": soft,
        "shadow_rays": [lv.shadow_rays if lv else 0 for lv in frame.lights],
    }
    return arrays, meta


def _layout(meta: dict, height: int, width: int, *, stored: bool = False) -> dict:
    """The dtype and shape of every array a frame with ``meta``'s lights and mirror holds
    (``stored``: those its entry holds, without the primary hits where it names them)."""
    kinds = meta["lights"]
    if not isinstance(kinds, list) or any(k not in (None, "hard", "soft") for k in kinds):
        raise CorruptEntry(f"lights: {kinds!r} is not a list of null, 'hard' or 'soft'")

    def shaped(table, prefix=""):
        return {
            prefix + name: [dtype, [height, width] + [len(kinds) if d == "L" else d for d in tail]]
            for name, (dtype, tail) in table.items()
        }

    layout = {} if stored and meta.get("primary") is not None else shaped(_FRAME_LAYOUT)
    for k, kind in enumerate(kinds):
        if kind is not None:
            layout.update(shaped(_SOFT_LAYOUT if kind == "soft" else _LIGHT_LAYOUT, f"light{k}_"))
    if meta["mirror"] is not None:
        layout.update(shaped(_MIRROR_LAYOUT, "mirror_"))
    return dict(sorted(layout.items()))


def _frame_from_entry(
    arrays: dict,
    meta: dict,
    key: str,
    resolution: tuple[int, int] | None,
    hits: dict | None = None,
) -> ReferenceFrame:
    """The frame an entry holds, after checking it is the entry of ``key`` (see the module
    docstring); raises :class:`CorruptEntry` (or a ValueError, KeyError, TypeError) if not.
    ``hits``: the primary hits of an entry stored without them (checked by the caller)."""
    if meta.get("key") != key:
        raise CorruptEntry(f"stored under key {meta.get('key')!r}, not {key!r}")
    if meta.get("shapes") != _shapes(arrays):
        raise CorruptEntry("arrays differ from the names, dtypes and shapes the entry promises")
    primary = meta.get("primary")
    if (primary is None) != (hits is None):
        raise CorruptEntry("primary hits both held and named, or neither")
    digest = _digest(arrays, None if primary is None else primary["digest"])
    if hits is not None:
        arrays = {**arrays, **hits}
    if "primitive_id" not in arrays or arrays["primitive_id"].ndim != 2:
        raise CorruptEntry("no (H, W) primitive_id")
    height, width = arrays["primitive_id"].shape
    if resolution is not None and (width, height) != tuple(resolution):
        raise CorruptEntry(f"{width}x{height} frame for a {resolution[0]}x{resolution[1]} camera")
    if _shapes(arrays) != _layout(meta, height, width):
        raise CorruptEntry("arrays are not the layout of a frame")
    if meta.get("digest") != digest:
        raise CorruptEntry("digest mismatch")
    primary_rays = int(meta["primary_rays"])
    if primary_rays != height * width:
        raise CorruptEntry(f"primary_rays {primary_rays} for {width}x{height} pixels")
    kinds = meta["lights"]
    if not isinstance(meta["shadow_rays"], list) or len(meta["shadow_rays"]) != len(kinds):
        raise CorruptEntry("shadow_rays: one count per light expected")
    shadow_rays = [int(n) for n in meta["shadow_rays"]]
    lights = []
    for k, kind in enumerate(kinds):
        if kind is None:
            lights.append(None)
        elif kind == "soft":
            fields = {name: arrays[f"light{k}_{name}"] for name in _SOFT_FIELDS}
            extra = meta["soft"][str(k)]
            lights.append(
                SoftLightVisibility(
                    shadow_rays=shadow_rays[k],
                    area_light_samples=int(extra["area_light_samples"]),
                    settings=dict(extra["settings"]),
                    **fields,
                )
            )
        else:
            fields = {name: arrays[f"light{k}_{name}"] for name in _LIGHT_FIELDS}
            lights.append(LightVisibility(shadow_rays=shadow_rays[k], **fields))
    mirror = None
    if meta["mirror"] is not None:
        mirror = MirrorReflection(
            **{name: arrays[f"mirror_{name}"] for name in MirrorReflection.ARRAY_FIELDS},
            reflection_rays=int(meta["mirror"]["reflection_rays"]),
            shadow_rays=int(meta["mirror"]["shadow_rays"]),
        )
    return ReferenceFrame(
        primitive_id=arrays["primitive_id"],
        position=arrays["position"],
        normal=arrays["normal"],
        lights=lights,
        primary_rays=primary_rays,
        reference_ms=float(meta["reference_ms"]),
        mirror=mirror,
    )
