"""Metrics of a run (tracking, margins, observer error, effort) and the paper's four claims."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fjmj.runner import RunResult

SETTLE_TIME = 5.0  # s, start of the window for "the tracking error becomes small"
OBSERVER_WINDOW = 5.0  # s, the final window for the observer RMS error
#: Claim 2 holds when max |z1| over t >= SETTLE_TIME is at most this (10 % of the paper's 0.5 rad
#: reference amplitude). The paper gives no number; this is our reading of "track effectively".
TRACKING_THRESHOLD = 0.05  # rad
#: Claim 3 holds when |d - d̂| at the end is at most this (5 % of the paper's d(∞) = 1 N·m).
OBSERVER_THRESHOLD = 0.05  # N·m


@dataclass(frozen=True)
class Metrics:
    """Summary numbers of one run (NaN where the run stopped before a window began)."""

    status: str  # run status
    duration: float  # s, simulated time covered by the samples
    max_abs_z1_after_settle: float  # rad, max |x1 - x_d| over t >= SETTLE_TIME
    rms_z1_after_settle: float  # rad
    rms_z1_all: float  # rad, over the whole run
    min_margin: tuple[float, float, float, float]  # per state j = 1..4, units of the state
    observer_error_final: float  # N·m, max_i |d_i - d̂_i| at the last sample
    observer_rms_last: float  # N·m, RMS of d - d̂ over the last OBSERVER_WINDOW s
    max_abs_u: float  # N·m
    integral_u2: float  # N²·m²·s, ∫ |u|² dt
    wall_time: float  # s
    real_time_factor: float  # simulated s per wall s

    def as_dict(self) -> dict:
        return asdict(self)


def tracking_error(result: RunResult) -> np.ndarray:
    """z1 = x1 - x_d, (T, n) rad."""
    n = result["u"].shape[1]
    return result["x"][:, :n] - result["ref"][:, 0, :]


def observer_error(result: RunResult) -> np.ndarray:
    """e = d - d̂, (T, n) N·m (NaN where the controller has no observer)."""
    if "diag/d_hat" not in result.arrays:
        return np.full_like(result["d"], np.nan)
    return result["d"] - result["diag/d_hat"]


def _nanmax(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else float("nan")


def _rms(a: np.ndarray) -> float:
    a = a[np.all(np.isfinite(a), axis=-1)] if a.ndim > 1 else a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def compute(result: RunResult) -> Metrics:
    """Metrics of a run."""
    t = result["t"]
    z1 = tracking_error(result)
    late = t >= SETTLE_TIME
    e = observer_error(result)
    last = t >= (t[-1] - OBSERVER_WINDOW) if t.size else t.astype(bool)
    u = result["u"]
    finite_u = u[np.all(np.isfinite(u), axis=1)]
    margin = result["margin"]
    min_margin = tuple(
        float(np.nanmin(margin[:, j])) if np.isfinite(margin[:, j]).any() else float("nan")
        for j in range(4)
    )
    final_e = e[np.all(np.isfinite(e), axis=1)]
    return Metrics(
        status=result.status,
        duration=result.duration,
        max_abs_z1_after_settle=_nanmax(np.abs(z1[late])) if late.any() else float("nan"),
        rms_z1_after_settle=_rms(z1[late]) if late.any() else float("nan"),
        rms_z1_all=_rms(z1),
        min_margin=min_margin,
        observer_error_final=float(np.abs(final_e[-1]).max()) if final_e.size else float("nan"),
        observer_rms_last=_rms(e[last]),
        max_abs_u=float(np.abs(finite_u).max()) if finite_u.size else float("nan"),
        integral_u2=float(np.sum(finite_u**2) * result.dt),
        wall_time=result.wall_time,
        real_time_factor=result.duration / result.wall_time if result.wall_time > 0 else 0.0,
    )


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
    complete = result.status == "completed" and result.duration >= duration - 1e-9
    mm = metrics.min_margin
    viol = result.violation
    c1_measured = (f"min margins z1 {mm[0]:.3g} rad, x2 {mm[1]:.3g} rad/s, x3 {mm[2]:.3g} rad, "
                   f"x4 {mm[3]:.3g} rad/s")
    if viol:
        c1_measured = (f"violated: {viol['state']} joint {viol['joint']} at t = "
                       f"{viol['time']:.3f} s by {viol['amount']:.3g}")
    return [
        Claim("1. every state stays inside its constraints for all t", c1_measured,
              complete and viol is None),
        Claim(f"2. the tracking error becomes small (max |z1| for t >= {SETTLE_TIME:g} s "
              f"<= {TRACKING_THRESHOLD:g} rad)",
              f"max |z1| = {metrics.max_abs_z1_after_settle:.4g} rad, "
              f"RMS {metrics.rms_z1_after_settle:.4g} rad (t >= {SETTLE_TIME:g} s)",
              complete and metrics.max_abs_z1_after_settle <= TRACKING_THRESHOLD),
        Claim(f"3. d̂ -> d (final |d - d̂| <= {OBSERVER_THRESHOLD:g} N·m)",
              f"final {metrics.observer_error_final:.4g} N·m, RMS over the last "
              f"{OBSERVER_WINDOW:g} s {metrics.observer_rms_last:.4g} N·m",
              complete and metrics.observer_error_final <= OBSERVER_THRESHOLD),
        Claim("4. u stays bounded", f"max |u| = {metrics.max_abs_u:.4g} N·m",
              complete and np.isfinite(metrics.max_abs_u)),
    ]
