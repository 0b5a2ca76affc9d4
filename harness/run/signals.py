"""Signal masks shared by the runners (the process pool and the local Dask cluster)."""

from __future__ import annotations

import contextlib
import signal
import threading


@contextlib.contextmanager
def sigint_blocked():
    """Block SIGINT in this thread for the duration (the main thread only; elsewhere a
    no-op). Processes and threads started meanwhile inherit the mask, so a Ctrl-C typed
    while they start never interrupts (and never prints a traceback from) one of them; a
    Ctrl-C meanwhile reaches this process when the block ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
