"""A scenario's controller acting as a policy on the environments' observations."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from fjmj.constraints import Bounds
from fjmj.envs.core import EnvCore, EnvError, load
from fjmj.runner import evaluate_grid
from fjmj.scenario import Scenario, loads

_BOUND_KEYS = tuple(f.name for f in dataclasses.fields(Bounds))


class ControllerPolicy:
    """The scenario's ``[controller]`` as a policy: ``policy(obs) -> action``.

    It does what ``fjmj run`` does with the controller, from the observation alone: at an
    episode's first observation (time 0) it builds a fresh controller (on the robot the
    controller believes in, `Scenario.controller_params`, so a ``[model_error]`` follows the
    episode's seed) and resets it with y(0), x_d(0) and the bounds at 0; then every call gives
    it t = k·control_period, obs["y"], obs["ref"] and the scenario's bounds at t (computed for
    the episode's whole time grid once, as the runner does), and returns its u. Driving
    `FjmjEnv` (or `DmEnv`) of the same scenario this way reproduces ``fjmj run``'s numpy path
    bit for bit (u, x, y of every step).

    Args:
        source: an environment (`FjmjEnv`, a wrapper of one, or `DmEnv`): the policy follows
            its episodes' scenarios (their seeds) and action units; or a `Scenario`, or a
            scenario file with `overrides`, whose run.seed it keeps.
        overrides: ``key=value`` assignments for a scenario file.
        controller: a ``[controller]`` table (a leaderboard entry's, e.g. ``{"kind":
            "pd_gravity"}``) put on every episode's scenario in place of its own, as ``fjmj
            bench`` puts an entry's; None: the scenario's controller.

    The action is u in N·m, or u / τ for an environment with normalize_actions (the
    default; u then comes back to within rounding, 1 ulp; `FjmjEnv` with
    ``normalize_actions=False`` reproduces ``fjmj run`` bit for bit).

    Raises:
        EnvError: a source of another kind, or an environment with normalize_observations;
            at a call, an observation that is not an episode's first while the policy has not
            seen one.
    """

    def __init__(self, source, *, overrides=(), controller: dict | None = None) -> None:
        core = getattr(getattr(source, "unwrapped", source), "core", None)
        if isinstance(core, EnvCore):
            self._core, scen = core, core.scenario
        elif isinstance(source, Scenario | str | Path):
            self._core, scen = None, load(source, overrides)
        else:
            raise EnvError(f"ControllerPolicy: expected an fjmj environment, a Scenario or a "
                           f"scenario file, got {type(source).__name__}")
        if self._core is not None and self._core.normalize_observations:
            raise EnvError("ControllerPolicy: the environment normalizes its observations; "
                           "the controller needs them in SI units (normalize_observations="
                           "False)")
        if controller is not None and not isinstance(controller, dict):
            raise EnvError(f"ControllerPolicy: controller: expected a [controller] table "
                           f"(dict) or None, got {type(controller).__name__}")
        self._table = controller
        if controller is not None:  # the table's errors now, not at the first observation
            loads(scen.text, file=scen.source, overrides=scen.overrides, controller=controller)
        self._base = scen
        self.control_period = scen.run.control_period
        self._steps = round(scen.run.duration / self.control_period)
        self._bounds_of = None  # the constraints `_bounds` were computed for
        self._bounds: list[np.ndarray] = []
        self.controller = None  # the current episode's controller

    def _grid_bounds(self, constraints) -> None:
        """The bounds on the episode's time grid, once per constraints object (an episode's
        draws may change them)."""
        if constraints is not self._bounds_of:
            t = np.arange(self._steps + 1) * self.control_period  # the environment's grid
            grid = evaluate_grid(constraints, "evaluate", t)
            self._bounds = [getattr(grid, key) for key in _BOUND_KEYS]
            self._bounds_of = constraints

    @property
    def scenario(self) -> Scenario:
        """The scenario of the episode being driven."""
        return self._core.episode_scenario if self._core is not None else self._base

    def __call__(self, obs: dict) -> np.ndarray:
        """The action for observation `obs` (a dict with "time", "y", "ref"; a flat (5n,)
        "ref", as `DmEnv` gives it, is read as (5, n))."""
        cp = self.control_period
        time = float(obs["time"][0])
        k = round(time / cp)
        ref = np.asarray(obs["ref"])
        if ref.ndim == 1:
            ref = ref.reshape(5, -1)
        if k == 0:
            scen = self.scenario
            if self._table is not None:
                scen = loads(scen.text, file=scen.source, overrides=scen.overrides,
                             controller=self._table)
            self._grid_bounds(scen.constraints)
            self.controller = scen.build_controller()
            self.controller.reset(0.0, obs["y"], scen.reference.derivatives(0.0),
                                  scen.constraints.evaluate(0.0))
        elif self.controller is None:
            raise EnvError(f"ControllerPolicy: the first observation must be an episode's "
                           f"first (time 0 s), got time {time:g} s")
        bounds = Bounds(*(b[k] for b in self._bounds))
        u, _ = self.controller(k * cp, obs["y"], ref, bounds, cp)
        if self._core is not None and self._core.normalize:
            return np.asarray(u, dtype=np.float64) / self._core.torque_scale
        return u
