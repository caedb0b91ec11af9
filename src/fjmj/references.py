"""Reference trajectories x_d(t) with analytic derivatives up to the 4th; registry by kind.

Every reference has ``derivatives(t) -> (5, n)``: rows are x_d, ẋ_d, ẍ_d, x_d⁽³⁾, x_d⁽⁴⁾ in
rad, rad/s, rad/s², rad/s³, rad/s⁴.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fjmj.params import per_joint, shaped


def _sine_derivatives(amp, w, phase, t) -> np.ndarray:
    """Rows k = 0..4 of d^k/dt^k [amp sin(w t + phase)]."""
    arg = w * t + phase
    s, c = np.sin(arg), np.cos(arg)
    return np.stack([amp * s, amp * w * c, -amp * w**2 * s, -amp * w**3 * c, amp * w**4 * s])


class Reference(Protocol):
    """A reference trajectory x_d(t) for n joints."""

    n: int

    def derivatives(self, t: float) -> np.ndarray:
        """x_d and its first four derivatives at t (s): (5, n), rad, rad/s, ..., rad/s⁴."""
        ...


@dataclass(frozen=True, eq=False, kw_only=True)
class Sine:
    """x_d(t) = offset + amplitude sin(frequency t + phase); the paper's is 0.5 sin t."""

    n: int  # number of joints
    amplitude: np.ndarray | float = 0.5  # (n,) rad
    frequency: np.ndarray | float = 1.0  # (n,) rad/s (angular frequency)
    phase: np.ndarray | float = 0.0  # (n,) rad
    offset: np.ndarray | float = 0.0  # (n,) rad

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency", "phase", "offset"):
            object.__setattr__(self, name, per_joint(getattr(self, name), self.n, name))

    def derivatives(self, t: float) -> np.ndarray:
        return self.grid_derivatives(np.array([t], dtype=np.float64))[0]

    def grid_derivatives(self, t: np.ndarray) -> np.ndarray:
        """`derivatives` at every t of a (T,) grid, (T, 5, n)."""
        out = _sine_derivatives(self.amplitude, self.frequency, self.phase, t[:, None])
        out[0] += self.offset
        return np.ascontiguousarray(np.moveaxis(out, 0, 1))


@dataclass(frozen=True, eq=False, kw_only=True)
class MultiSine:
    """x_d(t) = offset + sum_k amplitudes[k] sin(frequencies[k] t + phases[k])."""

    n: int  # number of joints
    amplitudes: np.ndarray  # (m, n) rad
    frequencies: np.ndarray  # (m, n) rad/s
    phases: np.ndarray | float = 0.0  # (m, n) rad
    offset: np.ndarray | float = 0.0  # (n,) rad

    def __post_init__(self) -> None:
        # m sinusoids: the rows of amplitudes (a number or n values is one sinusoid).
        m = np.shape(self.amplitudes)[0] if np.ndim(self.amplitudes) >= 2 else 1
        for name in ("amplitudes", "frequencies", "phases"):
            object.__setattr__(self, name, shaped(
                getattr(self, name), (m, self.n), name,
                f"a number, {self.n} values or rows of {self.n} values (one row per sinusoid, "
                f"{m} as in amplitudes)"))
        object.__setattr__(self, "offset", per_joint(self.offset, self.n, "offset"))

    def derivatives(self, t: float) -> np.ndarray:
        out = _sine_derivatives(self.amplitudes, self.frequencies, self.phases, t).sum(axis=1)
        out[0] += self.offset
        return out


@dataclass(frozen=True, eq=False, kw_only=True)
class QuinticStep:
    """A smoothed step from `start` to `end` over [t0, t0 + duration] (quintic, C² at the ends)."""

    n: int  # number of joints
    start: np.ndarray | float = 0.0  # (n,) rad
    end: np.ndarray | float = 0.5  # (n,) rad
    t0: float = 1.0  # s
    duration: float = 2.0  # s

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", per_joint(self.start, self.n, "start"))
        object.__setattr__(self, "end", per_joint(self.end, self.n, "end"))
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration: expected a finite value > 0 s, got {self.duration}")

    def derivatives(self, t: float) -> np.ndarray:
        T = self.duration
        tau = min(max((t - self.t0) / T, 0.0), 1.0)
        inside = 0.0 < (t - self.t0) / T < 1.0
        # p(tau) = 10 tau³ - 15 tau⁴ + 6 tau⁵ and its tau-derivatives.
        p = np.array([
            10 * tau**3 - 15 * tau**4 + 6 * tau**5,
            30 * tau**2 - 60 * tau**3 + 30 * tau**4,
            60 * tau - 180 * tau**2 + 120 * tau**3,
            60 - 360 * tau + 360 * tau**2,
            -360 + 720 * tau,
        ])
        if not inside:
            p[1:] = 0.0
        scale = np.array([1.0, 1 / T, 1 / T**2, 1 / T**3, 1 / T**4])[:, None]
        out = scale * p[:, None] * (self.end - self.start)
        out[0] += self.start
        return out


@dataclass(frozen=True, eq=False, kw_only=True)
class ConstantReference:
    """x_d(t) = value."""

    n: int  # number of joints
    value: np.ndarray | float = 0.0  # (n,) rad

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", per_joint(self.value, self.n, "value"))

    def derivatives(self, t: float) -> np.ndarray:
        return self.grid_derivatives(np.array([t], dtype=np.float64))[0]

    def grid_derivatives(self, t: np.ndarray) -> np.ndarray:
        """`derivatives` at every t of a (T,) grid, (T, 5, n)."""
        out = np.zeros((len(t), 5, self.n))
        out[:, 0] = self.value
        return out


REFERENCES = {
    "sine": Sine,
    "multisine": MultiSine,
    "quintic_step": QuinticStep,
    "constant": ConstantReference,
}
