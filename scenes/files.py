"""Files written whole or not at all: the one atomic writer of the package.

Every file shadowproof writes (results.json and baselines, images, the reference cache's
entries, the report's pages) goes through :func:`replacing`: a uniquely named temporary
file beside the target, renamed onto it when complete and removed on any error, Ctrl-C
included. Two writers of one file never collide, a reader sees the old file or the new
one and never half of one, and a symlink at the target is replaced, not written through.
It lives in the lowest layer so that the reference, the harness and the reports share it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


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
        dead processes are swept by name.

    Yields
    ------
    Path
        The temporary file (empty, mode :func:`new_file_mode`) to write.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent, prefix=prefix if prefix is not None else f".{path.name}-", suffix=suffix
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
