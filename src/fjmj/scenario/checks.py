"""The physics and consistency checks of a scenario: what its keys' types and ranges cannot say
(a timestep against the stiffest spring mode, an arm MuJoCo can build, rates that divide the
control rate, a run that fits in memory). Each refuses with a one-line `ScenarioError`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from fjmj import dynamics
from fjmj.errors import one_line
from fjmj.params import RobotParams
from fjmj.scenario.toml import ScenarioError, Table

#: Largest ω·dt for which each integrator is stable on an undamped oscillator is 2 for Euler;
#: RK4's is 2.83, but we keep the issue's conservative dt < 2/ω_max for every integrator.
STABILITY_LIMIT = 2.0

#: Largest condition number of the link inertia matrix M(q = 0) accepted. Solving
#: M q̈ = τ loses about log10(cond) of float64's 16 digits (relative error ≈ cond · 2.2e-16),
#: so at 1e12 the accelerations keep about 4 correct digits; beyond it they are noise.
MAX_MASS_CONDITION = 1e12

#: Most memory the runner may preallocate for one run's samples, in bytes: it keeps every
#: control step of every recorded quantity (`runner.allocate`) until the run ends.
MAX_RUN_BYTES = 4 * 2**30

#: Most control steps between two recorded samples (a longer stride is longer than any run).
MAX_STRIDE = 2**31


def check_mass_matrix(params: RobotParams, file: str) -> None:
    """Refuse links so heavy, light or short (against each other) that M(q = 0) overflows or
    is singular to working precision: the plant and the laws could not solve for q̈.

    Raises:
        ScenarioError: cond(M(q = 0)) above MAX_MASS_CONDITION, naming the lightest link.
    """
    with np.errstate(all="ignore"):
        about = params.mass * params.com**2 + params.inertia  # each link about its joint
        M = dynamics.mass_matrix(params, np.zeros(params.n))
        eig = np.linalg.eigvalsh(M) if np.all(np.isfinite(M)) else np.array([0.0, math.inf])
        cond = eig[-1] / eig[0] if eig[0] > 0 and np.isfinite(eig[-1]) else math.inf
    if not cond <= MAX_MASS_CONDITION:
        i = int(np.argmin(about)) if np.all(np.isfinite(about)) else int(np.argmax(about))
        raise ScenarioError(
            f"{file}: robot.mass, robot.length: expected links whose inertia matrix M(q = 0) "
            f"is invertible to working precision (condition number <= {MAX_MASS_CONDITION:g}),"
            f" got {cond:.3g}; link {i + 1} has m c² + I = {about[i]:.3g} kg·m²")


def check_timestep_stable(params: RobotParams, timestep: float, root: Table) -> None:
    """Refuse a plant timestep (s) at or above 2/ω_max, ω_max the stiffest spring mode at
    q = 0 (STABILITY_LIMIT).

    Raises:
        ScenarioError: the step is too long, or K against the inertias is out of float64's
            range.
    """
    omega_max = _stiffest_frequency(params, root.file)
    if not timestep * omega_max < STABILITY_LIMIT:
        raise root.error("plant.timestep", f"a step below 2/ω_max = {2 / omega_max:.4g} s "
                         f"(stiffest spring mode {omega_max:.4g} rad/s), got {timestep:g}")


def _stiffest_frequency(params: RobotParams, file: str) -> float:
    """rad/s, `dynamics.stiffest_frequency` at q = 0, or an error naming the keys when K against
    the inertias is out of float64's range (ω² = K/J overflows)."""
    with np.errstate(all="ignore"):
        try:
            omega = dynamics.stiffest_frequency(params, np.zeros(params.n))
        except np.linalg.LinAlgError:
            omega = math.inf
    if not math.isfinite(omega):
        with np.errstate(over="ignore"):
            ratio = params.stiffness / params.rotor_inertia
        raise ScenarioError(f"{file}: robot.stiffness, robot.rotor_inertia: expected a spring "
                            f"mode ω² ≈ K/J within float64's range, got K/J up to "
                            f"{ratio.max():.3g} 1/s²")
    return omega


