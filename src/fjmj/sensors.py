"""Sensor model: seeded Gaussian noise and quantization of the measured state y = Q(x + n).

The controller sees y; constraints and metrics use the true state x. Noise is drawn once per
run, for every control step, from a `numpy.random.Generator` seeded by the scenario's seed, so
the same scenario and seed give the same measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fjmj.compiled import kernel
from fjmj.params import shaped

QUANTITIES = ("q", "dq", "theta", "dtheta")  # the four blocks of x, in order
UNITS = ("rad", "rad/s", "rad", "rad/s")
#: Distinct stream of the scenario seed for sensor noise (disturbances use the seed itself).
NOISE_STREAM = 1


@dataclass(frozen=True, eq=False, kw_only=True)
class SensorModel:
    """Per-quantity noise standard deviation and quantization step (0 = off)."""

    n: int  # number of joints
    noise: np.ndarray | float = 0.0  # (4, n) std of q, q̇, θ, θ̇ (rad, rad/s)
    resolution: np.ndarray | float = 0.0  # (4, n) quantization step (rad, rad/s); 0 = none
    seed: int = 0  # the scenario's seed

    def __post_init__(self) -> None:
        for name in ("noise", "resolution"):
            arr = shaped(getattr(self, name), (4, self.n), name,
                         f"a number or rows of {self.n} values (rows q, dq, theta, dtheta)")
            if np.any(arr < 0):
                raise ValueError(f"{name}: expected finite values >= 0")
            object.__setattr__(self, name, arr)

    @property
    def ideal(self) -> bool:
        """True when y = x exactly (no noise, no quantization)."""
        return not (np.any(self.noise) or np.any(self.resolution))

    def noise_samples(self, steps: int) -> np.ndarray:
        """Additive noise for every control step, (steps, 4n); zeros when there is no noise."""
        if not np.any(self.noise):
            return np.zeros((steps, 4 * self.n))
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, NOISE_STREAM]))
        return rng.standard_normal((steps, 4 * self.n)) * self.noise.reshape(-1)

    def measure(self, x: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """y = Δ round((x + noise) / Δ) where Δ > 0, else x + noise; all shapes (4n,)."""
        return measure_k(x, noise, self.step)

    @property
    def step(self) -> np.ndarray:
        """(4n,) quantization step Δ of each entry of x (0: none)."""
        return self.resolution.reshape(-1)


@kernel(inline=True)
def measure_into_k(x, noise, step, y):
    """`measure_k` into y (4n,)."""
    for i in range(y.shape[0]):
        y[i] = x[i] + noise[i]
        if step[i] > 0.0:
            y[i] = step[i] * np.rint(y[i] / step[i])
    return y


@kernel
def measure_k(x, noise, step):
    """y = Δ rint((x + noise) / Δ) where Δ > 0 (half to even), else x + noise; (4n,) each."""
    return measure_into_k(x, noise, step, np.empty(x.shape[0]))
