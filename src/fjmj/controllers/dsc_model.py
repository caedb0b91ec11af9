"""Dynamic surface control with full model cancellation on the paper's SDF-transformed states.

References: the SDF transform, surfaces and filter structure of the paper this project
implements (../shared/paper/README.md, eqs. (6)-(9)); dynamic surface control as introduced by
D. Swaroop, J. K. Hedrick, P. P. Yip and J. C. Gerdes, "Dynamic surface control for a class of
nonlinear systems", IEEE Transactions on Automatic Control 45(10):1893-1899, 2000. This is a
baseline variant, not the paper's law: every virtual control cancels the known model instead
of dominating it with Young-inequality terms, and the filters are the linear DSC filters.

Index j = 1..4 is row j-1 of every (4, n) array; filter rows (3, n) are j = 2, 3, 4. The SDF of
eq. (6), s_j = v_j/h_j with v = (z1, x2, x3, x4), z1 = q - x_d, h_j = (F_j1 + v_j)(F_j2 - v_j),
has ṡ_j = μ_j v̇_j + ν_j (μ = ∂s/∂v, ν = ∂s/∂F · Ḟ; `paper.sdf`). Surfaces w_1 = s_1,
w_j = s_j - γ_j; each step makes ẇ_j = -k_j w_j when the next state equals its command:

    step 1: α_1 = ẋ_d + (-k_1 w_1 - ν_1)/μ_1                       (link-velocity command)
    step 2: q̈* = (γ̇_2 - ν_2 - k_2 w_2)/μ_2,
            α_2 = q + K⁻¹(M(q) q̈* + C(q, q̇) q̇ + G(q) - d̂)            (rotor-angle command)
    step 3: α_3 = (γ̇_3 - ν_3 - k_3 w_3)/μ_3                          (rotor-velocity command)
    step 4: θ̈* = (γ̇_4 - ν_4 - k_4 w_4)/μ_4,  u = J θ̈* + B θ̇ - K(q - θ)

α_2 inverts the link equation M q̈ + C q̇ + G + K(q - θ) = d of eq. (1) for θ, with d̂ in place
of d; u inverts the rotor equation. With x_2 = h_2(w_2 + γ_2), θ = h_3(w_3 + γ_3), etc., the
closed loop is ẇ_j = -k_j w_j plus couplings through the next surface w_{j+1} and the filter
error y_{j+1} = γ_{j+1} - α_j/h_{j+1}, and M⁻¹(d - d̂) in step 2.

Filters (linear DSC): ω_j γ̇_j = α_{j-1}/h_j - γ_j. γ̇_j in the steps above is this right-hand
side at the current sample; the filter is advanced by its exact solution with the input held
over the control period, γ⁺ = a + (γ - a) e^{-Δt/ω}, a = α_{j-1}/h_j. Initial state:
γ_j(0) = α_{j-1}(0)/h_j(0) (zero filter error); α_1 does not depend on γ and α_{j-1} depends
only on γ_{j-1}, so the initial values follow in the order j = 2, 3, 4 without iteration.

d̂ comes from the NDO of `fjmj.observers` ("exact" by default: ė = -c e + ḋ), with d̂(0) = 0.
Link-side viscous damping, absent from eq. (1), is not modelled here; the observer (whose r(x)
omits it too) sees it as part of d.

Scaling rule: the gains are rates in the transformed coordinates, k_j in 1/s (ẇ_j = -k_j w_j)
and ω_j in s, so they do not depend on the arm: the law itself scales the commands by the arm's
M(q), C, G, K, J, B (steps 2 and 4) and by the bounds through μ, ν, h. Filters must be faster
than the loop they feed (ω_j k_{j-1} ≪ 1) and ω_j should span several control periods: with
the input held, the right-hand side γ̇ overestimates the rate of a ramp by
(Δt/ω)/(1 - e^{-Δt/ω}) (5 % at ω = 10 Δt), and at ω ≈ Δt that excess drives w_j off zero.

Limits of this design (measured on the analytic plant at Δt = 1 ms, tuning the defaults):

* The rotor angle is a filtered virtual control, so θ lags α_2 by about ω_3 α̇_2 (partly
  offset by the excess γ̇ above), and the spring turns that lag into a link acceleration
  error M⁻¹K(θ - α_2). The tracking error grows roughly as (K/M) ω_3 α̇_2/(k_1 k_2), worst at
  the last joint, whose M_ii is smallest: on the paper's arm (K/M_ii = 100 s⁻² there) about
  1e-3 rad of rotor lag gives 3.4e-3 rad at joint 2; on a 3-link arm of 0.5 m links with
  1000 N·m/rad springs (K/M_ii = 1e4 s⁻² at its last joint) the error after 5 s is about
  0.1 rad and growing slowly.
* k_1 k_2 cannot be raised to compensate: from rest with ẋ_d(0) ≠ 0 the first command jump
  is θ - α_2 ≈ M k_2 ẋ_d(0)/K, turned into a rotor-speed command by k_3, and the start-up of
  filter 2 asks the rotor to move M k_1 ẋ_d(0)/K within about ω_2. On the paper's arm the
  defaults reach a rotor speed of 4.93 rad/s against the bound 5, and k_2 = 12 (instead of
  10) with k_3 = 20 sets up an oscillation that leaves the bound within 0.7 s.

The law is the kernel `dsc_model_law_k`, declared as `LAW` (`fjmj.controllers.law`). The
filters' e^{-Δt/ω} depends only on constants and is computed beforehand (numpy's exp, outside
the kernel).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjmj import dynamics as dyn
from fjmj import observers
from fjmj.compiled import kernel
from fjmj.constraints import Bounds, constrained_quantities_k
from fjmj.controllers.gains import check_joints, positive_table
from fjmj.controllers.law import Diagnostic, Law
from fjmj.controllers.paper import sdf_k, zero_filter_error
from fjmj.dynamics import chain_terms_k, matvec_k
from fjmj.observers import advance_k, estimate_k, observer_input_k
from fjmj.search import Search

#: Defaults chosen by the grid protocol of docs/defaults.md on scenarios/tuning/.
K_DEFAULT = (5.0, 10.0, 20.0, 20.0)  # 1/s, k_1..k_4
OMEGA_DEFAULT = (0.008, 0.005, 0.02)  # s, ω_2..ω_4
OBSERVER_GAIN = 30.0  # 1/s, c of the exact NDO (docs/defaults.md)


@dataclass(frozen=True, eq=False, kw_only=True)
class Gains:
    """Arm-independent gains of the model-cancelling DSC law.

    k has shape (4, n) (rows j = 1..4), omega (3, n) (rows j = 2, 3, 4); a scalar or one value
    per row is shared by the joints.
    """

    n: int  # number of joints
    k: np.ndarray | float = K_DEFAULT  # 1/s, (4, n) surface rates k_j (ẇ_j = -k_j w_j)
    omega: np.ndarray | float = OMEGA_DEFAULT  # s, (3, n) filter time constants ω_j
    k_scale: float = field(default=1.0, metadata={"low": 0.0, "low_open": True,
                                                  "search": Search(0.1, 10.0)})
    # multiplies k (1: as given), the form `fjmj tune` searches
    omega_scale: float = field(default=1.0, metadata={"low": 0.0, "low_open": True,
                                                      "search": Search(0.1, 10.0)})
    # multiplies omega
    observer: observers.ObserverParams = field(
        default_factory=lambda: observers.ObserverParams(kind="exact", gain=OBSERVER_GAIN))

    def __post_init__(self) -> None:
        check_joints(self.n)
        for name, rows in (("k", 4), ("omega", 3)):
            scale = getattr(self, f"{name}_scale")
            if not (np.isfinite(scale) and scale > 0):
                raise ValueError(f"{name}_scale: expected a finite value > 0, got {scale}")
            table = positive_table(getattr(self, name), rows, self.n, name)
            if scale != 1.0:
                table = positive_table(table * scale, rows, self.n, name)
            object.__setattr__(self, name, table)
        if not isinstance(self.observer, observers.ObserverParams):
            raise ValueError(f"observer: expected an ObserverParams, got "
                             f"{type(self.observer).__name__}")


class State(NamedTuple):
    """Controller state: filter outputs and observer state."""

    gamma: np.ndarray  # (3, n) γ_j for j = 2, 3, 4 (units of s_j)
    z: np.ndarray  # (n,) N·m, NDO internal state


def filter_decay(gains: Gains, dt: float) -> np.ndarray:
    """e^{-Δt/ω} (3, n): how much of the filter error survives a step of dt s (numpy's exp,
    outside the kernel)."""
    return np.exp(-dt / gains.omega)


@kernel
def dsc_model_law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state):
    """The law on arrays (`fjmj.controllers.law`) and one step of its filters and observer.

    params = (k (4, n), ω (3, n) the gains, fdecay = e^{-Δt/ω} (3, n), c the chain's
    `ChainArrays`, obs_kind, obs_gain the observer (`observers.KIND_CODES`), decay =
    e^{-c Δt}); state = (γ (3, n), z (n,)), advanced to t + Δt; no table; x_d and ẋ_d are
    used.

    Returns:
        u (n,) N·m and the diagnostics s, w (4, n), alpha, gamma, dgamma, y (3, n), d_hat,
        ddq_des, ddtheta_des (n,), in the order of DIAGNOSTICS.
    """
    k, om, fdecay, c, obs_kind, obs_gain, decay = params
    gamma, z = state
    x_d = ref[0]
    dx_d = ref[1]
    n = x_d.shape[-1]
    q, dq, theta, dtheta, M, C, G = chain_terms_k(c, y)
    d_hat = estimate_k(obs_kind, obs_gain, z, M, dq)

    s, mu, nu, h = sdf_k(constrained_quantities_k(y, x_d), lower, upper, d_lower,
                         d_upper)  # eq. (6)
    w = s.copy()
    w[1:] -= gamma

    # Step 1: ṡ1 = μ1(x2 - ẋ_d) + ν1 = -k1 w1 at x2 = α1.
    alpha1 = dx_d + (-k[0] * w[0] - nu[0]) / mu[0]
    a2 = alpha1 / h[1]
    dgamma2 = (a2 - gamma[0]) / om[0]

    # Step 2: ẇ2 = μ2 q̈ + ν2 - γ̇2 = -k2 w2 at q̈ = q̈*; θ from the link equation.
    ddq_des = (dgamma2 - nu[1] - k[1] * w[1]) / mu[1]
    alpha2 = q + (matvec_k(M, ddq_des) + matvec_k(C, dq) + G - d_hat) / c.K
    a3 = alpha2 / h[2]
    dgamma3 = (a3 - gamma[1]) / om[1]

    # Step 3: ẇ3 = μ3 θ̇ + ν3 - γ̇3 = -k3 w3 at θ̇ = α3.
    alpha3 = (dgamma3 - nu[2] - k[2] * w[2]) / mu[2]
    a4 = alpha3 / h[3]
    dgamma4 = (a4 - gamma[2]) / om[2]

    # Step 4: ẇ4 = μ4 θ̈ + ν4 - γ̇4 = -k4 w4 at θ̈ = θ̈*; u from the rotor equation.
    ddtheta_des = (dgamma4 - nu[3] - k[3] * w[3]) / mu[3]
    u = c.J * ddtheta_des + c.B * dtheta - c.K * (q - theta)

    a = np.empty((3, n))
    a[0] = a2
    a[1] = a3
    a[2] = a4
    alpha = np.empty((3, n))
    alpha[0] = alpha1
    alpha[1] = alpha2
    alpha[2] = alpha3
    dgamma = np.empty((3, n))
    dgamma[0] = dgamma2
    dgamma[1] = dgamma3
    dgamma[2] = dgamma4
    gamma_next = a + (gamma - a) * fdecay
    z_next = advance_k(z, observer_input_k(c, obs_kind, obs_gain, y, M, C, G), decay, obs_gain)
    diagnostics = (s, w, alpha, gamma.copy(), dgamma, gamma - a, d_hat, ddq_des, ddtheta_des)
    gamma[:] = gamma_next
    z[:] = z_next
    return u, diagnostics


def _params(gains: Gains, model: dyn.ChainModel, dt: float) -> tuple:
    obs = gains.observer
    return (gains.k, gains.omega, filter_decay(gains, dt), model.arrays, obs.code,
            float(obs.gain), obs.decay(dt))


def initial_state(
    t: float,
    y: np.ndarray,
    ref: np.ndarray,
    bounds: Bounds,
    gains: Gains,
    model: dyn.ChainModel,
    *,
    d_hat0: np.ndarray | None = None,
) -> State:
    """γ_j(0) = α_{j-1}(0)/h_j(0) (zero filter error, `paper.zero_filter_error`: α_{j-1}
    depends on γ_{j-1} only, so its first pass sets each γ_j exactly) and z(0) giving d̂(0) =
    d_hat0 (default 0)."""
    z0 = observers.initial_at(gains.observer, model, y, d_hat0)
    gamma = zero_filter_error(LAW.evaluate, State, t, y, ref, bounds, z0, gains, model)
    return State(gamma=gamma, z=z0)


#: Units by step j (row) where rows differ (as `paper.DIAGNOSTICS`).
DIAGNOSTICS = {
    "s": Diagnostic((4,), ("1/rad", "s/rad", "1/rad", "s/rad")),
    "w": Diagnostic((4,), ("1/rad", "s/rad", "1/rad", "s/rad")),
    "alpha": Diagnostic((3,), ("rad/s", "rad", "rad/s")),  # α_1..α_3: commands for x2..x4
    # γ_2..γ_4, filter outputs tracking α_{j-1}/h_j
    "gamma": Diagnostic((3,), ("s/rad", "1/rad", "s/rad")),
    "dgamma": Diagnostic((3,), ("1/rad", "1/(rad·s)", "1/rad")),  # γ̇_2..γ̇_4
    "y": Diagnostic((3,), ("s/rad", "1/rad", "s/rad")),  # y_j = γ_j - α_{j-1}/h_j
    "d_hat": Diagnostic((), ("N·m",)),
    "ddq_des": Diagnostic((), ("rad/s²",)),  # q̈* of step 2
    "ddtheta_des": Diagnostic((), ("rad/s²",)),  # θ̈* of step 4
}

SUMMARY = ("dynamic surface control on the paper's SDF states with full model cancellation "
           "and the exact NDO")


LAW = Law(kind="dsc_model", summary=SUMMARY, gains=Gains, kernel=dsc_model_law_k,
          diagnostics=DIAGNOSTICS, params=_params, initial=initial_state)
