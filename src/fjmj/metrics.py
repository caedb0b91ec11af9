"""Metrics of a run (tracking, margins, observer error, effort) and the paper's four claims."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from fjmj import dynamics as dyn
from fjmj.params import RobotParams
from fjmj.runner import RunResult, Status

SETTLE_TIME = 5.0  # s, the paper scenario's settle time (its [metrics] settle; 25 % of 20 s)
OBSERVER_WINDOW = 5.0  # s, the final window for the observer RMS error
#: Claim 2 holds when max |z1| over t >= SETTLE_TIME is at most this (10 % of the paper's 0.5 rad
#: reference amplitude). The paper gives no number; this is our reading of "track effectively".
TRACKING_THRESHOLD = 0.05  # rad
#: Claim 3 holds when |d - d̂| at the end is at most this (5 % of the paper's d(∞) = 1 N·m).
OBSERVER_THRESHOLD = 0.05  # N·m
#: The states of `Metrics.min_margin`, in order (the columns min_margin_z1 … of the tables).
MARGIN_NAMES = ("z1", "x2", "x3", "x4")
#: The leaderboard's ranking: status first in this order, then a later stop, then RMS |z1|.
STATUS_RANK = (Status.COMPLETED, Status.CONSTRAINT_VIOLATED, Status.DIVERGED,
               Status.CONTROLLER_TIMEOUT, Status.CONTROLLER_ERROR, Status.INTERRUPTED)
RANKING_RULE = ("status first (completed, then constraint_violated, then diverged, then any "
                "other ending: controller_timeout, controller_error, interrupted); among runs "
                "that stopped early, a later stop ranks better; then RMS |z1| after settling "
                "(a missing value ranks last)")


@dataclass(frozen=True)
class Metrics:
    """Summary numbers of one run. None where a window is empty (e.g. a run that stopped
    before the settle time): "n/a" in tables, null in JSON, never NaN.

    Attributes:
        status: how the run ended.
        duration: s, simulated time covered by the samples.
        settle: s, start of the "after settling" window.
        max_abs_z1_after_settle, rms_z1_after_settle: rad, |x1 - x_d| over t >= settle (every
            joint).
        rms_z1_all: rad, over the whole run.
        rms_tip_error, max_tip_error: m, distance of the last link's tip from where x_d would
            put it, over t >= settle.
        min_margin: per state j = 1..4 (z1, x2, x3, x4), the smallest distance to a bound
            (units of the state; negative at a violation).
        first_violation_time: s, when a constraint was first found violated (None if never).
        observer_error_final: N·m, max_i |d_i - d̂_i| at the last sample (None without d̂).
        observer_rms_last: N·m, RMS of d - d̂ over the last OBSERVER_WINDOW s.
        max_abs_u: N·m.
        integral_u2: N²·m²·s, ∫ |u|² dt.
        wall_time: s, wall-clock time of the loop.
        real_time_factor: simulated s per wall s.
    """

    status: str
    duration: float
    settle: float
    max_abs_z1_after_settle: float | None
    rms_z1_after_settle: float | None
    rms_z1_all: float | None
    rms_tip_error: float | None
    max_tip_error: float | None
    min_margin: tuple[float | None, float | None, float | None, float | None]
    first_violation_time: float | None
    observer_error_final: float | None
    observer_rms_last: float | None
    max_abs_u: float | None
    integral_u2: float
    wall_time: float
    real_time_factor: float

    def as_dict(self) -> dict:
        """Plain dict; every number finite or None (strict JSON)."""
        return {k: _json_safe(v) for k, v in asdict(self).items()}


def _json_safe(value):
    if isinstance(value, tuple | list):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def tracking_error(result: RunResult) -> np.ndarray:
    """z1 = x1 - x_d, (T, n) rad."""
    n = result["u"].shape[1]
    return result["x"][:, :n] - result["ref"][:, 0, :]


def observer_error(result: RunResult) -> np.ndarray:
    """e = d - d̂, (T, n) N·m (NaN where the controller has no observer)."""
    if "diag/d_hat" not in result.arrays:
        return np.full_like(result["d"], np.nan)
    return result["d"] - result["diag/d_hat"]


def tip_error(result: RunResult, params: RobotParams) -> np.ndarray:
    """(T,) m, distance between the last tip at q and at q = x_d.

    The tip is `kinematics.joint_positions`' last row, summed link by link in its order
    (x and z; y is 0), and the distance is `np.linalg.norm` of (dx, 0, dz), whose sum of
    squares is dx² + dz² in any order; so the bits are those of the (T, n + 1, 3) version.
    """
    n = params.n
    c = dyn.ChainModel.from_params(params).arrays

    def tip(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cos_phi, sin_phi = dyn.direction_k(c, np.asarray(q, dtype=np.float64))
        x = np.zeros(q.shape[:-1])
        z = np.zeros(q.shape[:-1])
        for i in range(n):
            x = x + c.length[i] * cos_phi[..., i]
            z = z + c.length[i] * sin_phi[..., i]
        return x, z

    x, z = tip(result["x"][:, :n])
    x_d, z_d = tip(result["ref"][:, 0, :])
    dx, dz = x - x_d, z - z_d
    return np.sqrt(dx * dx + dz * dz)


def _finite_rows(a: np.ndarray) -> np.ndarray:
    """The rows of `a` (the elements, when 1-D) that are all finite, C-contiguous. When every
    row is, `a` itself (made C-contiguous): the same values in the same layout as the copy."""
    finite = np.isfinite(a)
    if finite.all():
        return np.ascontiguousarray(a)
    return a[np.all(finite, axis=-1)] if a.ndim > 1 else a[finite]


def _extreme(a: np.ndarray, reduce) -> float | None:
    """`reduce` (np.max or np.min) over the finite elements of `a`, or None.

    With every element finite it reduces `a` as it is (no copy): the extreme of finite
    numbers is one value whichever order they are visited in, except that -0.0 and 0.0
    tie, so a zero result is recomputed over the compacted copy, as when some are not.
    """
    if a.size and np.isfinite(a).all():
        value = reduce(a)
        if value != 0.0:
            return float(value)
    a = a[np.isfinite(a)]
    return float(reduce(a)) if a.size else None


def _min_margins(margin: np.ndarray) -> tuple[float | None, ...]:
    """`_min` of each state block margin[:, j] (T, 4, n), the finiteness checked once for all
    four."""
    finite = margin.size and np.isfinite(margin).all()
    out = []
    for j in range(4):
        value = margin[:, j].min() if finite else 0.0
        out.append(float(value) if value != 0.0 else _min(margin[:, j]))  # see `_extreme`
    return tuple(out)


def _max(a: np.ndarray) -> float | None:
    return _extreme(a, np.max)


def _min(a: np.ndarray) -> float | None:
    return _extreme(a, np.min)


def _rms(a: np.ndarray) -> float | None:
    a = _finite_rows(a)
    return float(np.sqrt(np.mean(a**2))) if a.size else None


def _window(mask: np.ndarray) -> np.ndarray | slice:
    """A mask over the time axis, as a slice when it is True from its first True sample to
    the end (a window that ends the run, as on the time grid), else the mask itself: either
    selects the same rows (the slice as a view, not a copy)."""
    if mask.size and mask[-1]:
        start = int(np.argmax(mask))  # the first True
        if mask[start:].all():
            return slice(start, None)
    return mask


def compute(result: RunResult, params: RobotParams, *, settle: float,
            observer: bool = True) -> Metrics:
    """Metrics of a run of the robot `params` (the plant's, true parameters).

    Args:
        result: the run.
        params: the plant's robot (for the tip position).
        settle: s, start of the window for the "after settling" metrics.
        observer: False when the controller has no disturbance observer (a recorded d̂ = 0
            is then no estimate, and the observer metrics are missing).

    A run whose states are finite but huge has metrics that overflow to inf (null in JSON),
    without numpy warnings.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _compute(result, params, settle=settle, observer=observer)


def _compute(result: RunResult, params: RobotParams, *, settle: float,
             observer: bool) -> Metrics:
    t = result["t"]
    z1 = tracking_error(result)
    late = _window(t >= settle - 1e-9 * max(settle, 1.0))
    e = observer_error(result) if observer else np.full_like(result["d"], np.nan)
    last = _window(t >= (t[-1] - OBSERVER_WINDOW) if t.size else t.astype(bool))
    u = _finite_rows(result["u"])
    margin = result["margin"]
    min_margin = _min_margins(margin)
    final_e = _finite_rows(e)
    tip = tip_error(result, params)[late]
    viol = result.violation
    return Metrics(
        status=str(result.status),
        duration=result.duration,
        settle=float(settle),
        max_abs_z1_after_settle=_max(np.abs(z1[late])),
        rms_z1_after_settle=_rms(z1[late]),
        rms_z1_all=_rms(z1),
        rms_tip_error=_rms(tip),
        max_tip_error=_max(tip),
        min_margin=min_margin,
        first_violation_time=None if viol is None else viol.time,
        observer_error_final=float(np.abs(final_e[-1]).max()) if final_e.size else None,
        observer_rms_last=_rms(e[last]),
        max_abs_u=float(np.abs(u).max()) if u.size else None,
        integral_u2=float(np.sum(u**2) * result.dt),
        wall_time=result.wall_time,
        real_time_factor=result.duration / result.wall_time if result.wall_time > 0 else 0.0,
    )


def of_run(scen, result: RunResult) -> Metrics:
    """Metrics of a run of the scenario `scen`, with its robot and settle time."""
    obs = getattr(scen.gains, "observer", None)
    return compute(result, scen.params, settle=scen.metrics.settle_time(scen.run.duration),
                   observer=obs is None or obs.kind != "none")


def rank_key(metrics: Metrics) -> tuple:
    """Sort key of the leaderboard (smaller ranks better): see `RANKING_RULE`."""
    status = Status(metrics.status)
    stopped_early = status != Status.COMPLETED
    rms = metrics.rms_z1_after_settle
    return (STATUS_RANK.index(status), -metrics.duration if stopped_early else 0.0,
            rms is None, math.inf if rms is None else rms)


#: How `scores` turns the ranking key into one number per episode (quoted by the leaderboard).
SCORE_RULE = (
    "each episode's ranking key as one number (lower is better): a completed episode scores "
    "its RMS |z1| after settling (a missing value scores M/2); an episode that stopped early "
    "scores M·(2r + 1 − t/T), where r = 1 for constraint_violated, 2 for diverged and 3 for "
    "any other ending, t is when it stopped and T the scenario's duration; M is twice the "
    "scenario's largest bound on |z1|, which a completed episode never exceeds. So any failure "
    "scores above any completion, a later stop less than an earlier one with the same "
    "status, the gap between a failure and a completion exceeds every gap between two "
    "completions, and an episode's score does not depend on the other entries")


def z1_bound(constraints, duration: float) -> float:
    """rad, the largest bound on |z1| over [0, duration] (sampled at 201 instants), which
    every completed run's RMS |z1| stays below."""
    top = 0.0
    for t in np.linspace(0.0, duration, 201):
        b = constraints.evaluate(float(t))
        top = max(top, float(np.max(b.lower[0])), float(np.max(b.upper[0])))
    return top


def scores(outcomes: list[tuple[str, float, float | None]], *, duration: float,
           bound: float) -> list[float]:
    """`SCORE_RULE` for episodes of one scenario.

    Args:
        outcomes: (status, duration run s, RMS |z1| after settling or None) per episode.
        duration: s, the scenario's full duration T.
        bound: rad, its largest bound on |z1| (`z1_bound`).
    """
    scale = 2.0 * bound if bound > 0 and math.isfinite(bound) else 1.0
    out = []
    for status, ran, rms in outcomes:
        if status == Status.COMPLETED:
            out.append(scale / 2 if rms is None or not math.isfinite(rms) else rms)
            continue
        rank = STATUS_RANK.index(Status(status)) if status in (Status.CONSTRAINT_VIOLATED,
                                                               Status.DIVERGED) else 3
        lost = 1.0 - min(max(ran / duration, 0.0), 1.0) if duration > 0 else 1.0
        out.append(scale * (2 * rank + lost))
    return out


def fmt(value: float | None, spec: str = ".3g") -> str:
    """A metric for a table: "n/a" when missing."""
    return "n/a" if value is None else format(value, spec)


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims, measured."""

    claim: str  # what the paper says
    measured: str  # the numbers
    held: bool  # whether the run supports it


def claims(result: RunResult, metrics: Metrics, *, duration: float) -> list[Claim]:
    """The paper's four claims about its Section 4 simulation, checked on a run.

    Args:
        result: the run.
        metrics: its metrics.
        duration: s, the requested duration (a run that stopped early fails every claim that
            is about all t).
    """
    complete = result.status == Status.COMPLETED and result.duration >= duration - 1e-9
    settle = metrics.settle
    mm = metrics.min_margin
    viol = result.violation
    c1_measured = (f"min margins z1 {fmt(mm[0])} rad, x2 {fmt(mm[1])} rad/s, "
                   f"x3 {fmt(mm[2])} rad, x4 {fmt(mm[3])} rad/s")
    if viol:
        c1_measured = (f"violated: {viol.state} joint {viol.joint} at t = "
                       f"{viol.time:.3f} s by {viol.amount:.3g}")
    return [
        Claim("1. every state stays inside its constraints for all t", c1_measured,
              complete and viol is None),
        Claim(f"2. the tracking error becomes small (max |z1| for t >= {settle:g} s "
              f"<= {TRACKING_THRESHOLD:g} rad)",
              f"max |z1| = {fmt(metrics.max_abs_z1_after_settle, '.4g')} rad, "
              f"RMS {fmt(metrics.rms_z1_after_settle, '.4g')} rad (t >= {settle:g} s)",
              complete and _at_most(metrics.max_abs_z1_after_settle, TRACKING_THRESHOLD)),
        Claim(f"3. d̂ -> d (final |d - d̂| <= {OBSERVER_THRESHOLD:g} N·m)",
              f"final {fmt(metrics.observer_error_final, '.4g')} N·m, RMS over the last "
              f"{OBSERVER_WINDOW:g} s {fmt(metrics.observer_rms_last, '.4g')} N·m",
              complete and _at_most(metrics.observer_error_final, OBSERVER_THRESHOLD)),
        Claim("4. u stays bounded", f"max |u| = {fmt(metrics.max_abs_u, '.4g')} N·m",
              complete and metrics.max_abs_u is not None),
    ]


def _at_most(value: float | None, threshold: float) -> bool:
    return value is not None and value <= threshold
