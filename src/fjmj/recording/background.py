"""A writer process for a run's recording: the loop hands each block over and runs on.

The compiled loop holds the GIL, so a writer thread could not overlap it; a forked process
can, on another core. `BackgroundRecorder.write_block` (the runner's block callback) copies the
block's rows into a free slot of shared memory and tells the writer, which encodes and writes
the block into ``run.mcap.partial`` (closing and flushing a chunk, as `McapRecorder` does in
process) and streams it into ``run.rrd.partial`` (`RrdWriter`). `close` waits for the writer to
finish both files.

The writer is forked once and serves one recording after another (a fork and its
copy-on-write faults cost tens of ms; a process may record many runs); it exits with the
process that forked it.

Crash safety: a block in a slot is complete before the writer hears of it. If the run's
process dies (SIGKILL), the writer still writes every block it was handed, sees the pipe close,
and leaves ``run.mcap.partial`` for ``fjmj recover`` (the unfinished .rrd is removed, as when
the .rrd was written after the run). SIGINT and SIGTERM reach the writer too (the terminal
signals the whole process group): it ignores them (from its fork on) and finishes what the run
tells it to. It writes each step once: a block handed over again (the run's process
interrupted between sending it and noting that it did) is skipped.
"""

from __future__ import annotations

import atexit
import mmap
import os
import sys
import threading
import time
import traceback
from multiprocessing import reduction
from multiprocessing import util as mp_util
from pathlib import Path

import numpy as np

from fjmj import forked, stdio
from fjmj.errors import STORAGE_ERRNOS
from fjmj.recording import columns
from fjmj.recording.writer import PARTIAL_SUFFIX, WRITERS, Target

SLOTS = 3  # blocks that can wait for the writer before the loop waits for it
#: Steps the writer gathers into one ``send_columns`` per .rrd entity (each call has a fixed
#: cost); with one block left to come it sends what it has, so that the run's end has only the
#: last block to send.
RRD_BATCH_STEPS = 4000
ABORT_WAIT = 60.0  # s, how long `abort` waits for the writer before killing it
_ALLOWED: set[int] = set()  # in the writer: the CPUs it may use (`_cores`)


def available() -> bool:
    """Whether a writer process can be forked here (Linux, not from a daemonic process)."""
    return (sys.platform.startswith("linux") and forked.available()
            and hasattr(os, "memfd_create"))


class WriterError(RuntimeError):
    """The writer process failed or vanished (its traceback is in the message)."""


class _Slots:
    """SLOTS blocks of `rows` rows of every array in the layout, laid out in `memory` (shared
    with the writer; kept from one recording to the next, so its pages are touched once).

    The diagnostics (``diag/*``) of a slot are views into one (rows, D) table, as the runner
    keeps them (`runner.allocate`), so that a block of them is copied in one piece."""

    def __init__(self, layout: list[columns.ArraySpec], rows: int, memory: mmap.mmap) -> None:
        self.rows = rows
        sizes = [s.size for s in layout]
        per_slot = rows * sum(sizes) * 8
        places = [i for i, spec in enumerate(layout) if spec.key.startswith("diag/")]
        if places != list(range(places[0], places[0] + len(places)) if places else []):
            places = []  # not side by side in the layout: each copied on its own
        first = sum(sizes[:places[0]]) if places else 0  # the table's first column
        self.diag_columns = {}  # key -> (column, size) in the (rows, D) table
        width = 0
        for i in places:
            self.diag_columns[layout[i].key] = (width, sizes[i])
            width += sizes[i]
        self.views: list[dict[str, np.ndarray]] = []
        self.diag: list[np.ndarray] = []  # each slot's (rows, D) diagnostics table
        for slot in range(SLOTS):
            offset, views = slot * per_slot, {}
            table = np.frombuffer(memory, dtype=np.float64, count=rows * width,
                                  offset=offset + first * rows * 8).reshape(rows, width)
            for spec, size in zip(layout, sizes, strict=True):
                if spec.key in self.diag_columns:
                    column = self.diag_columns[spec.key][0]
                    views[spec.key] = table[:, column:column + size].reshape(rows, *spec.shape)
                else:
                    views[spec.key] = np.frombuffer(memory, dtype=np.float64,
                                                    count=rows * size, offset=offset).reshape(
                                                        rows, *spec.shape)
                offset += rows * size * 8
            self.views.append(views)
            self.diag.append(table)

    @staticmethod
    def nbytes(layout: list[columns.ArraySpec], rows: int) -> int:
        return max(1, SLOTS * rows * sum(s.size for s in layout) * 8)

    def block(self, slot: int, rows: int) -> dict[str, np.ndarray]:
        return {key: view[:rows] for key, view in self.views[slot].items()}

    def diag_table(self, arrays: dict[str, np.ndarray]) -> np.ndarray | None:
        """The runner's (steps, D) table that the diagnostics of `arrays` are views of, laid
        out as a slot's (None if they are not: each is then copied on its own)."""
        if not self.diag_columns:
            return None
        key = next(iter(self.diag_columns))
        base = arrays[key].base
        width = self.diag[0].shape[1]
        if not (isinstance(base, np.ndarray) and base.ndim == 2 and base.shape[1] == width
                and base.dtype == np.float64 and base.flags.c_contiguous):
            return None
        start = base.__array_interface__["data"][0]
        for key, (column, _) in self.diag_columns.items():
            view = arrays[key]
            if (view.base is not base or view.strides[0] != base.strides[0]
                    or view.__array_interface__["data"][0] != start + 8 * column):
                return None
        return base


