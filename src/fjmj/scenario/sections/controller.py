"""``[controller]``: a registered law (or the command line's plug-in) and its gains, read
from the fields of the law's gains dataclass."""

from __future__ import annotations

from typing import Any

from fjmj.controllers import ControllerSpec, plugins
from fjmj.errors import brief
from fjmj.scenario.fields import read_keys
from fjmj.scenario.toml import Table


def parse(table: Table, n: int,
          plugin: tuple[str, ControllerSpec] | None) -> tuple[str, ControllerSpec, Any]:
    """(kind, spec, gains) of [controller] for an n-joint robot (gains None for a law that
    has none); `plugin`: the command line's (path, spec), which the table's kind gives way
    to.

    Raises:
        ScenarioError: an unknown kind, an unknown key or a bad gain.
    """
    if plugin is not None:
        kind, spec = plugin
        table.raw("kind")
    else:
        kind = table.string("kind", "paper")
        spec = plugins.lookup(kind)
        if spec is None:  # a built-in kind never reads the installed entry points
            known = plugins.known_kinds()
            raise table.error("kind", f"one of {', '.join(map(repr, known))}, got {brief(kind)}")
    if spec.gains is None:
        table.finish()
        return kind, spec, None
    return kind, spec, read_keys(table, spec.gains, n, f"controller {kind!r}")
