"""The packed paper law against its readable reference, eqs. (5)-(36) (`paper_reference`).

`paper.LAW.evaluate` (the packed kernel `paper_law_packed_into_k`, run uncompiled) and its
compiled twin are compared with `paper_law_reference` at random states inside the
constraints: u, the state at t + dt and every diagnostic, on the paper's 2-link arm and a
3-link arm, with constant, shrinking and skewed bounds, for every observer kind.
"""

import functools
import itertools
import zlib

import numpy as np
import pytest

from fjmj import compiled, observers
from fjmj import dynamics as dyn
from fjmj.constraints import Bounds, ConstantBounds, ExponentialFunnel
from fjmj.controllers import paper
from fjmj.controllers.paper_reference import paper_law_reference
from fjmj.params import RobotParams, paper_2link
from fjmj.references import Sine

#: fjmj.params has no 3-link preset: this is the arm of scenarios/suite/arm3.toml, with the
#: horizontal zero angle (the 2-link preset hangs down), so both gravity branches are covered.
ARM3 = RobotParams(mass=[1.0, 0.7, 0.4], length=[0.5, 0.375, 0.25],
                   stiffness=[200.0, 150.0, 100.0], rotor_inertia=[0.1, 0.075, 0.05],
                   rotor_damping=[0.1, 0.1, 0.1], mass_distribution="point", gravity=9.8,
                   zero_angle="horizontal", rotor_placement="reduced")
ARMS = {"paper_2link": paper_2link(), "arm3": ARM3}
OBSERVERS = {"paper": observers.ObserverParams(kind="paper", gain=1.0),
             "exact": observers.ObserverParams(kind="exact", gain=3.0),
             "none": observers.ObserverParams(kind="none")}
BOUNDS = ("constant", "funnel", "skewed")
CASES = list(itertools.product(ARMS, BOUNDS, OBSERVERS))
DRAWS = 50
DT = 1e-3  # s
#: Each constrained quantity is drawn uniformly on (-FRAC F_j1, FRAC F_j2). Nearer the bounds
#: μ ~ 1/h² and the stiff filters (ω down to 1e-4 s, cubed errors) give u beyond 1e100.
FRAC = 0.6

#: Tolerance. The two forms evaluate the same expressions in a different order: Γ1 = M⁻¹(...)
#: by LAPACK's LU (np.linalg.solve) against the kernel's elimination, C q̇, M q̇, M A2 and τᵀτ
#: by BLAS against sums in order, (·)³ by pow against e·e·e. Each differs by a few ulp times
#: the condition of its expression (cond(M) up to 34 and 191 on the two arms). The chain then
#: amplifies them: y_j = γ_j - α_{j-1}/h_j cancels, γ̇_j = (β y_j)³/ω_j triples a relative
#: error and Ψ_j (+ γ̇_j²) doubles it, so `scales` carries an error along the chain to first
#: order (against the plain magnitude of u the discrepancy reached 1.3e-10, where γ4 and
#: α3/h4 agree to 0.7 %). Largest discrepancies measured over these draws, relative to `scales`:
#: α, y, γ̇ 5.3e-15 (24 ulp); u 1.9e-15; γ(t + dt) 9.5e-16; d̂ 4.0e-16; z(t + dt) 1.7e-17;
#: s, w, ζ (and the inputs γ, z, β passed through) equal bit for bit. RTOL is about ten times
#: the largest.
RTOL = 5e-14


def bounds_at(kind: str, n: int, t: float, rng: np.random.Generator) -> Bounds:
    """The bounds at t: constant and asymmetric (F_j1 = 4, F_j2 = 6), the exponential funnel
    (5 -> 1.5 at 0.7/s), or skewed: F_j1, F_j2 in (1, 6) and Ḟ_j1, Ḟ_j2 drawn apart, so that
    the (Ḟ_j2 - Ḟ_j1) term of ν (erratum 5) is not zero."""
    if kind == "constant":
        return ConstantBounds(n=n, lower=4.0, upper=6.0).evaluate(t)
    if kind == "funnel":
        return ExponentialFunnel(n=n, initial=5.0, final=1.5, rate=0.7).evaluate(t)
    zero = np.zeros((4, n))
    return Bounds(rng.uniform(1.0, 6.0, (4, n)), rng.uniform(1.0, 6.0, (4, n)),
                  rng.normal(0.0, 2.0, (4, n)), rng.normal(0.0, 2.0, (4, n)), zero, zero)