def _shared(fd: int) -> mmap.mmap:
    """The whole of the shared memory file `fd`, mapped."""
    return mmap.mmap(fd, os.fstat(fd).st_size)


class _RrdEnding:
    """The end of a run's .rrd on a thread of its own: its last send starts at once, its close
    waits for the run's status (`close`; `join` waits for the file). Meanwhile the writer's
    main thread writes the MCAP's last block and closes it: the run's process is waiting then
    and its core is free, and both
    files release the GIL for much of their ending (zstd, CRCs, fsync; Rerun's encoder), so
    they end side by side. During the run they take turns on the writer's core instead (two
    threads there would only slow the loop on the other core)."""

    def __init__(self, rrd_writer) -> None:
        self.rrd = rrd_writer
        self.ending: tuple[str, str] | None = None  # (status, message); None: abort
        self.error: BaseException | None = None
        self.path: Path | None = None
        self._go = threading.Event()
        self.thread = threading.Thread(target=self._run, name="fjmj-writer-rrd")
        self.thread.start()

    def _run(self) -> None:
        try:
            self.rrd.send()
            self._go.wait()
            if self.ending is None:
                self.rrd.abort()
            else:
                self.path = self.rrd.close({}, *self.ending)
        except BaseException as exc:
            self.error = exc

    def close(self, status: str, text: str) -> None:
        """Let the thread close the .rrd with the run's `status` and `text` (`join` waits)."""
        self.ending = (status, text)
        self._go.set()

    def join(self) -> Path:
        """Wait for the closed .rrd; its path (raises what the thread raised)."""
        self.thread.join()
        if self.error is not None:
            raise self.error
        return self.path

    def abort(self) -> None:
        """Remove the unfinished .rrd."""
        self._go.set()
        self.thread.join()
        if self.error is not None:
            self.rrd.abort()


