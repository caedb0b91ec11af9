"""Strict TOML scenario loader: a file becomes frozen dataclasses, or a one-line `ScenarioError`.

Every error names the file, the key path and what was expected. Variant sections use
``kind = "..."`` and the plain-dict registries of the modules that define them.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fjmj import constraints as cons
from fjmj import disturbances as dist
from fjmj import dynamics as dyn
from fjmj import mjcf, observers, references, sensors
from fjmj.controllers import ControllerSpec, plugins
from fjmj.errors import MAX_MESSAGE, UserError, brief, one_line
from fjmj.model_error import ModelError
from fjmj.params import MASS_DISTRIBUTIONS, PRESETS, ROTOR_PLACEMENTS, ZERO_ANGLES, RobotParams
from fjmj.plant import PLANT_KINDS as PLANTS

#: Largest ω·dt for which each integrator is stable on an undamped oscillator is 2 for Euler;
#: RK4's is 2.83, but we keep the issue's conservative dt < 2/ω_max for every integrator.
STABILITY_LIMIT = 2.0

#: s, the shortest plant timestep accepted: a nanosecond already limits a run to a few
#: milliseconds (MAX_RUN_BYTES); shorter steps only overflow the rates derived from them.
MIN_TIMESTEP = 1e-9

#: s, the longest plant timestep accepted (10 Hz physics is already far too coarse for a joint
#: spring; the stability check against the stiffest mode usually asks for much less).
MAX_TIMESTEP = 0.1


class ScenarioError(UserError, ValueError):
    """A user error in a scenario file, as one line: 'FILE: key.path: expected ...'."""


@dataclass(frozen=True)
class PlantConfig:
    """How the plant is simulated."""

    kind: str = "mujoco"  # "mujoco" or "analytic"
    integrator: str = "RK4"  # MuJoCo integrator (the analytic plant is always RK4)
    timestep: float = 1e-3  # s
    ctrl_limit: tuple[float, ...] | None = None  # N·m per joint, optional torque saturation


@dataclass(frozen=True)
class RunConfig:
    """Duration, control period, seed and initial state."""

    duration: float = 20.0  # s
    control_period: float = 1e-3  # s, a whole multiple of plant.timestep
    seed: int = 0  # seeds every random choice of the run
    x0: tuple[float, ...] | None = None  # (4n,) initial (q, q̇, θ, θ̇); None: zeros
    measurement_delay: int = 0  # control periods between a measurement and the u computed from it
    #: s of wall-clock time the controller's call may take at one step (None: no limit); a
    #: slower call ends the run as controller_timeout. The calls are then timed one by one on
    #: the numpy path, and the outcome depends on the machine, not only on the seed.
    controller_budget: float | None = None


@dataclass(frozen=True)
class MetricsConfig:
    """How a run is scored."""

    settle: float | None = None  # s, start of the "after settling" window; None: 25 % of duration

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


#: What `fjmj run` can write besides summary.json (always written).
OUTPUTS = ("mcap", "rrd", "figures")


@dataclass(frozen=True)
class RecordConfig:
    """What a run writes, and at which rates."""

    outputs: tuple[str, ...] = OUTPUTS  # subset of OUTPUTS
    display_rate: float = 100.0  # Hz, JSON channels of the MCAP (<= the control rate)
    view_rate: float = 50.0  # Hz, 3D arm (MCAP transforms, Rerun transforms)


@dataclass(frozen=True, eq=False)
class Scenario:
    """A loaded scenario."""

    name: str  # file stem
    source: str  # path it was read from
    text: str  # the TOML text as read
    params: RobotParams
    plant: PlantConfig
    reference: Any  # a references.REFERENCES instance
    disturbances: tuple  # of disturbances.SIGNALS instances (joint space)
    tip_forces: tuple  # of disturbances.CARTESIAN instances (forces at link tips)
    constraints: Any  # a constraints.CONSTRAINTS instance
    controller_kind: str  # the registered name, or package.module:factory for a plug-in
    controller_spec: ControllerSpec  # the law's gains dataclass and factory
    gains: Any  # an instance of controller_spec.gains (None if it has none)
    run: RunConfig
    sensors: sensors.SensorModel
    record: RecordConfig
    model_error: ModelError = dataclasses.field(default_factory=ModelError)  # the controller's
    metrics: MetricsConfig = dataclasses.field(default_factory=MetricsConfig)
    overrides: tuple[str, ...] = ()  # the --set assignments applied on top of `text`
    controller_table: dict | None = None  # a [controller] table that replaced the file's
    episodes: EpisodesConfig = dataclasses.field(default_factory=EpisodesConfig)

    def x0(self) -> np.ndarray:
        """(4n,) initial state."""
        n = self.params.n
        return np.zeros(4 * n) if self.run.x0 is None else np.array(self.run.x0)

    def disturbance(self) -> dist.Sum:
        """The sum of the joint-space disturbances."""
        return dist.Sum(self.disturbances, self.params.n)

    def check_plant(self, kind: str | None = None) -> None:
        """Refuse running this scenario on the plant `kind` (the command line's --plant) when
        the file's plant settings do not suit it, before anything is written.

        Raises:
            ScenarioError: e.g. the analytic plant for a scenario with integrator = "Euler".
        """
        if kind is not None:
            _check_plant(self.plant, kind, _shown(self.source), f" of --plant {kind}")
            if kind == "mujoco" and self.plant.kind != "mujoco":
                _check_mujoco(self, _shown(self.source))

    def build_plant(self, *, kind: str | None = None):
        """The plant (MuJoCo or analytic, `kind` overriding the file).

        Raises:
            ScenarioError: `kind` cannot run this scenario's plant settings (`check_plant`).
            PlantError: the analytic plant for a robot with rotor friction.
        """
        from fjmj.plant import make_plant

        self.check_plant(kind)
        limit = None if self.plant.ctrl_limit is None else np.array(self.plant.ctrl_limit)
        kind = kind or self.plant.kind
        on_mujoco = kind == "mujoco"
        return make_plant(kind, self.params, timestep=self.plant.timestep,
                          integrator=self.plant.integrator, ctrl_limit=limit,
                          xml=self.mjcf_xml() if on_mujoco else None,
                          model=self._take_checked_model() if on_mujoco else None)

    def _take_checked_model(self):
        """The MjModel that `_check_mujoco` compiled from `mjcf_xml`, handed out once (the
        first plant owns it; a later plant compiles its own), or None."""
        return self.__dict__.pop("_checked_model", None)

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
        return plugins.build(self.controller_spec, believed, dyn.ChainModel.from_params(believed),
                             self.gains, f"controller {self.controller_kind!r}")

    def mjcf_xml(self) -> str:
        """The MJCF of this scenario's robot and plant settings (generated once: a recorded
        run needs it twice)."""
        return self._mjcf_xml

    @functools.cached_property
    def _mjcf_xml(self) -> str:
        limit = None if self.plant.ctrl_limit is None else np.array(self.plant.ctrl_limit)
        return mjcf.to_xml_string(self.params, timestep=self.plant.timestep,
                                  integrator=self.plant.integrator, ctrl_limit=limit)


def _error(file: str, key: str, text: str, *, sep: str = ": ") -> ScenarioError:
    """'FILE: KEY: TEXT' (`sep` between key and text) on one line of at most MAX_MESSAGE
    characters: the key path is shortened (a key may be long, or hold a newline), then the
    text."""
    head = f"{file}: {one_line(key or '<root>', 80)}{sep}"
    return ScenarioError(head + one_line(text, max(40, MAX_MESSAGE - len(head))))


class _Table:
    """A TOML table being consumed key by key; unknown leftovers are errors."""

    def __init__(self, data: Any, path: str, file: str) -> None:
        if not isinstance(data, dict):
            raise _error(file, path, "expected a table")
        self.data, self.path, self.file, self.used = data, path, file, set()

    def key(self, key: str) -> str:
        key = key or '""'  # TOML's spelling of the empty key
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, expected: str) -> ScenarioError:
        return _error(self.file, self.key(key), f"expected {expected}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def table(self, key: str, *, required: bool = False) -> _Table:
        if key not in self.data and required:
            raise self.error(key, "a table (section missing)")
        return _Table(self.raw(key, {}), self.key(key), self.file)

    def string(self, key: str, default: str | None = None, *, choices=None) -> str:
        value = self.raw(key, default)
        if value is None:
            raise self.error(key, "a string (missing)")
        if not isinstance(value, str):
            raise self.error(key, f"a string, got {type(value).__name__} {brief(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"one of {', '.join(map(repr, choices))}, got {brief(value)}")
        return value

    def number(self, key: str, default: float | None = None, *, low: float | None = None,
               low_open: bool = False, high: float | None = None) -> float:
        value = self.raw(key, default)
        if value is None:
            raise self.error(key, "a number (missing)")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"a number, got {type(value).__name__} {brief(value)}")
        try:
            value = float(value)
        except OverflowError:  # an integer beyond float64 (TOML's parser keeps every digit)
            raise self.error(key, f"a finite number, got {brief(value)}") from None
        _check_range(self, key, value, low, low_open, high)
        return value

    def integer(self, key: str, default: int, *, low: int | None = None) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"an integer, got {type(value).__name__} {brief(value)}")
        if low is not None and value < low:
            raise self.error(key, f"an integer >= {low}, got {brief(value)}")
        if not -2**63 <= value < 2**63:  # TOML integers are 64-bit; tomllib keeps any size
            raise self.error(key, f"a 64-bit integer (at most 2^63 - 1), got {brief(value)}")
        return value

    def numbers(self, key: str, default: Any = None, *, length: int | None = None) -> Any:
        """A number or a (nested) list of numbers, as float or ndarray."""
        value = self.raw(key, default)
        if value is None:
            return None
        arr = _numeric(value)
        if arr is None:
            raise self.error(key, f"a number or a list of numbers, got {brief(value)}")
        if not np.all(np.isfinite(arr)):
            raise self.error(key, "finite numbers")
        if length is not None and (arr.ndim != 1 or arr.shape[0] != length):
            raise self.error(key, f"a list of {length} numbers, got {brief(value)}")
        return arr

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], "no such key here (unknown key)")


def _check_range(table: _Table, key: str, value: float, low, low_open, high) -> None:
    if not math.isfinite(value):
        raise table.error(key, f"a finite number, got {value}")
    if low is not None and (value <= low if low_open else value < low):
        raise table.error(key, f"a number {'>' if low_open else '>='} {low:g}, got {value:g}")
    if high is not None and value > high:
        raise table.error(key, f"a number <= {high:g}, got {value:g}")


def _numeric(value: Any) -> np.ndarray | None:
    def ok(v: Any) -> bool:
        if isinstance(v, list):
            return all(ok(e) for e in v)
        return isinstance(v, int | float) and not isinstance(v, bool)

    if not ok(value):
        return None
    try:
        return np.array(value, dtype=np.float64)
    except (ValueError, OverflowError):  # ragged, or an integer beyond float64
        return None


def _variant(table: _Table, registry: dict, n: int, *, extra: dict | None = None) -> Any:
    """Build registry[kind](n=n, **keys) with every key checked against the dataclass fields."""
    kind = table.string("kind", choices=sorted(registry))
    return _fields(table, registry[kind], n, f"kind {kind!r}", extra=extra)


def _fields(table: _Table, cls: type, n: int, what: str, *, extra: dict | None = None) -> Any:
    """cls(n=n, **keys) from a table, each key parsed by its field's type.

    A field's TOML key is its name or ``metadata["toml"]``; ``metadata`` may also give ``low``
    (with ``low_open``) and ``high`` for a float. A field of type `observers.ObserverParams`
    is parsed from the sub-table of the same name.
    """
    fields = {f.metadata.get("toml", f.name): f for f in dataclasses.fields(cls)
              if f.init and f.name != "n"}
    takes_n = any(f.name == "n" for f in dataclasses.fields(cls))
    kwargs: dict[str, Any] = dict(extra or {})
    for key in list(table.data):
        if key == "kind":
            continue
        if key not in fields:
            raise table.error(key, f"one of the keys of {what}: {', '.join(sorted(fields))}"
                              " (unknown key)")
        f = fields[key]
        ftype = str(f.type)
        meta = f.metadata
        if ftype == "int":
            kwargs[f.name] = table.integer(key, 0)
        elif ftype == "float":
            kwargs[f.name] = table.number(key, low=meta.get("low"),
                                          low_open=meta.get("low_open", False),
                                          high=meta.get("high"))
        elif ftype == "str":
            kwargs[f.name] = table.string(key, choices=meta.get("choices"))
        elif ftype.endswith("ObserverParams"):
            kwargs[f.name] = _observer(table.table(key), f.default_factory())
        else:
            kwargs[f.name] = table.numbers(key)
    table.finish()
    try:
        return cls(n=n, **kwargs) if takes_n else cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise _error(table.file, table.path, str(exc)) from None


def _observer(table: _Table, default: observers.ObserverParams) -> observers.ObserverParams:
    """[controller.observer]: kind and gain (1 for the paper's observer)."""
    kind = table.string("kind", default.kind, choices=observers.OBSERVER_KINDS)
    gain = table.number("gain", default.gain if kind == default.kind else 1.0, low=0.0,
                        low_open=True)
    table.finish()
    if kind == "paper" and gain != 1.0:
        raise table.error("gain", "1 for the paper's observer (eq. (5) has l g2 = I)")
    return observers.ObserverParams(kind=kind, gain=gain)


#: The per-joint parameters a preset lets a scenario (or --set, or a sweep) override.
PRESET_OVERRIDES = ("mass", "length", "stiffness", "rotor_inertia", "rotor_damping",
                    "link_damping", "rotor_mass")


def _robot(table: _Table) -> RobotParams:
    """[robot]: a preset (its own defaults for the keys not given, any of PRESET_OVERRIDES and
    gravity overridable) or preset = "custom"; either may add the per-joint non-idealities
    rotor_frictionloss and stiffness_cubic."""
    preset = table.string("preset", "paper_2link", choices=[*sorted(PRESETS), "custom"])
    custom = preset == "custom"
    # A preset keeps its own default for a key the file leaves out ("custom": the loader's).
    shape = {key: table.string(key, default, choices=choices)
             for key, default, choices in (("mass_distribution", "point", MASS_DISTRIBUTIONS),
                                           ("zero_angle", "down", ZERO_ANGLES),
                                           ("rotor_placement", "reduced", ROTOR_PLACEMENTS))
             if custom or table.has(key)}
    nonideal = {key: table.numbers(key) for key in ("rotor_frictionloss", "stiffness_cubic")
                if table.has(key)}
    if not custom:
        # A preset's per-joint parameters may be overridden one by one (e.g. a sweep over K).
        changed = {key: table.numbers(key) for key in PRESET_OVERRIDES if table.has(key)}
        if table.has("gravity"):
            changed["gravity"] = table.number("gravity", low=0.0)
        table.finish()
        try:
            params = PRESETS[preset](**shape)
            changed.update(nonideal)
            changed = {k: v if k == "gravity" or np.ndim(v) else np.full(params.n, float(v))
                       for k, v in changed.items()}  # a number sets every joint
            return params.replace(**changed) if changed else params
        except ValueError as exc:
            raise _error(table.file, "robot", str(exc), sep=".") from None
    kw: dict[str, Any] = dict(nonideal)
    for key in ("mass", "length", "stiffness", "rotor_inertia", "rotor_damping"):
        if not table.has(key):
            raise table.error(key, "a list of per-joint numbers (required for preset 'custom')")
        kw[key] = table.numbers(key)
    for key in ("com", "inertia", "link_damping", "rotor_mass"):
        if table.has(key):
            kw[key] = table.numbers(key)
    kw["gravity"] = table.number("gravity", 9.8, low=0.0)
    table.finish()
    try:
        return RobotParams(**shape, **kw)
    except ValueError as exc:
        raise _error(table.file, "robot", str(exc), sep=".") from None


def _controller(table: _Table, n: int,
                plugin: tuple[str, ControllerSpec] | None) -> tuple[str, ControllerSpec, Any]:
    """[controller]: a registered kind (or the command line's plug-in) and its gains."""
    if plugin is not None:
        kind, spec = plugin
        table.raw("kind")
    else:
        kind = table.string("kind", "paper")
        spec = plugins.lookup(kind)
        if spec is None:  # a built-in kind never reads the installed entry points
            known = plugins.known_kinds()
            raise table.error("kind", f"one of {', '.join(map(repr, known))}, got {brief(kind)}")
    if spec.gains is None:
        table.finish()
        return kind, spec, None
    return kind, spec, _fields(table, spec.gains, n, f"controller {kind!r}")


def parse_scenario(data: dict, *, file: str = "<scenario>", text: str = "",
                   plugin: tuple[str, ControllerSpec] | None = None,
                   overrides: tuple[str, ...] = (), source: str | None = None) -> Scenario:
    """Scenario from an already-parsed TOML document.

    Args:
        data: the document (as `tomllib` returns it, overrides applied).
        file: names the file in errors (and is the scenario's source unless `source` is given).
        text: the TOML text as read.
        plugin: a command-line controller (its path and spec).
        overrides: the --set assignments applied to `data`.
        source: the path the scenario was read from (default `file`).

    Raises:
        ScenarioError: any bad key or value, as one line naming `file` and the key.
    """
    source = file if source is None else source
    file = _shown(file)
    _check_depth(data, file)
    root = _Table(data, "", file)
    params = _robot(root.table("robot"))
    n = params.n
    _check_mass_matrix(params, file)

    pt = root.table("plant")
    plant = PlantConfig(
        kind=pt.string("kind", "mujoco", choices=PLANTS),
        integrator=pt.string("integrator", "RK4", choices=mjcf.INTEGRATORS),
        timestep=pt.number("timestep", 1e-3, low=0.0, low_open=True, high=MAX_TIMESTEP),
        ctrl_limit=None,
    )
    limit = pt.numbers("ctrl_limit", length=n)
    if limit is not None:
        if np.any(limit <= 0):
            raise pt.error("ctrl_limit", f"{n} numbers > 0 (N·m)")
        plant = dataclasses.replace(plant, ctrl_limit=tuple(limit.tolist()))
    if plant.timestep < MIN_TIMESTEP:
        raise pt.error("timestep", f"a step of at least {MIN_TIMESTEP:g} s, got "
                       f"{plant.timestep:g}")
    pt.finish()
    _check_plant(plant, plant.kind, file, "")
    omega_max = _stiffest_frequency(params, file)
    if not plant.timestep * omega_max < STABILITY_LIMIT:
        raise root.error("plant.timestep", f"a step below 2/ω_max = {2 / omega_max:.4g} s "
                         f"(stiffest spring mode {omega_max:.4g} rad/s), got {plant.timestep:g}")

    reference = _variant(root.table("reference", required=True), references.REFERENCES, n)
    dist_list = root.raw("disturbance", [])
    if not isinstance(dist_list, list):
        raise root.error("disturbance", "an array of tables ([[disturbance]])")
    seed = _peek_seed(root)
    joint_parts, tip_parts = [], []
    for i, item in enumerate(dist_list):
        table = _Table(item, f"disturbance[{i}]", file)
        kind = item.get("kind") if isinstance(item, dict) else None
        kind = kind if isinstance(kind, str) else None
        if kind in dist.CARTESIAN:
            tip_parts.append(_variant(table, dist.CARTESIAN, n))
        else:  # the merged registry only makes an unknown kind's error list every kind
            extra = {"seed": seed} if kind == "noise" and "seed" not in item else None
            joint_parts.append(_variant(table, {**dist.SIGNALS, **dist.CARTESIAN}, n,
                                        extra=extra))
    constraints = _variant(root.table("constraints", required=True), cons.CONSTRAINTS, n)
    controller_kind, spec, gains = _controller(root.table("controller"), n, plugin)
    model_error = _fields(root.table("model_error"), ModelError, n, "[model_error]")

    rt = root.table("run")
    run = RunConfig(
        duration=rt.number("duration", 20.0, low=0.0, low_open=True),
        control_period=rt.number("control_period", plant.timestep, low=0.0, low_open=True),
        seed=rt.integer("seed", 0, low=0),
        x0=None,
        measurement_delay=rt.integer("measurement_delay", 0, low=0),
        controller_budget=(rt.number("controller_budget", low=0.0, low_open=True, high=3600.0)
                           if rt.raw("controller_budget") is not None else None),
    )
    x0 = rt.numbers("x0", length=4 * n)
    if x0 is not None:
        run = dataclasses.replace(run, x0=tuple(x0.tolist()))
    rt.finish()
    if not _whole(run.control_period / plant.timestep):
        raise root.error("run.control_period", f"a whole multiple of plant.timestep = "
                         f"{plant.timestep:g} s, got {run.control_period:g}")
    _check_duration(run, n, root)
    sensor_model = _sensors(root.table("sensors"), n, run.seed)
    record = _record(root.table("record"), 1.0 / run.control_period)
    mt = root.table("metrics")
    settle = mt.raw("settle")
    if settle is not None:
        settle = mt.number("settle", low=0.0)
    mt.finish()
    episodes = _episodes(root.table("episodes"))
    root.finish()
    scen = Scenario(name=Path(source).stem, source=source, text=text, params=params,
                    plant=plant, reference=reference, disturbances=tuple(joint_parts),
                    tip_forces=tuple(tip_parts), constraints=constraints,
                    controller_kind=controller_kind, controller_spec=spec, gains=gains,
                    run=run, sensors=sensor_model, record=record, model_error=model_error,
                    metrics=MetricsConfig(settle=settle), overrides=tuple(overrides),
                    episodes=episodes)
    if plant.kind == "mujoco":
        _check_mujoco(scen, file)
    return scen


#: Most episodes a scenario may ask for (each is a run per entry).
MAX_EPISODES = 10_000


def _episodes(table: _Table) -> EpisodesConfig:
    """``[episodes]``: ``count`` and a ``sample`` table of key path -> distribution."""
    from fjmj.distributions import parse_distribution

    count = table.integer("count", EpisodesConfig.count, low=1)
    if count > MAX_EPISODES:
        raise table.error("count", f"an integer <= {MAX_EPISODES}, got {count}")
    sample = table.table("sample")
    pairs = []
    for key in sample.data:
        text = sample.string(key)
        if not _KEY_PATH.match(key) or key.split(".")[0] == "episodes":
            raise sample.error(key, "a scenario key path like reference.amplitude (the key "
                                    "of the value that varies)")
        parse_distribution(text, f"{table.file}: {sample.key(key)}", error=ScenarioError)
        pairs.append((key, text))
    sample.finish()
    table.finish()
    keys = [key for key, _ in pairs]
    for key in keys:
        outer = next((k for k in keys if key.startswith(k + ".")), None)
        if outer is not None:
            raise sample.error(key, f"a key outside {outer}, which varies too (one would hide "
                                    "the other)")
    return EpisodesConfig(count=count, samples=tuple(pairs))


_KEY_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)+$")


