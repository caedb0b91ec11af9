"""``[[disturbance]]``: the array of disturbance tables, each a joint-space signal
(`fjmj.disturbances.SIGNALS`) or a force at a link tip (`fjmj.disturbances.CARTESIAN`)."""

from __future__ import annotations

from fjmj.disturbances import CARTESIAN, SIGNALS
from fjmj.scenario.fields import read_variant
from fjmj.scenario.toml import Table


def parse(root: Table, n: int) -> tuple[tuple, tuple]:
    """(joint-space parts, tip forces) of the document's ``disturbance`` array for an n-joint
    robot; a noise part without a seed of its own takes run.seed.

    Raises:
        ScenarioError: not an array of tables, or a bad table.
    """
    items = root.raw("disturbance", [])
    if not isinstance(items, list):
        raise root.error("disturbance", "an array of tables ([[disturbance]])")
    seed = _peek_seed(root)
    joint, tip = [], []
    for i, item in enumerate(items):
        table = Table(item, f"disturbance[{i}]", root.file)
        kind = item.get("kind") if isinstance(item, dict) else None
        kind = kind if isinstance(kind, str) else None
        if kind in CARTESIAN:
            tip.append(read_variant(table, CARTESIAN, n))
        else:  # the merged registry only makes an unknown kind's error list every kind
            extra = {"seed": seed} if kind == "noise" and "seed" not in item else None
            joint.append(read_variant(table, {**SIGNALS, **CARTESIAN}, n,
                                      extra=extra))
    return tuple(joint), tuple(tip)


def _peek_seed(root: Table) -> int:
    """run.seed before the run section is parsed (disturbances take it as their default)."""
    run = root.data.get("run", {})
    seed = run.get("seed", 0) if isinstance(run, dict) else 0
    return seed if isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0 else 0
