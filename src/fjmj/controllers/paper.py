"""The paper's NDO + SDF + filtered-backstepping law, eqs. (6)-(36), as printed with its errata.

Index j = 1..4 of the paper is row j-1 of every (4, n) array here; filter rows (3, n) are
j = 2, 3, 4. Errata applied (see ../shared/paper/README.md): eq. (2) x4 = ẋ3; eq. (3) the bounds
of x_j are -F_j1 < x_j < F_j2; Section 4: every F is 5; eq. (7) second line as
μ2[M⁻¹(-C x2 - G - K(x1 - δ) + d̂ + e)] + ν2; ν_ji uses (Ḟ_j2 - Ḟ_j1); eq. (9) as
ω γ̇ = [β(α/h - γ)]³; eqs. (11), (14) h_ij = h_ji, μ_i1 = μ_1i; eq. (29) its first ζ2 is ζ3.

Choices the paper does not make, all parameters here: H; γ_j(0) = α_{j-1}(0)/h_j(0) (zero filter
error); d̂(0) = 0; the filter is advanced by its exact solution with α/h and β held over the
control period (explicit Euler is unstable at ω = 1e-4, Δt = 1 ms).

The law is the kernel `paper_law_k` over `paper_law_packed_into_k` (per joint, on scalars, into
a workspace, so that a compiled step allocates nothing), declared as `LAW`
(`fjmj.controllers.law`); `paper_step_k` is its compiled step. `fjmj.controllers.paper_reference`
is the same law written equation by equation in numpy, and the tests hold this one to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjmj import dynamics as dyn
from fjmj import observers
from fjmj.compiled import kernel, put_k, put_row2_k, put_row3_k
from fjmj.constraints import Bounds, constrained_quantities, constrained_quantities_into_k
from fjmj.controllers.gains import positive_table
from fjmj.controllers.law import Diagnostic, Law
from fjmj.dynamics import coriolis_into_k, gravity_into_k, mass_matrix_into_k, solve_spd_into_k
from fjmj.observers import advance_into_k, estimate_into_k, observer_input_into_k
from fjmj.search import Search

SECTION4_K = np.array([[2.5, 2.5], [4.5, 4.5], [0.1, 0.15], [5.0, 25.0]])


@dataclass(frozen=True, eq=False, kw_only=True)
class PaperGains:
    """Design parameters of the law, per step j and joint i. Section 4's values by default.

    k, r, l have shape (4, n) (rows j = 1..4); omega has shape (3, n) (rows j = 2, 3, 4). A
    scalar or one value per row is broadcast over joints. k_scale, omega_scale, r_scale and
    l_scale multiply their tables (1: as given), so that `fjmj tune` can scale Section 4's
    per-joint tables on an arm of any n; H, λ and the four scales declare their search ranges,
    each holding the printed value.
    """

    n: int  # number of joints
    k: np.ndarray | float | None = None  # (4, n) gains k_ji > 0; None: Section 4's values
    r: np.ndarray | float = 0.001  # (4, n) Young-inequality weights r_ji
    l: np.ndarray | float = 0.001  # (4, n) Young-inequality weights l_ji
    omega: np.ndarray | float = field(  # (3, n) s, filter time constants ω_ji, j = 2, 3, 4
        default_factory=lambda: [[0.001], [0.0015], [0.0001]]
    )
    lam: float = field(default=0.8, metadata={"toml": "lambda", "low": 0.0, "low_open": True,
                                              "search": Search(0.1, 5.0)})
    # 1/s, λ of β(t) = H tanh((1 + λt)/H); the TOML key is "lambda"
    H: float = field(default=2.0, metadata={"low": 1.0, "low_open": True,
                                            "search": Search(1.05, 30.0)})
    # saturation of β; the paper does not give it (it requires H > 1)
    k_scale: float = field(default=1.0, metadata={"low": 0.0, "low_open": True,
                                                  "search": Search(0.1, 10.0)})
    omega_scale: float = field(default=1.0, metadata={"low": 0.0, "low_open": True,
                                                      "search": Search(0.1, 10.0)})
    r_scale: float = field(default=1.0, metadata={"low": 0.0, "low_open": True,
                                                  "search": Search(0.1, 10.0)})
    l_scale: float = field(default=1.0, metadata={"low": 0.0, "low_open": True,
                                                  "search": Search(0.1, 10.0)})
    observer: observers.ObserverParams = field(default_factory=observers.ObserverParams)

    def __post_init__(self) -> None:
        n = self.n
        if self.k is None:
            # Section 4: k11 = k12 = 2.5, k21 = k22 = 4.5, k31 = 0.1, k32 = 0.15, k41 = 5,
            # k42 = 25. For n != 2 every joint gets joint 1's values.
            k = SECTION4_K if n == 2 else SECTION4_K[:, :1]
            object.__setattr__(self, "k", k)
        for name, rows in (("k", 4), ("r", 4), ("l", 4), ("omega", 3)):
            scale = getattr(self, f"{name}_scale")
            if not (np.isfinite(scale) and scale > 0):
                raise ValueError(f"{name}_scale: expected a finite value > 0, got {scale}")
            table = positive_table(getattr(self, name), rows, n, name)
            if scale != 1.0:
                table = positive_table(table * scale, rows, n, name)
            object.__setattr__(self, name, table)
        if not (np.isfinite(self.lam) and self.lam > 0):
            raise ValueError(f"lambda: expected a finite value > 0, got {self.lam}")
        if not (np.isfinite(self.H) and self.H > 1):
            raise ValueError(f"H: expected a finite value > 1 (the paper requires H > 1), "
                             f"got {self.H}")


class PaperState(NamedTuple):
    """Controller state: filter outputs and observer state."""

    gamma: np.ndarray  # (3, n) γ_j for j = 2, 3, 4 (units of s_j)
    z: np.ndarray  # (n,) N·m, NDO internal state


class SDF(NamedTuple):
    """The state-dependent-function transform of eq. (6) and its rates (below eq. (7))."""

    s: np.ndarray  # (4, n) s_j
    mu: np.ndarray  # (4, n) μ_j = ∂s_j/∂(quantity)
    nu: np.ndarray  # (4, n) ν_j = ∂s_j/∂F · Ḟ
    h: np.ndarray  # (4, n) h_j = (F_j1 + v)(F_j2 - v)


@kernel(inline=True)
def sdf_into_k(v, F1, F2, dF1, dF2, s, mu, nu, h):
    """Eq. (6) (see `sdf_k`) into s, mu, nu, h, each v's shape (4, n); returns them."""
    rows, n = v.shape
    for j in range(rows):
        for i in range(n):
            vi, a, b, da, db = v[j, i], F1[j, i], F2[j, i], dF1[j, i], dF2[j, i]
            hi = (a + vi) * (b - vi)
            h2 = hi * hi
            h[j, i] = hi
            s[j, i] = vi / hi
            mu[j, i] = (a * b + vi * vi) / h2
            nu[j, i] = -((da * b + a * db + (db - da) * vi) * vi) / h2
    return s, mu, nu, h