def _check_depth(data: dict, file: str) -> None:
    """Refuse a document nested deeper than MAX_DEPTH (what the loader recurses into must fit
    Python's stack; an override can nest as deep as its key path)."""
    stack = [(data, 0)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(f"{file}: not valid here: tables or arrays nested deeper than "
                                f"{MAX_DEPTH} levels")
        children = node.values() if isinstance(node, dict) else node
        stack.extend((child, depth + 1) for child in children if isinstance(child, dict | list))


#: Largest condition number of the link inertia matrix M(q = 0) accepted. Solving
#: M q̈ = τ loses about log10(cond) of float64's 16 digits (relative error ≈ cond · 2.2e-16),
#: so at 1e12 the accelerations keep about 4 correct digits; beyond it they are noise.
MAX_MASS_CONDITION = 1e12


def _check_mass_matrix(params: RobotParams, file: str) -> None:
    """Refuse links so heavy, light or short (against each other) that M(q = 0) overflows or
    is singular to working precision: the plant and the laws could not solve for q̈."""
    with np.errstate(all="ignore"):
        about = params.mass * params.com**2 + params.inertia  # each link about its joint
        M = dyn.mass_matrix(params, np.zeros(params.n))
        eig = np.linalg.eigvalsh(M) if np.all(np.isfinite(M)) else np.array([0.0, math.inf])
        cond = eig[-1] / eig[0] if eig[0] > 0 and np.isfinite(eig[-1]) else math.inf
    if not cond <= MAX_MASS_CONDITION:
        i = int(np.argmin(about)) if np.all(np.isfinite(about)) else int(np.argmax(about))
        raise ScenarioError(
            f"{file}: robot.mass, robot.length: expected links whose inertia matrix M(q = 0) "
            f"is invertible to working precision (condition number <= {MAX_MASS_CONDITION:g}),"
            f" got {cond:.3g}; link {i + 1} has m c² + I = {about[i]:.3g} kg·m²")


def _check_mujoco(scen: Scenario, file: str) -> None:
    """Compile the scenario's MJCF (kept for its run) and refuse an arm MuJoCo will not build,
    e.g. a body whose mass or inertia is below mjMINVAL (1e-15)."""
    import logging

    import mujoco

    warned: list[str] = []

    def collect(record: logging.LogRecord) -> bool:  # MuJoCo's warnings, via dm_control
        warned.append(record.getMessage())
        return False  # not printed: they become the error below

    log = logging.getLogger("absl")
    log.addFilter(collect)
    try:
        model = mujoco.MjModel.from_xml_string(scen.mjcf_xml())
    except ValueError as exc:
        lines = str(exc).removeprefix("Error: ").splitlines() or ["(no message)"]
        element = next((line.split("'")[1] for line in lines[1:]
                        if line.startswith("Element name '") and line.count("'") >= 2), "")
        keys = {"link": "robot.mass, robot.length, robot.com, robot.inertia",
                "rotor": "robot.rotor_inertia, robot.rotor_mass"}.get(element.split("_")[0],
                                                                       "robot")
        where = f" at body {element}" if element else ""
        raise ScenarioError(f"{file}: {keys}: expected an arm that MuJoCo can build, got "
                            f"{one_line(lines[0], 120)}{where}") from None
    finally:
        log.removeFilter(collect)
    if warned:
        raise ScenarioError(f"{file}: robot: expected an arm that MuJoCo builds without a "
                            f"warning, got {one_line(warned[0], 160)}")
    # The run's plant takes this model instead of compiling the same text again.
    object.__setattr__(scen, "_checked_model", model)


def _stiffest_frequency(params: RobotParams, file: str) -> float:
    """rad/s, `dyn.stiffest_frequency` at q = 0, or an error naming the keys when K against
    the inertias is out of float64's range (ω² = K/J overflows)."""
    with np.errstate(all="ignore"):
        try:
            omega = dyn.stiffest_frequency(params, np.zeros(params.n))
        except np.linalg.LinAlgError:
            omega = math.inf
    if not math.isfinite(omega):
        with np.errstate(over="ignore"):
            ratio = params.stiffness / params.rotor_inertia
        raise ScenarioError(f"{file}: robot.stiffness, robot.rotor_inertia: expected a spring "
                            f"mode ω² ≈ K/J within float64's range, got K/J up to "
                            f"{ratio.max():.3g} 1/s²")
    return omega


def _check_plant(plant: PlantConfig, kind: str, file: str, how: str) -> None:
    """Refuse a plant `kind` that cannot run `plant`'s settings (`how`: where kind was set)."""
    if kind == "analytic" and plant.integrator != "RK4":
        raise ScenarioError(f"{file}: plant.integrator: expected 'RK4' for the analytic "
                            f"plant{how}, got {plant.integrator!r} (it integrates eq. (2) "
                            "with RK4 only)")


#: Most memory the runner may preallocate for one run's samples, in bytes: it keeps every
#: control step of every recorded quantity (`runner.allocate`) until the run ends.
MAX_RUN_BYTES = 4 * 2**30


def run_bytes_per_step(n: int) -> int:
    """Bytes the runner preallocates per control step for an n-link arm (before the
    controller's diagnostics): every array of `runner.allocate`, 8 bytes a number."""
    from fjmj.runner import allocate

    return 8 * sum(int(np.prod(a.shape[1:])) for a in allocate(0, n, {}).values())


def _check_duration(run: RunConfig, n: int, root: _Table) -> None:
    """Refuse a run with no control step, or with more steps than MAX_RUN_BYTES holds."""
    if run.duration < run.control_period * (1 - 1e-9):
        raise root.error("run.duration", f"at least one control period "
                         f"({run.control_period:g} s), got {run.duration:g}")
    per_step = run_bytes_per_step(n)
    max_steps = MAX_RUN_BYTES // per_step
    ratio = run.duration / run.control_period  # the runner runs round(ratio) steps
    if not ratio <= max_steps + 1 or round(ratio) > max_steps:
        raise root.error("run.duration", f"at most {max_steps * run.control_period:.10g} s "
                         f"({max_steps} control steps: the runner keeps every step in memory, "
                         f"{per_step} B each for {n} links, {MAX_RUN_BYTES >> 30} GiB in all), "
                         f"got {run.duration:.10g}")


def _whole(ratio: float) -> bool:
    """True when `ratio` is a whole number >= 1 (to 1e-9 relative: rates and periods are
    decimal floats, so 0.003 / 0.001 is 2.9999999999999996)."""
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * ratio


def _peek_seed(root: _Table) -> int:
    """run.seed before the run section is parsed (disturbances take it as their default)."""
    run = root.data.get("run", {})
    seed = run.get("seed", 0) if isinstance(run, dict) else 0
    return seed if isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0 else 0


def _sensors(table: _Table, n: int, seed: int) -> sensors.SensorModel:
    """[sensors]: <quantity>_noise (std) and <quantity>_resolution (step) per state block."""
    noise = np.zeros((4, n))
    resolution = np.zeros((4, n))
    for j, (name, unit) in enumerate(zip(sensors.QUANTITIES, sensors.UNITS, strict=True)):
        for key, out in ((f"{name}_noise", noise), (f"{name}_resolution", resolution)):
            value = table.numbers(key)
            if value is None:
                continue
            if value.ndim > 1 or (value.ndim == 1 and value.shape[0] != n):
                raise table.error(key, f"a number or a list of {n} numbers ({unit})")
            if np.any(value < 0):
                raise table.error(key, f"numbers >= 0 ({unit}), got {brief(value.tolist())}")
            out[j] = value
    table.finish()
    return sensors.SensorModel(n=n, noise=noise, resolution=resolution, seed=seed)


#: Most control steps between two recorded samples (a longer stride is longer than any run).
MAX_STRIDE = 2**31


def _record(table: _Table, control_rate: float) -> RecordConfig:
    """[record]: outputs, display_rate and view_rate (each must divide the control rate)."""
    outputs = table.raw("outputs", list(OUTPUTS))
    if not isinstance(outputs, list) or not all(isinstance(o, str) for o in outputs):
        raise table.error("outputs", f"a list of strings from {', '.join(map(repr, OUTPUTS))}")
    for item in outputs:
        if item not in OUTPUTS:
            raise table.error("outputs", f"names from {', '.join(map(repr, OUTPUTS))}, "
                              f"got {brief(item)}")
    rates = {}
    for key, default in (("display_rate", 100.0), ("view_rate", 50.0)):
        given = table.has(key)
        rate = table.number(key, min(default, control_rate), low=0.0, low_open=True)
        if rate > control_rate * (1 + 1e-12) or not _whole(control_rate / rate):
            k = math.ceil(control_rate / min(rate, control_rate) - 1e-9)
            expected = (f"a rate that divides the control rate {control_rate:g} Hz (control "
                        f"rate / k for a whole k >= 1, e.g. {control_rate / k:g} for k = {k})")
            if given:
                raise table.error(key, f"{expected}, got {rate:g}")
            raise table.error(key, f"{expected}; its default {rate:g} Hz does not divide it, "
                              "so set it")
        if control_rate / rate > MAX_STRIDE:
            raise table.error(key, f"a rate of at least {control_rate / MAX_STRIDE:.3g} Hz (one "
                              f"sample per 2^31 control steps), got {rate:g}")
        rates[key] = rate
    table.finish()
    return RecordConfig(outputs=tuple(dict.fromkeys(outputs)), **rates)


def apply_override(data: dict, assignment: str, *, file: str) -> None:
    """Apply one ``path.to.key=value`` override in place; the value is parsed as one TOML
    value (text that is not exactly one TOML value is taken as a string)."""
    if "=" not in assignment:
        raise ScenarioError(f"{file}: --set {brief(assignment)}: expected path.to.key=value")
    path, _, text = assignment.partition("=")
    keys = path.strip().split(".")
    shown = one_line(path.strip(), 80)
    try:
        doc = tomllib.loads(f"v = {text.strip()}")
        value = doc["v"] if len(doc) == 1 else text.strip()
    except (tomllib.TOMLDecodeError, RecursionError):
        value = text.strip()
    node = data
    for i, key in enumerate(keys[:-1]):
        if key.isascii() and key.isdigit() and isinstance(node, list):
            if int(key) >= len(node):
                raise ScenarioError(f"{file}: --set {shown}: index {key} out of range "
                                    f"(the list has {len(node)} items)")
            node = node[int(key)]
            continue
        if not isinstance(node, dict):
            raise ScenarioError(f"{file}: --set {shown}: {one_line('.'.join(keys[:i]), 80)} "
                                "is not a table")
        node = node.setdefault(key, {})
    if not isinstance(node, dict):
        raise ScenarioError(f"{file}: --set {shown}: {one_line('.'.join(keys[:-1]), 80)} is "
                            "not a table")
    node[keys[-1]] = value


#: Largest scenario file read, in bytes: a scenario is a few kB of text written by a person;
#: this only stops a wrong path (a disk image, /dev/zero) from being read into memory.
MAX_FILE_BYTES = 16 * 2**20

#: Deepest nesting of tables and arrays accepted (a scenario needs 4: controller.observer.kind,
#: or the rows of controller.k); deeper documents would overflow Python's stack in the parser.
MAX_DEPTH = 32


def read_text(path: str | Path) -> str:
    """The UTF-8 text of a scenario file (newlines made \\n, as Python's text mode does).

    Raises:
        ScenarioError: the file cannot be read, is larger than MAX_FILE_BYTES or is not UTF-8.
    """
    file = _shown(str(path))
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{file}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(f"{file}: not a scenario file: larger than {MAX_FILE_BYTES >> 20} "
                            "MiB")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{file}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                            f"{exc.start}); a scenario is a TOML file") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _shown(file: str) -> str:
    """A file name as errors show it: one line, at most 120 characters."""
    return one_line(file, 120)


