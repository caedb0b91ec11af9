"""A process that draws a run's figures, started as the run begins.

`fjmj run` spends its first second on one core (its imports, numba's cache, the loop), and its
figures need matplotlib, about 0.3 s to import, once the run is done. `started` forks a process
as the run begins that imports `fjmj.plots` on the other core and waits; `FigureProcess.draw`
hands it the finished run and it draws the figures with `plots.plot_run` (itself and the second
drawer that forks). The run's arrays go through a shared-memory file (pickle protocol 5 with
out-of-band buffers), not through the pipe. Where no process can be forked, or it failed or
vanished, `draw` draws the figures in this process instead: the PNG bytes are the same.

The process ignores SIGINT and SIGTERM from its fork on (a signal during the figures is
ignored, as in the rest of a run's finishing, `fjmj.interrupts`), and exits when the process
that started it is gone (its pipe closes).
"""

from __future__ import annotations

import contextlib
import mmap
import os
import pickle
import sys
from collections.abc import Iterator
from multiprocessing import reduction
from multiprocessing import util as mp_util
from pathlib import Path

from fjmj import forked, stdio

_OPEN: list[FigureProcess] = []  # started and not closed (stopped at exit, forgotten in forks)


def available() -> bool:
    """Whether a drawing process can be forked here (Linux, not from a daemonic process)."""
    return (sys.platform.startswith("linux") and forked.available()
            and hasattr(os, "memfd_create"))


def _pack(obj) -> tuple[int, int, list[int]]:
    """`obj` pickled into a new shared-memory file: (its fd, the pickle's length, the
    lengths of the out-of-band buffers that follow it)."""
    buffers: list[pickle.PickleBuffer] = []
    data = pickle.dumps(obj, protocol=5, buffer_callback=buffers.append)
    raws = [b.raw() for b in buffers]
    lengths = [r.nbytes for r in raws]
    fd = os.memfd_create("fjmj-figures")
    total = len(data) + sum(lengths)
    os.ftruncate(fd, max(total, 1))
    with mmap.mmap(fd, max(total, 1)) as memory:
        memory[:len(data)] = data
        at = len(data)
        for raw, length in zip(raws, lengths, strict=True):
            memory[at:at + length] = raw
            at += length
    return fd, len(data), lengths


def _unpack(fd: int, size: int, lengths: list[int]):
    """The object `_pack` wrote (its arrays are views of the mapped file)."""
    memory = mmap.mmap(fd, os.fstat(fd).st_size)
    view = memoryview(memory)
    buffers, at = [], size
    for length in lengths:
        buffers.append(view[at:at + length])
        at += length
    return pickle.loads(view[:size], buffers=buffers)


def _serve(conn) -> None:
    """The drawing process: import matplotlib, then draw each run it is handed."""
    import traceback

    from fjmj import plots  # what this process is for: matplotlib, imported while the run runs

    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            break
        if message[0] != "draw":
            break
        _, out, title, size, lengths = message
        try:
            fd = reduction.recv_handle(conn)
            result = _unpack(fd, size, lengths)
            os.close(fd)
            paths = plots.plot_run(result, out, title=title)
            conn.send(("done", [str(p) for p in paths]))
        except Exception as exc:
            with contextlib.suppress(Exception):
                conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
    stdio.flush()
    os._exit(0)  # no interpreter teardown (matplotlib's, numba's): nothing is left to write


class FigureProcess:
    """The drawing process of one run (or none: `draw` then draws here)."""

    def __init__(self, *, fork: bool = True) -> None:
        self.process = self.conn = None
        self.error: str | None = None  # why the process did not draw (None: it did, or none)
        if not (fork and available()):
            return
        forked.start(_serve, "fjmj-figures", noted=self._opened)

    def _opened(self, process, conn) -> None:
        """Note the process as open (before signals are unblocked: a signal delivered then
        cannot leave it unstopped at exit)."""
        self.process, self.conn = process, conn
        _OPEN.append(self)

    def draw(self, result, outdir: str | Path, *, title: str) -> list[Path]:
        """`plots.plot_run(result, outdir, title=title)`, in the drawing process if there is
        one (else, or if it fails, here); the paths of the figures."""
        if self.process is not None:
            try:
                fd, size, lengths = _pack(result)
                try:
                    self.conn.send(("draw", str(outdir), title, size, lengths))
                    reduction.send_handle(self.conn, fd, self.process.pid)
                finally:
                    os.close(fd)
                reply = self.conn.recv()
                if reply[0] == "done":
                    return [Path(p) for p in reply[1]]
                self.error = reply[1]
            except (EOFError, OSError) as exc:
                self.error = f"the drawing process is gone: {exc}"
            self.close()
        from fjmj import plots

        return plots.plot_run(result, outdir, title=title)

    def close(self) -> None:
        """Stop the drawing process (it exits when its pipe closes)."""
        if self in _OPEN:
            _OPEN.remove(self)
        if self.conn is not None:
            with contextlib.suppress(OSError):
                self.conn.close()
        if self.process is not None:
            self.process.join(timeout=10.0)
            if self.process.is_alive():
                self.process.kill()
                self.process.join()
        self.process = self.conn = None


@contextlib.contextmanager
def started(enabled: bool = True) -> Iterator[FigureProcess]:
    """A `FigureProcess` for the body (forked only if `enabled`), closed at its end."""
    drawer = FigureProcess(fork=enabled)
    try:
        yield drawer
    finally:
        drawer.close()


def _stop_all() -> None:
    """At exit: stop the drawing processes before multiprocessing joins its children."""
    for drawer in list(_OPEN):
        drawer.close()


def _forget_after_fork() -> None:
    """In a process forked from this one (the recording writer, a drawer): the drawing
    processes are not its own; close its copies of their pipes."""
    for drawer in _OPEN:
        with contextlib.suppress(OSError):
            drawer.conn.close()
    _OPEN.clear()


os.register_at_fork(after_in_child=_forget_after_fork)
mp_util.Finalize(None, _stop_all, exitpriority=100)