@functools.cache
def draws(arm: str, bounds: str, observer: str) -> tuple:
    """DRAWS argument tuples of the law (seeded by the case's name): t in (0, 4) s, the state
    inside the constraints (see FRAC), d̂ ~ N(0, 2) N·m (z from it), and γ near the filters'
    targets: the fixed point γ = α(γ)/h of `paper.initial_state`, each entry times
    1 + N(0, 1) 10^U(-15, -1), so the filter errors y range from rounding level to large
    (α moves with γ).

    A state where that fixed point is not finite (its iteration diverges: the τᵀτ term of
    α2 is quadratic in γ3) is drawn again.
    """
    rng = np.random.default_rng(zlib.crc32(f"{arm}/{bounds}/{observer}".encode()))
    params = ARMS[arm]
    n = params.n
    model = dyn.ChainModel.from_params(params)
    gains = paper.PaperGains(n=n, observer=OBSERVERS[observer])
    reference = Sine(n=n, amplitude=0.5, frequency=1.0)
    out = []
    while len(out) < DRAWS:
        t = rng.uniform(0.0, 4.0)
        b = bounds_at(bounds, n, t, rng)
        ref = reference.derivatives(t)
        v = rng.uniform(-FRAC * b.lower, FRAC * b.upper)  # z1, x2, x3, x4
        x = np.concatenate([ref[0] + v[0], v[1], v[2], v[3]])
        with np.errstate(all="ignore"):
            start = paper.initial_state(t, x, ref, b, gains, model,
                                        d_hat0=rng.normal(0.0, 2.0, n))
        if not np.all(np.isfinite(start.gamma)):
            continue
        shape = start.gamma.shape
        gamma = start.gamma * (1.0 + rng.normal(size=shape) * 10.0 ** rng.uniform(-15, -1, shape))
        out.append((t, x, ref, b, paper.PaperState(gamma, start.z), gains, model, DT))
    return tuple(out)


def scales(args, u, next_state: paper.PaperState, diag: dict) -> dict[str, np.ndarray]:
    """The magnitude each of the reference's results (u, the state at t + dt, diag) is
    compared at (RTOL times it), per element.

    By default the largest magnitude in its row (the joints are coupled through M⁻¹, M A2,
    C q̇ and τᵀτ), over the operands as well where the result can cancel them (d̂ = z + c M q̇,
    z(t + dt) = e^{-c dt} z + ...: |z|). Along the filter chain the error is carried to first
    order, row j = 2, 3, 4 in turn: a_j = α_{j-1}/h_j at S_α/|h|; y_j = γ_j - a_j at S_a + |y|
    (γ is an input, exact); γ̇_j = (β y_j)³/ω_j at |γ̇| + 3 β³ y² S_y/ω; γ(t + dt) at
    S_a + S_y + |γ(t + dt)|; and α2 (through Ψ2 in A2 and M A2/K), α3 (Ψ3) and u (Ψ4) add
    |∂/∂γ̇| S_γ̇ = 2 l |γ̇ ζ/μ| S_γ̇ (times J for u).
    """
    _, x, ref, b, state, gains, model, _ = args
    n = model.n

    def row(*arrays):
        a = np.max([np.abs(np.atleast_1d(v)) for v in arrays], axis=0)
        return np.broadcast_to(np.max(a, axis=-1, keepdims=True), a.shape)

    v = np.stack([x[:n] - ref[0], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]])
    h = (b.lower + v) * (b.upper - v)
    mu = (b.lower * b.upper + v * v) / (h * h)
    beta, y, dgamma, zeta = float(diag["beta"]), diag["y"], diag["dgamma"], diag["zeta"]
    l, omega = gains.l, gains.omega
    M = np.abs(dyn.mass_matrix(model, x[:n]))
    s_alpha, s_a, s_y, s_dgamma = (np.zeros((3, n)) for _ in range(4))
    for j in range(3):  # rows of γ_{j+2}: α_{j+1}, a, y, γ̇
        s_alpha[j] = row(diag["alpha"][j])
        if j > 0:  # α2 and α3 through γ̇2 and γ̇3 in Ψ2 and Ψ3
            d = 2.0 * l[j] * np.abs(dgamma[j - 1] * zeta[j] / mu[j]) * s_dgamma[j - 1]
            s_alpha[j] += M @ d / model.K if j == 1 else d
        s_a[j] = s_alpha[j] / np.abs(h[j + 1])
        s_y[j] = s_a[j] + np.abs(y[j])
        s_dgamma[j] = np.abs(dgamma[j]) + 3.0 * beta**3 * y[j] ** 2 * s_y[j] / omega[j]
    s_u = row(u) + 2.0 * model.J * l[3] * np.abs(dgamma[2] * zeta[3] / mu[3]) * s_dgamma[2]
    out = {"u": s_u, "alpha": s_alpha, "y": s_y, "dgamma": s_dgamma,
           "gamma_next": s_a + s_y + np.abs(next_state.gamma),
           "d_hat": row(diag["d_hat"], state.z), "z_next": row(next_state.z, state.z)}
    for key in ("s", "w", "zeta", "gamma", "z_obs", "beta"):
        out[key] = row(diag[key])
    return out


