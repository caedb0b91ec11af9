"""Exact feedback linearisation of the flexible-joint model (Spong 1987), with an optional NDO.

Source: Spong, M. W. (1987), "Modeling and control of elastic joint robots", ASME Journal of
Dynamic Systems, Measurement, and Control 109(4):310-319. The link angle q has relative degree
4 from u; differentiating the link equation twice more and substituting the rotor equation
makes q⁽⁴⁾ an affine function of u, which the law inverts.

Derivation. With τ = M(q)q̈ + C(q, q̇)q̇ + G(q) + D_l q̇ (D_l the link damping, zero for the
presets), eq. (1) reads

    τ + K(q - θ) = d,        J θ̈ + B θ̇ - K(q - θ) = u,

so θ = q + K⁻¹(τ - d) and θ̈ = q̈ + K⁻¹(τ̈ - d̈). The disturbance is replaced by its estimate d̂,
held over the control step (d̂̇ = d̂̈ = 0). From the measured state (q, q̇, θ, θ̇):

    q̈ = M⁻¹(d̂ - C q̇ - G - D_l q̇ - K(q - θ))                           (link equation)
    q⃛ = M⁻¹(-K(q̇ - θ̇) - τ̇|_{q⃛=0} - D_l q̈)                            (its derivative)

since τ̇ = M q⃛ + τ̇|_{q⃛=0} + D_l q̈ (τ̇ is affine in q⃛ with coefficient M) and τ̇ = d̂̇ - K(q̇ - θ̇).
Likewise τ̈ = M q⁽⁴⁾ + τ̈|_{q⁽⁴⁾=0} + D_l q⃛. Asking for q⁽⁴⁾ = v with

    v = x_d⁽⁴⁾ - k3 e⁽³⁾ - k2 ë - k1 ė - k0 e,     e = q - x_d,

gives the rotor acceleration θ̈_cmd = q̈ + K⁻¹(τ̈ - d̂̈) with d̂̈ = 0, and the rotor equation the
torque u = J θ̈_cmd + B θ̇ - K(q - θ). With d̂ = d the closed loop is exactly
e⁽⁴⁾ + k3 e⁽³⁾ + k2 ë + k1 ė + k0 e = 0 (in continuous time). The gains put all four poles at
-p, p the bandwidth: (s + p)⁴ gives k0, k1, k2, k3 = p⁴, 4p³, 6p², 4p. τ̇|_{q⃛=0} and
τ̈|_{q⁽⁴⁾=0} come from `fjmj.inverse_dynamics.torque_jet`.

The disturbance estimate is the NDO of `fjmj.observers` chosen by ``Gains.observer``: "none"
(the default, d̂ = 0), "exact" (momentum-consistent, gain c) or "paper" (eq. (5) of the paper
as printed). It ignores link damping (zero for the presets). d̂(0) = 0.

The law is the kernel `feedback_linearization_law_k`, declared as `LAW`
(`fjmj.controllers.law`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjmj import dynamics as dyn
from fjmj import observers
from fjmj.compiled import kernel
from fjmj.constraints import Bounds
from fjmj.controllers.gains import check_joints
from fjmj.controllers.law import Diagnostic, Law
from fjmj.dynamics import chain_terms_k, matvec_k, solve_spd_k
from fjmj.inverse_dynamics import torque_jet_k
from fjmj.observers import advance_k, estimate_k, observer_input_k
from fjmj.search import Search

#: rad/s, the default closed-loop bandwidth p (all four error poles at -p), chosen by
#: the grid protocol of docs/defaults.md on scenarios/tuning/tracking. On the paper's arm
#: from rest, the
#: start-up transient drives the rotor to 2.5 rad/s at p = 10 and past the bound of 5 at p = 15.
DEFAULT_BANDWIDTH = 10.0


def _no_observer() -> observers.ObserverParams:
    return observers.ObserverParams(kind="none")


@dataclass(frozen=True, eq=False, kw_only=True)
class Gains:
    """Design parameters of the law; arm-independent.

    Attributes:
        n: number of joints.
        bandwidth: rad/s, p > 0: every pole of the linearised error dynamics at -p.
        observer: the disturbance observer ("none" by default: d̂ = 0).
    """

    n: int  # number of joints
    bandwidth: float = field(default=DEFAULT_BANDWIDTH, metadata={"search": Search(0.5, 60.0)})
    # rad/s, p: the error poles are all at -p
    observer: observers.ObserverParams = field(default_factory=_no_observer)  # gain in 1/s

    def __post_init__(self) -> None:
        check_joints(self.n)
        bw = self.bandwidth
        if isinstance(bw, bool) or not isinstance(bw, (int, float, np.floating, np.integer)) \
                or not (np.isfinite(bw) and bw > 0):
            raise ValueError(f"bandwidth: expected a finite value > 0 rad/s, got {bw!r}")
        object.__setattr__(self, "bandwidth", float(bw))
        if not isinstance(self.observer, observers.ObserverParams):
            raise ValueError(f"observer: expected an ObserverParams, got {self.observer!r}")

    def error_gains(self) -> np.ndarray:
        """k0, k1, k2, k3 = p⁴, 4p³, 6p², 4p (units 1/s⁴, 1/s³, 1/s², 1/s), from (s + p)⁴."""
        p = self.bandwidth
        return np.array([p**4, 4.0 * p**3, 6.0 * p**2, 4.0 * p])


class FLState(NamedTuple):
    """Controller state: only the observer's."""

    z: np.ndarray  # (n,) N·m, NDO internal state