@kernel
def sdf_k(v, F1, F2, dF1, dF2):
    """Eq. (6) on (4, n) arrays, element by element: s, μ, ν, h (see `sdf`)."""
    return sdf_into_k(v, F1, F2, dF1, dF2, np.empty(v.shape), np.empty(v.shape),
                      np.empty(v.shape), np.empty(v.shape))


def sdf(values: np.ndarray, bounds: Bounds) -> SDF:
    """Eq. (6): s = v / ((F1 + v)(F2 - v)), with μ, ν and h (erratum 5 in ν)."""
    return SDF(*sdf_k(values, bounds.lower, bounds.upper, bounds.d_lower, bounds.d_upper))


def scaling(gains: PaperGains, t: float | np.ndarray) -> tuple:
    """β(t) = H tanh((1 + λt)/H) and β̇(t) = λ (1 - tanh²(·)); floats, or arrays for an array t.

    It depends only on t, so the compiled path evaluates it for the whole time grid at once
    (numpy's tanh gives the same value element by element).
    """
    th = np.tanh((1.0 + gains.lam * t) / gains.H)
    beta, dbeta = gains.H * th, gains.lam * (1.0 - th * th)
    if np.ndim(t) == 0:
        return float(beta), float(dbeta)
    return beta, dbeta