def load_scenario(path: str | Path, *, overrides: list[str] | tuple[str, ...] = (),
                  controller: dict | None = None, plugin: str | None = None) -> Scenario:
    """Read, override and validate a scenario file; raises `ScenarioError` (one line).

    Args:
        path: the TOML file, or the name of a shipped scenario (``paper_2link``,
            ``suite/arm3``; `fjmj.data.find`) where no such file exists.
        overrides: ``key=value`` assignments applied after `controller` (see `apply_override`).
        controller: a ``[controller]`` table that replaces the file's (how `fjmj bench` puts
            its controllers on a suite scenario).
        plugin: ``package.module:factory`` of a controller outside fjmj (``--controller``);
            the file's ``[controller]`` table is then dropped (``--set controller.KEY=...``
            still sets the plug-in's gains).

    Raises:
        ScenarioError: any problem with the file, the overrides or a value (see `read_text`,
            `loads`).
        PluginError: `plugin` cannot be imported.
    """
    path = resolve(path)
    return loads(read_text(path), file=str(path), overrides=overrides, controller=controller,
                 plugin=plugin)


def resolve(path: str | Path) -> Path:
    """`path` itself when it exists or names a folder, else the shipped scenario of that name
    (`fjmj.data.find`), else `path` (which `read_text` then refuses).

    Raises:
        ScenarioError: a bare name (no folder in it) that is neither a file nor a shipped
            scenario.
    """
    from fjmj import data

    path = Path(path)
    if path.exists():
        return path
    found = data.find(str(path))
    if found is not None:
        return found
    if len(path.parts) == 1:
        raise ScenarioError(f"{_shown(str(path))}: no such file, and no shipped scenario of "
                            "that name (`fjmj scenarios` lists them)")
    return path


