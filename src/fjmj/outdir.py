"""The output folder of one ``fjmj run``, ``fjmj bench`` or ``fjmj sweep``: checked, locked
against a second one, emptied first.

`claim` checks ``--out`` before anything runs (a file, a path under a file or a folder that
cannot be written is a one-line `OutputError`), takes an exclusive lock on it (``flock`` on
``.<name>.lock`` beside it, holding the holder's pid and start time; the kernel drops it when
the holder dies, even by SIGKILL, so a stale lock file never blocks a run) and removes an
earlier run's outputs, summary.json first, so that no file of that run survives, nor passes for
this one if it fails. The run then writes its files there, each under a temporary name renamed
into place, and summary.json last: a folder with summary.json is one complete run. A folder
that holds anything its verb does not write (its `Layout`) is refused rather than emptied; a
bench or sweep that resumes keeps what is there.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from fjmj.errors import UserError, check_name_length
from fjmj.recording.writer import files

#: The files a run writes into its folder, summary.json first (the order they are removed in).
OUTPUTS = ("summary.json", *files())
FIGURES = "figures"  # the folder of the run's PNGs


@dataclass(frozen=True)
class Layout:
    """What one verb writes into its output folder.

    Attributes:
        verb: the command, as messages name it ("fjmj run").
        files: the files, in the order they are removed (the one that marks a complete
            output first).
        pngs: folders holding only the verb's PNGs (emptied on a fresh start).
        trees: folders the verb fills as it likes (the run folders of a bench; removed on a
            fresh start).
    """

    verb: str
    files: tuple[str, ...]
    pngs: tuple[str, ...] = ()
    trees: tuple[str, ...] = ()


RUN = Layout("fjmj run", OUTPUTS, pngs=(FIGURES,))
BENCH = Layout("fjmj bench", ("leaderboard.md", "leaderboard.html", "results.json",
                              "results.csv", "results.parquet", "results.jsonl"),
               pngs=("leaderboard",), trees=("runs",))
SWEEP = Layout("fjmj sweep", ("sweep.md", "results.csv", "results.parquet", "results.jsonl"),
               pngs=("plots",))


class OutputError(UserError, ValueError):
    """An output folder that cannot be used (a file, not writable, in use): one line."""


def lock_path(out: Path) -> Path:
    """The lock file of the output folder `out`: ``.<name>.lock`` beside it."""
    return out.parent / f".{out.name}.lock"


def _real(out: str | Path) -> Path:
    """`out` with symbolic links and ``..`` resolved: one folder, one lock, however named."""
    return Path(os.path.realpath(out))


def check(out: str | Path) -> None:
    """Refuse an `out` that is a file, under a file, or in a folder that cannot be written.

    Raises:
        OutputError: naming `out`, the offending path and what was expected.
    """
    check_name_length(out, "--out")
    given, path = out, Path(os.path.abspath(out))
    if path.exists() and not path.is_dir():
        raise OutputError(f"--out {given}: is a file; expected a folder for the run's outputs")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"--out {given}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"--out {given}: cannot write in {existing} ({_why(existing)})")
    if existing == path and not os.access(path.parent, os.W_OK | os.X_OK):
        raise OutputError(f"--out {given}: cannot write in {path.parent} "
                          f"({_why(path.parent)}), where its lock file goes")


def _why(folder: Path) -> str:
    """Why `folder` cannot be written: a read-only file system, or its permissions."""
    try:
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            return "a read-only file system"
    except OSError:
        pass
    return "permission denied"


def _temporary(name: str, layout: Layout) -> bool:
    """Whether `name` is a temporary file of one of the layout's files (``.<file>.*.tmp``,
    left by a writer that was killed)."""
    return name.endswith(".tmp") and any(name.startswith(f".{f}.") for f in layout.files)


def _foreign(out: Path, layout: Layout = RUN) -> str | None:
    """The first entry of `out` that the layout's verb does not write (None: there is none)."""
    for entry in sorted(out.iterdir()):
        name = entry.name
        real_dir = entry.is_dir() and not entry.is_symlink()
        if name in layout.pngs and real_dir:
            for fig in sorted(entry.iterdir()):
                if not (fig.is_file() and (fig.suffix == ".png" or fig.name.endswith(".tmp.png")
                                           or fig.name.endswith(".png.tmp"))):
                    return f"{name}/{fig.name}"
        elif name in layout.trees and real_dir:
            continue
        elif not ((name in layout.files or _temporary(name, layout)) and entry.is_file()):
            return name
    return None


