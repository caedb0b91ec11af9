"""``[episodes]``: how many episodes `fjmj bench` runs per entry, and a ``sample`` table of
key path -> distribution (`model.EpisodesConfig`)."""

from __future__ import annotations

import re

from fjmj.distributions import parse_distribution
from fjmj.scenario.model import EpisodesConfig
from fjmj.scenario.toml import ScenarioError, Table

#: Most episodes a scenario may ask for (each is a run per entry).
MAX_EPISODES = 10_000

#: A scenario key path, e.g. ``reference.amplitude`` or ``disturbance.0.scale``.
KEY_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)+$")


def parse(table: Table) -> EpisodesConfig:
    """``count`` and the ``sample`` table, each key a key path outside [episodes] and outside
    any other sampled key.

    Raises:
        ScenarioError: a bad count, key path or distribution.
    """
    count = table.integer("count", EpisodesConfig.count, low=1, high=MAX_EPISODES)
    sample = table.table("sample")
    pairs = []
    for key in sample.data:
        text = sample.string(key)
        if not KEY_PATH.match(key) or key.split(".")[0] == "episodes":
            raise sample.error(key, "a scenario key path like reference.amplitude (the key "
                                    "of the value that varies)")
        parse_distribution(text, f"{table.file}: {sample.key(key)}", error=ScenarioError)
        pairs.append((key, text))
    sample.finish()
    table.finish()
    keys = [key for key, _ in pairs]
    for key in keys:
        outer = next((k for k in keys if key.startswith(k + ".")), None)
        if outer is not None:
            raise sample.error(key, f"a key outside {outer}, which varies too (one would hide "
                                    "the other)")
    return EpisodesConfig(count=count, samples=tuple(pairs))