@kernel(inline=True)
def filter_rate(a, gamma, beta, omega):
    """Eq. (9) with erratum 6: γ̇ = [β(a - γ)]³ / ω, where a = α_{j-1}/h_j."""
    e = beta * (a - gamma)
    return e * e * e / omega


@kernel(inline=True)
def filter_advance_into(a, gamma, beta, omega, row0, dt, out):
    """`filter_advance` into out (a's shape), with ω_j in row row0 + j of omega (the packed
    gains of `pack_gains_k` hold it from `OMEGA0`); returns out."""
    rows, n = a.shape
    beta3 = beta * beta * beta
    for j in range(rows):
        for i in range(n):
            e = gamma[j, i] - a[j, i]
            out[j, i] = a[j, i] + e / np.sqrt(1.0 + 2.0 * beta3 * e * e * dt
                                              / omega[row0 + j, i])
    return out


@kernel
def filter_advance(a, gamma, beta, omega, dt):
    """Exact solution of eq. (9) over dt with a and β held, element by element.

    With e = γ - a, ė = -(β³/ω) e³, so e(dt) = e / sqrt(1 + 2 β³ e² dt / ω): it shrinks
    monotonically for every step size.
    """
    return filter_advance_into(a, gamma, beta, omega, 0, dt, np.empty(a.shape))


class PaperWorkspace(NamedTuple):
    """Every array one evaluation of the law writes (`paper_law_into_k`), for n joints, packed
    by shape into five arrays (compiled, each array a kernel binds costs a reference count, so
    five arrays cost less than twenty-seven); the rows are named by the `VEC`, `ROWS3`,
    `ROWS4` and `SQUARE` indices below.

    `paper_workspace_k` builds one; the compiled path keeps one for the whole run, so its
    steps allocate nothing, and `paper_law_k` builds a fresh one per call.

    Attributes:
        vec: (9, n) rows u (N·m), z_next (the observer state at t + dt), d_hat (N·m), G(q),
            rhs = -C q̇ - G - K q + d̂ and Γ1 = M⁻¹ rhs (eq. (22)), A2 (eq. (24) before M/K),
            r_obs (the observer's input r(x)) and psi (scratch of M, C and G).
        rows3: (5, 3, n) gamma_next (γ at t + dt), alpha (α_{j-1}), dgamma (γ̇_j), y (eq.
            (11)) and a = α_{j-1}/h_j.
        rows4: (7, 4, n) s, w, zeta (eqs. (6), (8), (10)), v (the constrained quantities),
            mu, nu and h (eq. (6)).
        square: (5, n, n) M(q), C(q, q̇), and the scratch S, X (of M and C) and A (of the
            solve).
        dM: (n, n, n) dM/dq (scratch of C).
    """

    vec: np.ndarray
    rows3: np.ndarray
    rows4: np.ndarray
    square: np.ndarray
    dM: np.ndarray


#: Rows of `PaperWorkspace.vec`, `.rows3`, `.rows4` and `.square`, in that order.
U, Z_NEXT, D_HAT, G_ROW, RHS, GAMMA1, A2_ROW, R_OBS, PSI = range(9)
GAMMA_NEXT, ALPHA, DGAMMA, Y_ROW, A_ROW = range(5)
S_ROW, W_ROW, ZETA, V_ROW, MU, NU, H_ROW = range(7)
M_SQ, C_SQ, S_SQ, X_SQ, A_SQ = range(5)


@kernel
def paper_workspace_k(n):
    """A `PaperWorkspace` for n joints (uninitialised arrays)."""
    return PaperWorkspace(np.empty((9, n)), np.empty((5, 3, n)), np.empty((7, 4, n)),
                          np.empty((5, n, n)), np.empty((n, n, n)))


#: First rows of k, r, l and ω in the packed gains (`pack_gains_k`), (15, n) in all.
K0, R0, L0, OMEGA0 = 0, 4, 8, 12


