"""The scenario × entry mappings the suite-level statistics take, and their one check."""

from __future__ import annotations

from collections.abc import Mapping


def scenario_entries(table: Mapping[str, Mapping], who: str) -> tuple[list[str], list[str]]:
    """(scenarios, entries) of a scenario -> (entry -> value) mapping, the entries in the first
    scenario's order.

    Raises:
        ValueError: no scenarios, no entries, or a scenario whose entries differ from the
            first's; the message starts with `who`.
    """
    if not table:
        raise ValueError(f"{who}: no scenarios")
    scenarios = list(table)
    entries = list(table[scenarios[0]])
    if not entries:
        raise ValueError(f"{who}: scenario {scenarios[0]!r} has no entries")
    for s in scenarios:
        row = table[s]
        if set(row) != set(entries) or len(row) != len(entries):
            raise ValueError(f"{who}: scenario {s!r} has entries {sorted(row)}, "
                             f"{scenarios[0]!r} has {sorted(entries)}")
    return scenarios, entries