def _record(conn, slots: _Slots, target: Target, names: tuple[str, ...], total_steps: int,
            stale: tuple[Path, ...]) -> bool:
    """Write one recording as the run's messages say, first removing the files `stale`;
    False once the run's process is gone (or the recording failed: the writer then exits).

    Every format of `names` is opened from `target` (`writer.WRITERS`) and written block by
    block (`Writer.write_rows`), then closed; the .rrd, which is not crash-safe, instead
    gathers its blocks while the run sends new ones and sends them when the writer would
    otherwise wait, and ends on a thread of its own (`_RrdEnding`).
    """
    writers = []
    rrd_writer = ending = None
    streamed = {}  # name -> writer, written block by block
    try:
        _cores(one=True)
        for path in stale:  # (a large file's unlink takes ms: done here, not in the run)
            path.unlink(missing_ok=True)
        for name in names:
            opened = WRITERS[name].open(target)
            writers.append(opened)
            if name == "rrd":
                rrd_writer = opened
            else:
                streamed[name] = opened
        busy = 0.0
        written = 0  # steps written so far: a block sent again is not written again
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):  # the run's process is gone
                for writer in writers:
                    writer.abort()
                return False
            kind = message[0]
            if kind in ("block", "rows"):
                began = time.perf_counter()
                if kind == "block":
                    _, slot, start, rows = message
                    block = slots.block(slot, rows)
                else:
                    _, start, block = message
                    rows = len(block["t"])
                if start < written:  # handed over again: only its new rows are written
                    block = {key: arr[written - start:] for key, arr in block.items()}
                    rows, start = max(0, start + rows - written), written
                if rows > 0:
                    if rrd_writer is not None:
                        rrd_writer.add(block, start)  # a copy: the slot is handed back below
                        if start + rows >= total_steps:  # the last block: the .rrd's end
                            _cores(one=False)
                            ending = _RrdEnding(rrd_writer)
                            writers[writers.index(rrd_writer)] = ending
                            rrd_writer = None
                    for opened in streamed.values():
                        opened.write_rows(block, start)
                    written = start + rows
                if kind == "block":
                    conn.send(("free", slot))
                # The .rrd is not crash-safe in any case: gather its blocks while the run
                # sends new ones, and send them when the writer would otherwise wait.
                if rrd_writer is not None and not conn.poll():
                    left = total_steps - (start + rows)  # steps still to come
                    rrd_writer.send(at_least=RRD_BATCH_STEPS if left > slots.rows else 0)
                busy += time.perf_counter() - began
            elif kind == "sync":
                conn.send(("synced",))
            elif kind == "close":
                _, result_metadata, status, text = message
                began = time.perf_counter()
                _cores(one=False)
                if rrd_writer is not None:  # the run stopped early: the .rrd ends now
                    ending = _RrdEnding(rrd_writer)
                    writers[writers.index(rrd_writer)] = ending
                if ending is not None:
                    ending.close(status, text)
                paths = {name: opened.close(result_metadata, status, text)
                         for name, opened in streamed.items()}
                if ending is not None:
                    paths["rrd"] = ending.join()
                writers.clear()
                busy += time.perf_counter() - began
                conn.send(("closed", paths, busy))
                return True
            else:  # abort
                for writer in writers:
                    writer.abort()
                writers.clear()
                conn.send(("aborted",))
                return True
    except BaseException as exc:
        # Said first: aborting a writer whose file system failed can block in Rerun (its
        # sink thread gone), and the run's process stops this one after a few seconds then,
        # removing the .rrd itself (`BackgroundRecorder.abort`).
        try:
            if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS:  # passed on as it was
                conn.send(("oserror", exc.errno, exc.strerror, exc.filename))
            else:
                conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
        except Exception:
            pass
        for writer in writers:
            try:
                writer.abort()
            except Exception:
                pass
        return False


def _serve(conn) -> None:
    """The writer process: one recording after another until the run's process goes.

    Rerun's own log (its Rust side, on stderr) is off here unless RUST_LOG says otherwise:
    each of its failures also fails a call (a flush), which the run reports in one line.
    """
    os.environ.setdefault("RUST_LOG", "off")
    _ALLOWED.update(os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else ())
    memory = None
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message[0] != "open":  # "quit": every file is closed (or aborted) by now
            _exit_now()
        _, layout, rows, target, names, total_steps, stale, new_memory = message
        if new_memory:
            fd = reduction.recv_handle(conn)
            memory = _shared(fd)
            os.close(fd)
        going_on = _record(conn, _Slots(layout, rows, memory), target, names, total_steps,
                           stale)
        if not going_on:
            return


