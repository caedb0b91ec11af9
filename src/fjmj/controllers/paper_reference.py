"""The paper's law, eqs. (5)-(36), written equation by equation in plain numpy.

`paper_law_reference` is the readable form of `fjmj.controllers.paper.LAW.evaluate`: same
arguments, same results, same diagnostics, but vectorised over the joints and ordered as the
paper prints the design (NDO, SDF transform, filters, steps 1-4), each line or group tagged with
its equation number. The fast form (`paper.paper_law_packed_into_k`: scalar loops over packed
rows, compiled by numba) is tested against it, as MuJoCo keeps ``py_rollout`` beside
``rollout``. It is never on the simulation path.

Notation: index j = 1..4 of the paper is the variable suffix (s1..s4, mu1..mu4, ...); each such
name is an (n,) array over joints i. Bounds, s, w, ζ, μ, ν, h are (4, n) with row j - 1 for
step j; γ and the filter quantities are (3, n) with rows j = 2, 3, 4.

It applies the errata and choices of `fjmj.controllers.paper` (see its docstring and
../shared/paper/README.md): x4 = ẋ3 (eq. (2)); -F_j1 < x_j < F_j2 (eq. (3)); eq. (7) read with
d̂ + e inside M⁻¹(...); (Ḟ_j2 - Ḟ_j1) in ν_j; eq. (9) as ω γ̇ = [β(α/h - γ)]³; h_ij = h_ji and
μ_i1 = μ_1i (eqs. (11), (14)); the first ζ2 of eq. (29) is ζ3. The filters and the observer
are advanced over the control period by the exact solutions of their ODEs with their inputs
held.

It calls no kernel of the law; M, C and G come from `fjmj.dynamics` (tested against MuJoCo on
their own).
"""

from __future__ import annotations

import numpy as np

from fjmj import dynamics as dyn
from fjmj.constraints import Bounds
from fjmj.controllers.paper import PaperGains, PaperState


