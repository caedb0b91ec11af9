"""The Gymnasium environment over a scenario file: `FjmjEnv`, and `flat` for a Box observation."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

from fjmj.envs.core import (
    CONTROL_WEIGHT,
    RUNNING,
    TRACKING_WEIGHT,
    TRANSIENT_WEIGHT,
    VIOLATION_PENALTY,
    EnvCore,
    EnvError,
    draw_seed,
    observation_names,
)
from fjmj.errors import UserError
from fjmj.scenario import Scenario

#: What ``render_mode`` accepts.
RENDER_MODES = ("rgb_array",)


class ResetNeeded(UserError, gymnasium.error.ResetNeeded):
    """step() on an episode that has ended (or before the first reset): one line."""


class FjmjEnv(gymnasium.Env):
    """A scenario's plant (MuJoCo by default) as a Gymnasium environment; the action is u.

    Each step is one control period of ``fjmj run``'s loop (`runner.control_step`, the same
    code): the action replaces the scenario's controller, everything else (reference,
    disturbances, sensor model, measurement delay, constraints, plant) is the scenario's.

    Spaces:
        observation: ``Dict`` of float64 Boxes (float64 so that `ControllerPolicy` gives the
            controller exactly what ``fjmj run`` gives it; `flat` makes one float32 Box):
            ``margin`` (4, n) signed distance of z1 = q − x_d, q̇, θ, θ̇ to their nearest
            bound (rad, rad/s, rad, rad/s; ≤ 0 outside); ``ref`` (5, n) x_d and its first
            four derivatives (rad, rad/s, rad/s², rad/s³, rad/s⁴); ``time`` (1,) t in s, in
            [0, run.duration]; ``y`` (4n,) the measured state (q, q̇, θ, θ̇; rad, rad/s)
            after the sensor model and the measurement delay, what the scenario's controller
            is given. All but ``time`` are unbounded. With ``normalize_observations`` each is
            divided by the scenario's own scale (`EnvCore._obs_scale`: the bounds for the
            margins and the velocities, the reference's amplitude for x_d, its derivatives
            and the angles, the duration for time, so time is in [0, 1]).
        action: float32 ``Box`` (n,). By default normalized, [−1, 1], u = action · τ with
            τ = plant.ctrl_limit where the scenario has one (an action outside is clipped,
            where MuJoCo would saturate u), else τ = 5 × the largest gravity torque of each
            joint (`core.torque_scale`; [147, 49] N·m for the paper's arm; declared only, u
            is applied as given). With ``normalize_actions=False`` the Box is u in N·m,
            ±plant.ctrl_limit or ±`UNLIMITED_ACTION_BOUND` (1000 N·m, declared only).

    Reward (`EnvCore.act`): −dt·(w_t Σ (z1/b)² + ρ Σ (u/τ)²) per step, dt the control period,
    b the largest bound on |z1| (rad), w_t = w from the scenario's settle time on (the window of
    the leaderboard's RMS |z1|) and w·transient_weight (default 0) before it; ρ = 1e-7 makes
    the returns of the shipped laws rank as the leaderboard ranks them. A step that ends the
    episode early (a violation, a divergence) is rewarded −c·W·(T + T − t) instead, the worst
    return of a whole episode plus that of the time left (W = n(w + ρ) per s, c =
    violation_penalty): with actions in the Box, ending early never pays.

    ``info``: "cost" 1.0 at a step whose observation violates a constraint (the episode then
    terminates; `fjmj.envs.safety` gives Safety-Gymnasium's API, where it goes on), else 0.0;
    "status" "running", "completed" (truncated at run.duration), "constraint_violated" or
    "diverged" (a non-finite state or a MuJoCo warning: terminated, the previous observation
    repeated); "step" the steps taken; "reward_tracking", "reward_control" (the terms
    Σ (z1/b)² and Σ (u/τ)², before their weights) and "reward_penalty" (the early end's reward,
    else 0.0); "violation" {state, joint (from 1), margin (≤ 0), time} where the observation is
    outside. The reset's info has "seed" (the episode's run.seed), "episode" (its bench
    index, or None for the scenario as written), "cost", "status" and "step".

    Seeding: ``reset(seed=i)`` runs ``fjmj bench``'s episode i of the scenario (``--seed
    bench_seed``, default 0): the ``[episodes]`` draws (stiffness, reference amplitude, …) and
    run.seed of that episode, bit for bit the same each time; ``reset()`` draws the next
    episode's index from ``self.np_random``; the first reset without any seed runs the scenario
    as written (the file's run.seed, no draws: ``fjmj run``) and seeds ``np_random`` with
    that run.seed.

    Args:
        scenario: a scenario file (path) or a loaded `Scenario`.
        overrides: ``key=value`` assignments, as ``fjmj run --set`` (e.g. "run.duration=2").
        plant: "mujoco" or "analytic"; None: the scenario's plant.kind.
        normalize_actions: actions in [−1, 1] (default); False: u in N·m.
        tracking_weight: w. control_weight: ρ. transient_weight: the tracking term's weight
            before the settle time, relative to w, in [0, 1]. violation_penalty: c >= 0 (1
            keeps the guarantee above; 0 ends early for free).
        normalize_observations: divide the observation by the scenario's scales.
        duration: s, the episode's run.duration (settle time 25 % of it), applied before
            `overrides`; None: the file's. The shipped ids set 5 s.
        bench_seed: the ``fjmj bench --seed`` whose episodes ``reset(seed=i)`` runs.
        render_mode: None or "rgb_array" (`render` returns (480, 640, 3) uint8 frames from
            MuJoCo's offscreen renderer; needs MUJOCO_GL=egl or osmesa, see `render`).

    Raises:
        EnvError: a bad argument (plant, weights, penalty, duration, overrides, render_mode);
            at reset, an initial state outside the constraints; at step, an action that is
            not (n,) finite numbers; at render, no GL backend.
        ScenarioError: the scenario file cannot be read or is invalid (at construction, so at
            ``gymnasium.make``).
        ResetNeeded: step() after the episode ended (or before the first reset).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 30}  # noqa: RUF012

    def __init__(self, scenario: str | Path | Scenario, *, overrides=(), plant: str | None = None,
                 normalize_actions: bool = True, tracking_weight: float = TRACKING_WEIGHT,
                 control_weight: float = CONTROL_WEIGHT,
                 transient_weight: float = TRANSIENT_WEIGHT,
                 violation_penalty: float = VIOLATION_PENALTY,
                 normalize_observations: bool = False, duration: float | None = None,
                 bench_seed: int = 0, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise EnvError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.core = core = EnvCore(scenario, overrides=overrides, plant=plant,
                                   normalize_actions=normalize_actions,
                                   tracking_weight=tracking_weight,
                                   control_weight=control_weight,
                                   transient_weight=transient_weight,
                                   violation_penalty=violation_penalty,
                                   normalize_observations=normalize_observations,
                                   duration=duration, bench_seed=bench_seed)
        n = core.n
        self.render_mode = render_mode
        self._frames = None  # render.Frames, built at the first render()
        self.action_space = spaces.Box(-core.action_bound.astype(np.float32),
                                       core.action_bound.astype(np.float32), dtype=np.float32)
        unbounded = dict(low=-np.inf, high=np.inf, dtype=np.float64)
        top = 1.0 if core.normalize_observations else core.end_time
        self.observation_space = spaces.Dict({
            "margin": spaces.Box(shape=(4, n), **unbounded),
            "ref": spaces.Box(shape=(5, n), **unbounded),
            "time": spaces.Box(0.0, top, shape=(1,), dtype=np.float64),
            "y": spaces.Box(shape=(4 * n,), **unbounded),
        })
        #: The names of `flat`'s components (`core.observation_names`).
        self.observation_names = observation_names(n)
        self._started = False

    @property
    def scenario(self) -> Scenario:
        """The current episode's scenario (its draws and run.seed)."""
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
            episode = int(seed)
        elif self._np_random is None:
            episode = None
            super().reset(seed=self.core.scenario.run.seed)
        else:
            episode = draw_seed(self.np_random)
        obs = self.core.start(episode)
        self._started = True
        return obs, {"seed": self.scenario.run.seed, "episode": episode, "cost": 0.0,
                     "status": RUNNING, "step": 0}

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
        obs, reward, cost, terminated, truncated, terms = core.act(action)
        return obs, reward, terminated, truncated, step_info(core, cost, terms)

    def render(self):
        """The robot at the last observation's true state: (480, 640, 3) uint8 RGB, from a
        camera that frames the whole reach of the arm (`render.Frames`); None without
        render_mode. Headless, start Python with ``MUJOCO_GL=egl`` (Mesa's libEGL renders in
        software where there is no GPU) or ``MUJOCO_GL=osmesa``.

        Raises:
            EnvError: no episode yet, or MuJoCo's rendering is off or cannot start.
        """
        if self.render_mode is None:
            return None
        if not self._started:
            raise EnvError("render(): no episode yet; call reset() first")
        from fjmj.envs.render import Frames

        scen = self.core.episode_scenario
        if self._frames is None or self._frames.xml != scen.mjcf_xml():
            if self._frames is not None:
                self._frames.close()
            self._frames = Frames(scen.mjcf_xml(), scen.params)
        return self._frames.frame(self.core.state())

    def close(self) -> None:
        """Free the renderer's GL context, if one was made."""
        if self._frames is not None:
            self._frames.close()
            self._frames = None
        super().close()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_frames"] = None  # a GL context does not copy; a copy renders with its own
        return state


def step_info(core: EnvCore, cost: float, terms: dict) -> dict:
    """The info of a step (see `FjmjEnv`)."""
    info = {"cost": cost, "status": str(core.status), "step": core.k,
            "reward_tracking": terms["tracking"], "reward_control": terms["control"],
            "reward_penalty": terms["penalty"]}
    violation = core.last_violation() if cost else None  # only an observation outside
    if violation is not None:
        info["violation"] = violation
    return info


class FlatObservation(gymnasium.ObservationWrapper):
    """The Dict observation as one float32 Box: margin (4n, state-major), ref (5n), time (1),
    y (4n), in that order, named by ``env.unwrapped.observation_names``. time keeps its bounds;
    the rest is unbounded."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        inner = env.observation_space
        low = np.concatenate([np.ravel(inner[k].low) for k in inner]).astype(np.float32)
        high = np.concatenate([np.ravel(inner[k].high) for k in inner]).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._keys = list(inner)

    def observation(self, observation: dict) -> np.ndarray:
        return np.concatenate([np.ravel(observation[k]) for k in self._keys]).astype(np.float32)


def flat(env: gymnasium.Env) -> gymnasium.Env:
    """`env` with its Dict observation flattened to one float32 Box (`FlatObservation`)."""
    return FlatObservation(env)
