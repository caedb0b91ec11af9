"""The strict TOML reader of scenario files: text in, a document of tables out, and every error
a one-line `ScenarioError` naming the file and the key path ('FILE: key.path: expected ...').

`Table` hands out a table's keys one by one, each checked for its type and range, and refuses
the keys no one asked for.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from fjmj.errors import MAX_MESSAGE, UserError, brief, one_line

#: Largest scenario file read, in bytes: a scenario is a few kB of text written by a person;
#: this only stops a wrong path (a disk image, /dev/zero) from being read into memory.
MAX_FILE_BYTES = 16 * 2**20

#: Deepest nesting of tables and arrays accepted (a scenario needs 4: controller.observer.kind,
#: or the rows of controller.k); deeper documents would overflow Python's stack in the parser.
MAX_DEPTH = 32


class ScenarioError(UserError, ValueError):
    """A user error in a scenario file, as one line: 'FILE: key.path: expected ...'."""


def shown(file: str) -> str:
    """A file name as errors show it: one line, at most 120 characters."""
    return one_line(file, 120)


def error(file: str, key: str, text: str, *, sep: str = ": ") -> ScenarioError:
    """'FILE: KEY: TEXT' (`sep` between key and text) on one line of at most MAX_MESSAGE
    characters: the key path is shortened (a key may be long, or hold a newline), then the
    text."""
    head = f"{file}: {one_line(key or '<root>', 80)}{sep}"
    return ScenarioError(head + one_line(text, max(40, MAX_MESSAGE - len(head))))


def read_text(path: str | Path) -> str:
    """The UTF-8 text of a scenario file (newlines made \\n, as Python's text mode does).

    Raises:
        ScenarioError: the file cannot be read, is larger than MAX_FILE_BYTES or is not UTF-8.
    """
    file = shown(str(path))
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{file}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(f"{file}: not a scenario file: larger than {MAX_FILE_BYTES >> 20} "
                            "MiB")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{file}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                            f"{exc.start}); a scenario is a TOML file") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def parse_toml(text: str, file: str) -> dict:
    """The document of a scenario's TOML `text` (`file`: the name errors show).

    Raises:
        ScenarioError: text that is not TOML, or is nested too deep for the parser.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{file}: not valid TOML: {one_line(str(exc), 200)}") from None
    except RecursionError:
        raise ScenarioError(f"{file}: not valid TOML here: tables or arrays nested deeper "
                            f"than {MAX_DEPTH} levels") from None


def check_depth(data: dict, file: str) -> None:
    """Refuse a document nested deeper than MAX_DEPTH (what the loader recurses into must fit
    Python's stack; an override can nest as deep as its key path).

    Raises:
        ScenarioError: a table or array deeper than MAX_DEPTH levels.
    """
    stack = [(data, 0)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(f"{file}: not valid here: tables or arrays nested deeper than "
                                f"{MAX_DEPTH} levels")
        children = node.values() if isinstance(node, dict) else node
        stack.extend((child, depth + 1) for child in children if isinstance(child, dict | list))


class Table:
    """A TOML table being consumed key by key; unknown leftovers are errors (`finish`).

    Attributes:
        data: the table as `tomllib` returns it.
        path: its key path in the document ("" for the root), e.g. ``controller.observer``.
        file: the file name errors show.
        used: the keys read so far.
    """

    def __init__(self, data: Any, path: str, file: str) -> None:
        if not isinstance(data, dict):
            raise error(file, path, "expected a table")
        self.data, self.path, self.file, self.used = data, path, file, set()

    def key(self, key: str) -> str:
        """The key path of `key` in this table."""
        key = key or '""'  # TOML's spelling of the empty key
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, expected: str) -> ScenarioError:
        """'FILE: path.key: expected EXPECTED'."""
        return error(self.file, self.key(key), f"expected {expected}")

    def has(self, key: str) -> bool:
        """True when the file gives `key`."""
        return key in self.data

    def raw(self, key: str, default: Any = None) -> Any:
        """The value of `key` as parsed (`default` when absent), marked as read."""
        self.used.add(key)
        return self.data.get(key, default)

    def table(self, key: str, *, required: bool = False) -> Table:
        """The sub-table `key` (empty when absent, unless `required`)."""
        if key not in self.data and required:
            raise self.error(key, "a table (section missing)")
        return Table(self.raw(key, {}), self.key(key), self.file)

    def string(self, key: str, default: str | None = None, *, choices=None) -> str:
        """A string (one of `choices` if given)."""
        value = self.raw(key, default)
        if value is None:
            raise self.error(key, "a string (missing)")
        if not isinstance(value, str):
            raise self.error(key, f"a string, got {type(value).__name__} {brief(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"one of {', '.join(map(repr, choices))}, got {brief(value)}")
        return value

    def strings(self, key: str, default: tuple[str, ...], *, choices) -> tuple[str, ...]:
        """A list of strings from `choices`, each kept once in its first place."""
        value = self.raw(key, list(default))
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(key, f"a list of strings from {', '.join(map(repr, choices))}")
        for item in value:
            if item not in choices:
                raise self.error(key, f"names from {', '.join(map(repr, choices))}, "
                                 f"got {brief(item)}")
        return tuple(dict.fromkeys(value))

    def number(self, key: str, default: float | None = None, *, low: float | None = None,
               low_open: bool = False, high: float | None = None) -> float:
        """A finite float in [low, high] (low excluded when `low_open`)."""
        value = self.raw(key, default)
        if value is None:
            raise self.error(key, "a number (missing)")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"a number, got {type(value).__name__} {brief(value)}")
        try:
            value = float(value)
        except OverflowError:  # an integer beyond float64 (TOML's parser keeps every digit)
            raise self.error(key, f"a finite number, got {brief(value)}") from None
        if not math.isfinite(value):
            raise self.error(key, f"a finite number, got {value}")
        if low is not None and (value <= low if low_open else value < low):
            raise self.error(key, f"a number {'>' if low_open else '>='} {low:g}, got {value:g}")
        if high is not None and value > high:
            raise self.error(key, f"a number <= {high:g}, got {value:g}")
        return value

    def integer(self, key: str, default: int, *, low: int | None = None,
                high: int | None = None) -> int:
        """A 64-bit integer in [low, high]."""
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"an integer, got {type(value).__name__} {brief(value)}")
        if low is not None and value < low:
            raise self.error(key, f"an integer >= {low}, got {brief(value)}")
        if not -2**63 <= value < 2**63:  # TOML integers are 64-bit; tomllib keeps any size
            raise self.error(key, f"a 64-bit integer (at most 2^63 - 1), got {brief(value)}")
        if high is not None and value > high:
            raise self.error(key, f"an integer <= {high}, got {value}")
        return value

    def numbers(self, key: str, default: Any = None, *, length: int | None = None) -> Any:
        """A number or a (nested) list of numbers, as float or ndarray (None when absent);
        `length`: a flat list of that many numbers."""
        value = self.raw(key, default)
        if value is None:
            return None
        arr = _numeric(value)
        if arr is None:
            raise self.error(key, f"a number or a list of numbers, got {brief(value)}")
        if not np.all(np.isfinite(arr)):
            raise self.error(key, "finite numbers")
        if length is not None and (arr.ndim != 1 or arr.shape[0] != length):
            raise self.error(key, f"a list of {length} numbers, got {brief(value)}")
        return arr

    def finish(self) -> None:
        """Refuse the first key (in sorted order) that no one read."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], "no such key here (unknown key)")


def _numeric(value: Any) -> np.ndarray | None:
    """`value` (a number or nested lists of numbers) as a float64 array, or None."""
    def ok(v: Any) -> bool:
        if isinstance(v, list):
            return all(ok(e) for e in v)
        return isinstance(v, int | float) and not isinstance(v, bool)

    if not ok(value):
        return None
    try:
        return np.array(value, dtype=np.float64)
    except (ValueError, OverflowError):  # ragged, or an integer beyond float64
        return None
