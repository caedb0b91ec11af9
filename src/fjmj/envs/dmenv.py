"""The dm_env environment over a scenario file: `DmEnv`, the same core as `FjmjEnv`."""

from __future__ import annotations

from pathlib import Path

import dm_env
import numpy as np
from dm_env import specs

from fjmj.envs.core import (
    CONTROL_WEIGHT,
    RUNNING,
    TRACKING_WEIGHT,
    TRANSIENT_WEIGHT,
    VIOLATION_PENALTY,
    EnvCore,
    EnvError,
    draw_seed,
)
from fjmj.scenario import Scenario


class DmEnv(dm_env.Environment):
    """A scenario's plant as a `dm_env.Environment`; actions, reward, episodes and seeds are
    `FjmjEnv`'s (see its docstring for units and defaults).

    observation_spec(): a dict of 1-D float64 `specs.Array`s, so that a consumer that
    concatenates observations (Acme's ``ConcatObservationWrapper``) can: ``margin`` (4n,),
    ``ref`` (5n,) (FjmjEnv's (4, n) and (5, n), row-major), ``y`` (4n,), and ``time`` (1,)
    in [0, run.duration] (`specs.BoundedArray`). Nothing else is in it: the cost, the status
    and the reward's terms are the step's extras (`extras`, the dm_env counterpart of
    Gymnasium's info, Acme's ``extras`` pattern). With ``cost_in_observation`` the
    observation also has ``cost`` () in [0, 1] (the layout of earlier versions).
    action_spec(): `specs.BoundedArray` (n,) float32 "action" ([−1, 1], u = action · τ, or
    N·m with normalize_actions=False). TimeSteps: FIRST (reward and discount None) from
    reset(); MID with discount 1.0; LAST with discount 0.0 when the episode terminates (a
    violation or a divergence) and 1.0 when it is truncated at run.duration. As dm_env
    prescribes, step() on a fresh environment or after a LAST step starts a new episode (its
    action ignored).

    Episode seeds: the first episode is ``fjmj bench``'s episode `seed` (None: the scenario as
    written); each later one's index is drawn from a generator seeded with the first's run.seed
    (None) or `seed`, the same sequence as `FjmjEnv`'s ``reset(seed=s)`` followed by
    ``reset()`` calls.

    Args:
        scenario, overrides, plant, normalize_actions, tracking_weight, control_weight,
            transient_weight, violation_penalty, normalize_observations, duration,
            bench_seed: as for `FjmjEnv`.
        seed: the first episode's bench index (an int >= 0), or None.
        cost_in_observation: put ``cost`` in the observation as well.

    Raises:
        EnvError: a bad argument (as `FjmjEnv`, or a seed that is not an int >= 0); at
            step, an action that is not (n,) finite numbers.
        ScenarioError: the scenario file cannot be read or is invalid.
    """

    def __init__(self, scenario: str | Path | Scenario, *, overrides=(), plant: str | None = None,
                 normalize_actions: bool = True, tracking_weight: float = TRACKING_WEIGHT,
                 control_weight: float = CONTROL_WEIGHT,
                 transient_weight: float = TRANSIENT_WEIGHT,
                 violation_penalty: float = VIOLATION_PENALTY,
                 normalize_observations: bool = False, duration: float | None = None,
                 bench_seed: int = 0, seed: int | None = None,
                 cost_in_observation: bool = False) -> None:
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                                 or seed < 0):
            raise EnvError(f"seed: expected an int >= 0 or None, got {seed!r}")
        self.core = core = EnvCore(scenario, overrides=overrides, plant=plant,
                                   normalize_actions=normalize_actions,
                                   tracking_weight=tracking_weight,
                                   control_weight=control_weight,
                                   transient_weight=transient_weight,
                                   violation_penalty=violation_penalty,
                                   normalize_observations=normalize_observations,
                                   duration=duration, bench_seed=bench_seed)
        self._first = seed
        self._rng: np.random.Generator | None = None
        self._running = False
        self._cost_in_observation = bool(cost_in_observation)
        #: The last TimeStep's extras: cost, status, step, the reward's terms, the violation.
        self.extras: dict = {}
        n = core.n
        top = 1.0 if core.normalize_observations else core.end_time
        spec = {
            "margin": specs.Array((4 * n,), np.float64, name="margin"),
            "ref": specs.Array((5 * n,), np.float64, name="ref"),
            "time": specs.BoundedArray((1,), np.float64, 0.0, top, name="time"),
            "y": specs.Array((4 * n,), np.float64, name="y"),
        }
        if self._cost_in_observation:
            spec = {"cost": specs.BoundedArray((), np.float64, 0.0, 1.0, name="cost"), **spec}
        self._observation_spec = spec
        self._action_spec = specs.BoundedArray((n,), np.float32,
                                               -core.action_bound.astype(np.float32),
                                               core.action_bound.astype(np.float32),
                                               name="action")

    @property
    def scenario(self) -> Scenario:
        """The current episode's scenario (its draws and run.seed)."""
        return self.core.episode_scenario

    def _observation(self, obs: dict, cost: float) -> dict:
        out = {key: value.reshape(-1) for key, value in obs.items()}
        if self._cost_in_observation:
            out = {"cost": np.array(cost), **out}
        return out

    def reset(self) -> dm_env.TimeStep:
        """Start an episode; a FIRST TimeStep.

        Raises:
            EnvError: the initial state is outside the constraints.
        """
        if self._rng is None:
            episode = self._first
            root = self.core.scenario.run.seed if episode is None else episode
            self._rng = np.random.default_rng(root)
        else:
            episode = draw_seed(self._rng)
        obs = self.core.start(episode)
        self._running = True
        self.extras = {"cost": 0.0, "status": RUNNING, "step": 0,
                       "seed": self.scenario.run.seed, "episode": episode}
        return dm_env.restart(self._observation(obs, 0.0))

    def step(self, action) -> dm_env.TimeStep:
        """One control period with u from `action` (a new episode after a LAST step).

        Raises:
            EnvError: an action that is not (n,) finite numbers.
        """
        from fjmj.envs.gym_env import step_info

        if not self._running:
            return self.reset()
        obs, reward, cost, terminated, truncated, terms = self.core.act(action)
        self.extras = step_info(self.core, cost, terms)
        obs = self._observation(obs, cost)
        if terminated:
            self._running = False
            return dm_env.termination(reward, obs)
        if truncated:
            self._running = False
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def observation_spec(self) -> dict[str, specs.Array]:
        """The observation's specs (see the class docstring)."""
        return self._observation_spec

    def action_spec(self) -> specs.BoundedArray:
        """The action, (n,) float32 within the bounds ([−1, 1] normalized, else N·m)."""
        return self._action_spec