def _cores(*, one: bool) -> None:
    """Keep the writer's threads (its own, Rerun's encoder, the syncer) to one core during a
    run, or let them use every core at its end.

    On a machine with two cores for this process, the writer keeps to the second while the
    loop runs, so that none of its threads takes the core the loop runs on (the scheduler keeps
    the loop on the other); at the run's end that core is free and both files' endings use it.
    With more cores there is room for both, and several recordings at once must not share one
    pinned core: nothing changes.
    """
    if len(_ALLOWED) != 2:
        return
    mask = {max(_ALLOWED)} if one else set(_ALLOWED)
    try:
        for task in os.listdir("/proc/self/task"):
            try:
                os.sched_setaffinity(int(task), mask)
            except OSError:  # a thread that has just ended
                pass
    except (AttributeError, OSError):
        pass


def _exit_now() -> None:
    """End the writer at once: its files are finished, and the interpreter's teardown (rerun's
    exit hooks, module cleanup; some 0.2-0.3 s) would only keep the run's process waiting in
    `_Writer.stop`."""
    stdio.flush()
    os._exit(0)


class _Writer:
    """One forked writer process and the run's end of its pipe."""

    def __init__(self) -> None:
        self.memory: mmap.mmap | None = None  # the slots' shared memory, as the writer has it
        self.process, self.conn = forked.start(_serve, "fjmj-recorder")

    def stop(self, *, wait: float) -> None:
        """Tell the writer to exit (it exits anyway when this end closes) and reap it."""
        try:
            self.conn.send(("quit",))
        except (OSError, ValueError):
            pass
        self.conn.close()
        self.process.join(timeout=wait)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()


_IDLE: list[_Writer] = []  # writers waiting for a recording
_ALL: list[_Writer] = []  # every writer of this process
_LOCK = threading.Lock()


def _acquire() -> _Writer:
    with _LOCK:
        while _IDLE:
            writer = _IDLE.pop()
            if writer.process.is_alive():
                return writer
            _ALL.remove(writer)
        writer = _Writer()
        _ALL.append(writer)
        return writer


def _release(writer: _Writer, *, healthy: bool) -> None:
    with _LOCK:
        if healthy and writer.process.is_alive():
            _IDLE.append(writer)
            return
        if writer in _ALL:
            _ALL.remove(writer)
    writer.stop(wait=5.0)


def _stop_all() -> None:
    """At exit: stop the writers (before multiprocessing joins its children, which would wait
    for a writer that waits for its pipe to close)."""
    with _LOCK:
        writers = list(_ALL)
        _ALL.clear()
        _IDLE.clear()
    for writer in writers:
        writer.stop(wait=10.0)


def _forget_after_fork() -> None:
    """In a process forked from this one: the writers are not its own; close its copies of
    their pipes, so that each writer still sees its own run's process go."""
    for writer in _ALL:
        try:
            writer.conn.close()
        except OSError:
            pass
    _ALL.clear()
    _IDLE.clear()


os.register_at_fork(after_in_child=_forget_after_fork)
# Run by multiprocessing's exit function before it joins the children (and by atexit, if
# multiprocessing's never runs).
mp_util.Finalize(None, _stop_all, exitpriority=100)
atexit.register(_stop_all)


