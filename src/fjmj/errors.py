"""The base of every error a user can cause (bad file, bad argument): one line, exit code 2.

A user error's text is one line of at most `MAX_MESSAGE` characters; `brief` and `one_line`
shorten the values and names that go into it (a value can be a 200 000-element list, a key
can hold a newline).
"""

from __future__ import annotations

#: Longest user error message, in characters (the project's rule for one-line errors).
MAX_MESSAGE = 300

#: Longest rendering of one value or name inside a message (a message names a file, a key and
#: what was expected besides it, all in MAX_MESSAGE characters).
MAX_VALUE = 60


class UserError(Exception):
    """An error the user caused; its text is one line, shown as is, and the CLI exits 2."""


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
