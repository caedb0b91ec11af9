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

The law is the kernel `feedback_linearization_law_k` (`fjmj.compiled`): the pure function
`feedback_linearization_law` calls it uncompiled, and `feedback_linearization_step_k` is its
form for the compiled loop; `make` wraps it for the runner.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjmj import dynamics as dyn
from fjmj import observers
from fjmj.compiled import kernel, put_k
from fjmj.constraints import Bounds
from fjmj.controllers.wrapper import LawController
from fjmj.dynamics import coriolis_k, gravity_k, mass_matrix_k, matvec_k, solve_spd_k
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
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ValueError(f"n: expected an integer >= 1, got {self.n!r}")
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
def feedback_linearization_law_k(y, ref, z, c, k, obs_kind, obs_gain, decay):
    """The law on arrays (see `feedback_linearization_law`) and one step of its observer.

    Args (n joints): y (4n,); ref (5, n); z (n,) the observer state; c the chain's
    `ChainArrays`; k (4,) the error gains k0..k3; obs_kind, obs_gain the observer
    (`observers.KIND_CODES`); decay = e^{-c dt}.

    Returns:
        u (n,); z at t + dt; the diagnostics (e (4, n), ddq, dddq, v, ddtheta_cmd, d_hat,
        z_obs, each (n,)) in the order of DIAGNOSTIC_SHAPES.
    """
    n = ref.shape[-1]
    q = y[:n]
    dq = y[n : 2 * n]
    theta = y[2 * n : 3 * n]
    dtheta = y[3 * n :]
    M = mass_matrix_k(c, q)
    C = coriolis_k(c, q, dq)
    G = gravity_k(c, q)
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
    return u, z_next, (e, jet[2].copy(), jet[3].copy(), v, ddtheta_cmd, d_hat, z.copy())


def feedback_linearization_law(
    t: float,
    y: np.ndarray,
    ref: np.ndarray,
    bounds: Bounds,
    state: FLState,
    gains: Gains,
    model: dyn.ChainModel,
    dt: float,
) -> tuple[np.ndarray, FLState, dict[str, np.ndarray]]:
    """One evaluation of the law and one step of its observer (`feedback_linearization_law_k`).

    Args:
        t: s, time (unused: the law is time-invariant).
        y: (4n,) measured state (q, q̇, θ, θ̇).
        ref: (5, n) x_d, ẋ_d, ẍ_d, x_d⁽³⁾, x_d⁽⁴⁾ in rad, rad/s, ..., rad/s⁴.
        bounds: constraint bounds at t (unused: the law does not see the constraints).
        state: observer state at t.
        gains: design parameters.
        model: the analytic chain (M, C, G, K, J, B, link damping).
        dt: s, control period: how far the observer is advanced.

    Returns:
        u (n,) N·m; the state at t + dt; diagnostics e (4, n) (e, ė, ë, e⃛ of q - x_d),
        ddq, dddq (n,) the model's q̈ and q⃛, v (n,) the commanded q⁽⁴⁾, ddtheta_cmd (n,),
        d_hat (n,), z_obs (n,).
    """
    obs = gains.observer
    u, z, diag = feedback_linearization_law_k(
        np.asarray(y, dtype=np.float64), ref, state.z, model.arrays, gains.error_gains(),
        obs.code, obs.gain, obs.decay(dt))
    return u, FLState(z=z), dict(zip(DIAGNOSTIC_SHAPES, diag, strict=True))


@kernel
def feedback_linearization_step_k(t, y, ref, lower, upper, d_lower, d_upper, table, params,
                                  state, u_out, diag):
    """`feedback_linearization_law_k` in the compiled loop's form (`engine.CompiledLaw.step`).

    params = (chain, error gains, observer kind, observer gain, decay); state = (z,), advanced
    in place; no table. Returns the diagnostic width written.
    """
    c, k, obs_kind, obs_gain, decay = params
    z = state[0]
    u, z_next, d = feedback_linearization_law_k(y, ref, z, c, k, obs_kind, obs_gain, decay)
    u_out[:] = u
    o = put_k(diag, 0, d[0])
    o = put_k(diag, o, d[1])
    o = put_k(diag, o, d[2])
    o = put_k(diag, o, d[3])
    o = put_k(diag, o, d[4])
    o = put_k(diag, o, d[5])
    o = put_k(diag, o, d[6])
    z[:] = z_next
    return o


def compiled(controller: LawController, t: np.ndarray, dt: float):
    """The compiled path from the current state (`engine.CompiledLaw`)."""
    from fjmj.engine import CompiledLaw

    g, obs = controller.gains, controller.gains.observer
    params = (controller.model.arrays, g.error_gains(), obs.code, float(obs.gain),
              obs.decay(dt))
    return CompiledLaw(name="the feedback_linearization law",
                       step=feedback_linearization_step_k, params=params,
                       state=(controller.state.z.copy(),), table=np.zeros((len(t), 0)))


def initial_state(y: np.ndarray, gains: Gains, model: dyn.ChainModel, *,
                  d_hat0: np.ndarray | None = None) -> FLState:
    """z(0) giving d̂(0) = d_hat0 (default 0) at the measured state y (4n,)."""
    n = model.n
    q, dq = y[:n], y[n : 2 * n]
    d_hat0 = np.zeros(n) if d_hat0 is None else np.asarray(d_hat0, dtype=np.float64)
    M = dyn.mass_matrix(model, q)
    return FLState(z=observers.initial_state(gains.observer, M, dq, d_hat0))


#: Shape of each diagnostic before the joint axis.
DIAGNOSTIC_SHAPES = {
    "e": (4,), "ddq": (), "dddq": (), "v": (), "ddtheta_cmd": (), "d_hat": (), "z_obs": (),
}

#: Unit of each diagnostic (one per row of e).
DIAGNOSTIC_UNITS = {
    "e": ("rad", "rad/s", "rad/s²", "rad/s³"),  # e = q - x_d and its first three derivatives
    "ddq": ("rad/s²",),  # q̈ from the link equation with d̂
    "dddq": ("rad/s³",),  # q⃛ from its derivative with d̂̇ = 0
    "v": ("rad/s⁴",),  # commanded q⁽⁴⁾
    "ddtheta_cmd": ("rad/s²",),  # commanded rotor acceleration θ̈
    "d_hat": ("N·m",),
    "z_obs": ("N·m",),
}

SUMMARY = ("exact feedback linearisation of the flexible-joint model (Spong 1987), error poles "
           "at -bandwidth, optional NDO")


def _initial(t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds, gains: Gains,
             model: dyn.ChainModel):
    """The law's state at the first sample."""
    return initial_state(y, gains, model)


def make(params, model: dyn.ChainModel, gains: Gains) -> LawController:
    """The registry's factory: the pure law with its state (the law needs only the model)."""
    return LawController("feedback_linearization", feedback_linearization_law, _initial,
                         DIAGNOSTIC_SHAPES, DIAGNOSTIC_UNITS, gains, model, compiled=compiled)
