"""One scenario stepped from outside: episodes, actions, observations, reward and cost.

`EnvCore` is what `FjmjEnv` (Gymnasium) and `DmEnv` (dm_env) both wrap. It runs the control
step of `fjmj run` with the action in place of the scenario's controller, on the rows of the
same preallocated arrays, so an episode is a `RunResult` like a run's (`EnvCore.result`): the
compiled loop's kernels (`engine.env_step_k`: step k's acting, step k + 1's sensing) where
numba is installed, else the numpy path's (`runner.control_step`); both give the same bits.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fjmj import runner
from fjmj.engine import BAD_CONTROL
from fjmj.errors import UserError
from fjmj.plant import PLANT_KINDS
from fjmj.runner import RunResult, Status
from fjmj.scenario import Scenario, load_scenario, loads

#: N·m, the raw action Box of every joint of a scenario without plant.ctrl_limit (declared
#: only: the env applies u as given, as `fjmj run` applies any controller's u).
UNLIMITED_ACTION_BOUND = 1000.0
#: Reward weights (see `EnvCore.act`): w on the tracking term Σ (z1 / b)² after the settle time,
#: w·`TRANSIENT_WEIGHT` before it, ρ on the control term Σ (u / τ)². ρ = 1e-7 is 30× below the
#: largest ρ at which the returns of the shipped laws (and zero torque) through
#: `ControllerPolicy` rank as the leaderboard's RMS |z1| after settling ranks them on
#: paper_2link, saturation and funnel (2 s episodes; the tightest, funnel, allows 3.8e-6:
#: dsc_model tracks 1.5× better than feedback_linearization_ndo with 25× its control term).
TRACKING_WEIGHT = 1.0
CONTROL_WEIGHT = 1e-7
#: The tracking term's weight before the settle time, relative to after it: 0 is the
#: leaderboard's window (RMS |z1| after settling), so a completed episode's tracking return is
#: −w·b⁻²·(T − settle)·RMS² of that window.
TRANSIENT_WEIGHT = 0.0
#: The terminal penalty of an episode that ends early (a violation or a divergence), in units
#: of the worst return of a whole episode plus that of the time left (see `EnvCore.penalty`).
VIOLATION_PENALTY = 1.0
#: τ = ACTION_SCALE × G for a scenario without plant.ctrl_limit, where G (n,) N·m is the
#: largest gravity torque of each joint over all configurations (the arm held out level):
#: [29.4, 9.8] N·m for the paper's arm, so normalized actions of ±1 are ±147 and ±49 N·m.
ACTION_SCALE = 5.0
#: info["status"] of an episode that has not ended.
RUNNING = "running"
#: Episode seeds drawn from the environment's generator lie in [0, SEED_RANGE).
SEED_RANGE = 2**31 - 1
#: The constrained states, the rows of the observation's margin (4, n).
STATE_ROWS = ("z1", "dq", "theta", "dtheta")
#: The rows of the observation's ref (5, n): x_d and its first four derivatives.
REF_ROWS = ("x_d", "dx_d", "d2x_d", "d3x_d", "d4x_d")
#: The blocks of the observation's y (4n,).
Y_BLOCKS = ("q", "dq", "theta", "dtheta")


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


def _number(name: str, value, *, high: float | None = None) -> float:
    """`value` as a finite float >= 0 (and <= `high`), else an EnvError naming `name`."""
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not np.isfinite(value) or value < 0 or (high is not None and value > high):
        top = "" if high is None else f" and <= {high:g}"
        raise EnvError(f"{name}: expected a finite number >= 0{top}, got {value!r}")
    return float(value)


def gravity_scale(params) -> np.ndarray:
    """G (n,) N·m: the largest gravity torque of each joint over all configurations, reached
    with the arm held out level (every joint's distal chain horizontal): the larger of
    |G(q)| at q = (0, 0, …) and (π/2, 0, …), one of which is level whatever the zero angle."""
    from fjmj import dynamics

    q = np.zeros((2, params.n))
    q[1, 0] = np.pi / 2
    return np.abs(dynamics.gravity_vector(params, q)).max(axis=0)


def torque_scale(scen: Scenario) -> np.ndarray:
    """τ (n,) N·m, what a normalized action of 1 means: plant.ctrl_limit where the scenario
    has one, else `ACTION_SCALE` × `gravity_scale` (a joint that gravity does not load, g = 0
    or nothing distal, takes ACTION_SCALE × K·1 rad of its spring instead)."""
    if scen.plant.ctrl_limit is not None:
        return np.array(scen.plant.ctrl_limit, dtype=np.float64)
    g = gravity_scale(scen.params)
    return ACTION_SCALE * np.where(g > 0, g, np.asarray(scen.params.stiffness) * 1.0)


def z1_scale(scen: Scenario) -> float:
    """b, rad: the largest bound on |z1| over the episode (`metrics.z1_bound`, half the
    leaderboard's failure scale M); 1 rad where that is not a finite number > 0."""
    from fjmj.metrics import z1_bound

    b = z1_bound(scen.constraints, scen.run.duration)
    return b if np.isfinite(b) and b > 0 else 1.0


def bench_episode(scen: Scenario, episode: int, *, bench_seed: int = 0) -> tuple[str, ...]:
    """The ``--set`` assignments of ``fjmj bench --seed BENCH_SEED``'s episode `episode` of
    `scen` (its ``[episodes]`` draws, then run.seed), drawn as `fjmj.sweep.spec.variant_values`
    draws variant `episode` of ``SeedSequence(bench.scenario_seed(bench_seed, scen.name))``:
    child ``spawn_key=(episode,)`` (which does not depend on how many episodes the bench
    runs), its values from ``default_rng(child)`` in the table's order, its run.seed
    ``child.generate_state(1)[0]``. The current values are read from the scenario's text after
    its overrides, as ``fjmj sweep --set`` does.

    Raises:
        EnvError: a ``scale`` draw of a key the scenario has no value for.
    """
    from fjmj.bench import scenario_seed
    from fjmj.sweep import spec as sw

    samples = tuple(sw.parse_sample(f"{k}={v}") for k, v in scen.episodes.samples)
    spec = sw.SweepSpec(scenario=scen.source, samples=samples, sets=tuple(scen.overrides),
                        seed=scenario_seed(bench_seed, scen.name))
    data = sw.draw_document(spec, scen.text)
    missing = sw.current_value({}, "absent")  # the sentinel of a key with no value
    current = []
    for s in samples:
        value = sw.base_value(spec, data, s.key)
        if value is missing:
            if s.dist.kind == "scale":
                raise EnvError(f"{scen.source}: [episodes.sample] {s.key}: no value to scale")
            value = 0.0
        current.append(value)
    child = np.random.SeedSequence(spec.seed, spawn_key=(episode,))
    rng = np.random.default_rng(child)
    out = [f"{s.key}={sw.toml_text(s.dist.draw(rng, value))}"
           for s, value in zip(samples, current, strict=True)]
    if spec.seeds_run:
        out.append(f"run.seed={int(child.generate_state(1)[0])}")
    return tuple(out)


class EnvCore:
    """A scenario's plant driven by actions, one episode at a time.

    Observation (a dict of float64 arrays, keys in this order): ``margin`` (4, n), the signed
    distance of z1 = q - x_d, q̇, θ, θ̇ to their nearest bound (units of each state: rad,
    rad/s, rad, rad/s; ≤ 0 outside); ``ref`` (5, n), x_d and its first four derivatives (rad,
    rad/s, …, rad/s⁴); ``time`` (1,), t in s; ``y`` (4n,), the measured state (q, q̇, θ, θ̇ in
    rad and rad/s) after the scenario's sensor model and measurement delay: exactly what the
    scenario's controller is given at that step. With ``normalize_observations`` each is
    divided by `obs_scale` (see there).

    Attributes:
        scenario: the loaded scenario (its own run.seed, no episode draws).
        episode_scenario: the current episode's.
        n: joints. steps: control steps of an episode (round(duration / control_period)).
        control_period: s. limit: (n,) N·m, plant.ctrl_limit, or None.
        normalize: actions are u / τ (τ = `torque_scale`), the Box [-1, 1].
        action_bound: (n,) the action Box's bound (1 when normalized).
        z1_scale: b, rad (`z1_scale`). torque_scale: τ (n,) N·m (`torque_scale`).
        settle: s, the scenario's settle time (metrics.settle, else 25 % of the duration).
        worst_rate: W, 1/s: the largest rate n·(w·max(1, transient) + ρ) of the running
            reward's loss inside the constraints and the action Box.
        terminate_on_violation: False in the Safety-Gymnasium mode (`fjmj.envs.safety`).
        obs_scale: the divisors of the observation (all ones without normalization).
    """

    def __init__(self, scenario: str | Path | Scenario, *, overrides=(), plant: str | None = None,
                 normalize_actions: bool = True, tracking_weight: float = TRACKING_WEIGHT,
                 control_weight: float = CONTROL_WEIGHT,
                 transient_weight: float = TRANSIENT_WEIGHT,
                 violation_penalty: float = VIOLATION_PENALTY,
                 normalize_observations: bool = False, duration: float | None = None,
                 bench_seed: int = 0) -> None:
        """Load the scenario and build its plant (once; every episode resets it, and an
        episode whose draws change the robot builds its own).

        Raises:
            EnvError: a bad plant, weight, penalty, duration or bench_seed.
            ScenarioError: the scenario file or an override (from `load`).
        """
        if duration is not None:
            _number("duration", duration)
            if duration <= 0:
                raise EnvError(f"duration: expected a number > 0 (s), got {duration!r}")
            overrides = (f"run.duration={float(duration)!r}",
                         f"metrics.settle={0.25 * float(duration)!r}",
                         *_overrides(overrides))
        scen = load(scenario, overrides)
        if plant is not None and plant not in PLANT_KINDS:
            raise EnvError(f"plant: expected one of {', '.join(map(repr, PLANT_KINDS))}, "
                           f"got {plant!r}")
        self.tracking_weight = _number("tracking_weight", tracking_weight)
        self.control_weight = _number("control_weight", control_weight)
        self.transient_weight = _number("transient_weight", transient_weight, high=1.0)
        self.violation_penalty = _number("violation_penalty", violation_penalty)
        if isinstance(bench_seed, bool) or not isinstance(bench_seed, int) or bench_seed < 0:
            raise EnvError(f"bench_seed: expected an int >= 0, got {bench_seed!r}")
        self.bench_seed = bench_seed
        self.scenario = self.episode_scenario = scen
        self.plant_kind = plant or scen.plant.kind
        self.plant = scen.build_plant(kind=self.plant_kind)
        self._plant_key: tuple = ()  # the draws the plant was built with
        self.n, self.control_period = scen.params.n, scen.run.control_period
        self.steps = round(scen.run.duration / self.control_period)
        self.limit = None if scen.plant.ctrl_limit is None else np.array(scen.plant.ctrl_limit)
        self.normalize = bool(normalize_actions)
        self._unit = "u / τ, in [-1, 1]" if self.normalize else "u in N·m"
        self.torque_scale = torque_scale(scen)
        if self.normalize:
            self.action_bound = np.ones(self.n)
        elif self.limit is not None:
            self.action_bound = self.limit.copy()
        else:
            self.action_bound = np.full(self.n, UNLIMITED_ACTION_BOUND)
        self.z1_scale = z1_scale(scen)
        self.settle = scen.metrics.settle_time(scen.run.duration)
        # the metrics' window: t >= settle to 1e-9 relative (`metrics._compute`)
        self._settle_edge = self.settle - 1e-9 * max(self.settle, 1.0)
        self.worst_rate = self.n * (self.tracking_weight * max(1.0, self.transient_weight)
                                    + self.control_weight)
        self.terminate_on_violation = True
        self.end_time = self.steps * self.control_period  # s, t of the last observation
        self.normalize_observations = bool(normalize_observations)
        self.obs_scale = self._obs_scale() if self.normalize_observations else None
        self._ctx = None  # the episode's runner._Context (None before the first)
        self.k = 0  # the row of the current observation
        self.status: str = RUNNING
        self.message = ""
        self.violation = None
        self._recorded = 0  # rows of the episode's RunResult
        self._obs_row = 0  # the row the last observation came from
        self._began = self._ended = 0.0  # perf_counter s: the episode's start and end

    def _obs_scale(self) -> dict[str, np.ndarray]:
        """The divisors of ``normalize_observations``, from the scenario's own scales over
        the episode's time grid: margin row j by the largest bound of state j (per joint);
        ref row i by the largest |x_d⁽ⁱ⁾| (per joint; 1 where it is 0); y's q and θ by the
        largest |x_d|, its q̇ and θ̇ by the largest bounds of q̇ and θ̇; time by the duration."""
        scen, n = self.scenario, self.n
        t = np.arange(self.steps + 1) * self.control_period
        grid = runner.evaluate_grid(scen.constraints, "evaluate", t)
        bound = np.maximum(grid.lower, grid.upper).max(axis=0)  # (4, n)
        bound = np.where(np.isfinite(bound) & (bound > 0), bound, 1.0)
        ref = np.abs(runner.evaluate_grid(scen.reference, "derivatives", t)).max(axis=0)
        ref = np.where(ref > 0, ref, 1.0)  # (5, n)
        y = np.concatenate([ref[0], bound[1], ref[0], bound[3]])
        return {"margin": bound, "ref": ref, "time": np.array([max(self.end_time, 1e-300)]),
                "y": y.reshape(4 * n)}

    def __getstate__(self) -> dict:
        """For copy.deepcopy and pickle (planning and tree search copy environments): the
        plant, the episode's arrays and everything else, without the control step's closures,
        which `__setstate__` builds again on the copy's own plant and arrays. A copy is an
        independent environment: stepping it never moves the original."""
        state = self.__dict__.copy()
        state.pop("_observe", None)
        state.pop("_actuate", None)
        state.pop("_compiled", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self._ctx is not None:
            self._observe, self._actuate = runner.control_step(self._ctx)
            self._compiled = self._compiled_step()

    def _compiled_step(self):
        """The episode's compiled step (`engine.EnvStep`), or None: numba is missing, or
        the plant has no compiled kernels (the numpy path's control step runs then)."""
        from fjmj import compiled

        if not compiled.available():
            return None
        from fjmj import engine

        if engine.plant_kernels(self.plant, self._ctx.substeps) is None:
            return None
        ctx = self._ctx
        return engine.EnvStep(self.plant, ctx.substeps,
                              rows=runner.compiled_rows(ctx, self._diag_flat), noise=ctx.noise,
                              sensors=ctx.sensors, tip=ctx.tip, z1_scale=self.z1_scale,
                              torque_scale=self.torque_scale,
                              bound=None if self.limit is None else self.action_bound,
                              normalize=self.normalize)

    @property
    def done(self) -> bool:
        """True once the episode terminated or was truncated."""
        return self.status != RUNNING

    def episode(self, seed: int | None) -> Scenario:
        """The scenario of the episode `seed`: None is the scenario as written (its own
        run.seed, no draws: ``fjmj run``); an int is ``fjmj bench``'s episode `seed`
        (`bench_episode`: the ``[episodes]`` draws and run.seed of the bench's episode of
        that index)."""
        if seed is None:
            return self.scenario
        return reload(self.scenario, bench_episode(self.scenario, seed,
                                                   bench_seed=self.bench_seed))

    def start(self, seed: int | None) -> dict[str, np.ndarray]:
        """Begin the episode `seed` (see `episode`); its first observation.

        The episode is the run of its scenario with the actions in place of the controller:
        the same noise, disturbances and plant.

        Raises:
            EnvError: the scenario's initial state is already outside its constraints.
        """
        scen = self.episode_scenario = self.episode(seed)
        key = tuple(o for o in scen.overrides[len(self.scenario.overrides):]
                    if not o.startswith("run.seed="))
        if key != self._plant_key:  # the draws change the robot or the plant: build its own
            self.plant = scen.build_plant(kind=self.plant_kind)
            self._plant_key = key
        self._ctx, self._diag_flat = runner.prepare(
            self.plant, None, reference=scen.reference, constraints=scen.constraints,
            disturbance=scen.disturbance(), x0=scen.x0(), duration=scen.run.duration,
            control_period=self.control_period, sensors=scen.sensors,
            tip_force_parts=scen.tip_forces, measurement_delay=scen.run.measurement_delay,
            extra_rows=1)
        self._observe, self._actuate = runner.control_step(self._ctx)
        self._compiled = self._compiled_step()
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
        """u (n,) N·m of an action (u itself, or u / τ when normalized), clipped to the
        action Box where the scenario has plant.ctrl_limit: MuJoCo would saturate u there
        anyway, and the recorded u and the reward's u are then the u applied (a normalized
        5.0 is the limit, not 5 × the limit). Without a limit the Box is declared only: u is
        applied as given, as `fjmj run` applies a controller's.

        Raises:
            EnvError: not n finite numbers.
        """
        arr = self._action(action)
        if not np.isfinite(arr).all():
            raise EnvError(f"action must be finite numbers ({self._unit}), got {arr.tolist()}")
        if self.limit is not None:
            np.minimum(np.maximum(arr, -self.action_bound, out=arr), self.action_bound, out=arr)
        if self.normalize:
            arr *= self.torque_scale
        return arr

    def _action(self, action) -> np.ndarray:
        """`action` as a new float64 (n,) array, its shape and type checked (`torque`, and the
        compiled step, check that it is finite, clip and scale it)."""
        if type(action) is np.ndarray and action.shape == (self.n,) \
                and action.dtype.kind == "f":  # an agent's array (float32 too)
            return action.astype(np.float64)
        return runner.checked_control(action, self.n, name="action", unit=self._unit,
                                      error=EnvError).copy()

    def penalty(self, k: int) -> float:
        """The reward of a step k (from t_k = k·control_period) that ends the episode early:
        −c·W·(T + (T − t_k)), c = violation_penalty, W = `worst_rate`: the worst return of a
        whole episode plus the worst of the time left, this step included. So, with actions
        in the Box, ending early never raises the return: a branch from the same step that
        goes on (ends later, or completes) returns at least as much, and every early end
        returns less than every completed episode (the leaderboard's order of statuses)."""
        return -self.violation_penalty * self.worst_rate * self.control_period \
            * (2 * self.steps - k)

    def act(self, action) -> tuple[dict[str, np.ndarray], float, float, bool, bool, dict]:
        """Apply `action` over one control period; (observation, reward, cost, terminated,
        truncated, terms).

        reward = −dt·(w_t·Σ (z1/b)² + ρ·Σ (u/τ)²), dt = control_period, z1 = q − x_d of the
        true state of the returned observation (at t_{k+1}), b = `z1_scale`, u the applied
        torque, τ = `torque_scale`; w_t = w at t_{k+1} ≥ settle (the leaderboard's window),
        w·transient_weight before. Inside the constraints |z1| ≤ b, and inside the Box
        |u| ≤ τ, so a running step loses at most W·dt (`worst_rate`). A step that ends the
        episode early (a violation, or a divergence: a non-finite state or a MuJoCo warning,
        the returned observation then the previous one) is rewarded `penalty` instead.
        cost = 1.0 when the returned observation is outside the constraints, else 0.0; a
        violation terminates the episode unless terminate_on_violation is False (the
        Safety-Gymnasium mode: no penalty, the episode goes on). The episode truncates at
        t = run.duration. terms: "tracking" (Σ (z1/b)²), "control" (Σ (u/τ)²), "penalty"
        (the penalty or 0.0).

        Raises:
            EnvError: a bad action (see `torque`).
        """
        assert self._ctx is not None and not self.done, "act() needs a running episode"
        k = self.k
        arrays = self._ctx.arrays
        if self._compiled is not None:  # u, step k's acting and step k + 1's sensing
            code, at, tracking, control = self._compiled.step(k, self._action(action))
            if code == BAD_CONTROL and at == k:  # a non-finite action: nothing was done
                self.torque(action)  # raises, naming it
            u = arrays["u"][k]
            stop = runner.step_stop(self._ctx, code, at)
            self.k = at
        else:
            u = self.torque(action)
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                stop = self._actuate(k, u, {})
                if stop is None:
                    stop = self._observe(k + 1)[0]
                    self.k = k + 1
        observed = stop is None or stop[0] == Status.CONSTRAINT_VIOLATED
        row = k + 1 if self.k == k + 1 and observed else k  # diverged: the last finite one
        if self._compiled is None:
            from fjmj.engine import env_terms_k

            tracking, control = env_terms_k(arrays["x"][row], arrays["ref"][row, 0], u,
                                            self.z1_scale, self.torque_scale)
        obs = self._observation(row, self._y_used(row), arrays["ref"][row])
        w = self.tracking_weight if (k + 1) * self.control_period >= self._settle_edge \
            else self.tracking_weight * self.transient_weight
        reward = -self.control_period * (w * tracking + self.control_weight * control)
        violated = stop is not None and stop[0] == Status.CONSTRAINT_VIOLATED
        if violated and not self.terminate_on_violation:  # Safety-Gymnasium: the episode goes on
            if self.violation is None:
                self.message, self.violation = stop[1], stop[2]
            stop = None
        penalty = 0.0
        if stop is not None:
            self.status, self.message, self.violation, self._recorded = stop
            penalty = reward = self.penalty(k)
        elif self.k == self.steps:
            self._recorded = self.steps
            if self.violation is None:
                self.status, self.message = (Status.COMPLETED,
                                             f"ran {self.scenario.run.duration:g} s")
            else:  # a Safety-Gymnasium episode that left its bounds: all its rows
                self.status = Status.CONSTRAINT_VIOLATED
        else:
            self._recorded = self.k + 1
        if self.done:
            self._ended = time.perf_counter()
        terminated = stop is not None
        cost = 1.0 if violated else 0.0
        truncated = self.k == self.steps and not terminated
        return obs, reward, cost, terminated, truncated, {
            "tracking": tracking, "control": control, "penalty": penalty}

    def end(self, message: str) -> None:
        """End the running episode from outside (a cost budget): status "interrupted"."""
        assert not self.done, "end() needs a running episode"
        self.status, self.message = Status.INTERRUPTED, message
        self._recorded = self.k + 1
        self._ended = time.perf_counter()

    def state(self) -> np.ndarray:
        """The true state x (4n,) at the step of the last observation (what the reward and
        the constraints see; the observation's y is the measured one)."""
        assert self._ctx is not None, "state() needs an episode"
        return self._ctx.arrays["x"][self._obs_row].copy()

    def last_violation(self) -> dict | None:
        """The step's violation for info: state ("z1", "x2", "x3", "x4"), joint (from 1),
        margin (≤ 0, units of the state) and time (s) of the returned observation, or None
        where it is inside (the worst margin of the observation)."""
        if self._ctx is None:
            return None
        margin = self._ctx.arrays["margin"][self._obs_row]
        i = int(np.argmin(margin))
        worst = float(margin.flat[i])
        if not worst <= 0.0:
            return None
        row, joint = divmod(i, self.n)
        return {"state": ("z1", "x2", "x3", "x4")[row], "joint": joint + 1, "margin": worst,
                "time": self._obs_row * self.control_period}

    def _y_used(self, k: int) -> np.ndarray:
        return self._ctx.arrays["y"][max(k - self._ctx.delay, 0)]

    def _observation(self, k: int, y_used: np.ndarray, ref: np.ndarray) -> dict:
        self._obs_row = k
        arrays = self._ctx.arrays
        obs = {"margin": arrays["margin"][k].copy(), "ref": np.array(ref),
               "time": arrays["t"][k : k + 1].copy(), "y": np.array(y_used)}
        if self.obs_scale is not None:
            for key, scale in self.obs_scale.items():
                obs[key] /= scale
        return obs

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


def observation_names(n: int) -> list[str]:
    """The names of `flat`'s components, in its order: ``margin.STATE[j]`` (4n, state-major),
    ``ref.ROW[j]`` (5n), ``time``, ``y.BLOCK[j]`` (4n); STATE in `STATE_ROWS`, ROW in
    `REF_ROWS`, BLOCK in `Y_BLOCKS`, j the joint from 0 (MJCF's numbering)."""
    return ([f"margin.{s}[{j}]" for s in STATE_ROWS for j in range(n)]
            + [f"ref.{r}[{j}]" for r in REF_ROWS for j in range(n)] + ["time"]
            + [f"y.{b}[{j}]" for b in Y_BLOCKS for j in range(n)])


def _overrides(overrides) -> tuple:
    """`overrides` checked as `load` checks them (so that `duration` can go in front)."""
    overrides = () if overrides is None else overrides
    if not isinstance(overrides, list | tuple) or not all(isinstance(o, str) for o in overrides):
        raise EnvError(f"overrides: expected a list of 'key=value' strings, got {overrides!r}")
    return tuple(overrides)


def with_seed(scen: Scenario, seed: int) -> Scenario:
    """`scen` with run.seed = `seed` (itself when it has that seed already)."""
    return scen if scen.run.seed == seed else reload(scen, (f"run.seed={seed}",))