class BackgroundRecorder:
    """The run's recordings, written by a writer process.

    Args:
        layout: the column layout of the run's arrays.
        block_rows: the most rows a block has (the runner's block, one simulated second).
        total_steps: the control steps of the whole run (the writer plans its .rrd sends).
        stale: files the writer removes before it writes anything (an earlier run's
            recording in the same folder); they are gone once the writer has read the first
            block, and before `close` returns.
        target: what the writers are opened from.
        names: the formats to write (`writer.WRITERS`).
    """

    def __init__(self, layout: list[columns.ArraySpec], *, block_rows: int, total_steps: int,
                 target: Target, names: tuple[str, ...],
                 stale: tuple[Path, ...] = ()) -> None:
        self.layout = layout
        self.target, self.names = target, tuple(names)
        self.block_time = 0.0  # s, wall time of write_block in the run's process
        self.writer_time = 0.0  # s, the writer's busy time (known after close)
        self._free = list(range(SLOTS))
        self._sent = 0  # steps handed over so far
        self._writer = writer = _acquire()
        self._conn = writer.conn
        try:
            needed = _Slots.nbytes(layout, block_rows)
            fd = None
            if writer.memory is None or len(writer.memory) < needed:
                fd = os.memfd_create("fjmj-recorder-slots")
                try:
                    os.ftruncate(fd, needed)
                except OSError as exc:  # RLIMIT_FSIZE limits a memfd too
                    os.close(fd)
                    raise OSError(exc.errno, exc.strerror,
                                  f"the recorder's shared memory ({needed} bytes)") from None
                writer.memory = _shared(fd)
            self.slots = _Slots(layout, block_rows, writer.memory)
            self._conn.send(("open", layout, block_rows, target, self.names, total_steps,
                             tuple(stale), fd is not None))
            if fd is not None:
                reduction.send_handle(self._conn, fd, writer.process.pid)
                os.close(fd)
        except BaseException:
            _release(writer, healthy=False)
            raise

    def _receive(self, *, wait: bool) -> tuple | None:
        """One message from the writer (None if `wait` is False and there is none)."""
        if not wait and not self._conn.poll():
            return None
        try:
            message = self._conn.recv()
        except (EOFError, OSError):
            self._writer.process.join()
            code = self._writer.process.exitcode
            _release(self._writer, healthy=False)
            raise WriterError(f"the recording writer exited (code {code}) before "
                              "finishing") from None
        if message[0] == "error":
            _release(self._writer, healthy=False)
            raise WriterError(f"the recording writer failed: {message[1]}")
        if message[0] == "oserror":  # the file system's doing (full, read-only): as it was
            _release(self._writer, healthy=False)
            raise OSError(*message[1:])
        if message[0] == "free":
            self._free.append(message[1])
        return message

    def write_block(self, arrays: dict[str, np.ndarray], start: int, stop: int) -> None:
        """Hand rows start..stop-1 to the writer (the runner's block callback)."""
        began = time.perf_counter()
        start = max(start, self._sent)  # a block handed over already is not sent twice
        if start < stop:
            while self._receive(wait=False) is not None:
                pass
            if stop - start > self.slots.rows:  # larger than a slot: through the pipe
                self._conn.send(("rows", start, {key: np.ascontiguousarray(arr[start:stop])
                                                 for key, arr in arrays.items()}))
            else:
                while not self._free:
                    self._receive(wait=True)
                slot = self._free.pop(0)
                table = self.slots.diag_table(arrays)
                for key, view in self.slots.views[slot].items():
                    if table is None or key not in self.slots.diag_columns:
                        view[:stop - start] = arrays[key][start:stop]
                if table is not None:
                    self.slots.diag[slot][:stop - start] = table[start:stop]
                self._conn.send(("block", slot, start, stop - start))
            self._sent = stop
        self.block_time += time.perf_counter() - began

    def sync(self) -> None:
        """Wait until the writer has written every block handed over (each then is on
        disk, as after `McapRecorder.write_block`)."""
        self._conn.send(("sync",))
        while self._receive(wait=True)[0] != "synced":
            pass

    def close(self, result_metadata: dict[str, str], status: str,
              message: str) -> dict[str, Path]:
        """Finish every file with the run's outcome (`Writer.close`); their paths, by
        format."""
        self._conn.send(("close", result_metadata, str(status), message))
        while True:
            reply = self._receive(wait=True)
            if reply[0] == "closed":
                break
        self.slots = None
        _release(self._writer, healthy=True)
        _, paths, self.writer_time = reply
        return paths

    def abort(self) -> None:
        """Stop the recording: the MCAP stays ``.partial`` (recoverable), the .rrd is removed.
        Returns once the writer is done with both files."""
        healthy = False
        try:
            self._conn.send(("abort",))
            deadline = time.monotonic() + ABORT_WAIT
            while time.monotonic() < deadline:
                if self._conn.poll(0.1):
                    reply = self._receive(wait=True)
                    if reply[0] == "aborted":
                        healthy = True
                        break
        except (OSError, ValueError, WriterError):
            pass
        finally:
            self.slots = None
            if self._writer in _ALL:
                _release(self._writer, healthy=healthy)
            for name in self.names if not healthy else ():  # a writer stopped before it
                if not WRITERS[name].recoverable:  # removed a file no one can recover
                    (self.target.folder / (WRITERS[name].file + PARTIAL_SUFFIX)).unlink(
                        missing_ok=True)
