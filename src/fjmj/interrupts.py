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

A plug-in controller that never returns (`controllers.guard`) would keep the loop from its next
boundary: a second signal while one of its methods runs raises `Stuck` inside it, and the run
ends there as ``interrupted``, its files finished; a plug-in that catches even that is ended by
a third signal at once (exit 128 + the signal's number, ``run.mcap.partial`` left for ``fjmj
recover``). `Budget` raises `Overrun` inside a controller's call that takes longer than a
per-step time budget (``run.controller_budget``).
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _Named:
    """An exception for one signal: its text the signal's name.

    Attributes:
        signum: the signal's number.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class Interrupted(_Named, KeyboardInterrupt):
    """SIGINT or SIGTERM before the loop started (the run is dropped)."""


class Signalled(_Named, KeyboardInterrupt):
    """SIGINT or SIGTERM in the console script outside a handler of a command's own (its
    start-up, a command's set-up or finishing; `early`)."""


def _raise_signalled(signum: int, frame) -> None:
    raise Signalled(signum)


def early() -> None:
    """In the console script, first: SIGINT and SIGTERM raise `Signalled` where they come, so
    that a signal in the start-up, a command's set-up or its finishing ends the command with
    exit 128 + its number (`cli.main`), never with a traceback or a death by the signal. A
    command's own handling (`handled`, a sweep's journal) takes over while it runs. A signal
    that was ignored (a background job's SIGINT) stays ignored."""
    for signum in SIGNALS:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, _raise_signalled)


class LoopStop(BaseException):
    """Raised inside a controller's call to end the run's loop there (a `BaseException`, so
    that a plug-in's ``except Exception`` lets it through; `controllers.guard` does too)."""


class Stuck(_Named, LoopStop):
    """A second SIGINT or SIGTERM while a plug-in's method had not returned since the first."""


class Overrun(LoopStop):
    """A controller's call ran past its time budget (`Budget`)."""


#: Plug-in methods running in each thread (`controllers.guard` counts them in ``depth``): a
#: second signal raises `Stuck` only inside one, never in fjmj's own code.
in_plugin = threading.local()
real_exit = os._exit  # `controllers.guard` replaces os._exit inside a plug-in's methods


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
    repeats: int = 0  # signals after the first that came inside a plug-in's method

    @property
    def name(self) -> str:
        """The first signal's name ("SIGINT", "SIGTERM"), or "" if none came."""
        return signal.Signals(self.signum).name if self.signum is not None else ""

    def _handle(self, signum: int, frame) -> None:
        if self.signum is None:
            self.signum = signum
            if not self.deferred:
                self.deferred = True  # a second signal must not interrupt the clean-up
                raise Interrupted(signum)
            return
        if not getattr(in_plugin, "depth", 0):
            return  # fjmj's own code reaches its next step boundary, or is finishing
        self.repeats += 1
        if self.repeats == 1:
            raise Stuck(signum)  # the run ends inside the plug-in's call
        name = signal.Signals(signum).name
        sys.stderr.write(f"fjmj: {name} again and the controller still did not return: "
                         "exiting now; run.mcap.partial in the output folder keeps the "
                         "finished blocks (fjmj recover)\n")
        sys.stderr.flush()
        real_exit(128 + signum)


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


def ignore_now() -> None:
    """Ignore SIGINT and SIGTERM from now on (the console script, once its command is over:
    only the exit is left, whose handlers finish the files)."""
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
        atexit.register(ignore_now)


_ignoring_at_exit = False
_console = False


def console() -> None:
    """Say that this process is the ``fjmj`` console script, which exits right after its
    command (`ignore_at_exit`); library use and in-process calls keep their handlers."""
    global _console
    _console = True


def active() -> Stop | None:
    """The `Stop` of the `handled` block running now, or None (library use)."""
    return _active


def defer() -> Stop | None:
    """Called by the loop as it starts: the active `Stop`, now deferring (None without
    `handled`). The loop ends the run at its next step boundary once `Stop.signum` is set."""
    if _active is not None:
        _active.deferred = True
    return _active


@contextmanager
def held() -> Iterator[None]:
    """SIGINT and SIGTERM wait for the end of the block, then act as their handlers say (the
    first one that came; a handler that raises raises at the block's end). For a step that a
    signal must not cut in two: starting a spawn worker, whose preparation data this process
    writes to it after it started (cut there, the worker reads nothing, prints a traceback and
    outlives the command). Outside the main thread (where Python cannot set handlers) nothing
    changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    previous = {}
    for signum in SIGNALS:
        if signal.getsignal(signum) not in (signal.SIG_IGN, None):
            previous[signum] = signal.signal(signum, lambda signum, frame: came.append(signum))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if came:
            signal.raise_signal(came[0])


def die_with_parent(parent: int, sig: int = signal.SIGTERM) -> None:
    """In a child process (Linux): have the kernel send it `sig` when its parent dies, even
    by SIGKILL, which no handler sees; exit at once if `parent` (the pid it was started by)
    is already gone. Elsewhere, nothing."""
    import ctypes

    if not sys.platform.startswith("linux"):
        return
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return
    prctl(1, int(sig))  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before that took effect
        os._exit(1)


class Budget:
    """A time budget for each controller call, in wall-clock seconds.

    `call` runs one call; when it takes longer than `seconds` it raises `Overrun`. In the main
    thread an interval timer (SIGALRM) also raises `Overrun` inside a call that has not
    returned by then, so that a call that never returns ends too; elsewhere (a thread, or
    SIGALRM taken by someone else) the call is only timed once it returns. `close` puts the
    previous SIGALRM handler back.
    """

    def __init__(self, seconds: float) -> None:
        self.seconds = float(seconds)
        self._previous = None
        self._armed = (threading.current_thread() is threading.main_thread()
                       and signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None))
        if self._armed:
            self._previous = signal.signal(signal.SIGALRM, self._fire)

    def _fire(self, signum: int, frame) -> None:
        raise Overrun(f"had not returned after {self.seconds * 1e3:.6g} ms")

    def call(self, fn, *args):
        """fn(*args), or `Overrun` when it takes longer than the budget."""
        start = time.perf_counter()
        if self._armed:
            signal.setitimer(signal.ITIMER_REAL, self.seconds)
            try:
                out = fn(*args)
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
        else:
            out = fn(*args)
        took = time.perf_counter() - start
        if took > self.seconds:
            raise Overrun(f"took {took * 1e3:.6g} ms")
        return out

    def close(self) -> None:
        """Disarm, and restore the SIGALRM handler found at the start."""
        if self._armed:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self._previous or signal.SIG_DFL)
            self._armed = False