@kernel
def feedback_linearization_law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state):
    """The law on arrays (`fjmj.controllers.law`) and one step of its observer.

    params = (c the chain's `ChainArrays`, k (4,) the error gains k0..k3 (`Gains.error_gains`),
    obs_kind, obs_gain the observer (`observers.KIND_CODES`), decay = e^{-c dt}); state = (z,)
    the observer's (n,), advanced to t + dt; no table; the bounds are not used.

    Returns:
        u (n,) N·m and the diagnostics e (4, n) (e, ė, ë, e⃛ of q - x_d), ddq, dddq (n,) the
        model's q̈ and q⃛, v (n,) the commanded q⁽⁴⁾, ddtheta_cmd, d_hat, z_obs (n,), in the
        order of DIAGNOSTICS.
    """
    c, k, obs_kind, obs_gain, decay = params
    z = state[0]
    n = ref.shape[-1]
    q, dq, theta, dtheta, M, C, G = chain_terms_k(c, y)
    d_hat = estimate_k(obs_kind, obs_gain, z, M, dq)
    K = c.K
    Dl = c.link_damping
    spring = K * (q - theta)

    jet = np.zeros((5, n))
    jet[0] = q
    jet[1] = dq
    jet[2] = solve_spd_k(M, d_hat - matvec_k(C, dq) - G - Dl * dq - spring)
    tau_dot0 = torque_jet_k(c, jet)[1]  # τ̇ with q⃛ = 0
    jet[3] = solve_spd_k(M, -K * (dq - dtheta) - tau_dot0 - Dl * jet[2])
    tau_ddot0 = torque_jet_k(c, jet)[2]  # τ̈ with q⁽⁴⁾ = 0

    e = jet[:4] - ref[:4]
    v = ref[4] - k[3] * e[3] - k[2] * e[2] - k[1] * e[1] - k[0] * e[0]
    tau_ddot = tau_ddot0 + matvec_k(M, v) + Dl * jet[3]
    ddtheta_cmd = jet[2] + tau_ddot / K  # d̂̈ = 0
    u = c.J * ddtheta_cmd + c.B * dtheta - spring

    z_next = advance_k(z, observer_input_k(c, obs_kind, obs_gain, y, M, C, G), decay, obs_gain)
    diagnostics = (e, jet[2].copy(), jet[3].copy(), v, ddtheta_cmd, d_hat, z.copy())
    z[:] = z_next
    return u, diagnostics


def _params(gains: Gains, model: dyn.ChainModel, dt: float) -> tuple:
    obs = gains.observer
    return (model.arrays, gains.error_gains(), obs.code, float(obs.gain), obs.decay(dt))


def initial_state(y: np.ndarray, gains: Gains, model: dyn.ChainModel, *,
                  d_hat0: np.ndarray | None = None) -> FLState:
    """z(0) giving d̂(0) = d_hat0 (default 0) at the measured state y (4n,)."""
    return FLState(z=observers.initial_at(gains.observer, model, y, d_hat0))


DIAGNOSTICS = {
    # e = q - x_d and its first three derivatives
    "e": Diagnostic((4,), ("rad", "rad/s", "rad/s²", "rad/s³")),
    "ddq": Diagnostic((), ("rad/s²",)),  # q̈ from the link equation with d̂
    "dddq": Diagnostic((), ("rad/s³",)),  # q⃛ from its derivative with d̂̇ = 0
    "v": Diagnostic((), ("rad/s⁴",)),  # commanded q⁽⁴⁾
    "ddtheta_cmd": Diagnostic((), ("rad/s²",)),  # commanded rotor acceleration θ̈
    "d_hat": Diagnostic((), ("N·m",)),
    "z_obs": Diagnostic((), ("N·m",)),
}

SUMMARY = ("exact feedback linearisation of the flexible-joint model (Spong 1987), error poles "
           "at -bandwidth, optional NDO")


def _initial(t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds, gains: Gains,
             model: dyn.ChainModel):
    """The law's state at the first sample."""
    return initial_state(y, gains, model)


LAW = Law(kind="feedback_linearization", summary=SUMMARY, gains=Gains,
          kernel=feedback_linearization_law_k, diagnostics=DIAGNOSTICS, params=_params,
          initial=_initial)
