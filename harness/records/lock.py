"""One writer at a time for an output folder.

A ``run`` or ``score`` into ``OUT`` holds an exclusive lock on ``OUT/.shadowproof.lock``
(``flock``) while it writes, with its process id in the file; a second writer of the same
folder is refused with one line naming the holder (exit 2), and ``report`` refuses a
folder being written. The kernel releases a lock when its process dies, however it dies,
so the lock of a dead process (a file left by ``kill -9``) is simply taken over, and the
temporary files that process was writing are removed. The file is removed when its holder
is done.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path

from shadowproof.scenes.errors import UserError
from shadowproof.scenes.files import new_file_mode, remove_dead_temporaries

#: The lock file's name in an output folder.
LOCK_NAME = ".shadowproof.lock"


class FolderBusyError(UserError):
    """Another shadowproof process is writing the folder (exit 2)."""


def _holder(fd: int) -> str:
    """The process id written in a lock file (``?`` when it cannot be read)."""
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return "?"
    return text if text.isdigit() else "?"


def _open(path: Path) -> int:
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, new_file_mode())
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise FolderBusyError(
                f"{path}: a symlink where shadowproof keeps its lock; remove it"
            ) from None
        raise


@contextlib.contextmanager
def writing(folder, flag: str = "-o"):
    """Hold ``folder``'s lock while the block writes into it.

    A folder this makes and leaves empty (the block failed before writing) is removed
    again, so a refused input leaves nothing behind.

    Raises
    ------
    FolderBusyError
        Another live process holds the lock.
    """
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    while True:
        fd = _open(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise FolderBusyError(
                f"{flag}: {folder}: another shadowproof process (pid {holder}) is writing "
                f"this folder; wait for it to end, or choose another {flag}"
            ) from None
        try:  # its last holder may have removed the file between our open and our lock
            same = os.fstat(fd).st_ino == os.stat(path, follow_symlinks=False).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    remove_dead_temporaries(folder)  # an earlier writer's, killed mid image write
    try:
        yield
    finally:
        path.unlink(missing_ok=True)
        os.close(fd)  # releases the lock
        if created and not any(folder.iterdir()):
            folder.rmdir()


def writer_of(folder) -> str | None:
    """The process id of the live writer of ``folder``, or None when nobody writes it."""
    path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _holder(fd)
    finally:
        os.close(fd)
    return None


def refuse_if_written(folder, what: str) -> None:
    """Refuse (exit 2) to read ``folder`` while another process writes it.

    Raises
    ------
    FolderBusyError
    """
    holder = writer_of(folder)
    if holder is not None:
        raise FolderBusyError(
            f"{folder}: shadowproof process {holder} is writing this run; {what} it when "
            "that process has ended"
        )
