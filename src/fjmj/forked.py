"""A helper process forked from this one and reached through a pipe: the recording writer
(`fjmj.recording.background`), the figure drawer (`fjmj.figure_process`) and the second
figure-drawing process of `fjmj.plots`.

SIGINT and SIGTERM stay blocked across the fork until the child ignores them (the run's
handler must never run there; a terminal's Ctrl-C reaches the whole process group), and are
delivered here after it. The child closes this process's end of the pipe, so that it sees the
pipe close when this process is gone.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import warnings
from collections.abc import Callable

SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})


def available() -> bool:
    """Whether a process can be forked here (a start method "fork", and this process not a
    daemonic one, which may not have children)."""
    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


def _child(target: Callable, conn, parent_end) -> None:
    parent_end.close()  # else the pipe would not close when the parent dies
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)  # blocked by the fork: see `start`
    target(conn)


def start(target: Callable, name: str, *, noted: Callable | None = None):
    """Fork a process `name` that runs target(conn) with SIGINT and SIGTERM ignored; returns
    (the process, this end of its pipe). `noted(process, conn)`, if given, runs before the
    signals are unblocked here, so that a signal delivered then cannot leave the process
    unrecorded."""
    conn, child = mp.Pipe()
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        with warnings.catch_warnings():
            # Python >= 3.12 warns about fork in a threaded process; the children take no
            # lock of another thread (numpy, zstandard, files, matplotlib; Rerun cleans up
            # after a fork).
            warnings.simplefilter("ignore", DeprecationWarning)
            process = mp.get_context("fork").Process(target=_child, name=name,
                                                     args=(target, child, conn))
            process.start()
        if noted is not None:
            noted(process, conn)
    finally:
        child.close()
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    return process, conn