@kernel(inline=True)
def pack_gains_k(k, r, l, om, out):
    """k, r, l (4, n) and ω (3, n) into out (15, n), rows from K0, R0, L0 and OMEGA0 (one array
    to bind per step instead of four); returns out."""
    n = k.shape[1]
    for i in range(n):
        for j in range(4):
            out[K0 + j, i] = k[j, i]
            out[R0 + j, i] = r[j, i]
            out[L0 + j, i] = l[j, i]
        for j in range(3):
            out[OMEGA0 + j, i] = om[j, i]
    return out


@kernel(inline=True)
def paper_law_packed_into_k(x, x_d, dx_d, lower, upper, d_lower, d_upper, beta, gamma, z, g,
                            consts, D, inertia_sum, sign, E, K, J, B, vec, rows3, rows4, square,
                            dM):
    """The law on arrays: eqs. (6)-(36) and one step of filters and NDO, written into the
    `PaperWorkspace` arrays (vec, rows3, rows4, square, dM).

    Args (n joints): x (4n,); x_d, dx_d (n,); the bounds (4, n); beta = β(t); gamma (3, n), z
    (n,) the state (read only: γ and z at t + dt go into the workspace); the gains packed,
    g (15, n) of `pack_gains_k`; consts = (λ,
    cos φ0, sin φ0, gravity, observer kind, observer gain, decay, dt) (numbers only); the
    chain's arrays that the law reads (`ChainArrays` fields of the same names) and the
    workspace's arrays (`PaperWorkspace` fields), each passed on its own: compiled, every
    array a kernel binds costs a reference count per step, and a tuple one per array member.
    (Python passes a call of more than 30 arguments as *args, which numba cannot inline.)

    Steps 1-4 are per joint, as the paper writes them, in loops over i on scalars (so the
    compiled twin makes few temporary arrays); the terms that couple the joints (C q̇ in Γ1,
    τ², α2 = M A2 / K) are sums over j in order from 0.

    Its results (u (n,); γ, z at t + dt; the diagnostics s, w, zeta (4, n), alpha, dgamma, y
    (3, n), d_hat (n,)) are rows of the workspace (see `PaperWorkspace`), among its
    temporaries.
    """
    n = x_d.shape[-1]
    q = x[:n]
    dq = x[n : 2 * n]
    theta = x[2 * n : 3 * n]
    dtheta = x[3 * n :]
    # Every array is bound once, here (compiled, each binding is a reference count).
    lam, cos0, sin0, gravity, obs_kind, obs_gain, decay, dt = consts
    # Rows that no other kernel reads (u, A2, alpha, dgamma, y, w, zeta) are indexed in
    # place: a row view is a reference count too.
    z_next, d_hat, G, rhs = vec[Z_NEXT], vec[D_HAT], vec[G_ROW], vec[RHS]
    Gamma1, r_obs, psi = vec[GAMMA1], vec[R_OBS], vec[PSI]
    gamma_next, a = rows3[GAMMA_NEXT], rows3[A_ROW]
    s, v = rows4[S_ROW], rows4[V_ROW]
    mu, nu, h = rows4[MU], rows4[NU], rows4[H_ROW]
    M, C, S, X, A = square[M_SQ], square[C_SQ], square[S_SQ], square[X_SQ], square[A_SQ]
    mass_matrix_into_k(D, inertia_sum, q, psi, X, M)
    coriolis_into_k(D, sign, q, dq, psi, S, X, dM, C)
    gravity_into_k(cos0, sin0, gravity, E, q, psi, G)
    estimate_into_k(obs_kind, obs_gain, z, M, dq, d_hat)

    constrained_quantities_into_k(x, x_d, v)
    sdf_into_k(v, lower, upper, d_lower, d_upper, s, mu, nu, h)  # eq. (6)
    for i in range(n):
        for j in range(4):
            wj = s[j, i] if j == 0 else s[j, i] - gamma[j - 1, i]  # eq. (8)
            rows4[W_ROW, j, i] = wj
            rows4[ZETA, j, i] = beta * wj  # eq. (10)
        cq = C[i, 0] * dq[0]
        for j in range(1, n):
            cq = cq + C[i, j] * dq[j]
        rhs[i] = -cq - G[i] - K[i] * q[i] + d_hat[i]
    lam2 = lam * lam
    # The joint-coupled terms of step 2: Γ1 (eq. (22)) and τ² = |h3 w3|² (eq. (24)).
    solve_spd_into_k(M, rhs, A, Gamma1)
    tau2 = 0.0
    for i in range(n):
        tau = h[2, i] * rows4[W_ROW, 2, i]
        tau2 = tau * tau if i == 0 else tau2 + tau * tau

    # Per joint i (scalars, row j - 1 of every array): a_j = α_{j-1}/h_j, γ̇_j of eq. (9).
    # w_j, ζ_j, α_j and γ̇_j are scalars here (wj, zj, alpha_j, dgamma_j), stored into their
    # rows of the workspace.
    for i in range(n):
        mu1, mu2 = mu[0, i], mu[1, i]
        w1, w2 = rows4[W_ROW, 0, i], rows4[W_ROW, 1, i]
        z1, z2 = rows4[ZETA, 0, i], rows4[ZETA, 1, i]
        # Step 1, eqs. (17)-(18).
        Phi1 = mu1 * mu1 * (dx_d[i] * dx_d[i] + 2.0)
        Psi1 = nu[0, i] * nu[0, i] + lam2 * (w1 * w1)
        alpha1 = -(g[K0, i] + g[R0, i] * Phi1 + g[L0, i] * Psi1) * z1 / mu1
        rows3[ALPHA, 0, i] = alpha1
        a[0, i] = alpha1 / h[1, i]
        dgamma2 = filter_rate(a[0, i], gamma[0, i], beta, g[OMEGA0, i])  # eq. (9), j = 2
        rows3[DGAMMA, 0, i] = dgamma2
        # Step 2, eqs. (22)-(25).
        Phi2 = 3.0 * (mu2 * mu2) + (Gamma1[i] * Gamma1[i]) * (mu2 * mu2)
        Psi2 = nu[1, i] * nu[1, i] + dgamma2 * dgamma2 + lam2 * (w2 * w2)
        vec[A2_ROW, i] = (-(g[K0 + 1, i] + g[R0 + 1, i] * Phi2 + g[L0 + 1, i] * Psi2
                            + (mu1 * mu1) * (w1 * w1) * (h[1, i] * h[1, i]))
                          * z2 / mu2 - beta * mu2 * z2 * tau2)
    for i in range(n):
        mu3, mu4 = mu[2, i], mu[3, i]
        w3, w4 = rows4[W_ROW, 2, i], rows4[W_ROW, 3, i]
        z3, z4 = rows4[ZETA, 2, i], rows4[ZETA, 3, i]
        MA2 = M[i, 0] * vec[A2_ROW, 0]
        for j in range(1, n):
            MA2 = MA2 + M[i, j] * vec[A2_ROW, j]
        alpha2 = MA2 / K[i]  # eq. (24), K diagonal
        rows3[ALPHA, 1, i] = alpha2
        a[1, i] = alpha2 / h[2, i]
        dgamma3 = filter_rate(a[1, i], gamma[1, i], beta, g[OMEGA0 + 1, i])  # eq. (9), j = 3
        rows3[DGAMMA, 1, i] = dgamma3
        # Step 3, eqs. (29)-(31).
        Phi3 = 2.0 * (mu3 * mu3)
        Psi3 = nu[2, i] * nu[2, i] + dgamma3 * dgamma3 + lam2 * (w3 * w3)
        alpha3 = -(g[K0 + 2, i] + g[R0 + 2, i] * Phi3 + g[L0 + 2, i] * Psi3) * z3 / mu3
        rows3[ALPHA, 2, i] = alpha3
        a[2, i] = alpha3 / h[3, i]
        dgamma4 = filter_rate(a[2, i], gamma[2, i], beta, g[OMEGA0 + 2, i])  # eq. (9), j = 4
        rows3[DGAMMA, 2, i] = dgamma4
        # Step 4, eqs. (34)-(36).
        Gamma2 = (-B[i] * dtheta[i] + K[i] * (q[i] - theta[i])) / J[i]
        Phi4 = (mu4 * mu4) * (Gamma2 * Gamma2)
        Psi4 = nu[3, i] * nu[3, i] + dgamma4 * dgamma4 + lam2 * (w4 * w4)
        A4 = (-(g[K0 + 3, i] + g[R0 + 3, i] * Phi4 + g[L0 + 3, i] * Psi4
                + (mu3 * mu3) * (w3 * w3) * (h[3, i] * h[3, i]))
              * z4 / mu4)
        vec[U, i] = J[i] * A4
        for j in range(3):
            rows3[Y_ROW, j, i] = gamma[j, i] - a[j, i]  # eq. (11)

    filter_advance_into(a, gamma, beta, g, OMEGA0, dt, gamma_next)
    observer_input_into_k(obs_kind, obs_gain, K, x, M, C, G, r_obs)
    advance_into_k(z, r_obs, decay, obs_gain, z_next)


