"""The data model of a scenario: the frozen dataclasses a scenario file loads into, in SI units.

The fields of `PlantConfig`, `RunConfig`, `RecordConfig` and `MetricsConfig` declare their
TOML keys' types, ranges and defaults in their metadata (read by `fields.read_section`).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fjmj import disturbances, dynamics, mjcf, sensors
from fjmj.controllers import ControllerSpec, plugins
from fjmj.model_error import ModelErrorSpec
from fjmj.params import RobotParams
from fjmj.plant import PLANT_KINDS, make_plant
from fjmj.recording.writer import WRITERS
from fjmj.scenario.checks import check_plant_kind, checked_model, divides_control_rate
from fjmj.scenario.model_cache import CHECKED_MODELS
from fjmj.scenario.toml import shown

#: s, the shortest plant timestep accepted: a nanosecond already limits a run to a few
#: milliseconds (MAX_RUN_BYTES); shorter steps only overflow the rates derived from them.
MIN_TIMESTEP = 1e-9

#: s, the longest plant timestep accepted (10 Hz physics is already far too coarse for a joint
#: spring; the stability check against the stiffest mode usually asks for much less).
MAX_TIMESTEP = 0.1

#: What `fjmj run` can write besides summary.json (always written).
OUTPUTS = (*WRITERS, "figures")


def _at_least_min_timestep(value: float, context: Mapping[str, Any], given: bool) -> str | None:
    """What plant.timestep should be when it is below MIN_TIMESTEP, else None."""
    if value < MIN_TIMESTEP:
        return f"a step of at least {MIN_TIMESTEP:g} s, got {value:g}"
    return None


@dataclass(frozen=True)
class PlantConfig:
    """How the plant is simulated (``[plant]``).

    Attributes:
        kind: "mujoco" or "analytic".
        integrator: MuJoCo's integrator, one of `mjcf.INTEGRATORS` (the analytic plant is
            always RK4).
        timestep: s, in [MIN_TIMESTEP, MAX_TIMESTEP].
        ctrl_limit: (n,) N·m, each > 0: the torque saturation per joint; None: none.
    """

    kind: str = field(default="mujoco", metadata={"choices": PLANT_KINDS})
    integrator: str = field(default="RK4", metadata={"choices": mjcf.INTEGRATORS})
    timestep: float = field(default=1e-3, metadata={
        "low": 0.0, "low_open": True, "high": MAX_TIMESTEP, "check": _at_least_min_timestep})
    ctrl_limit: tuple[float, ...] | None = field(default=None, metadata={
        "length": lambda context: context["n"], "low": 0.0, "low_open": True, "unit": "N·m"})


@dataclass(frozen=True)
class RunConfig:
    """Duration, control period, seed and initial state (``[run]``).

    Attributes:
        duration: s, > 0.
        control_period: s, a whole multiple of plant.timestep (default: plant.timestep).
        seed: >= 0; seeds every random choice of the run.
        measurement_delay: control periods between a measurement and the u computed from it.
        controller_budget: s of wall-clock time the controller's call may take at one step,
            in (0, 3600] (None: no limit); a slower call ends the run as controller_timeout.
            The calls are then timed one by one on the numpy path, and the outcome depends on
            the machine, not only on the seed.
        x0: (4n,) initial (q, q̇, θ, θ̇) in rad and rad/s; None: zeros.
    """

    duration: float = field(default=20.0, metadata={"low": 0.0, "low_open": True})
    control_period: float = field(default=1e-3, metadata={
        "low": 0.0, "low_open": True, "default": lambda default, context: context["timestep"]})
    seed: int = field(default=0, metadata={"low": 0})
    measurement_delay: int = field(default=0, metadata={"low": 0})
    controller_budget: float | None = field(default=None, metadata={
        "low": 0.0, "low_open": True, "high": 3600.0})
    x0: tuple[float, ...] | None = field(default=None, metadata={
        "length": lambda context: 4 * context["n"]})


def _at_most_control_rate(default: float, context: Mapping[str, Any]) -> float:
    """Hz, a rate's default capped at the control rate."""
    return min(default, context["control_rate"])


