"""Gymnasium and dm_env environments over fjmj's scenario files and its MuJoCo plant.

``import fjmj.envs`` registers the Gymnasium ids (or name the module in the id:
``gymnasium.make("fjmj.envs:fjmj/Scenario-v0", scenario=PATH)``, which imports it first).
The shipped ids run 5 s episodes (``duration=5.0``: run.duration 5 s, the settle time of the
reward and of RMS |z1| at 1.25 s, 25 % as in the files) and set ``max_episode_steps`` = 5000
(the control period is 1 ms); ``gymnasium.make(ID, duration=D, max_episode_steps=round(D /
0.001))`` runs other lengths:

- ``fjmj/Scenario-v0``: any scenario, with the file's own duration and no step limit:
  ``gymnasium.make("fjmj/Scenario-v0", scenario="scenarios/paper_2link.toml",
  overrides=["run.duration=2.0"])``; the overrides are ``fjmj run --set`` assignments.
- ``fjmj/Paper2Link-v0``: the paper's Section 4 simulation (scenarios/paper_2link.toml).
- ``fjmj/Saturation-v0``: the paper's arm with |u| ≤ 10 N·m (scenarios/suite/saturation.toml;
  a normalized action of 1 is the limit).
- ``fjmj/SensorNoise-v0``: seeded Gaussian noise and quantization on every measurement
  (scenarios/suite/sensor_noise.toml).
- ``fjmj/Funnel-v0``: a shrinking exponential funnel of bounds (scenarios/suite/funnel.toml).

Every id takes the keyword arguments of `FjmjEnv` (overrides, plant, normalize_actions,
tracking_weight, control_weight, transient_weight, violation_penalty,
normalize_observations, duration, bench_seed, render_mode). The action is float32 in [−1, 1]
by default; ``reset(seed=i)`` is ``fjmj bench``'s episode i. The observation is a ``Dict`` of
float64 arrays: ``y`` (4n,) the measured state, ``ref`` (5, n) x_d and derivatives,
``margin`` (4, n) the distance to the constraints, ``time`` (1,); `flat` makes it one float32
Box (names: ``env.unwrapped.observation_names``). `DmEnv` is the same environment for dm_env;
`fjmj.envs.safety` gives Safety-Gymnasium's API; `ControllerPolicy` turns a scenario's
controller into a policy; `RecordEpisode` writes each episode as ``fjmj run`` writes a run.
"""

from __future__ import annotations

import gymnasium

from fjmj import data
from fjmj.envs.core import (
    CONTROL_WEIGHT,
    TRACKING_WEIGHT,
    TRANSIENT_WEIGHT,
    UNLIMITED_ACTION_BOUND,
    VIOLATION_PENALTY,
    EnvError,
)
from fjmj.envs.dmenv import DmEnv
from fjmj.envs.gym_env import FjmjEnv, FlatObservation, ResetNeeded, flat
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
#: s, the episode of every shipped id but fjmj/Scenario-v0.
EPISODE_DURATION = 5.0
#: Its control steps (the shipped scenarios' control period is 1 ms).
EPISODE_STEPS = 5000


def _register() -> None:
    for env_id, path in IDS.items():
        if env_id not in gymnasium.registry:
            if path is None:
                gymnasium.register(env_id, entry_point="fjmj.envs.gym_env:FjmjEnv")
            else:
                gymnasium.register(env_id, entry_point="fjmj.envs.gym_env:FjmjEnv",
                                   kwargs={"scenario": str(path),
                                           "duration": EPISODE_DURATION},
                                   max_episode_steps=EPISODE_STEPS)


_register()

__all__ = ["CONTROL_WEIGHT", "EPISODE_DURATION", "EPISODE_STEPS", "IDS", "TRACKING_WEIGHT",
           "TRANSIENT_WEIGHT", "UNLIMITED_ACTION_BOUND", "VIOLATION_PENALTY",
           "ControllerPolicy", "DmEnv", "EnvError", "FjmjEnv", "FlatObservation",
           "RecordEpisode", "ResetNeeded", "flat"]