@kernel(inline=True)
def paper_law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state):
    """The law on arrays (`fjmj.controllers.law`): `paper_law_packed_into_k` and its results
    copied out of the workspace.

    table = (β(t),); params = `step_params` (the gains packed, the numbers, the chain's
    arrays the law reads and a `PaperWorkspace`'s arrays, overwritten at every call); state =
    (γ (3, n), z (n,)), advanced to t + dt; x_d and ẋ_d are used.

    Returns:
        u (n,) N·m and the diagnostics s, w, zeta (4, n), alpha, gamma, dgamma, y (3, n),
        d_hat, z_obs (n,) and beta (1,), in the order of DIAGNOSTICS.
    """
    g, consts, D, inertia_sum, sign, E, K, J, B, vec, rows3, rows4, square, dM = params
    gamma, z = state
    paper_law_packed_into_k(y, ref[0], ref[1], lower, upper, d_lower, d_upper, table[0], gamma,
                            z, g, consts, D, inertia_sum, sign, E, K, J, B, vec, rows3, rows4,
                            square, dM)
    diagnostics = (rows4[S_ROW].copy(), rows4[W_ROW].copy(), rows4[ZETA].copy(),
                   rows3[ALPHA].copy(), gamma.copy(), rows3[DGAMMA].copy(), rows3[Y_ROW].copy(),
                   vec[D_HAT].copy(), z.copy(), table[:1].copy())
    gamma[:] = rows3[GAMMA_NEXT]
    z[:] = vec[Z_NEXT]
    return vec[U].copy(), diagnostics


