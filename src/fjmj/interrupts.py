"""SIGINT and SIGTERM during ``fjmj run``: at once before the loop, at a step boundary after.

`handled` installs one handler for both signals for the duration of a run (in the main
thread; a signal that was ignored when it began, as for a background job, stays ignored).
Until the loop starts, a signal raises `Interrupted` at once: nothing worth keeping has been
computed. The loop calls `defer` as it starts; from then on to the end of `handled` a signal
is only noted: the loop sees it at its next step boundary (between two compiled chunks, at most
1 % of the run or one block apart) and ends the run as ``interrupted``, and a signal during the
finishing (closing the MCAP, the .rrd, the figures, summary.json) or a second one is ignored,
so that every file is finished exactly once. Without `handled` (library use) nothing changes:
`defer` returns None.
"""

from __future__ import annotations

import atexit
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM before the loop started (the run is dropped).

    Attributes:
        signum: the signal's number.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@dataclass
class Stop:
    """What `handled` saw.

    Attributes:
        signum: the first SIGINT or SIGTERM received (None: none).
        deferred: True once the loop runs (a signal then waits for a step boundary), or
            once a first signal was raised (a second one is ignored).
    """

    signum: int | None = None
    deferred: bool = False

    @property
    def name(self) -> str:
        """The first signal's name ("SIGINT", "SIGTERM"), or "" if none came."""
        return signal.Signals(self.signum).name if self.signum is not None else ""

    def _handle(self, signum: int, frame) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if first and not self.deferred:
            self.deferred = True  # a second signal must not interrupt the clean-up
            raise Interrupted(signum)


_active: Stop | None = None


@contextmanager
def handled() -> Iterator[Stop]:
    """Handle SIGINT and SIGTERM as the module says while the block runs; the `Stop` says
    which came first. The previous handlers are restored at the end. In a thread other than the
    main one (where Python cannot set handlers) the `Stop` stays empty and signals behave as
    before."""
    global _active
    stop = Stop()
    if threading.current_thread() is not threading.main_thread() or _active is not None:
        yield stop
        return
    previous = {}
    for signum in SIGNALS:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            previous[signum] = signal.signal(signum, stop._handle)
    _active = stop
    try:
        yield stop
    finally:
        _active = None
        for signum, handler in previous.items():
            # The console script exits right after its command: from here on, ignored.
            signal.signal(signum, signal.SIG_IGN if _ignoring_at_exit and _console else handler)


def _ignore() -> None:
    for signum in SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


def ignore_at_exit() -> None:
    """Ignore SIGINT and SIGTERM once the interpreter exits (after the run, while the writer
    process is stopped), so that a late signal cannot turn a finished run's exit into a
    traceback or a death by signal. Registered once; atexit runs it before the functions
    registered earlier. In the console script (`console`) they are ignored from the end of
    `handled` on, which leaves no moment between the two for a signal to act as before."""
    global _ignoring_at_exit
    if not _ignoring_at_exit:
        _ignoring_at_exit = True
        atexit.register(_ignore)


_ignoring_at_exit = False
_console = False


def console() -> None:
    """Say that this process is the ``fjmj`` console script, which exits right after its
    command (`ignore_at_exit`); library use and in-process calls keep their handlers."""
    global _console
    _console = True


def defer() -> Stop | None:
    """Called by the loop as it starts: the active `Stop`, now deferring (None without
    `handled`). The loop ends the run at its next step boundary once `Stop.signum` is set."""
    if _active is not None:
        _active.deferred = True
    return _active


def die_with_parent(parent: int, sig: int = signal.SIGTERM) -> None:
    """In a child process (Linux): have the kernel send it `sig` when its parent dies, even
    by SIGKILL, which no handler sees; exit at once if `parent` (the pid it was started by)
    is already gone. Elsewhere, nothing."""
    import ctypes
    import os
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return
    prctl(1, int(sig))  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before that took effect
        os._exit(1)
