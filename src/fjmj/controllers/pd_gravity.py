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

The law is the kernel `pd_gravity_law_k` (`fjmj.compiled`): the pure function `pd_gravity_law`
calls it uncompiled, and `pd_gravity_step_k` is its form for the compiled loop; `make` wraps it
for the runner.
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
from fjmj.dynamics import gravity_k, mass_matrix_k
from fjmj.search import Search

#: Defaults chosen by the grid protocol of docs/defaults.md on scenarios/tuning/.
KP_RATIO = 0.3  # 1, K_p = KP_RATIO · K (docs/defaults.md)
ZETA = 1.2  # 1, damping ratio of the link mode in the K_d rule


@dataclass(frozen=True, eq=False, kw_only=True)
class Gains:
    """Arm-independent gains of the PD + gravity law (scaled to the arm by the module's rule).

    Each per-joint field takes a scalar or one value per joint.
    """

    n: int  # number of joints
    kp_ratio: np.ndarray | float = field(default=KP_RATIO,
                                         metadata={"search": Search(0.03, 30.0)})
    # 1, K_p = kp_ratio · K
    zeta: np.ndarray | float = field(default=ZETA, metadata={"search": Search(0.2, 5.0)})
    # 1, K_d = 2 ζ sqrt(K_s (M_ii(q_d) + J))

    def __post_init__(self) -> None:
        if not (isinstance(self.n, int) and self.n >= 1):
            raise ValueError(f"n: expected an integer >= 1, got {self.n!r}")
        object.__setattr__(self, "kp_ratio", positive_per_joint(self.kp_ratio, self.n,
                                                                "kp_ratio"))
        object.__setattr__(self, "zeta", positive_per_joint(self.zeta, self.n, "zeta"))


class State(NamedTuple):
    """The law is static: no internal state."""


@kernel
def pd_gravity_law_k(y, q_d, c, kp_ratio, zeta):
    """The law on arrays (see `pd_gravity_law`).

    Args: y (4n,); q_d (n,); c the chain's `ChainArrays`; kp_ratio, zeta (n,).

    Returns:
        u (n,) and the diagnostics (theta_d, u_gravity, kp, kd), each (n,), in the order of
        DIAGNOSTIC_SHAPES.
    """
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


def pd_gravity_law(
    t: float,
    y: np.ndarray,
    ref: np.ndarray,
    bounds: Bounds,
    state: State,
    gains: Gains,
    model: dyn.ChainModel,
    dt: float,
) -> tuple[np.ndarray, State, dict[str, np.ndarray]]:
    """u = K_p(θ_d - θ) - K_d θ̇ + G(q_d), θ_d = q_d + K⁻¹G(q_d) (`pd_gravity_law_k`).

    Args:
        t: s, time (unused: the law is static).
        y: (4n,) measured state (q, q̇, θ, θ̇).
        ref: (5, n) x_d and its derivatives (only x_d is used).
        bounds: constraint bounds (unused: this law ignores the constraints).
        state: the empty state.
        gains: kp_ratio, zeta.
        model: the analytic chain (G, M, K, J).
        dt: s, control period (unused).

    Returns:
        u (n,) N·m; the (empty) next state; diagnostics theta_d (n,) rad, u_gravity (n,) N·m,
        kp (n,) N·m/rad and kd (n,) N·m·s/rad.
    """
    u, diag = pd_gravity_law_k(np.asarray(y, dtype=np.float64), ref[0], model.arrays,
                               gains.kp_ratio, gains.zeta)
    return u, state, dict(zip(DIAGNOSTIC_SHAPES, diag, strict=True))


@kernel
def pd_gravity_step_k(t, y, ref, lower, upper, d_lower, d_upper, table, params, state, u_out,
                      diag):
    """`pd_gravity_law_k` in the compiled loop's form (`engine.CompiledLaw.step`).

    params = (chain, kp_ratio, zeta); no state, no table. Returns the diagnostic width written.
    """
    c, kp_ratio, zeta = params
    u, d = pd_gravity_law_k(y, ref[0], c, kp_ratio, zeta)
    u_out[:] = u
    o = put_k(diag, 0, d[0])
    o = put_k(diag, o, d[1])
    o = put_k(diag, o, d[2])
    return put_k(diag, o, d[3])


def compiled(controller: LawController, t: np.ndarray, dt: float):
    """The compiled path (`engine.CompiledLaw`); the law is static, so it has no state."""
    from fjmj.engine import CompiledLaw

    g = controller.gains
    return CompiledLaw(name="the pd_gravity law", step=pd_gravity_step_k,
                       params=(controller.model.arrays, g.kp_ratio, g.zeta), state=(),
                       table=np.zeros((len(t), 0)))


DIAGNOSTIC_SHAPES = {"theta_d": (), "u_gravity": (), "kp": (), "kd": ()}
DIAGNOSTIC_UNITS = {
    "theta_d": ("rad",),  # rotor set point θ_d = q_d + K⁻¹G(q_d)
    "u_gravity": ("N·m",),  # G(q_d)
    "kp": ("N·m/rad",),  # K_p
    "kd": ("N·m·s/rad",),  # K_d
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


def _initial(t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds, gains: Gains,
             model: dyn.ChainModel):
    """The law's state at the first sample."""
    return State()


def make(params, model: dyn.ChainModel, gains: Gains) -> LawController:
    """The registry's factory: the pure law with its state (the law needs only the model)."""
    return LawController("pd_gravity", pd_gravity_law, _initial, DIAGNOSTIC_SHAPES,
                         DIAGNOSTIC_UNITS, gains, model, compiled=compiled)