def loads(text: str, *, file: str = "<scenario>", overrides: list[str] | tuple[str, ...] = (),
          controller: dict | None = None, plugin: str | None = None) -> Scenario:
    """`load_scenario` of a scenario's TOML text (`file` names it in errors).

    Raises:
        ScenarioError: text that is not TOML or is nested deeper than MAX_DEPTH, a bad
            override or a bad value.
        PluginError: `plugin` cannot be imported.
    """
    source, file = file, _shown(file)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{file}: not valid TOML: {one_line(str(exc), 200)}") from None
    except RecursionError:
        raise ScenarioError(f"{file}: not valid TOML here: tables or arrays nested deeper "
                            f"than {MAX_DEPTH} levels") from None
    spec = None
    if plugin is not None:  # the file's [controller] is dropped; `controller` sets its gains
        spec = (plugin, plugins.load_path(plugin))
        data["controller"] = dict(controller or {})
    elif controller is not None:
        data["controller"] = dict(controller)
    for assignment in overrides:
        apply_override(data, assignment, file=file)
    scen = parse_scenario(data, file=file, text=text, plugin=spec, overrides=tuple(overrides),
                          source=source)
    if controller is not None and plugin is None:
        checked = scen
        scen = dataclasses.replace(scen, controller_table=dict(controller))
        # Robot and plant are unchanged: keep the MJCF and its checked model.
        for key in ("_mjcf_xml", "_checked_model"):
            if key in checked.__dict__:
                object.__setattr__(scen, key, checked.__dict__[key])
    return scen
