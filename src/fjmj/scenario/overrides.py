"""``--set path.to.key=value``: one assignment applied to a parsed TOML document."""

from __future__ import annotations

import tomllib

from fjmj.errors import brief, one_line
from fjmj.scenario.toml import ScenarioError


def apply_override(data: dict, assignment: str, *, file: str) -> None:
    """Apply one ``path.to.key=value`` override to `data` in place; the value is parsed as
    one TOML value (text that is not exactly one TOML value is taken as a string). A key that
    is a whole number indexes a list (``disturbance.0.scale``); missing tables are made.

    Raises:
        ScenarioError: no "=", an index out of range, or a key under a value that is not a
            table.
    """
    if "=" not in assignment:
        raise ScenarioError(f"{file}: --set {brief(assignment)}: expected path.to.key=value")
    path, _, text = assignment.partition("=")
    keys = path.strip().split(".")
    shown = one_line(path.strip(), 80)
    try:
        doc = tomllib.loads(f"v = {text.strip()}")
        value = doc["v"] if len(doc) == 1 else text.strip()
    except (tomllib.TOMLDecodeError, RecursionError):
        value = text.strip()
    node = data
    for i, key in enumerate(keys[:-1]):
        if key.isascii() and key.isdigit() and isinstance(node, list):
            if int(key) >= len(node):
                raise ScenarioError(f"{file}: --set {shown}: index {key} out of range "
                                    f"(the list has {len(node)} items)")
            node = node[int(key)]
            continue
        if not isinstance(node, dict):
            raise ScenarioError(f"{file}: --set {shown}: {one_line('.'.join(keys[:i]), 80)} "
                                "is not a table")
        node = node.setdefault(key, {})
    if not isinstance(node, dict):
        raise ScenarioError(f"{file}: --set {shown}: {one_line('.'.join(keys[:-1]), 80)} is "
                            "not a table")
    node[keys[-1]] = value
