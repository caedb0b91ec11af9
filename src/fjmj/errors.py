"""The base of every error a user can cause (bad file, bad argument): one line, exit code 2.

A user error's text is one line of at most `MAX_MESSAGE` characters; `brief` and `one_line`
shorten the values and names that go into it (a value can be a 200 000-element list, a key
can hold a newline).
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

#: Longest user error message, in characters (the project's rule for one-line errors).
MAX_MESSAGE = 300

#: Longest rendering of one value or name inside a message (a message names a file, a key and
#: what was expected besides it, all in MAX_MESSAGE characters).
MAX_VALUE = 60


class UserError(Exception):
    """An error the user caused; its text is one line, shown as is, and the CLI exits 2."""


#: errno values of an OSError that the file system or its owner caused, not fjmj (full,
#: over quota, a file size limit, read-only, failing, not permitted): the CLI says them in one
#: line and exits 2 (`storage_message`); the recording writer passes them on as they were.
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO,
                            errno.EACCES, errno.EPERM})


def with_filename(exc: OSError, path) -> OSError:
    """`exc`, naming `path` when it names no file (a write or a flush that failed on a full
    disk names none)."""
    if exc.filename is not None or path is None:
        return exc
    return OSError(exc.errno, exc.strerror, os.fspath(path))


def storage_message(exc: OSError) -> str | None:
    """One line for an OSError in `STORAGE_ERRNOS` ("cannot write FILE: No space left on
    device"), or None for any other."""
    if exc.errno not in STORAGE_ERRNOS:
        return None
    # The system's words (pyarrow's and others' wrap them); an I/O error keeps its own.
    what = (exc.strerror or os.strerror(exc.errno)) if exc.errno == errno.EIO else \
        os.strerror(exc.errno)
    where = f"cannot write {one_line(str(exc.filename), 160)}" if exc.filename else \
        "cannot write its outputs"
    return f"{where}: {what}"


def one_line(text: str, limit: int = MAX_VALUE) -> str:
    """`text` on one printable line of at most `limit` characters (escaped as Python writes a
    string's non-printable characters, cut with "…" and its length when too long)."""
    text = str(text)
    shown = text if text.isprintable() else repr(text)[1:-1]
    if len(shown) <= limit:
        return shown
    tail = f"… ({len(text)} characters)"
    return shown[: max(0, limit - len(tail))] + tail


def brief(value: object, limit: int = MAX_VALUE) -> str:
    """repr(value) on one line of at most about `limit` characters.

    A long list keeps its first items and says how many it has, e.g. ``[1.0, 2.0, … 200000
    values]``; a long string keeps its start and says its length; anything else is cut.
    """
    if isinstance(value, list | tuple):
        text = repr(list(value))
        if len(text) <= limit and text.isprintable():
            return text
        tail = f"… {len(value)} value{'s' if len(value) != 1 else ''}]"
        items: list[str] = []
        used = 1 + len(tail)  # "[" and the tail
        for item in value:  # each item once, in the room left: linear in the nesting depth
            room = limit - used - 2  # ", " after it
            if room < 1:
                break
            shown = brief(item, room)
            if used + len(shown) + 2 > limit:
                break
            items.append(shown)
            used += len(shown) + 2
        return "[" + "".join(f"{item}, " for item in items) + tail
    if isinstance(value, str):
        text = repr(value)
        if len(text) <= limit:
            return text
        tail = f"…' ({len(value)} characters)"
        return text[: max(1, limit - len(tail))] + tail
    text = repr(value)
    return text if len(text) <= limit and text.isprintable() else one_line(text, limit)


#: The longest name of one path component on Linux (NAME_MAX).
NAME_MAX = 255


def check_output_path(path: str | os.PathLike, flag: str = "", *, example: str | None = None,
                      make_parents: bool = False) -> Path:
    """The file `path` as an output may be written to: a name that fits, not a folder, in a
    folder that exists (or, with `make_parents`, under no file), and either not there yet or
    a regular file. A device, a FIFO, a socket or a symbolic link there is refused (writing
    to a temporary name and renaming it into place would replace it with a file); so is a
    name too long for the file system. Every command that writes a file checks it here.

    Args:
        path: the file to write.
        flag: how the message names it ("-o", "--save").
        example: a file name to suggest when `path` is a folder (e.g. "run.mcap").
        make_parents: the caller makes the missing folders: only a file in the way is refused.

    Raises:
        UserError: one line naming `flag`, the path and what is wrong.
    """
    given = check_name_length(path, flag)
    shown = f"{flag} {one_line(str(path), 120)}".strip()
    try:
        mode = os.lstat(given).st_mode
    except (FileNotFoundError, NotADirectoryError):  # nothing there
        mode = None
    except OSError as exc:
        raise UserError(f"{shown}: cannot use it ({exc.strerror})") from None
    if mode is not None and stat.S_ISDIR(mode):
        hint = f", e.g. {one_line(str(given / example), 120)}" if example else ""
        raise UserError(f"{shown}: is a folder; give the file to write{hint}")
    if mode is not None and not stat.S_ISREG(mode):
        kind = ("a symbolic link" if stat.S_ISLNK(mode)
                else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
                else "a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "not a regular file")
        raise UserError(f"{shown}: is {kind}; expected a regular file to write (it would be "
                        "replaced)")
    parent = given.parent if str(given.parent) else Path(".")
    above = parent
    while make_parents and not above.exists() and above != above.parent:
        above = above.parent
    if above.exists() and not above.is_dir():
        raise UserError(f"{shown}: {one_line(str(above), 80)} is a file, not a folder")
    if not above.exists():
        raise UserError(f"{shown}: the folder {one_line(str(parent), 80)} does not exist")
    return given


def check_name_length(path: str | os.PathLike, flag: str = "") -> Path:
    """`path`, unless one of its names is longer than the file system takes (every call on
    it would fail with ENAMETOOLONG).

    Raises:
        UserError: one line naming `flag`, the path and the name's length.
    """
    given = Path(path)
    for part in given.parts:
        if len(os.fsencode(part)) > NAME_MAX:
            raise UserError(f"{flag} {one_line(str(path), 120)}: a name of "
                            f"{len(os.fsencode(part))} bytes; the file system takes at most "
                            f"{NAME_MAX}".strip())
    return given


def umask() -> int:
    """This process's file mode creation mask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
