"""The console script's standard streams: closed ones, and a standard output that fails.

`guard` runs first in the ``fjmj`` console script. A closed standard input, output or error
(``>&-``) gets /dev/null on its descriptor, so that no file fjmj opens later can take descriptor
0, 1 or 2 and receive what is written there; a closed standard output is refused (the report of
what was written would vanish). A standard output that fails (``> /dev/full``, a full disk)
raises an OSError naming it, which the CLI says in one line (exit 2). `flush` ends a process
without a traceback from a stream that cannot take its last bytes.
"""

from __future__ import annotations

import contextlib
import os
import sys

from fjmj.errors import with_filename

#: How a failing standard output is named in the one-line error.
STDOUT = "standard output"


class _Named:
    """A text stream whose write and flush errors name it (an OSError from them has no file
    name); everything else is the stream's own."""

    def __init__(self, stream, name: str) -> None:
        self._stream, self._name = stream, name

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise with_filename(exc, self._name) from None

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            raise with_filename(exc, self._name) from None

    def __getattr__(self, attr: str):
        return getattr(self._stream, attr)


def _closed(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return True
    return False


def guard() -> str | None:
    """Open /dev/null on each closed standard descriptor, name standard output's write errors;
    the one-line reason to refuse the command (standard output closed), or None."""
    closed = [fd for fd in (0, 1, 2) if _closed(fd)]
    for fd in closed:  # in order: os.open takes the lowest free descriptor
        got = os.open(os.devnull, os.O_RDWR)
        if got != fd:
            os.dup2(got, fd)
            os.close(got)
    if 2 in closed:
        sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace",
                          closefd=False)
    if 1 in closed:
        return ("standard output is closed (>&-): fjmj reports what it wrote there; give it a "
                "file, or /dev/null")
    if sys.stdout is not None:
        sys.stdout = _Named(sys.stdout, STDOUT)
    return None


def flush() -> None:
    """Flush standard output and error, dropping what they cannot take (the error was said,
    and the process is ending)."""
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