def clear(out: Path, layout: Layout = RUN) -> None:
    """Remove the outputs of an earlier run of the layout's verb from `out` (the file that
    marks a complete output first)."""
    for name in layout.files:
        (out / name).unlink(missing_ok=True)
    for leftover in out.iterdir():
        if _temporary(leftover.name, layout):
            leftover.unlink(missing_ok=True)
    for folder in (*layout.pngs, *layout.trees):
        shutil.rmtree(out / folder, ignore_errors=True)


def _holder(fd: int) -> str:
    """What the lock file open at `fd` says of its holder (which writes it just after taking
    the lock: read again for up to a second until it has)."""
    for _ in range(100):
        try:
            data = json.loads(os.pread(fd, 4096, 0).decode())
            return f"pid {int(data['pid'])}, started {data['started']}"
        except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError):
            time.sleep(0.01)
    return "pid unknown"


def _lock(out: Path, given: str | Path, verb: str = "fjmj run") -> int:
    """An open descriptor of `out`'s lock file, locked by this process.

    Raises:
        OutputError: another process holds the lock, or the lock file cannot be made.
    """
    path = lock_path(out)
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise OutputError(f"--out {given}: cannot create its lock file {path} "
                              f"({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _holder(fd)
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise OutputError(f"--out {given}: in use by another {verb} ({holder}); wait "
                                  "for it or choose another --out") from None
            raise OutputError(f"--out {given}: cannot lock {path} ({exc.strerror})") from None
        try:  # the holder before us may have removed the file as we opened it: start again
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    started = time.strftime("%Y-%m-%dT%H:%M:%S")
    record = json.dumps({"pid": os.getpid(), "started": started, "out": str(out)}) + "\n"
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, record.encode(), 0)
    except OSError as exc:  # a full disk
        os.close(fd)
        raise OutputError(f"--out {given}: cannot write its lock file {path} "
                          f"({exc.strerror})") from None
    return fd


@contextmanager
def claim(out: str | Path, layout: Layout = RUN, *, keep: bool = False) -> Iterator[Path]:
    """Check `out`, lock it and remove an earlier run's outputs; yields the folder (created).

    The lock is held until the block ends; its file is then removed.

    Args:
        out: the folder.
        layout: what its verb writes there.
        keep: leave an earlier run's outputs in place (a bench or sweep that resumes).

    Raises:
        OutputError: see `check`; `out` is locked by another run; `out` holds files that
            the verb does not write (it is not emptied then).
    """
    check(out)
    given, path = out, _real(out)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {given}: cannot create {path.parent} ({exc.strerror})") from None
    fd = _lock(path, given, layout.verb)
    try:
        if path.exists():
            foreign = _foreign(path, layout)
            if foreign is not None:
                raise OutputError(f"--out {given}: holds {foreign!r}, which {layout.verb} does "
                                  "not write; choose a new or empty folder, or an earlier "
                                  f"{layout.verb.split()[-1]}'s")
            if not keep:
                clear(path, layout)
        try:
            path.mkdir(exist_ok=True)
        except OSError as exc:
            raise OutputError(f"--out {given}: cannot create it ({exc.strerror})") from None
        yield path
    finally:
        try:
            lock_path(path).unlink(missing_ok=True)  # under the lock: see `_lock`
        finally:
            os.close(fd)
