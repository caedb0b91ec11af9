"""Composite (singular-perturbation) control: rigid computed torque plus fast spring damping.

References: M. W. Spong, "Modeling and control of elastic joint robots", ASME Journal of Dynamic
Systems, Measurement, and Control 109(4):310-319, 1987; M. W. Spong, K. Khorasani and
P. V. Kokotovic, "An integral manifold approach to the feedback control of flexible joint
robots", IEEE Journal of Robotics and Automation 3(4):291-300, 1987.

With the spring torque as fast variable and ε² ~ 1/K, setting ε = 0 in eq. (1) (θ = q) leaves
the rigid (slow) model, the link and rotor equations summed:

    (M(q) + J) q̈ + C(q, q̇) q̇ + G(q) + (B + D_link) q̇ = u_s.

The law, as implemented (J, B, K diagonal; e = q - q_d):

    u_s = (M(q) + J)(q̈_d - 2 ζ ω ė - ω² e) + C q̇ + G + (B + D_link) q̇   (rigid computed torque)
    u_f = K_f (q̇ - θ̇)                                                     (fast damping)
    u   = u_s + u_f

u_f vanishes on the slow manifold (θ̇ = q̇ when the spring deflection is steady) and damps the
rotor-against-link oscillation. This is the composite control of order zero in ε; the
O(ε) corrective terms of the integral-manifold design are not included, so the tracking error
on a moving reference is O(ε). Summing the link and rotor equations with θ = q + δ gives
(M + J)(q̈ - q̈_cmd) = -J δ̈ - (B + K_f) δ̇, and the spring deflection the motion needs is
δ ≈ K⁻¹(M q̈_d + C q̇_d + G(q_d)) = O(1/K); the fast damping also acts on δ̇, since
q̇ - θ̇ = -δ̇ is not zero on the slow manifold. On the paper's arm with 0.5 sin t this predicts
about [0.014, 0.019] rad after the transient with the tuned defaults; measured [0.023, 0.021]
rad (the estimate is first order in the ratio of slow to fast time scales, 0.5 here).

Scaling rule (arm-independent gains, matrices from the arm's model): the slow loop has
bandwidth ω (rad/s) and damping ratio ζ on the rigid model, whatever the inertia, because
M(q) + J is cancelled; the fast gain is K_f = 2 ζ_f sqrt(K J), damping ratio ζ_f of a rotor of
inertia J on a spring K against a locked link. The slow bandwidth must stay well below the
lowest fast (joint) frequency, about sqrt(K/(J + M_ii)) … sqrt(K/J), for the time-scale
separation to hold.

The law is the kernel `singular_perturbation_law_k` (`fjmj.compiled`): the pure function
`singular_perturbation_law` calls it uncompiled, and `singular_perturbation_step_k` is its form
for the compiled loop; `make` wraps it for the runner.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjmj import dynamics as dyn
from fjmj.compiled import kernel, put_k
from fjmj.constraints import Bounds
from fjmj.controllers.gains import positive_per_joint
from fjmj.controllers.wrapper import LawController
from fjmj.dynamics import coriolis_k, gravity_k, mass_matrix_k, matvec_k
from fjmj.search import Search

#: Defaults chosen by the grid protocol of docs/defaults.md on scenarios/tuning/.
BANDWIDTH = 5.0  # rad/s, ω of the slow (rigid) loop (docs/defaults.md)
ZETA = 1.0  # 1, ζ of the slow loop
ZETA_FAST = 1.0  # 1, ζ_f of the fast (spring) mode (docs/defaults.md)


@dataclass(frozen=True, eq=False, kw_only=True)
class Gains:
    """Arm-independent gains of the composite law (scaled to the arm by the module's rule).

    Each per-joint field takes a scalar or one value per joint.
    """

    n: int  # number of joints
    bandwidth: np.ndarray | float = field(default=BANDWIDTH,
                                          metadata={"search": Search(0.3, 60.0)})
    # rad/s, slow-loop natural frequency ω
    zeta: np.ndarray | float = field(default=ZETA, metadata={"search": Search(0.3, 3.0)})
    # 1, slow-loop damping ratio ζ
    zeta_fast: np.ndarray | float = field(default=ZETA_FAST,
                                          metadata={"search": Search(0.05, 5.0)})
    # 1, K_f = 2 ζ_f sqrt(K J)

    def __post_init__(self) -> None:
        if not (isinstance(self.n, int) and self.n >= 1):
            raise ValueError(f"n: expected an integer >= 1, got {self.n!r}")
        for name in ("bandwidth", "zeta", "zeta_fast"):
            object.__setattr__(self, name, positive_per_joint(getattr(self, name), self.n, name))


class State(NamedTuple):
    """The law is static: no internal state."""


@kernel
def singular_perturbation_law_k(y, ref, c, bandwidth, zeta, zeta_fast):
    """The law on arrays (see `singular_perturbation_law`).

    Args: y (4n,); ref (5, n); c the chain's `ChainArrays`; bandwidth, zeta, zeta_fast (n,).

    Returns:
        u (n,) and the diagnostics (u_slow, u_fast, ddq_cmd), each (n,), in the order of
        DIAGNOSTIC_SHAPES.
    """
    n = ref.shape[-1]
    q = y[:n]
    dq = y[n : 2 * n]
    dtheta = y[3 * n :]
    M = mass_matrix_k(c, q)
    C = coriolis_k(c, q, dq)
    G = gravity_k(c, q)
    e = q - ref[0]
    de = dq - ref[1]
    w = bandwidth
    ddq_cmd = ref[2] - 2.0 * zeta * w * de - w * w * e
    u_slow = (matvec_k(M, ddq_cmd) + c.J * ddq_cmd + matvec_k(C, dq) + G
              + (c.B + c.link_damping) * dq)
    k_fast = 2.0 * zeta_fast * np.sqrt(c.K * c.J)
    u_fast = k_fast * (dq - dtheta)
    return u_slow + u_fast, (u_slow, u_fast, ddq_cmd)


def singular_perturbation_law(
    t: float,
    y: np.ndarray,
    ref: np.ndarray,
    bounds: Bounds,
    state: State,
    gains: Gains,
    model: dyn.ChainModel,
    dt: float,
) -> tuple[np.ndarray, State, dict[str, np.ndarray]]:
    """u = u_s + u_f: rigid computed torque on (M + J) plus K_f (q̇ - θ̇)
    (`singular_perturbation_law_k`).

    Args:
        t: s, time (unused: the law is static).
        y: (4n,) measured state (q, q̇, θ, θ̇).
        ref: (5, n) x_d and its derivatives (x_d, ẋ_d, ẍ_d are used).
        bounds: constraint bounds (unused: this law ignores the constraints).
        state: the empty state.
        gains: bandwidth, zeta, zeta_fast.
        model: the analytic chain (M, C, G, K, J, B, link damping).
        dt: s, control period (unused).

    Returns:
        u (n,) N·m; the (empty) next state; diagnostics u_slow, u_fast (n,) N·m and
        ddq_cmd (n,) rad/s², the commanded rigid acceleration.
    """
    u, diag = singular_perturbation_law_k(np.asarray(y, dtype=np.float64), ref, model.arrays,
                                          gains.bandwidth, gains.zeta, gains.zeta_fast)
    return u, state, dict(zip(DIAGNOSTIC_SHAPES, diag, strict=True))


@kernel
def singular_perturbation_step_k(t, y, ref, lower, upper, d_lower, d_upper, table, params,
                                 state, u_out, diag):
    """`singular_perturbation_law_k` in the compiled loop's form (`engine.CompiledLaw.step`).

    params = (chain, bandwidth, zeta, zeta_fast); no state, no table. Returns the diagnostic
    width written.
    """
    c, bandwidth, zeta, zeta_fast = params
    u, d = singular_perturbation_law_k(y, ref, c, bandwidth, zeta, zeta_fast)
    u_out[:] = u
    o = put_k(diag, 0, d[0])
    o = put_k(diag, o, d[1])
    return put_k(diag, o, d[2])


def compiled(controller: LawController, t: np.ndarray, dt: float):
    """The compiled path (`engine.CompiledLaw`); the law is static, so it has no state."""
    from fjmj.engine import CompiledLaw

    g = controller.gains
    return CompiledLaw(name="the singular_perturbation law", step=singular_perturbation_step_k,
                       params=(controller.model.arrays, g.bandwidth, g.zeta, g.zeta_fast),
                       state=(), table=np.zeros((len(t), 0)))


DIAGNOSTIC_SHAPES = {"u_slow": (), "u_fast": (), "ddq_cmd": ()}
DIAGNOSTIC_UNITS = {
    "u_slow": ("N·m",),  # rigid computed torque u_s
    "u_fast": ("N·m",),  # fast damping u_f = K_f (q̇ - θ̇)
    "ddq_cmd": ("rad/s²",),  # q̈_d - 2ζω ė - ω² e
}

SUMMARY = ("composite singular-perturbation control: rigid computed torque plus fast spring "
           "damping (Spong 1987)")


def _initial(t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds, gains: Gains,
             model: dyn.ChainModel):
    """The law's state at the first sample."""
    return State()


def make(params, model: dyn.ChainModel, gains: Gains) -> LawController:
    """The registry's factory: the pure law with its state (the law needs only the model)."""
    return LawController("singular_perturbation", singular_perturbation_law, _initial,
                         DIAGNOSTIC_SHAPES, DIAGNOSTIC_UNITS, gains, model, compiled=compiled)
