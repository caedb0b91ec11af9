"""The Gymnasium environment over a scenario file: `FjmjEnv`, and `flat` for a Box observation."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

from fjmj.envs.core import CONTROL_WEIGHT, RUNNING, TRACKING_WEIGHT, EnvCore, EnvError, draw_seed
from fjmj.errors import UserError
from fjmj.scenario import Scenario


class ResetNeeded(UserError, gymnasium.error.ResetNeeded):
    """step() on an episode that has ended (or before the first reset): one line."""


class FjmjEnv(gymnasium.Env):
    """A scenario's plant (MuJoCo by default) as a Gymnasium environment; the action is u.

    Each step is one control period of ``fjmj run``'s loop (`runner.control_step`, the same
    code): the action replaces the scenario's controller, everything else (reference,
    disturbances, sensor model, measurement delay, constraints, plant) is the scenario's.

    Spaces (float64 throughout):
        observation: ``Dict`` with ``margin`` (4, n) signed distance of z1 = q − x_d, q̇, θ, θ̇
            to their nearest bound (rad, rad/s, rad, rad/s; ≤ 0 outside); ``ref`` (5, n)
            x_d and its first four derivatives (rad, rad/s, rad/s², rad/s³, rad/s⁴);
            ``time`` (1,) t in s, in [0, run.duration]; ``y`` (4n,) the measured state
            (q, q̇, θ, θ̇; rad, rad/s) after the sensor model and the measurement delay, what
            the scenario's controller is given. All but ``time`` are unbounded.
        action: ``Box`` (n,), u in N·m within ±plant.ctrl_limit when the scenario has one
            (an action outside is clipped to the Box, where MuJoCo would saturate u: the
            recorded u and the reward's are the u applied), else ±`UNLIMITED_ACTION_BOUND`
            (1000 N·m, declared only: u is applied as given); with ``normalize_actions`` the
            Box is [−1, 1] (clipped likewise) and u = action · ctrl_limit.

    Reward −(w Σ z1² + ρ Σ u²) per step, z1 of the true state of the returned observation
    (w = `tracking_weight`, default 1 rad⁻²; ρ = `control_weight`, default 1e-4 (N·m)⁻²).
    ``info["cost"]`` is 1.0 at a step whose observation violates a constraint (the episode
    then terminates; Safety-Gymnasium's convention), else 0.0; ``info["status"]`` is
    "running", "completed" (truncated at run.duration), "constraint_violated" or "diverged"
    (a non-finite state or a MuJoCo warning: terminated, the previous observation repeated).
    The reset's info has ``seed``, the episode's run.seed.

    Seeding: ``reset(seed=s)`` runs the episode of ``fjmj run --set run.seed=s`` (sensor noise,
    random disturbances and model error all come from it), bit for bit the same each time;
    ``reset()`` draws the next episode's seed from ``self.np_random``; the first reset
    without any seed uses the file's run.seed (and seeds ``np_random`` with it), so an
    unseeded environment replays ``fjmj run`` exactly.

    Args:
        scenario: a scenario file (path) or a loaded `Scenario`.
        overrides: ``key=value`` assignments, as ``fjmj run --set`` (e.g. "run.duration=2").
        plant: "mujoco" or "analytic"; None: the scenario's plant.kind.
        normalize_actions: actions in [−1, 1] (needs plant.ctrl_limit).
        tracking_weight: w, rad⁻². control_weight: ρ, (N·m)⁻².
        render_mode: None only (record episodes with `RecordEpisode`, view them in
            ``fjmj view``).

    Raises:
        EnvError: a bad argument (plant, weights, overrides, render_mode, normalize_actions
            without a limit); at reset, an initial state outside the constraints; at step,
            an action that is not (n,) finite numbers.
        ScenarioError: the scenario file cannot be read or is invalid (at construction, so at
            ``gymnasium.make``).
        ResetNeeded: step() after the episode ended (or before the first reset).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's own class attribute)

    def __init__(self, scenario: str | Path | Scenario, *, overrides=(), plant: str | None = None,
                 normalize_actions: bool = False, tracking_weight: float = TRACKING_WEIGHT,
                 control_weight: float = CONTROL_WEIGHT, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise EnvError(f"render_mode: fjmj environments render nothing, got {render_mode!r}"
                           "; record episodes with fjmj.envs.RecordEpisode and open them in "
                           "fjmj view")
        self.core = core = EnvCore(scenario, overrides=overrides, plant=plant,
                                   normalize_actions=normalize_actions,
                                   tracking_weight=tracking_weight,
                                   control_weight=control_weight)
        n = core.n
        self.render_mode = None
        self.action_space = spaces.Box(-core.action_bound, core.action_bound, dtype=np.float64)
        unbounded = dict(low=-np.inf, high=np.inf, dtype=np.float64)
        self.observation_space = spaces.Dict({
            "margin": spaces.Box(shape=(4, n), **unbounded),
            "ref": spaces.Box(shape=(5, n), **unbounded),
            "time": spaces.Box(0.0, core.end_time, shape=(1,), dtype=np.float64),
            "y": spaces.Box(shape=(4 * n,), **unbounded),
        })
        self._started = False

    @property
    def scenario(self) -> Scenario:
        """The current episode's scenario (run.seed = its seed)."""
        return self.core.episode_scenario

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode (see the class docstring for the seed); (observation, info).

        Raises:
            EnvError: options given (there are none), or the initial state is outside the
                constraints.
        """
        if options:
            raise EnvError(f"options: FjmjEnv.reset takes none, got {sorted(options)}")
        if seed is not None:
            super().reset(seed=seed)
            episode_seed = int(seed)
        elif self._np_random is None:
            episode_seed = self.core.scenario.run.seed
            super().reset(seed=episode_seed)
        else:
            episode_seed = draw_seed(self.np_random)
        obs = self.core.start(episode_seed)
        self._started = True
        return obs, {"seed": episode_seed, "cost": 0.0, "status": RUNNING}

    def step(self, action):
        """One control period with u from `action`; (obs, reward, terminated, truncated,
        info).

        Raises:
            ResetNeeded: the episode ended, or reset() was never called.
            EnvError: an action that is not (n,) finite numbers.
        """
        core = self.core
        if not self._started or core.done:
            when = (f"it ended ({core.status}: {core.message})" if self._started
                    else "none was started")
            raise ResetNeeded(f"step(): no running episode, {when}; call reset() first")
        obs, reward, cost, terminated, truncated = core.act(action)
        return obs, reward, terminated, truncated, {"cost": cost, "status": str(core.status)}


def flat(env: gymnasium.Env) -> gymnasium.Env:
    """`env` with its Dict observation flattened to one float64 Box (gymnasium's
    ``FlattenObservation``): margin (4n, row-major), ref (5n), time (1), y (4n), in that
    order."""
    return gymnasium.wrappers.FlattenObservation(env)