def worst_discrepancy(args, got, want) -> dict[str, float]:
    """max |got - want| / scale per result, for got and want = (u, next state, diagnostics);
    asserts the diagnostics' keys match and every value is finite."""
    (u_got, next_got, diag_got), (u, next_state, diag) = got, want
    assert diag_got.keys() == diag.keys()
    scale = scales(args, u, next_state, diag)
    pairs = {"u": (u_got, u), "gamma_next": (next_got.gamma, next_state.gamma),
             "z_next": (next_got.z, next_state.z)}
    pairs.update({key: (diag_got[key], diag[key]) for key in diag})
    worst = {}
    for key, (g, w) in pairs.items():
        g, w = np.atleast_1d(g), np.atleast_1d(w)
        assert g.shape == w.shape, key
        assert np.all(np.isfinite(w)) and np.all(np.isfinite(g)), key
        diff = np.abs(g - w)
        with np.errstate(divide="ignore"):  # a difference where the scale is 0: inf, caught
            ratio = np.divide(diff, scale[key], out=np.zeros_like(diff), where=diff != 0.0)
        worst[key] = float(np.max(ratio))
    return worst


def assert_close(args, got, want) -> None:
    worst = worst_discrepancy(args, got, want)
    bad = {key: value for key, value in worst.items() if value > RTOL}
    assert not bad, f"beyond RTOL = {RTOL:g} at t = {args[0]}, x = {args[1]}: {bad}"


@pytest.mark.parametrize(("arm", "bounds", "observer"), CASES)
def test_packed_law_matches_the_reference(arm, bounds, observer):
    for args in draws(arm, bounds, observer):
        assert_close(args, paper.LAW.evaluate(*args), paper_law_reference(*args))


def kernel_args(args) -> tuple:
    """The arguments of `paper.paper_law_k` for the law's arguments (the state copied: the
    kernel advances it in place)."""
    t, x, ref, b, state, gains, model, dt = args
    return (x, ref, b.lower, b.upper, b.d_lower, b.d_upper, paper.LAW.rows(gains, [t])[0],
            paper.step_params(gains, model, dt), (state.gamma.copy(), state.z.copy()))


@pytest.mark.skipif(not compiled.available(), reason="numba is not installed")
@pytest.mark.parametrize(("arm", "observer"), list(itertools.product(ARMS, OBSERVERS)))
def test_compiled_kernel_matches_the_reference(arm, observer):
    """The compiled twin of `paper_law_k` equals the uncompiled kernel bit for bit (as the
    project states for every kernel), its state too, and so the reference within RTOL; 10
    draws per bounds."""
    twin = compiled.jit(paper.paper_law_k)
    for bounds in BOUNDS:
        for args in draws(arm, bounds, observer)[:10]:
            kargs, want_args = kernel_args(args), kernel_args(args)
            u, diagnostics = twin(*kargs)
            want_u, want_diagnostics = paper.paper_law_k(*want_args)
            np.testing.assert_array_equal(u, want_u)
            for g, w in zip((*diagnostics, *kargs[-1]), (*want_diagnostics, *want_args[-1]),
                            strict=True):
                np.testing.assert_array_equal(g, w)
            n = args[6].n
            diag = {name: np.asarray(a).reshape(() if d.shape is None else (*d.shape, n))
                    for (name, d), a in zip(paper.DIAGNOSTICS.items(), diagnostics,
                                            strict=True)}
            assert_close(args, (u, paper.PaperState(*kargs[-1]), diag),
                         paper_law_reference(*args))
