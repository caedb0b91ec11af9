"""A dataclass read from a TOML table through its fields: each key parsed by its field's type
and checked against its field's metadata, so that a section or a variant is declared once, as
a dataclass.

A field's TOML key is its name or ``metadata["toml"]``. Its type (the annotation's text)
chooses the reader (`read_field`):

- ``int``: an integer, in [``low``, ``high``] when given;
- ``float``: a finite number, in [``low``, ``high``] (``low_open``: low excluded);
- ``str``: a string, one of ``choices`` when given;
- `observers.ObserverParams`: the sub-table of the same name;
- anything else: a number or a (nested) list of numbers, as float or ndarray.

A section's fields (`read_section`) may also be

- ``float | None``: a number as for ``float``, None when the file leaves it out;
- ``tuple[str, ...]``: a list of strings from ``choices``, each kept once;
- ``tuple[float, ...] | None``: a list of ``length(context)`` finite numbers, each in
  ``low``/``low_open`` (the error names ``unit``), None when left out;

and declare ``default(field default, context)``, the value of a key the file leaves out, and
``check(value, context, given) -> expected text or None``, run on the value just read
(`given`: the file sets the key).
``context`` holds what the section depends on (e.g. ``n``, the number of joints).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from fjmj import observers
from fjmj.scenario.toml import Table, error


def read_field(table: Table, key: str, field: dataclasses.Field, default: Any) -> Any:
    """The value of `key` parsed as `field` declares (`default` when the file leaves it out),
    for the types every table shares: int, float, str, `observers.ObserverParams`, and
    numbers for any other.

    Raises:
        ScenarioError: a value of the wrong type or out of the field's range.
    """
    ftype, meta = str(field.type), field.metadata
    if ftype == "int":
        return table.integer(key, default, low=meta.get("low"), high=meta.get("high"))
    if ftype == "float":
        return table.number(key, default, low=meta.get("low"),
                            low_open=meta.get("low_open", False), high=meta.get("high"))
    if ftype == "str":
        return table.string(key, default, choices=meta.get("choices"))
    if ftype.endswith("ObserverParams"):
        return _observer(table.table(key), field.default_factory())
    return table.numbers(key)


def _read_section_field(table: Table, key: str, field: dataclasses.Field, default: Any,
                        context: Mapping[str, Any]) -> Any:
    """`read_field`, and the types of sections' fields: ``float | None``, ``tuple[str, ...]`` and
    ``tuple[float, ...] | None``."""
    ftype, meta = str(field.type), field.metadata
    if ftype == "float | None":
        if table.raw(key) is None:
            return None
        return table.number(key, low=meta.get("low"), low_open=meta.get("low_open", False),
                            high=meta.get("high"))
    if ftype == "tuple[str, ...]":
        return table.strings(key, default, choices=meta["choices"])
    if ftype == "tuple[float, ...] | None":
        length = meta["length"](context)
        arr = table.numbers(key, length=length)
        if arr is None:
            return None
        low = meta.get("low")
        if low is not None and (arr <= low if meta.get("low_open") else arr < low).any():
            sign = ">" if meta.get("low_open") else ">="
            raise table.error(key, f"{length} numbers {sign} {low:g} ({meta['unit']})")
        return tuple(arr.tolist())
    return read_field(table, key, field, default)


def read_section(table: Table, cls: type, **context: Any) -> Any:
    """cls(**keys) from a section's table: each field read in the order of declaration (its
    default when left out) and checked (its ``check``), then the unknown keys refused.

    Raises:
        ScenarioError: a bad value, a failed check or an unknown key ("no such key here").
    """
    values = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        key, meta = _key(f), f.metadata
        default = meta["default"](f.default, context) if "default" in meta else f.default
        values[f.name] = value = _read_section_field(table, key, f, default, context)
        expected = meta["check"](value, context, table.has(key)) if "check" in meta else None
        if expected is not None:
            raise table.error(key, expected)
    table.finish()
    return cls(**values)


def read_keys(table: Table, cls: type, n: int, what: str, *, extra: dict | None = None) -> Any:
    """cls(n=n, **keys) (``n`` when cls takes it) from the keys the table gives, in the file's
    order; `extra` adds keyword arguments. `what` names cls in the error of an unknown key,
    which lists the known ones; cls's own ValueError or TypeError names the table.

    Raises:
        ScenarioError: an unknown key, a bad value, or cls refusing the values.
    """
    fields = {_key(f): f for f in dataclasses.fields(cls) if f.init and f.name != "n"}
    takes_n = any(f.name == "n" for f in dataclasses.fields(cls))
    kwargs: dict[str, Any] = dict(extra or {})
    for key in list(table.data):
        if key == "kind":
            continue
        if key not in fields:
            raise table.error(key, f"one of the keys of {what}: {', '.join(sorted(fields))}"
                              " (unknown key)")
        kwargs[fields[key].name] = read_field(table, key, fields[key], None)
    table.finish()
    try:
        return cls(n=n, **kwargs) if takes_n else cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise error(table.file, table.path, str(exc)) from None


def read_variant(table: Table, registry: dict, n: int, *, extra: dict | None = None) -> Any:
    """registry[kind](n=n, **keys) for the table's ``kind`` (`read_keys`).

    Raises:
        ScenarioError: an unknown kind, an unknown key or a bad value.
    """
    kind = table.string("kind", choices=sorted(registry))
    return read_keys(table, registry[kind], n, f"kind {kind!r}", extra=extra)


def _key(field: dataclasses.Field) -> str:
    """The TOML key of `field`."""
    return field.metadata.get("toml", field.name)


def _observer(table: Table, default: observers.ObserverParams) -> observers.ObserverParams:
    """[controller.observer]: kind and gain (1 for the paper's observer)."""
    kind = table.string("kind", default.kind, choices=observers.OBSERVER_KINDS)
    gain = table.number("gain", default.gain if kind == default.kind else 1.0, low=0.0,
                        low_open=True)
    table.finish()
    if kind == "paper" and gain != 1.0:
        raise table.error("gain", "1 for the paper's observer (eq. (5) has l g2 = I)")
    return observers.ObserverParams(kind=kind, gain=gain)