@kernel(inline=True)
def paper_step_k(t, y, ref, lower, upper, d_lower, d_upper, table, params, state, u_out, diag):
    """`paper_law_k` in the compiled loop's form (`engine.CompiledLaw.step`), without its
    copies: the workspace's rows go straight into u_out and diag (without views of them,
    each a reference count). Returns the diagnostic width written.
    """
    g, consts, D, inertia_sum, sign, E, K, J, B, vec, rows3, rows4, square, dM = params
    gamma, z = state
    beta = table[0]
    paper_law_packed_into_k(y, ref[0], ref[1], lower, upper, d_lower, d_upper, beta, gamma, z,
                            g, consts, D, inertia_sum, sign, E, K, J, B, vec, rows3, rows4,
                            square, dM)
    put_row2_k(u_out, 0, vec, U)
    o = put_row3_k(diag, 0, rows4, S_ROW)
    o = put_row3_k(diag, o, rows4, W_ROW)
    o = put_row3_k(diag, o, rows4, ZETA)
    o = put_row3_k(diag, o, rows3, ALPHA)
    o = put_k(diag, o, gamma)
    o = put_row3_k(diag, o, rows3, DGAMMA)
    o = put_row3_k(diag, o, rows3, Y_ROW)
    o = put_row2_k(diag, o, vec, D_HAT)
    o = put_k(diag, o, z)
    diag[o] = beta
    for i in range(z.shape[0]):
        for j in range(3):
            gamma[j, i] = rows3[GAMMA_NEXT, j, i]
        z[i] = vec[Z_NEXT, i]
    return o + 1