@dataclass(frozen=True)
class RecordConfig:
    """What a run writes, and at which rates (``[record]``).

    Attributes:
        outputs: a subset of OUTPUTS, in the file's order.
        display_rate: Hz, JSON channels of the MCAP; divides the control rate.
        view_rate: Hz, the 3D arm (MCAP transforms, Rerun transforms); divides the control
            rate.
    """

    outputs: tuple[str, ...] = field(default=OUTPUTS, metadata={"choices": OUTPUTS})
    display_rate: float = field(default=100.0, metadata={
        "low": 0.0, "low_open": True, "default": _at_most_control_rate,
        "check": divides_control_rate})
    view_rate: float = field(default=50.0, metadata={
        "low": 0.0, "low_open": True, "default": _at_most_control_rate,
        "check": divides_control_rate})


@dataclass(frozen=True)
class MetricsConfig:
    """How a run is scored (``[metrics]``).

    Attributes:
        settle: s, >= 0, the start of the "after settling" window; None: 25 % of the duration.
    """

    settle: float | None = field(default=None, metadata={"low": 0.0})

    def settle_time(self, duration: float) -> float:
        """s, the settle time for a run of `duration` s."""
        return 0.25 * duration if self.settle is None else self.settle


@dataclass(frozen=True)
class EpisodesConfig:
    """How a scenario's episodes vary (``[episodes]``): what `fjmj bench` runs per entry.

    Episode i of a scenario gets the same draws for every entry (common random numbers):
    `fjmj.bench` draws them like ``fjmj sweep --sample`` with ``--runs count`` (one
    `numpy.random.SeedSequence` child per episode), and every episode has its own run.seed
    (noise, model error). A single ``fjmj run`` ignores the table.

    Attributes:
        count: episodes per entry (``fjmj bench --episodes N`` overrides it).
        samples: (key path, distribution) pairs in the file's order: the ``--set`` key and its
            ``uniform(lo,hi)``, ``normal(mu,sigma)`` or ``scale(lo,hi)`` text.
    """

    count: int = 10
    samples: tuple[tuple[str, str], ...] = ()

    def varies(self) -> str:
        """What changes from one episode to the next, on one line."""
        return "; ".join(["run.seed", *(f"{key} ~ {text}" for key, text in self.samples)])


