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

The law is the kernel `singular_perturbation_law_k`, declared as `LAW` (`fjmj.controllers.law`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fjmj import dynamics as dyn
from fjmj.compiled import kernel
from fjmj.controllers.gains import PerJointGains
from fjmj.controllers.law import Diagnostic, Law
from fjmj.dynamics import chain_terms_k, matvec_k
from fjmj.search import Search

#: Defaults chosen by the grid protocol of docs/defaults.md on scenarios/tuning/.
BANDWIDTH = 5.0  # rad/s, ω of the slow (rigid) loop (docs/defaults.md)
ZETA = 1.0  # 1, ζ of the slow loop
ZETA_FAST = 1.0  # 1, ζ_f of the fast (spring) mode (docs/defaults.md)


@dataclass(frozen=True, eq=False, kw_only=True)
class Gains(PerJointGains):
    """Arm-independent gains of the composite law (scaled to the arm by the module's rule),
    each a scalar or one value per joint."""

    bandwidth: np.ndarray | float = field(default=BANDWIDTH,
                                          metadata={"search": Search(0.3, 60.0)})
    # rad/s, slow-loop natural frequency ω
    zeta: np.ndarray | float = field(default=ZETA, metadata={"search": Search(0.3, 3.0)})
    # 1, slow-loop damping ratio ζ
    zeta_fast: np.ndarray | float = field(default=ZETA_FAST,
                                          metadata={"search": Search(0.05, 5.0)})
    # 1, K_f = 2 ζ_f sqrt(K J)


@kernel
def singular_perturbation_law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state):
    """u = u_s + u_f: rigid computed torque on (M + J) plus K_f (q̇ - θ̇), on arrays
    (`fjmj.controllers.law`).

    params = (c the chain's `ChainArrays`, bandwidth, zeta, zeta_fast (n,)); no state, no
    table; x_d, ẋ_d, ẍ_d are used (the law ignores the constraints).

    Returns:
        u (n,) N·m and the diagnostics u_slow, u_fast (n,) N·m and ddq_cmd (n,) rad/s², the
        commanded rigid acceleration, in the order of DIAGNOSTICS.
    """
    c, bandwidth, zeta, zeta_fast = params
    q, dq, _, dtheta, M, C, G = chain_terms_k(c, y)
    e = q - ref[0]
    de = dq - ref[1]
    w = bandwidth
    ddq_cmd = ref[2] - 2.0 * zeta * w * de - w * w * e
    u_slow = (matvec_k(M, ddq_cmd) + c.J * ddq_cmd + matvec_k(C, dq) + G
              + (c.B + c.link_damping) * dq)
    k_fast = 2.0 * zeta_fast * np.sqrt(c.K * c.J)
    u_fast = k_fast * (dq - dtheta)
    return u_slow + u_fast, (u_slow, u_fast, ddq_cmd)


def _params(gains: Gains, model: dyn.ChainModel, dt: float) -> tuple:
    return (model.arrays, gains.bandwidth, gains.zeta, gains.zeta_fast)


DIAGNOSTICS = {
    "u_slow": Diagnostic((), ("N·m",)),  # rigid computed torque u_s
    "u_fast": Diagnostic((), ("N·m",)),  # fast damping u_f = K_f (q̇ - θ̇)
    "ddq_cmd": Diagnostic((), ("rad/s²",)),  # q̈_d - 2ζω ė - ω² e
}

SUMMARY = ("composite singular-perturbation control: rigid computed torque plus fast spring "
           "damping (Spong 1987)")


LAW = Law(kind="singular_perturbation", summary=SUMMARY, gains=Gains,
          kernel=singular_perturbation_law_k, diagnostics=DIAGNOSTICS, params=_params)
