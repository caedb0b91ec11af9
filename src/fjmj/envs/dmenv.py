"""The dm_env environment over a scenario file: `DmEnv`, the same core as `FjmjEnv`."""

from __future__ import annotations

from pathlib import Path

import dm_env
import numpy as np
from dm_env import specs

from fjmj.envs.core import CONTROL_WEIGHT, TRACKING_WEIGHT, EnvCore, EnvError, draw_seed
from fjmj.scenario import Scenario


class DmEnv(dm_env.Environment):
    """A scenario's plant as a `dm_env.Environment`; observations, actions, reward and
    episodes are `FjmjEnv`'s (see its docstring for units and defaults).

    observation_spec(): a dict of float64 specs: ``margin`` (4, n), ``ref`` (5, n), ``y``
    (4n,) (`specs.Array`), ``time`` (1,) in [0, run.duration] and ``cost`` () in [0, 1]
    (`specs.BoundedArray`): cost is 1.0 at a step whose observation violates a constraint,
    else 0.0. action_spec(): `specs.BoundedArray` (n,) "u", N·m (or [−1, 1] with
    normalize_actions). TimeSteps: FIRST (reward and discount None) from reset(); MID with
    discount 1.0; LAST with discount 0.0 when the episode terminates (a violation or a
    divergence) and 1.0 when it is truncated at run.duration. As dm_env prescribes, step()
    on a fresh environment or after a LAST step starts a new episode (its action ignored).

    Episode seeds: the first episode's run.seed is `seed` (None: the file's run.seed); each
    later one is drawn from a generator seeded with that first seed, the same sequence as
    `FjmjEnv`'s ``reset(seed=s)`` followed by ``reset()`` calls.

    Args:
        scenario, overrides, plant, normalize_actions, tracking_weight, control_weight: as
            for `FjmjEnv`.
        seed: the first episode's run.seed (an int >= 0), or None.

    Raises:
        EnvError: a bad argument (as `FjmjEnv`, or a seed that is not an int >= 0); at
            step, an action that is not (n,) finite numbers.
        ScenarioError: the scenario file cannot be read or is invalid.
    """

    def __init__(self, scenario: str | Path | Scenario, *, overrides=(), plant: str | None = None,
                 normalize_actions: bool = False, tracking_weight: float = TRACKING_WEIGHT,
                 control_weight: float = CONTROL_WEIGHT, seed: int | None = None) -> None:
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                                 or seed < 0):
            raise EnvError(f"seed: expected an int >= 0 or None, got {seed!r}")
        self.core = core = EnvCore(scenario, overrides=overrides, plant=plant,
                                   normalize_actions=normalize_actions,
                                   tracking_weight=tracking_weight,
                                   control_weight=control_weight)
        self._first_seed = core.scenario.run.seed if seed is None else seed
        self._rng: np.random.Generator | None = None
        self._running = False
        n = core.n
        self._observation_spec = {
            "cost": specs.BoundedArray((), np.float64, 0.0, 1.0, name="cost"),
            "margin": specs.Array((4, n), np.float64, name="margin"),
            "ref": specs.Array((5, n), np.float64, name="ref"),
            "time": specs.BoundedArray((1,), np.float64, 0.0, core.end_time, name="time"),
            "y": specs.Array((4 * n,), np.float64, name="y"),
        }
        self._action_spec = specs.BoundedArray((n,), np.float64, -core.action_bound,
                                               core.action_bound, name="u")

    @property
    def scenario(self) -> Scenario:
        """The current episode's scenario (run.seed = its seed)."""
        return self.core.episode_scenario

    def reset(self) -> dm_env.TimeStep:
        """Start an episode; a FIRST TimeStep.

        Raises:
            EnvError: the initial state is outside the constraints.
        """
        if self._rng is None:
            self._rng = np.random.default_rng(self._first_seed)
            seed = self._first_seed
        else:
            seed = draw_seed(self._rng)
        obs = self.core.start(seed)
        self._running = True
        return dm_env.restart({"cost": np.array(0.0), **obs})

    def step(self, action) -> dm_env.TimeStep:
        """One control period with u from `action` (a new episode after a LAST step).

        Raises:
            EnvError: an action that is not (n,) finite numbers.
        """
        if not self._running:
            return self.reset()
        obs, reward, cost, terminated, truncated = self.core.act(action)
        obs = {"cost": np.array(cost), **obs}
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
        """u, (n,) N·m within the bounds (or [−1, 1] normalized)."""
        return self._action_spec
