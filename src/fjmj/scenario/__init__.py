"""Scenarios: a strict TOML file loaded into frozen dataclasses, or a one-line `ScenarioError`.

Every error names the file, the key path and what was expected. The modules, each importing
only those listed before it: `toml` (the reader and its errors), `checks` (physics and
consistency), `model_cache` (the models compiled while checking), `model` (the dataclasses),
`fields` (a dataclass read from a table), `sections` (the tables that need code of their
own), `overrides` (``--set``) and `loader` (file, text or document to `Scenario`).
"""

from fjmj.scenario.checks import (
    MAX_MASS_CONDITION,
    MAX_RUN_BYTES,
    MAX_STRIDE,
    STABILITY_LIMIT,
    run_bytes_per_step,
)
from fjmj.scenario.loader import load_scenario, loads, parse_scenario, resolve
from fjmj.scenario.model import (
    MAX_TIMESTEP,
    MIN_TIMESTEP,
    OUTPUTS,
    EpisodesConfig,
    MetricsConfig,
    PlantConfig,
    RecordConfig,
    RunConfig,
    Scenario,
)
from fjmj.scenario.model_cache import CHECKED_MODELS, ModelCache
from fjmj.scenario.overrides import apply_override
from fjmj.scenario.sections.episodes import MAX_EPISODES
from fjmj.scenario.sections.robot import PRESET_OVERRIDES
from fjmj.scenario.toml import MAX_DEPTH, MAX_FILE_BYTES, ScenarioError, read_text

__all__ = [
    "CHECKED_MODELS", "MAX_DEPTH", "MAX_EPISODES", "MAX_FILE_BYTES", "MAX_MASS_CONDITION",
    "MAX_RUN_BYTES", "MAX_STRIDE", "MAX_TIMESTEP", "MIN_TIMESTEP", "OUTPUTS",
    "PRESET_OVERRIDES", "STABILITY_LIMIT", "EpisodesConfig", "MetricsConfig", "ModelCache",
    "PlantConfig", "RecordConfig", "RunConfig", "Scenario", "ScenarioError", "apply_override",
    "load_scenario", "loads", "parse_scenario", "read_text", "resolve", "run_bytes_per_step",
]