@dataclass(frozen=True, eq=False)
class Scenario:
    """A loaded scenario.

    Attributes:
        name: the file's stem.
        source: the path it was read from.
        text: the TOML text as read.
        params: the true robot (``[robot]``).
        plant: how the plant is simulated.
        reference: a `references.REFERENCES` instance.
        disturbances: `disturbances.SIGNALS` instances (joint space, N·m).
        tip_forces: `disturbances.CARTESIAN` instances (forces at link tips, N).
        constraints: a `constraints.CONSTRAINTS` instance.
        controller_kind: the registered name, or package.module:factory for a plug-in.
        controller_spec: the law's gains dataclass and factory.
        gains: an instance of controller_spec.gains (None if it has none).
        run: duration, control period, seed and initial state.
        sensors: the measurement model.
        record: what a run writes.
        model_error: the error of the robot the controller believes in.
        metrics: how a run is scored.
        overrides: the --set assignments applied on top of `text`.
        controller_table: a [controller] table that replaced the file's, or None.
        episodes: how the episodes of `fjmj bench` vary.
    """

    name: str
    source: str
    text: str
    params: RobotParams
    plant: PlantConfig
    reference: Any
    disturbances: tuple
    tip_forces: tuple
    constraints: Any
    controller_kind: str
    controller_spec: ControllerSpec
    gains: Any
    run: RunConfig
    sensors: sensors.SensorModel
    record: RecordConfig
    model_error: ModelErrorSpec = field(default_factory=ModelErrorSpec)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    overrides: tuple[str, ...] = ()
    controller_table: dict | None = None
    episodes: EpisodesConfig = field(default_factory=EpisodesConfig)

    def x0(self) -> np.ndarray:
        """(4n,) initial state."""
        n = self.params.n
        return np.zeros(4 * n) if self.run.x0 is None else np.array(self.run.x0)

    def disturbance(self) -> disturbances.Sum:
        """The sum of the joint-space disturbances."""
        return disturbances.Sum(self.disturbances, self.params.n)

    def check_plant(self, kind: str | None = None) -> None:
        """Refuse running this scenario on the plant `kind` (the command line's --plant) when
        the file's plant settings do not suit it, before anything is written.

        Raises:
            ScenarioError: e.g. the analytic plant for a scenario with integrator = "Euler".
        """
        if kind is not None:
            file = shown(self.source)
            check_plant_kind(kind, self.plant.integrator, file, f" of --plant {kind}")
            if kind == "mujoco" and self.plant.kind != "mujoco":
                CHECKED_MODELS.put(self.mjcf_xml(), checked_model(self.mjcf_xml(), file))

    def build_plant(self, *, kind: str | None = None):
        """The plant (MuJoCo or analytic, `kind` overriding the file); a MuJoCo plant takes
        the model that loading compiled from the same MJCF, if `CHECKED_MODELS` holds one.

        Raises:
            ScenarioError: `kind` cannot run this scenario's plant settings (`check_plant`).
            PlantError: the analytic plant for a robot with rotor friction.
        """
        self.check_plant(kind)
        limit = None if self.plant.ctrl_limit is None else np.array(self.plant.ctrl_limit)
        kind = kind or self.plant.kind
        on_mujoco = kind == "mujoco"
        return make_plant(kind, self.params, timestep=self.plant.timestep,
                          integrator=self.plant.integrator, ctrl_limit=limit,
                          xml=self.mjcf_xml() if on_mujoco else None,
                          model=CHECKED_MODELS.take(self.mjcf_xml()) if on_mujoco else None)

    def simulate(self, *, plant: str | None = None, progress=None, on_block=None,
                 engine: str | None = None, notify=None):
        """Run this scenario (on `plant` "mujoco"/"analytic" if given); a `RunResult`.

        A law that blows up (e.g. from an x0 on its bounds) ends the run as "diverged" or
        "constraint_violated"; numpy's floating-point warnings are not printed.
        """
        from fjmj.runner import run_closed_loop

        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return run_closed_loop(
                self.build_plant(kind=plant), self.build_controller(),
                reference=self.reference, constraints=self.constraints,
                disturbance=self.disturbance(), x0=self.x0(), duration=self.run.duration,
                control_period=self.run.control_period, sensors=self.sensors,
                tip_force_parts=self.tip_forces, progress=progress, on_block=on_block,
                measurement_delay=self.run.measurement_delay, engine=engine, notify=notify,
                controller_budget=self.run.controller_budget,
            )

    def controller_params(self) -> RobotParams:
        """The robot the controller believes in: eq. (1)'s model of the plant.

        It is the true robot with the model error applied, and without the non-idealities
        that no law here models (Coulomb friction on the rotors, the cubic spring term).
        """
        ideal = self.params
        if np.any(ideal.rotor_frictionloss) or np.any(ideal.stiffness_cubic):
            n = ideal.n
            ideal = ideal.replace(rotor_frictionloss=np.zeros(n), stiffness_cubic=np.zeros(n))
        return self.model_error.apply(ideal, self.run.seed)

    def build_controller(self):
        """A fresh controller instance for one run, built on `controller_params`."""
        believed = self.controller_params()
        chain = dynamics.ChainModel.from_params(believed)
        return plugins.build(self.controller_spec, believed, chain, self.gains,
                             f"controller {self.controller_kind!r}")

    def mjcf_xml(self) -> str:
        """The MJCF of this scenario's robot and plant settings (generated on the first call,
        a pure function of `params` and `plant`: a recorded run needs it twice)."""
        return self._mjcf_xml

    @functools.cached_property
    def _mjcf_xml(self) -> str:
        limit = None if self.plant.ctrl_limit is None else np.array(self.plant.ctrl_limit)
        return mjcf.to_xml_string(self.params, timestep=self.plant.timestep,
                                  integrator=self.plant.integrator, ctrl_limit=limit)
