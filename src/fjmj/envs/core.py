"""One scenario stepped from outside: episodes, actions, observations, reward and cost.

`EnvCore` is what `FjmjEnv` (Gymnasium) and `DmEnv` (dm_env) both wrap. It runs the control
step of `fjmj run`'s numpy path (`runner.control_step`) with the action in place of the
scenario's controller, on the rows of the same preallocated arrays, so an episode is a
`RunResult` like a run's (`EnvCore.result`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fjmj import runner
from fjmj.errors import UserError
from fjmj.plant import PLANT_KINDS
from fjmj.runner import RunResult, Status
from fjmj.scenario import Scenario, load_scenario, loads

#: N·m, the action Box of every joint of a scenario without plant.ctrl_limit (declared only:
#: the env applies u as given, as `fjmj run` applies any controller's u).
UNLIMITED_ACTION_BOUND = 1000.0
#: Reward weights: w on Σ z1² (rad⁻²) and ρ on Σ u² ((N·m)⁻²).
TRACKING_WEIGHT = 1.0
CONTROL_WEIGHT = 1e-4
#: info["status"] of an episode that has not ended.
RUNNING = "running"
#: Episode seeds drawn from the environment's generator lie in [0, SEED_RANGE).
SEED_RANGE = 2**31 - 1


class EnvError(UserError, ValueError):
    """A bad argument, action or call of an fjmj environment: one line."""


def draw_seed(rng: np.random.Generator) -> int:
    """The next episode's seed from the environment's generator (a reset without a seed)."""
    return int(rng.integers(0, SEED_RANGE))


def load(scenario: str | Path | Scenario, overrides) -> Scenario:
    """The scenario of an environment: a file (with ``key=value`` overrides, as ``fjmj run
    --set``) or an already loaded `Scenario` (with `overrides` applied on top of its own).

    Raises:
        EnvError: overrides that are not a list of strings.
        ScenarioError: a file that cannot be read, or a bad scenario or override.
    """
    overrides = () if overrides is None else overrides
    if not isinstance(overrides, list | tuple) or not all(isinstance(o, str) for o in overrides):
        raise EnvError(f"overrides: expected a list of 'key=value' strings, got {overrides!r}")
    if isinstance(scenario, Scenario):
        return reload(scenario, tuple(overrides)) if overrides else scenario
    if not isinstance(scenario, str | Path):
        raise EnvError(f"scenario: expected a scenario file (path) or a Scenario, got "
                       f"{type(scenario).__name__}")
    return load_scenario(scenario, overrides=list(overrides))


def reload(scen: Scenario, extra: tuple[str, ...]) -> Scenario:
    """`scen` parsed again from its own text, overrides, controller table and plug-in, with
    `extra` assignments after its overrides (how an episode's seed becomes ``run.seed``)."""
    plugin = scen.controller_kind if ":" in scen.controller_kind else None
    return loads(scen.text, file=scen.source, overrides=(*scen.overrides, *extra),
                 controller=scen.controller_table, plugin=plugin)


class EnvCore:
    """A scenario's plant driven by actions, one episode at a time.

    Observation (a dict of float64 arrays, keys in this order): ``margin`` (4, n), the signed
    distance of z1 = q - x_d, q̇, θ, θ̇ to their nearest bound (units of each state: rad,
    rad/s, rad, rad/s; ≤ 0 outside); ``ref`` (5, n), x_d and its first four derivatives (rad,
    rad/s, …, rad/s⁴); ``time`` (1,), t in s; ``y`` (4n,), the measured state (q, q̇, θ, θ̇ in
    rad and rad/s) after the scenario's sensor model and measurement delay: exactly what the
    scenario's controller is given at that step.

    Attributes:
        scenario: the loaded scenario (its own run.seed).
        episode_scenario: the current episode's (run.seed = the episode's seed).
        n: joints. steps: control steps of an episode (round(duration / control_period)).
        control_period: s. limit: (n,) N·m, plant.ctrl_limit, or None.
        normalize: actions are u / limit in [-1, 1].
        action_bound: (n,) the action Box's bound (1 when normalized).
    """

    def __init__(self, scenario: str | Path | Scenario, *, overrides=(), plant: str | None = None,
                 normalize_actions: bool = False, tracking_weight: float = TRACKING_WEIGHT,
                 control_weight: float = CONTROL_WEIGHT) -> None:
        """Load the scenario and build its plant (once; every episode resets it).

        Raises:
            EnvError: a bad plant, weight or normalize_actions for a scenario without a limit.
            ScenarioError: the scenario file or an override (from `load`).
        """
        scen = load(scenario, overrides)
        if plant is not None and plant not in PLANT_KINDS:
            raise EnvError(f"plant: expected one of {', '.join(map(repr, PLANT_KINDS))}, "
                           f"got {plant!r}")
        for name, value in (("tracking_weight", tracking_weight),
                            ("control_weight", control_weight)):
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or not np.isfinite(value) or value < 0:
                raise EnvError(f"{name}: expected a finite number >= 0, got {value!r}")
        self.scenario = self.episode_scenario = scen
        self.plant_kind = plant or scen.plant.kind
        self.plant = scen.build_plant(kind=self.plant_kind)
        self.n, self.control_period = scen.params.n, scen.run.control_period
        self.steps = round(scen.run.duration / self.control_period)
        self.limit = None if scen.plant.ctrl_limit is None else np.array(scen.plant.ctrl_limit)
        if normalize_actions and self.limit is None:
            raise EnvError(f"{scen.source}: normalize_actions needs plant.ctrl_limit (N·m per "
                           "joint, e.g. overrides=['plant.ctrl_limit=[10.0, 10.0]'])")
        self.normalize = bool(normalize_actions)
        if self.normalize:
            self.action_bound = np.ones(self.n)
        elif self.limit is not None:
            self.action_bound = self.limit.copy()
        else:
            self.action_bound = np.full(self.n, UNLIMITED_ACTION_BOUND)
        self.tracking_weight, self.control_weight = float(tracking_weight), float(control_weight)
        self.end_time = self.steps * self.control_period  # s, t of the last observation
        self._ctx = None  # the episode's runner._Context (None before the first)
        self.k = 0  # the row of the current observation
        self.status: str = RUNNING
        self.message = ""
        self.violation = None
        self._recorded = 0  # rows of the episode's RunResult
        self._obs_row = 0  # the row the last observation came from
        self._began = self._ended = 0.0  # perf_counter s: the episode's start and end

    def __getstate__(self) -> dict:
        """For copy.deepcopy and pickle (planning and tree search copy environments): the
        plant, the episode's arrays and everything else, without the control step's closures,
        which `__setstate__` builds again on the copy's own plant and arrays. A copy is an
        independent environment: stepping it never moves the original."""
        state = self.__dict__.copy()
        state.pop("_observe", None)
        state.pop("_actuate", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self._ctx is not None:
            self._observe, self._actuate = runner.control_step(self._ctx)

    @property
    def done(self) -> bool:
        """True once the episode terminated or was truncated."""
        return self.status != RUNNING

    def start(self, seed: int) -> dict[str, np.ndarray]:
        """Begin an episode whose scenario has run.seed = `seed`; its first observation.

        The episode is ``fjmj run --set run.seed=SEED`` with the actions in place of the
        controller: the same noise, disturbances and plant.

        Raises:
            EnvError: the scenario's initial state is already outside its constraints.
        """
        scen = self.episode_scenario
        if scen.run.seed != seed:
            scen = self.episode_scenario = with_seed(self.scenario, seed)
        self._ctx, _ = runner.prepare(
            self.plant, None, reference=scen.reference, constraints=scen.constraints,
            disturbance=scen.disturbance(), x0=scen.x0(), duration=scen.run.duration,
            control_period=self.control_period, sensors=scen.sensors,
            tip_force_parts=scen.tip_forces, measurement_delay=scen.run.measurement_delay,
            extra_rows=1)
        self._observe, self._actuate = runner.control_step(self._ctx)
        self.k, self.status, self.message, self.violation = 0, RUNNING, "", None
        self._began = time.perf_counter()
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            stop, y_used, ref, _ = self._observe(0)
        if stop is not None:  # the episode is over before it began
            self.status, self.message, self.violation, self._recorded = stop
            raise EnvError(f"{scen.source}: the initial state is outside the constraints: "
                           f"{stop[1]}")
        self._recorded = 1
        return self._observation(0, y_used, ref)

    def torque(self, action) -> np.ndarray:
        """u (n,) N·m of an action (u itself, or u / limit when normalized), clipped to the
        action Box where the scenario has plant.ctrl_limit: MuJoCo would saturate u there
        anyway, and the recorded u and the reward's u are then the u applied (a normalized
        5.0 is the limit, not 5 × the limit).

        Raises:
            EnvError: not n finite numbers.
        """
        unit = "u / plant.ctrl_limit, in [-1, 1]" if self.normalize else "u in N·m"
        arr = runner.checked_control(action, self.n, name="action", unit=unit, error=EnvError)
        if not np.all(np.isfinite(arr)):
            raise EnvError(f"action must be finite numbers ({unit}), got {arr.tolist()}")
        if self.limit is None:
            return arr.copy()  # asarray may not copy
        clipped = np.clip(arr, -self.action_bound, self.action_bound)
        return clipped * self.limit if self.normalize else clipped

    def act(self, action) -> tuple[dict[str, np.ndarray], float, float, bool, bool]:
        """Apply `action` over one control period; (observation, reward, cost, terminated,
        truncated).

        reward = −(w Σ z1² + ρ Σ u²) with z1 = q − x_d of the true state of the returned
        observation and u the action in N·m; cost = 1.0 when that observation is outside the
        constraints (the episode then terminates), else 0.0. On divergence (a non-finite
        state or a MuJoCo warning) the episode terminates with cost 0.0 and the returned
        observation is the previous one. The episode truncates at t = run.duration.

        Raises:
            EnvError: a bad action (see `torque`).
        """
        assert self._ctx is not None and not self.done, "act() needs a running episode"
        u = self.torque(action)
        k = self.k
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            stop = self._actuate(k, u, {})
            row = k
            if stop is None:
                stop, y_used, ref, _ = self._observe(k + 1)
                self.k = k + 1
                if stop is None or stop[0] == Status.CONSTRAINT_VIOLATED:
                    row = k + 1
            if row == k:  # diverged: the last finite observation again
                y_used, ref = self._y_used(k), self._ctx.arrays["ref"][k]
            obs = self._observation(row, y_used, ref)
            x = self._ctx.arrays["x"][row, : self.n]
            z1 = x - ref[0]
            reward = -(self.tracking_weight * float(z1 @ z1)
                       + self.control_weight * float(u @ u))
        if stop is not None:
            self.status, self.message, self.violation, self._recorded = stop
        elif self.k == self.steps:
            self.status, self.message = Status.COMPLETED, f"ran {self.scenario.run.duration:g} s"
            self._recorded = self.steps
        else:
            self._recorded = self.k + 1
        if self.done:
            self._ended = time.perf_counter()
        terminated = stop is not None
        cost = 1.0 if self.status == Status.CONSTRAINT_VIOLATED else 0.0
        return obs, reward, cost, terminated, self.status == Status.COMPLETED

    def state(self) -> np.ndarray:
        """The true state x (4n,) at the step of the last observation (what the reward and
        the constraints see; the observation's y is the measured one)."""
        assert self._ctx is not None, "state() needs an episode"
        return self._ctx.arrays["x"][self._obs_row].copy()

    def _y_used(self, k: int) -> np.ndarray:
        return self._ctx.arrays["y"][max(k - self._ctx.delay, 0)]

    def _observation(self, k: int, y_used: np.ndarray, ref: np.ndarray) -> dict:
        self._obs_row = k
        arrays = self._ctx.arrays
        return {"margin": arrays["margin"][k].copy(), "ref": np.array(ref),
                "time": arrays["t"][k : k + 1].copy(), "y": np.array(y_used)}

    def result(self) -> RunResult:
        """The episode so far as a `RunResult` (the arrays of a ``fjmj run`` of the
        episode's scenario, without the controller's diag/*): rows 0.. of every step whose
        state was observed, u NaN on a last row that was not acted on. Status: the episode's,
        or "interrupted" while it runs."""
        assert self._ctx is not None, "result() needs an episode"
        rows = self._recorded
        status, message = (self.status, self.message) if self.done else (
            Status.INTERRUPTED,
            f"episode ended at t = {self._obs_row * self.control_period:.6g} s before its end")
        return RunResult(status=Status(status), message=message, plant=self.plant_kind,
                         n_samples=rows, dt=self.control_period,
                         wall_time=(self._ended if self.done else time.perf_counter())
                         - self._began, violation=self.violation,
                         arrays={key: arr[:rows].copy() for key, arr in self._ctx.arrays.items()},
                         engine="numpy")


def with_seed(scen: Scenario, seed: int) -> Scenario:
    """`scen` with run.seed = `seed` (itself when it has that seed already)."""
    return scen if scen.run.seed == seed else reload(scen, (f"run.seed={seed}",))