def paper_law_reference(t: float, x: np.ndarray, ref: np.ndarray, bounds: Bounds,
                        state: PaperState, gains: PaperGains, model: dyn.ChainModel,
                        dt: float) -> tuple[np.ndarray, PaperState, dict[str, np.ndarray]]:
    """One evaluation of the law and one step of its filters and observer, eq. by eq.

    Args:
        t: s, time.
        x: (4n,) measured state (x1, x2, x3, x4) = (q, q̇, θ, θ̇) in rad, rad/s, rad, rad/s;
            it must lie inside the constraints.
        ref: (5, n) x_d (rad) and its derivatives (only x_d and ẋ_d are used).
        bounds: F_j1, F_j2 and Ḟ_j1, Ḟ_j2 at t, each (4, n), in the units of each state.
        state: γ (3, n) and the observer's z ((n,), N·m) at t.
        gains: design parameters (k, r, l, ω, λ, H and the observer).
        model: the analytic chain (M, C, G, K, J, B).
        dt: s, control period: how far the filters and the observer are advanced.

    Returns:
        u (n,) N·m; the state at t + dt; the diagnostics of `paper.LAW.evaluate`: s, w, zeta
        (4, n), alpha, gamma, dgamma, y (3, n), d_hat (n,) N·m, z_obs (n,) N·m (z at t), beta
        (0-d array).
    """
    n = model.n
    x = np.asarray(x, dtype=np.float64)
    x1, x2, x3, x4 = dyn.split_state(x, n)  # eq. (2): q, q̇, θ, θ̇
    x_d, dx_d = ref[0], ref[1]
    K, J, B = model.K, model.J, model.B  # diagonals of eq. (1), (n,) each
    M = dyn.mass_matrix(model, x1)
    C = dyn.coriolis_matrix(model, x1, x2)
    G = dyn.gravity_vector(model, x1)

    # Eq. (5), the NDO: d̂ = z + p(x), ż = -l g2 z - l (g2 p + f + g1 u). With l = [0, M, 0, 0]
    # and p = M x2 (its second block), l g2 = I and l g1 = 0, so
    # ż = -z + (-M x2 + C x2 + G + K(x1 - x3)): ż = -c z + r with c = 1. "exact" is the
    # momentum-consistent form d̂ = z + c M x2, r = c(-c M x2 - Cᵀ x2 + G + K(x1 - x3));
    # "none" estimates nothing (d̂ = 0, r = 0).
    obs = gains.observer
    c = obs.gain
    p = M @ x2
    spring = K * (x1 - x3)
    if obs.kind == "paper":
        d_hat = state.z + p
        r_obs = -p + C @ x2 + G + spring
    elif obs.kind == "exact":
        d_hat = state.z + c * p
        r_obs = c * (-c * p - C.T @ x2 + G + spring)
    else:
        d_hat = np.zeros(n)
        r_obs = np.zeros(n)

    # Eq. (6) and the rates below eq. (7) (ν with Ḟ_j2 - Ḟ_j1): the constrained quantities are
    # z1 = x1 - x_d and x2, x3, x4 (eq. (3)).
    F1, F2 = bounds.lower, bounds.upper
    dF1, dF2 = bounds.d_lower, bounds.d_upper
    v = np.stack([x1 - x_d, x2, x3, x4])
    h = (F1 + v) * (F2 - v)
    s = v / h
    mu = (F1 * F2 + v**2) / h**2
    nu = -((dF1 * F2 + F1 * dF2 + (dF2 - dF1) * v) * v) / h**2
    _, h2, h3, h4 = h
    mu1, mu2, mu3, mu4 = mu
    nu1, nu2, nu3, nu4 = nu

    # The scaling function, below eq. (7): β(t) = H tanh((1 + λt)/H).
    lam, H = gains.lam, gains.H
    beta = float(H * np.tanh((1.0 + lam * t) / H))

    # Eqs. (8) and (10): w1 = s1, w_j = s_j - γ_j (j = 2, 3, 4); ζ_j = β w_j.
    gamma = state.gamma
    gamma2, gamma3, gamma4 = gamma
    w = s - np.concatenate([np.zeros((1, n)), gamma])
    zeta = beta * w
    w1, w2, w3, w4 = w
    zeta1, zeta2, zeta3, zeta4 = zeta

    k1, k2, k3, k4 = gains.k
    r1, r2, r3, r4 = gains.r
    l1, l2, l3, l4 = gains.l
    omega2, omega3, omega4 = gains.omega

    # Step 1, eqs. (17)-(18).
    Phi1 = mu1**2 * (dx_d**2 + 2.0)  # below (17)
    Psi1 = nu1**2 + lam**2 * w1**2  # below (17)
    alpha1 = -(k1 + r1 * Phi1 + l1 * Psi1) * zeta1 / mu1  # (18), α1 = A1
    dgamma2 = (beta * (alpha1 / h2 - gamma2)) ** 3 / omega2  # (9), j = 2

    # Step 2, eqs. (22)-(25).
    Gamma1 = np.linalg.solve(M, -C @ x2 - G - K * x1 + d_hat)  # below (22)
    tau = h3 * w3  # below (22)
    Phi2 = 3.0 * mu2**2 + Gamma1**2 * mu2**2  # below (23)
    Psi2 = nu2**2 + dgamma2**2 + lam**2 * w2**2  # below (23)
    A2 = (-(k2 + r2 * Phi2 + l2 * Psi2 + mu1**2 * w1**2 * h2**2) * zeta2 / mu2
          - beta * mu2 * zeta2 * (tau @ tau))  # (25)
    alpha2 = (M @ A2) / K  # (24), α2 = K⁻¹ M A2 with K diagonal
    dgamma3 = (beta * (alpha2 / h3 - gamma3)) ** 3 / omega3  # (9), j = 3

    # Step 3, eqs. (29)-(31) (erratum: the first ζ2 of (29) is ζ3).
    Phi3 = 2.0 * mu3**2  # below (30)
    Psi3 = nu3**2 + dgamma3**2 + lam**2 * w3**2  # below (30)
    alpha3 = -(k3 + r3 * Phi3 + l3 * Psi3) * zeta3 / mu3  # (31), α3 = A3
    dgamma4 = (beta * (alpha3 / h4 - gamma4)) ** 3 / omega4  # (9), j = 4

    # Step 4, eqs. (34)-(36).
    Gamma2 = (-B * x4 + K * (x1 - x3)) / J  # below (34)
    Phi4 = mu4**2 * Gamma2**2  # below (35)
    Psi4 = nu4**2 + dgamma4**2 + lam**2 * w4**2  # below (35)
    A4 = -(k4 + r4 * Phi4 + l4 * Psi4 + mu3**2 * w3**2 * h4**2) * zeta4 / mu4  # (36)
    u = J * A4  # (36), u = J A4

    # Eq. (11): y_j = γ_j - α_{j-1}/h_j, the filter errors.
    alpha = np.stack([alpha1, alpha2, alpha3])
    a = alpha / h[1:]
    y = gamma - a

    # Eq. (9) over dt with a = α/h and β held: with e = γ - a (= y), ė = -(β³/ω) e³, solved
    # exactly, e(dt) = e / sqrt(1 + 2 β³ e² dt / ω).
    gamma_next = a + y / np.sqrt(1.0 + 2.0 * beta**3 * y**2 * dt / gains.omega)
    # Eq. (5) over dt with r held: z(dt) = e^{-c dt} z + (1 - e^{-c dt}) r / c.
    decay = np.exp(-c * dt)
    z_next = decay * state.z + (1.0 - decay) * r_obs / c

    diag = {
        "s": s, "w": w, "zeta": zeta,
        "alpha": alpha,
        "gamma": gamma.copy(),
        "dgamma": np.stack([dgamma2, dgamma3, dgamma4]),
        "y": y,
        "d_hat": d_hat,
        "z_obs": state.z.copy(),
        "beta": np.array(beta),
    }
    return u, PaperState(gamma=gamma_next, z=z_next), diag
