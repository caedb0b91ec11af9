"""Full-state constraint bounds F_j1(t), F_j2(t) (eq. (3), erratum 2) with derivatives; margins.

The constrained quantities are z1 = x1 - x_d (j = 1) and x2, x3, x4 (j = 2, 3, 4):
-F_j1(t) < (quantity)_ji < F_j2(t). Bounds are arrays of shape (4, n): row j-1 is state j.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fjmj.compiled import kernel
from fjmj.params import shaped

STATE_NAMES = ("z1 (link angle error)", "x2 (link velocity)", "x3 (rotor angle)",
               "x4 (rotor velocity)")


def _bounds(value: object, n: int, name: str) -> np.ndarray:
    """`value` as read-only (4, n) bounds: a number, n per-joint values (every state), 4 rows
    of one value, or the full (4, n) table; a ValueError naming `name` otherwise."""
    arr = shaped(value, (4, n), name, f"a number, {n} values, 4 rows of 1 value or 4 rows of "
                 f"{n} values (rows z1, x2, x3, x4)")
    if np.any(arr <= 0):
        raise ValueError(f"{name}: every bound must be finite and > 0")
    return arr


@dataclass(frozen=True, eq=False)
class Bounds:
    """F_j1, F_j2 and their first two time derivatives at one instant, each (4, n)."""

    lower: np.ndarray  # F_j1 (> 0): quantity > -F_j1
    upper: np.ndarray  # F_j2 (> 0): quantity < F_j2
    d_lower: np.ndarray  # Ḟ_j1 per s
    d_upper: np.ndarray  # Ḟ_j2 per s
    dd_lower: np.ndarray  # F̈_j1 per s²
    dd_upper: np.ndarray  # F̈_j2 per s²


class Constraints(Protocol):
    """The constraint bounds F_j1(t), F_j2(t) of every constrained quantity."""

    def evaluate(self, t: float) -> Bounds:
        """The bounds and their first two time derivatives at t (s)."""
        ...


@dataclass(frozen=True, eq=False, kw_only=True)
class ConstantBounds:
    """F_j1 = lower, F_j2 = upper for all t (the paper: all 5)."""

    n: int  # number of joints
    lower: np.ndarray | float = 5.0  # (4, n), units of each state
    upper: np.ndarray | float = 5.0  # (4, n)

    def __post_init__(self) -> None:
        object.__setattr__(self, "lower", _bounds(self.lower, self.n, "lower"))
        object.__setattr__(self, "upper", _bounds(self.upper, self.n, "upper"))

    def evaluate(self, t: float) -> Bounds:
        zero = np.zeros((4, self.n))
        return Bounds(self.lower, self.upper, zero, zero, zero, zero)

    def grid_evaluate(self, t: np.ndarray) -> Bounds:
        """`evaluate` at every t of a (T,) grid: each field (T, 4, n)."""
        shape = (len(t), 4, self.n)
        zero = np.zeros(shape)
        return Bounds(np.broadcast_to(self.lower, shape), np.broadcast_to(self.upper, shape),
                      zero, zero, zero, zero)


@dataclass(frozen=True, eq=False, kw_only=True)
class ExponentialFunnel:
    """F(t) = (F0 - F_inf) exp(-rate t) + F_inf for both sides (a shrinking funnel)."""

    n: int  # number of joints
    initial: np.ndarray | float = 5.0  # (4, n) F0
    final: np.ndarray | float = 1.0  # (4, n) F_inf
    rate: float = 0.5  # 1/s

    def __post_init__(self) -> None:
        object.__setattr__(self, "initial", _bounds(self.initial, self.n, "initial"))
        object.__setattr__(self, "final", _bounds(self.final, self.n, "final"))
        if not (np.isfinite(self.rate) and self.rate >= 0):
            raise ValueError(f"rate: expected a finite value >= 0 1/s, got {self.rate}")

    def evaluate(self, t: float) -> Bounds:
        b = self.grid_evaluate(np.array([t], dtype=np.float64))
        return Bounds(*(getattr(b, key)[0] for key in _FIELDS))

    def grid_evaluate(self, t: np.ndarray) -> Bounds:
        """`evaluate` at every t of a (T,) grid: each field (T, 4, n)."""
        e = np.exp(-self.rate * t)[:, None, None]
        gap = self.initial - self.final
        F = gap * e + self.final
        dF = -self.rate * gap * e
        ddF = self.rate**2 * gap * e
        return Bounds(F, F, dF, dF, ddF, ddF)


_FIELDS = ("lower", "upper", "d_lower", "d_upper", "dd_lower", "dd_upper")


CONSTRAINTS = {"constant": ConstantBounds, "funnel": ExponentialFunnel}


@kernel(inline=True)
def constrained_quantities_into_k(x, x_d, out):
    """`constrained_quantities_k` into out (4, n)."""
    n = x_d.shape[-1]
    for i in range(n):
        out[0, i] = x[i] - x_d[i]
    for j in range(1, 4):
        for i in range(n):
            out[j, i] = x[j * n + i]
    return out


@kernel
def constrained_quantities_k(x, x_d):
    """(4, n): z1 = x1 - x_d, x2, x3, x4 from the state x (4n,) and reference x_d (n,)."""
    return constrained_quantities_into_k(x, x_d, np.empty((4, x_d.shape[-1])))


@kernel(inline=True)
def margins_into_k(values, lower, upper, out):
    """min(value + F_j1, F_j2 - value) into out (4, n) (see `margins`)."""
    rows, n = values.shape
    for j in range(rows):
        for i in range(n):
            out[j, i] = np.minimum(values[j, i] + lower[j, i], upper[j, i] - values[j, i])
    return out


@kernel
def margins_k(values, lower, upper):
    """min(value + F_j1, F_j2 - value), (4, n) (see `margins`)."""
    return margins_into_k(values, lower, upper, np.empty(values.shape))


def constrained_quantities(x: np.ndarray, x_d: np.ndarray, n: int) -> np.ndarray:
    """(4, n): z1 = x1 - x_d, x2, x3, x4 from the state x (4n,) and reference x_d (n,)."""
    return constrained_quantities_k(np.asarray(x, dtype=np.float64),
                                    np.broadcast_to(np.asarray(x_d, dtype=np.float64), (n,)))


def margins(values: np.ndarray, bounds: Bounds) -> np.ndarray:
    """Signed distance to the nearest bound, (4, n): min(value + F_j1, F_j2 - value).

    Positive inside the constraint region, zero on its boundary, negative outside.
    """
    return margins_k(values, bounds.lower, bounds.upper)
