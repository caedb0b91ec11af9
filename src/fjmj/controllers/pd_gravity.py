"""Motor-side PD with constant gravity compensation at the set point (Tomei 1991), a baseline.

Reference: P. Tomei, "A simple PD controller for robots with elastic joints", IEEE Transactions
on Automatic Control 36(10):1208-1213, 1991.

The law, as implemented (all gain matrices diagonal, products per joint):

    θ_d = q_d + K⁻¹ G(q_d)                       (rotor angle that holds q_d against gravity)
    u   = K_p (θ_d - θ) - K_d θ̇ + G(q_d)

At q = q_d, θ = θ_d, θ̇ = q̇ = 0 the link equation gives G(q_d) + K(q_d - θ_d) = 0 and the rotor
equation u = K(θ_d - q_d) = G(q_d), so the set point is an exact equilibrium. Tomei proves it
globally asymptotically stable (for constant q_d) when the smallest eigenvalue of
[[K, -K], [-K, K + K_p]] exceeds a bound α on ‖∂G/∂q‖; the Lyapunov derivative is
-θ̇ᵀ(B + K_d)θ̇, so any positive diagonal K_d works, including one that depends on q_d. The law
is a regulator: a moving q_d is followed only quasi-statically (no feedforward).

Scaling rule (the gains are arm-independent; matrices come from the arm's model):

* K_p = kp_ratio · K. Per joint, the smallest eigenvalue of [[K, -K], [-K, (1 + κ)K]] is
  K (2 + κ - sqrt(κ² + 4))/2 (κ = kp_ratio), i.e. 0.38 K at κ = 1 and 0.22 K at κ = 0.5: the
  ratio sets how much of the joint stiffness is available against the gravity gradient.
  Larger κ pins the rotor harder, which leaves the motor-side damper less grip on the link
  mode: for a linear two-mass joint the best achievable decay rate falls roughly as 1/κ for
  κ ≥ 1.
* K_d = 2 ζ sqrt(K_s (M_ii(q_d) + J)), with the series stiffness K_s = K K_p/(K + K_p) and the
  inertia M_ii(q_d) + J that joint i moves with the distal joints locked. For a linear
  two-mass joint (link inertia M, rotor J, spring K, motor spring K_p, damper K_d on the
  rotor) the K_d that maximises the slowest decay rate gives ζ = 0.93…1.33 over
  M/J = 1…500 and κ = 0.5…1, so one ζ serves arms of very different size. The sampled law
  also needs K_d Δt/J ≲ 1 (a light rotor under a large K_d is unstable at Δt = 1 ms).

The defaults (κ = 0.3, ζ = 1.2, chosen by the grid protocol of docs/defaults.md on set-point
tasks) hold the paper's arm at q_d = 0.5 rad within 1.6e-4 rad after 5 s, but they do not
satisfy Tomei's condition for that arm: λ_min = 13.9 against α = 33.5 N·m/rad
(`tomei_condition`; it needs κ ≥ 0.85). They rely on gravity being restoring near the hanging
pose; with the "horizontal" zero angle at q_d = 0.5 rad the slowest linearised decay rate is
0.04 1/s. With κ = 1 (λ_min = 38.2) and ζ = 1.2 the error after 5 s is 1.4e-2 rad (the best
linearised decay rate there is 0.69 1/s): a motor-side damper cannot damp the link mode fast
through a stiff motor spring.

The law is the kernel `pd_gravity_law_k`, declared as `LAW` (`fjmj.controllers.law`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fjmj import dynamics as dyn
from fjmj.compiled import kernel
from fjmj.controllers.gains import PerJointGains
from fjmj.controllers.law import Diagnostic, Law
from fjmj.dynamics import gravity_k, mass_matrix_k
from fjmj.search import Search

#: Defaults chosen by the grid protocol of docs/defaults.md on scenarios/tuning/.
KP_RATIO = 0.3  # 1, K_p = KP_RATIO · K (docs/defaults.md)
ZETA = 1.2  # 1, damping ratio of the link mode in the K_d rule


@dataclass(frozen=True, eq=False, kw_only=True)
class Gains(PerJointGains):
    """Arm-independent gains of the PD + gravity law (scaled to the arm by the module's rule),
    each a scalar or one value per joint."""

    kp_ratio: np.ndarray | float = field(default=KP_RATIO,
                                         metadata={"search": Search(0.03, 30.0)})
    # 1, K_p = kp_ratio · K
    zeta: np.ndarray | float = field(default=ZETA, metadata={"search": Search(0.2, 5.0)})
    # 1, K_d = 2 ζ sqrt(K_s (M_ii(q_d) + J))


@kernel
def pd_gravity_law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state):
    """u = K_p(θ_d - θ) - K_d θ̇ + G(q_d), θ_d = q_d + K⁻¹G(q_d), on arrays (`fjmj.controllers.law`).

    params = (c the chain's `ChainArrays`, kp_ratio (n,), zeta (n,)); no state, no table; only
    x_d = ref[0] is used (the law ignores the constraints).

    Returns:
        u (n,) N·m and the diagnostics theta_d rad, u_gravity N·m, kp N·m/rad, kd N·m·s/rad,
        each (n,), in the order of DIAGNOSTICS.
    """
    c, kp_ratio, zeta = params
    q_d = ref[0]
    n = q_d.shape[0]
    theta = y[2 * n : 3 * n]
    dtheta = y[3 * n :]
    K = c.K
    g_d = gravity_k(c, q_d)
    theta_d = q_d + g_d / K
    kp = kp_ratio * K
    k_series = K * kp / (K + kp)
    M = mass_matrix_k(c, q_d)
    inertia = np.empty(n)
    for i in range(n):
        inertia[i] = M[i, i] + c.J[i]
    kd = 2.0 * zeta * np.sqrt(k_series * inertia)
    u = kp * (theta_d - theta) - kd * dtheta + g_d
    return u, (theta_d, g_d, kp, kd)


def _params(gains: Gains, model: dyn.ChainModel, dt: float) -> tuple:
    return (model.arrays, gains.kp_ratio, gains.zeta)


DIAGNOSTICS = {
    "theta_d": Diagnostic((), ("rad",)),  # rotor set point θ_d = q_d + K⁻¹G(q_d)
    "u_gravity": Diagnostic((), ("N·m",)),  # G(q_d)
    "kp": Diagnostic((), ("N·m/rad",)),  # K_p
    "kd": Diagnostic((), ("N·m·s/rad",)),  # K_d
}

SUMMARY = "motor-side PD with gravity compensation at the set point (Tomei 1991)"


def tomei_condition(gains: Gains, model: dyn.ChainModel) -> tuple[float, float]:
    """Tomei's sufficient condition for global asymptotic stability: λ_min > α.

    λ_min is the smallest eigenvalue of [[K, -K], [-K, K + K_p]] (per joint, with κ = kp_ratio,
    K (2 + κ - sqrt(κ² + 4))/2). α bounds ‖∂G/∂q‖₂ over all q: |∂G_j/∂q_k| ≤ g Σ_{a≥max(j,k)} E_a
    entrywise, and the spectral norm of that non-negative bound matrix bounds the norm.

    Returns:
        (λ_min, α), both in N·m/rad; the condition holds when λ_min > α.
    """
    kappa = gains.kp_ratio
    lam = float(np.min(model.K * (2.0 + kappa - np.sqrt(kappa * kappa + 4.0)) / 2.0))
    tail = np.cumsum(model.E[::-1])[::-1]  # Σ_{a≥m} E_a
    idx = np.arange(model.n)
    bound = model.gravity * tail[np.maximum(idx[:, None], idx[None, :])]
    return lam, float(np.linalg.norm(bound, 2))


LAW = Law(kind="pd_gravity", summary=SUMMARY, gains=Gains, kernel=pd_gravity_law_k,
          diagnostics=DIAGNOSTICS, params=_params)