def check_plant_kind(kind: str, integrator: str, file: str, how: str) -> None:
    """Refuse a plant `kind` that cannot run the scenario's `integrator` (`how`: where kind
    was set, e.g. " of --plant analytic").

    Raises:
        ScenarioError: the analytic plant with an integrator other than RK4.
    """
    if kind == "analytic" and integrator != "RK4":
        raise ScenarioError(f"{file}: plant.integrator: expected 'RK4' for the analytic "
                            f"plant{how}, got {integrator!r} (it integrates eq. (2) "
                            "with RK4 only)")


def checked_model(xml: str, file: str):
    """The MjModel of a scenario's MJCF `xml`, compiled to refuse an arm MuJoCo will not
    build (e.g. a body whose mass or inertia is below mjMINVAL, 1e-15) or builds with a
    warning.

    Raises:
        ScenarioError: MuJoCo's error or first warning, naming the keys of the body.
    """
    import logging

    import mujoco

    warned: list[str] = []

    def collect(record: logging.LogRecord) -> bool:  # MuJoCo's warnings, via dm_control
        warned.append(record.getMessage())
        return False  # not printed: they become the error below

    log = logging.getLogger("absl")
    log.addFilter(collect)
    try:
        model = mujoco.MjModel.from_xml_string(xml)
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
    return model


def _whole(ratio: float) -> bool:
    """True when `ratio` is a whole number >= 1 (to 1e-9 relative: rates and periods are
    decimal floats, so 0.003 / 0.001 is 2.9999999999999996)."""
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * ratio


def check_control_period(period: float, timestep: float, root: Table) -> None:
    """Refuse a control period (s) that is not a whole multiple of the plant timestep (s).

    Raises:
        ScenarioError: naming run.control_period.
    """
    if not _whole(period / timestep):
        raise root.error("run.control_period", f"a whole multiple of plant.timestep = "
                         f"{timestep:g} s, got {period:g}")


def run_bytes_per_step(n: int) -> int:
    """Bytes the runner preallocates per control step for an n-link arm (before the
    controller's diagnostics): every array of `runner.allocate`, 8 bytes a number."""
    from fjmj.runner import allocate

    return 8 * sum(int(np.prod(a.shape[1:])) for a in allocate(0, n, {}).values())


def check_run_duration(duration: float, period: float, n: int, root: Table) -> None:
    """Refuse a run of `duration` s with no control period (`period`, s) in it, or with more
    steps than MAX_RUN_BYTES holds for n links.

    Raises:
        ScenarioError: naming run.duration.
    """
    if duration < period * (1 - 1e-9):
        raise root.error("run.duration", f"at least one control period "
                         f"({period:g} s), got {duration:g}")
    per_step = run_bytes_per_step(n)
    max_steps = MAX_RUN_BYTES // per_step
    ratio = duration / period  # the runner runs round(ratio) steps
    if not ratio <= max_steps + 1 or round(ratio) > max_steps:
        raise root.error("run.duration", f"at most {max_steps * period:.10g} s "
                         f"({max_steps} control steps: the runner keeps every step in memory, "
                         f"{per_step} B each for {n} links, {MAX_RUN_BYTES >> 30} GiB in all), "
                         f"got {duration:.10g}")


def divides_control_rate(rate: float, context: Mapping[str, Any], given: bool) -> str | None:
    """What a recording rate (Hz) of a ``[record]`` field should be when it does not divide
    ``context["control_rate"]`` (Hz) or samples less than once every MAX_STRIDE control
    steps; None when it is fine. `given`: the file sets the rate (else it is the default)."""
    control_rate = context["control_rate"]
    if rate > control_rate * (1 + 1e-12) or not _whole(control_rate / rate):
        k = math.ceil(control_rate / min(rate, control_rate) - 1e-9)
        expected = (f"a rate that divides the control rate {control_rate:g} Hz (control "
                    f"rate / k for a whole k >= 1, e.g. {control_rate / k:g} for k = {k})")
        if given:
            return f"{expected}, got {rate:g}"
        return f"{expected}; its default {rate:g} Hz does not divide it, so set it"
    if control_rate / rate > MAX_STRIDE:
        return (f"a rate of at least {control_rate / MAX_STRIDE:.3g} Hz (one sample per 2^31 "
                f"control steps), got {rate:g}")
    return None