def step_params(gains: PaperGains, model: dyn.ChainModel, dt: float) -> tuple:
    """The params of `paper_law_k` and `paper_step_k` for one run (gains packed once, a fresh
    workspace)."""
    obs = gains.observer
    c = model.arrays
    n = gains.k.shape[1]
    packed = pack_gains_k(gains.k, gains.r, gains.l, gains.omega, np.empty((15, n)))
    consts = (float(gains.lam), float(c.cos0), float(c.sin0), float(c.gravity), obs.code,
              float(obs.gain), obs.decay(dt), float(dt))
    return (packed, consts, c.D, c.inertia_sum, c.sign, c.E, c.K, c.J, c.B,
            *paper_workspace_k(n))


def beta_table(gains: PaperGains, t: np.ndarray) -> np.ndarray:
    """β on the time grid t (s), (len(t), 1): the law's one input that depends only on t."""
    return scaling(gains, t)[0].reshape(-1, 1)


def initial_state(
    t: float,
    x: np.ndarray,
    ref: np.ndarray,
    bounds: Bounds,
    gains: PaperGains,
    model: dyn.ChainModel,
    *,
    d_hat0: np.ndarray | None = None,
) -> PaperState:
    """γ_j(0) = α_{j-1}(0)/h_j(0) (zero filter error, `zero_filter_error`) and z(0) giving
    d̂(0) = d_hat0 (default 0)."""
    z0 = observers.initial_at(gains.observer, model, x, d_hat0)
    gamma = zero_filter_error(LAW.evaluate, PaperState, t, x, ref, bounds, z0, gains, model)
    return PaperState(gamma=gamma, z=z0)


def zero_filter_error(evaluate, state_type, t: float, y: np.ndarray, ref: np.ndarray,
                      bounds: Bounds, z0: np.ndarray, gains, model: dyn.ChainModel) -> np.ndarray:
    """The filter outputs γ (3, n) with zero filter error at the first sample, γ_j = α_{j-1}/h_j
    (a law of the paper's structure: this module's, `dsc_model`'s).

    α depends on γ (in the paper's law α2 on γ2 through γ̇2 and on γ3 through τ = h3 w3), so γ
    is a fixed point γ = α(γ)/h. It is found by repeated passes in the order j = 2, 3, 4 (a
    few passes reach rounding level; a pass that changes nothing ends the loop). `evaluate`
    is the law's numpy call (t, y, ref, bounds, state, gains, model, dt) -> (u, state,
    diagnostics with "alpha"), with state_type(gamma, z).
    """
    n = model.n
    h = sdf(constrained_quantities(y, ref[0], n), bounds).h
    gamma = np.zeros((3, n))
    for _ in range(100):
        previous = gamma.copy()
        for j in range(3):
            _, _, diag = evaluate(t, y, ref, bounds, state_type(gamma.copy(), z0), gains,
                                  model, 0.0)
            gamma[j] = diag["alpha"][j] / h[j + 1]
        if np.array_equal(gamma, previous):
            break
    return gamma


#: Units by paper step j (row) where rows differ. s_j = v_j / h_j (eq. (6)) has the inverse
#: unit of its state; the paper's backstepping signals w, ζ, α/h, γ, y live in s-space (eqs.
#: (9)-(36)), so they carry the unit of the s_j they are compared with.
DIAGNOSTICS = {
    "s": Diagnostic((4,), ("1/rad", "s/rad", "1/rad", "s/rad")),
    "w": Diagnostic((4,), ("1/rad", "s/rad", "1/rad", "s/rad")),
    "zeta": Diagnostic((4,), ("1/rad", "s/rad", "1/rad", "s/rad")),
    "alpha": Diagnostic((3,), ("rad/s", "rad", "rad/s")),  # α_1..α_3: controls for x2..x4
    # γ_2..γ_4, filter outputs tracking α_{j-1}/h_j
    "gamma": Diagnostic((3,), ("s/rad", "1/rad", "s/rad")),
    "dgamma": Diagnostic((3,), ("1/rad", "1/(rad·s)", "1/rad")),  # γ̇_2..γ̇_4
    "y": Diagnostic((3,), ("s/rad", "1/rad", "s/rad")),  # y_j = γ_j - α_{j-1}/h_j, eq. (11)
    "d_hat": Diagnostic((), ("N·m",)),
    "z_obs": Diagnostic((), ("N·m",)),
    "beta": Diagnostic(None, ("1",)),
}

