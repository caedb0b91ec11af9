"""Gymnasium and dm_env environments over fjmj's scenario files and its MuJoCo plant.

``import fjmj.envs`` registers the Gymnasium ids (or name the module in the id:
``gymnasium.make("fjmj.envs:fjmj/Scenario-v0", scenario=PATH)``, which imports it first):

- ``fjmj/Scenario-v0``: any scenario, ``gymnasium.make("fjmj/Scenario-v0",
  scenario="scenarios/paper_2link.toml", overrides=["run.duration=2.0"])``; the overrides
  are ``fjmj run --set`` assignments.
- ``fjmj/Paper2Link-v0``: the paper's Section 4 simulation (scenarios/paper_2link.toml).
- ``fjmj/Saturation-v0``: the paper's arm with |u| ≤ 10 N·m (scenarios/suite/saturation.toml;
  the one family with plant.ctrl_limit, so ``normalize_actions=True`` works as is).
- ``fjmj/SensorNoise-v0``: seeded Gaussian noise and quantization on every measurement
  (scenarios/suite/sensor_noise.toml; the seed of ``reset`` drives the noise).
- ``fjmj/Funnel-v0``: a shrinking exponential funnel of bounds (scenarios/suite/funnel.toml).

Every id takes the keyword arguments of `FjmjEnv` (overrides, plant, normalize_actions,
tracking_weight, control_weight). The observation is a ``Dict`` of float64 arrays: ``y``
(4n,) the measured state, ``ref`` (5, n) x_d and derivatives, ``margin`` (4, n) the distance
to the constraints, ``time`` (1,); `flat` (gymnasium's ``FlattenObservation``) makes it one
Box. `DmEnv` is the same environment for dm_env; `ControllerPolicy` turns a scenario's
controller into a policy; `RecordEpisode` writes each episode as ``fjmj run`` writes a run.
"""

from __future__ import annotations

import gymnasium

from fjmj import data
from fjmj.envs.core import CONTROL_WEIGHT, TRACKING_WEIGHT, UNLIMITED_ACTION_BOUND, EnvError
from fjmj.envs.dmenv import DmEnv
from fjmj.envs.gym_env import FjmjEnv, ResetNeeded, flat
from fjmj.envs.policy import ControllerPolicy
from fjmj.envs.recording import RecordEpisode

#: The shipped scenarios (package data; `fjmj.data`).
SCENARIOS = data.SCENARIOS
#: Registered id -> scenario file (None: the caller gives ``scenario=``).
IDS = {
    "fjmj/Scenario-v0": None,
    "fjmj/Paper2Link-v0": SCENARIOS / "paper_2link.toml",
    "fjmj/Saturation-v0": SCENARIOS / "suite" / "saturation.toml",
    "fjmj/SensorNoise-v0": SCENARIOS / "suite" / "sensor_noise.toml",
    "fjmj/Funnel-v0": SCENARIOS / "suite" / "funnel.toml",
}


def _register() -> None:
    for env_id, path in IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="fjmj.envs.gym_env:FjmjEnv",
                               kwargs={} if path is None else {"scenario": str(path)})


_register()

__all__ = ["CONTROL_WEIGHT", "IDS", "TRACKING_WEIGHT", "UNLIMITED_ACTION_BOUND",
           "ControllerPolicy", "DmEnv", "EnvError", "FjmjEnv", "RecordEpisode", "ResetNeeded",
           "flat"]
