"""A compiled law declared in one module, for tests/test_law.py: PID on the link error.

    e = x_d - q,  u = k_p e + k_i ∫e dt + k_d (ẋ_d - q̇)

It is the whole of what a new compiled law writes (`fjmj.controllers.law`): its gains, its
kernel, its parameters, its initial state, its diagnostics and ``LAW``; the registry line is
the test's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fjmj.compiled import kernel
from fjmj.controllers.gains import PerJointGains
from fjmj.controllers.law import Diagnostic, Law


@dataclass(frozen=True, eq=False, kw_only=True)
class Gains(PerJointGains):
    """Per-joint gains (a scalar or one value per joint)."""

    kp: np.ndarray | float = 40.0  # N·m/rad
    ki: np.ndarray | float = 1.0  # N·m/(rad·s)
    kd: np.ndarray | float = 4.0  # N·m·s/rad


@kernel
def pid_link_law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state):
    """u (n,) N·m and the diagnostics (e rad, ∫e rad·s); the integral advanced by dt."""
    kp, ki, kd, dt = params
    integral = state[0]
    n = ref.shape[-1]
    e = ref[0] - y[:n]
    u = kp * e + ki * integral + kd * (ref[1] - y[n : 2 * n])
    diagnostics = (e, integral.copy())
    integral[:] = integral + e * dt
    return u, diagnostics


def _params(gains: Gains, model, dt: float) -> tuple:
    return (gains.kp, gains.ki, gains.kd, float(dt))


def _initial(t, y, ref, bounds, gains: Gains, model) -> tuple:
    return (np.zeros(gains.n),)


LAW = Law(kind="pid_link", summary="PID on the link error (a test law)", gains=Gains,
          kernel=pid_link_law_k, params=_params, initial=_initial,
          diagnostics={"e": Diagnostic((), ("rad",)), "integral": Diagnostic((), ("rad·s",))})