SUMMARY = ("the paper's NDO + SDF + filtered-backstepping law, eqs. (6)-(36), as printed "
           "with its errata")

LAW = Law(kind="paper", summary=SUMMARY, gains=PaperGains, kernel=paper_law_k,
          diagnostics=DIAGNOSTICS, params=step_params, initial=initial_state, table=beta_table,
          step=paper_step_k)


def transformed_rates(
    x: np.ndarray,
    ref: np.ndarray,
    bounds: Bounds,
    model: dyn.ChainModel,
    u: np.ndarray,
    d: np.ndarray,
) -> np.ndarray:
    """ṡ from eq. (7) (with erratum 4, d̂ + e = d), shape (4, n); used to test the transform."""
    n = model.n
    q, dq, theta, dtheta = dyn.split_state(x, n)
    s, mu, nu, h = sdf(constrained_quantities(x, ref[0], n), bounds)
    delta = h[2] * s[2]  # = x3
    M = dyn.mass_matrix(model, q)
    rhs = -dyn.coriolis_matrix(model, q, dq) @ dq - dyn.gravity_vector(model, q) \
        - model.K * (q - delta) + d
    out = np.empty((4, n))
    out[0] = mu[0] * (h[1] * s[1] - ref[1]) + nu[0]
    out[1] = mu[1] * np.linalg.solve(M, rhs) + nu[1]
    out[2] = mu[2] * h[3] * s[3] + nu[2]
    out[3] = mu[3] * (-model.B * dtheta + model.K * (q - theta) + u) / model.J + nu[3]
    return out


def design_conditions(gains: PaperGains, h: np.ndarray, beta: np.ndarray) -> list[dict]:
    """The theorem's parameter conditions along a trajectory.

    Args:
        gains: design parameters.
        h: (T, 4, n) h_j along the run.
        beta: (T,) β along the run.

    Returns:
        One dict per condition: name, equation, worst margin (over time and joints; > 0 means
        it holds), the joint and time index of the worst, and whether it held throughout.
        Conditions: after eq. (18) 1/ω2 ≥ h2⁴/(2r1) + 1/4 + λ²/β + ω*2; after eq. (25)
        1/ω3 ≥ 1/4 + λ²/β + ω*3; after eq. (31) 1/ω4 ≥ h4⁴/(2r3) + 1/4 + λ²/β + ω*4; below
        eq. (40) ω*3 - h̄3/(2r2) > 0 with h̄3 ≥ h3²; and k_ji > 0. ω* > 0 is required, so the
        margin is the largest admissible ω*.
    """
    lam2_beta = (gains.lam**2 / beta)[:, None]
    om, r = gains.omega, gains.r
    w2 = 1 / om[0] - (h[:, 1] ** 4 / (2 * r[0]) + 0.25 + lam2_beta)
    w3 = 1 / om[1] - (0.25 + lam2_beta)
    w4 = 1 / om[2] - (h[:, 3] ** 4 / (2 * r[2]) + 0.25 + lam2_beta)
    w3_updated = w3 - h[:, 2] ** 2 / (2 * r[1])
    k_margin = np.broadcast_to(gains.k.min(axis=0), w2.shape)
    rows = []
    for name, eq, margin in [
        ("omega*_2 > 0", "after (18)", w2),
        ("omega*_3 > 0", "after (25)", w3),
        ("omega*_4 > 0", "after (31)", w4),
        ("omega*_3 - h3^2/(2 r2) > 0", "below (40)", w3_updated),
        ("k_ji > 0", "(18), (25), (31), (36)", k_margin),
    ]:
        idx = np.unravel_index(int(np.argmin(margin)), margin.shape)
        rows.append({
            "condition": name,
            "equation": eq,
            "worst_margin": float(margin[idx]),
            "joint": int(idx[1]) + 1,
            "sample": int(idx[0]),
            "held": bool(np.all(margin > 0)),
        })
    return rows
