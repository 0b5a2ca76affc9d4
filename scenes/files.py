"""Files written whole or not at all: the one atomic writer of the package.

Every file shadowproof writes (results.json and baselines, images, the reference cache's
entries, the report's pages) goes through :func:`replacing`: a uniquely named temporary
file beside the target, renamed onto it when complete and removed on any error, Ctrl-C
included. Two writers of one file never collide, a reader sees the old file or the new
one and never half of one, and a symlink at the target is replaced, not written through.
A temporary file's name carries its writer's process id (``.NAME-pid1234-XXXXXXXX.ext``),
so that one left by a writer killed mid-write (``kill -9`` leaves no chance to remove it)
is removed by the next writer of the folder (:func:`remove_dead_temporaries`). It lives in the lowest layer so that the reference, the harness and the reports share it.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
import stat
import tempfile
from pathlib import Path

#: A temporary file of :func:`replacing`: ``PREFIX-pidN-`` then mkstemp's eight characters.
_TEMPORARY = re.compile(r"-pid(\d+)-[a-z0-9_]{8}(\.[A-Za-z0-9]+)?$")


def _umask() -> int:
    """This process's umask, read without changing it where Linux says it (/proc)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, hence the above)
    os.umask(mask)
    return mask


def new_file_mode() -> int:
    """The permissions a new file gets from ``open``: 0666 less the umask.

    Files are written to a ``mkstemp`` file (mode 0600) renamed into place; they are given
    this mode first, as any other tool's output would have.
    """
    return 0o666 & ~_umask()


@contextlib.contextmanager
def replacing(path, *, suffix: str = ".tmp", prefix: str | None = None):
    """A fresh temporary file beside ``path`` to write, renamed onto ``path`` when the
    block ends without an error, and removed when it raises (Ctrl-C included).

    Parameters
    ----------
    path : path-like
        The file to write; its folder is made if missing.
    suffix : str
        Kept at the end of the temporary name (writers that tell the format from it).
    prefix : str, optional
        The temporary name's start (default ``.NAME-``), for a folder whose leftovers of
        dead processes are swept by name; ``pidN-`` follows it.

    Yields
    ------
    Path
        The temporary file (empty, mode :func:`new_file_mode`) to write.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent,
        prefix=f"{prefix if prefix is not None else f'.{path.name}-'}pid{os.getpid()}-",
        suffix=suffix,
    )
    try:
        os.fchmod(fd, new_file_mode())
        os.close(fd)
        fd = None
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        if fd is not None:
            os.close(fd)
        Path(tmp).unlink(missing_ok=True)
        raise


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _written_by_a_dead_process(name: str) -> bool:
    """Whether ``name`` is a temporary file of :func:`replacing` whose writer has ended."""
    match = _TEMPORARY.search(name)
    return match is not None and not _alive(int(match[1]))


def remove_dead_temporaries(folder) -> int:
    """Remove, under ``folder``, the hidden temporary files of :func:`replacing` whose
    writer is no longer running (killed mid-write), and say how many. Symlinks are
    neither followed nor removed; a live writer's file is left alone."""
    removed = 0
    for root, _, files in os.walk(folder):  # os.walk follows no symlinked folder
        for name in files:
            if not name.startswith(".") or not _written_by_a_dead_process(name):
                continue
            path = Path(root) / name
            with contextlib.suppress(OSError):
                if stat.S_ISREG(path.lstat().st_mode):
                    path.unlink()
                    removed += 1
    return removed


#: A temporary folder of :func:`fresh_folder`: ``PREFIX-pidN-`` then twelve hex digits.
_TEMPORARY_FOLDER = re.compile(r"-pid(\d+)-[0-9a-f]{12}\.tmp$")


def fresh_folder(parent, prefix: str) -> Path:
    """A new, empty folder ``PREFIXpidN-XXXXXXXXXXXX.tmp`` in ``parent`` (N: this process's
    id, so that :func:`remove_dead_temporary_folders` knows its writer), of the
    permissions any new folder gets (``mkdtemp`` would make it 0700)."""
    while True:
        path = Path(parent) / f"{prefix}pid{os.getpid()}-{secrets.token_hex(6)}.tmp"
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path


def remove_dead_temporary_folders(parent, prefix: str) -> int:
    """Remove the folders of :func:`fresh_folder` in ``parent`` named with ``prefix`` whose
    writer is no longer running (killed mid-write), and say how many. A symlink is
    neither followed nor removed; a live writer's folder is left alone."""
    removed = 0
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return 0
    for entry in entries:
        match = _TEMPORARY_FOLDER.search(entry.name)
        if not entry.name.startswith(prefix) or match is None or _alive(int(match[1])):
            continue
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path, ignore_errors=True)
            removed += 1
    return removed


class BoundedReadError(OSError):
    """A file :func:`read_bounded` would not read: ``kind`` is ``missing``, ``unreadable``
    (``detail``: the system's words), ``not_regular`` (``detail``: what it is) or
    ``too_large`` (``detail``: its size in bytes, or None when it grew while read)."""

    def __init__(self, kind: str, detail=None):
        super().__init__(kind)
        self.kind, self.detail = kind, detail


def _file_kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "a special file"


def read_bounded(path, max_bytes: int) -> bytes:
    """The bytes of ``path``, a regular file of at most ``max_bytes``: a FIFO or a device
    is refused from its ``stat`` (never read, so never waited on), a larger file unread.

    Raises
    ------
    BoundedReadError
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise BoundedReadError("missing") from None
    except OSError as exc:
        raise BoundedReadError("unreadable", exc.strerror or str(exc)) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise BoundedReadError("not_regular", _file_kind(info.st_mode))
        if info.st_size > max_bytes:
            raise BoundedReadError("too_large", info.st_size)
        with os.fdopen(os.dup(fd), "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except BoundedReadError:
        raise
    except OSError as exc:
        raise BoundedReadError("unreadable", exc.strerror or str(exc)) from None
    finally:
        os.close(fd)
    if len(raw) > max_bytes:
        raise BoundedReadError("too_large", None)
    return raw


class StrictJSONError(ValueError):
    """Bytes :func:`parse_strict_json` refuses: ``kind`` is ``not_utf8`` (``detail``: the
    byte), ``invalid`` (``detail``: ``(line, column, message)``), ``too_deep`` or
    ``not_plain`` (``detail``: a NaN or Infinity literal, or a duplicate key)."""

    def __init__(self, kind: str, detail=None):
        super().__init__(kind)
        self.kind, self.detail = kind, detail


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _object_without_duplicates(pairs):
    table = {}
    for key, value in pairs:
        if key in table:
            raise ValueError(f"key {key!r} appears twice in one object")
        table[key] = value
    return table


def parse_strict_json(raw: bytes):
    """``raw`` as UTF-8 JSON, refusing NaN and Infinity literals, duplicate keys and
    nesting deeper than Python's recursion limit.

    Raises
    ------
    StrictJSONError
    """
    try:
        return json.loads(
            raw.decode("utf-8"),
            parse_constant=_refuse_constant,
            object_pairs_hook=_object_without_duplicates,
        )
    except UnicodeDecodeError as exc:
        raise StrictJSONError("not_utf8", exc.start) from None
    except json.JSONDecodeError as exc:
        raise StrictJSONError("invalid", (exc.lineno, exc.colno, exc.msg)) from None
    except RecursionError:
        raise StrictJSONError("too_deep") from None
    except ValueError as exc:
        raise StrictJSONError("not_plain", str(exc)) from None
