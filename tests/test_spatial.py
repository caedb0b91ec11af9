"""The spatial algorithms (`fjmj.chain.spatial`: CRBA, RNEA) reproduce the planar closed form
(`fjmj.dynamics`) on every planar arm fjmj ships and on random planar chains, and their
compiled twins give the same bits.

Tolerance: ≤ 1e-12 relative to the largest entry (issue 19). Both sides are sums of O(n²)
products of O(1) numbers taken in different orders, so they differ by a few n² ulps
(n ≤ 7: about 50 · 2.2e-16 ≈ 1e-14 relative); 1e-12 leaves a margin of 100 and still fails
on any wrong term (a missing product is O(1) relative).
"""

from pathlib import Path

import numpy as np
import pytest

from fjmj import compiled, crosscheck, dynamics, kinematics
from fjmj.chain import spatial
from fjmj.params import RobotParams
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted(p for p in (ROOT / "scenarios").rglob("*.toml") if "tuning" not in p.parts)
RTOL = 1e-12


def _close(a, b, what: str, scale: float | None = None) -> None:
    """a = b to RTOL relative to `scale` (the largest entry of b by default)."""
    if scale is None:
        scale = max(float(np.max(np.abs(b), initial=0.0)), 1e-300)
    err = float(np.max(np.abs(np.asarray(a) - b), initial=0.0)) / scale
    assert err <= RTOL, f"{what}: relative error {err:.3g}"


def _planar(params: RobotParams, states: int, seed: int) -> None:
    c = spatial.from_planar(params)
    rng = np.random.default_rng(seed)
    n = params.n
    for _ in range(states):
        q, dq, ddq = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n), rng.normal(0, 5, n)
        M = dynamics.mass_matrix(params, q)
        G = dynamics.gravity_vector(params, q)
        bias = dynamics.coriolis_matrix(params, q, dq) @ dq + G
        _close(spatial.crba_k(c, q), M, "M")
        _close(spatial.gravity_k(c, q), G, "G")
        _close(spatial.bias_k(c, q, dq), bias, "C q̇ + G")
        _close(spatial.rnea_k(c, q, dq, ddq), M @ ddq + bias, "M q̈ + C q̇ + G")
        # link i's frame origin is joint i + 1, its point (l_i, 0, 0) the tip of link i + 1
        joints = kinematics.joint_positions(params, q)
        _close(spatial.frames_k(c, q)[1], joints[:n], "joint positions")
        _close(spatial.point_k(c, q, n - 1, np.array([params.length[-1], 0.0, 0.0])),
               joints[n], "tip")


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_spatial_algorithms_reproduce_every_shipped_planar_arm(path):
    _planar(load_scenario(path).params, states=10, seed=0)


@pytest.mark.parametrize("n", range(1, 8))
def test_spatial_algorithms_reproduce_random_planar_chains(n):
    rng = np.random.default_rng(100 + n)
    for distribution in ("point", "rod", "general"):
        for zero_angle in ("down", "horizontal"):
            for gravity in (9.81, 0.0):
                length = rng.uniform(0.2, 1.5, n)
                extra = {} if distribution != "general" else {
                    "com": length * rng.uniform(0.1, 0.9, n),
                    "inertia": rng.uniform(0.01, 0.5, n)}
                params = RobotParams(
                    mass=rng.uniform(0.3, 3.0, n), length=length,
                    stiffness=np.full(n, 100.0), rotor_inertia=np.full(n, 0.5),
                    rotor_damping=np.full(n, 0.1), gravity=gravity,
                    mass_distribution=distribution, zero_angle=zero_angle, **extra)
                _planar(params, states=4, seed=n)


def test_a_wrong_spatial_term_is_caught():
    # The check can fail: a chain whose COM is moved off the link by 1 mm is not the planar
    # closed form (its gravity and M move by far more than the tolerance).
    params = load_scenario(ROOT / "scenarios" / "paper_2link.toml").params
    c = spatial.from_planar(params)
    moved = c._replace(com=c.com + np.array([0.001, 0.0, 0.0]))
    q = np.array([0.3, -0.7])
    with pytest.raises(AssertionError):
        _close(spatial.gravity_k(moved, q), dynamics.gravity_vector(params, q), "G")
    with pytest.raises(AssertionError):
        _close(spatial.crba_k(moved, q), dynamics.mass_matrix(params, q), "M")


def test_a_spatial_chain_is_checked():
    with pytest.raises(ValueError, match="axis: every joint axis must be non-zero"):
        spatial.chain(np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 3)), [1.0],
                      np.zeros((1, 3)), np.eye(3)[None], [0.0, 0.0, -9.81])
    with pytest.raises(ValueError, match=r"offset: expected shape \(2, 3\)"):
        spatial.chain(np.broadcast_to(np.eye(3), (2, 3, 3)), np.zeros((1, 3)),
                      np.ones((2, 3)), [1.0, 1.0], np.zeros((2, 3)),
                      np.broadcast_to(np.eye(3), (2, 3, 3)), [0.0, 0.0, -9.81])


@pytest.mark.parametrize("n", [1, 4, 7])
def test_rnea_and_crba_agree_on_random_spatial_chains(n):
    # On a chain with no planar twin, the two algorithms witness each other: RNEA's τ at q̈
    # is CRBA's M q̈ plus RNEA's bias, M is symmetric positive definite, and the bias is
    # quadratic in q̇ beyond gravity (C(q, s q̇) s q̇ = s² C q̇ q̇).
    rng = np.random.default_rng(n)
    c = crosscheck.random_spatial_chain(rng, n)
    for _ in range(5):
        q, dq, ddq = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n), rng.normal(0, 5, n)
        M = spatial.crba_k(c, q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0.0
        bias, gravity = spatial.bias_k(c, q, dq), spatial.gravity_k(c, q)
        _close(spatial.rnea_k(c, q, dq, ddq), M @ ddq + bias, "M q̈ + bias")
        # relative to the size of its terms, ‖M‖ ‖3 q̇‖² (a one-joint chain has none: 0 ± ulps)
        _close(spatial.bias_k(c, q, 3.0 * dq) - gravity, 9.0 * (bias - gravity), "C q̇ q̇",
               scale=float(np.abs(M).max() * 9.0 * (dq @ dq)))


@pytest.mark.skipif(not compiled.available(), reason="numba is not installed")
def test_the_compiled_twins_give_the_same_bits():
    rng = np.random.default_rng(7)
    c = crosscheck.random_spatial_chain(rng, 5)
    q, dq, ddq = rng.normal(size=5), rng.normal(size=5), rng.normal(size=5)
    for kern, args in ((spatial.crba_k, (q,)), (spatial.rnea_k, (q, dq, ddq)),
                       (spatial.bias_k, (q, dq)), (spatial.gravity_k, (q,))):
        np.testing.assert_array_equal(compiled.jit(kern)(c, *args), kern(c, *args),
                                      err_msg=kern.__name__)


def _q_jet(rng, n: int) -> np.ndarray:
    return np.stack([rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n), rng.normal(0, 5, n),
                     rng.normal(0, 10, n), rng.normal(0, 20, n)])


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_the_spatial_torque_jet_is_the_planar_one(path):
    from fjmj.inverse_dynamics import torque_jet

    params = load_scenario(path).params
    c = spatial.from_planar(params)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q_jet = _q_jet(rng, params.n)
        expected = torque_jet(dynamics.ChainModel.from_params(params), q_jet)
        got = spatial.torque_jet(c, q_jet)
        for k, what in enumerate(("τ", "τ̇", "τ̈")):
            _close(got[k], expected[k], what)


@pytest.mark.parametrize("n", [1, 3, 7])
def test_the_spatial_torque_jet_is_the_derivative_of_rnea(n):
    # Against central differences of RNEA along q(t) = Σ q_k t^k / k!, a sanity witness: with
    # h = 1e-4 their error is h²/6 ‖τ⁽³⁾‖ (h²/12 ‖τ⁽⁴⁾‖ for τ̈; these derivatives reach a few
    # thousand here, so about 1e-5 absolute) plus 4 eps ‖τ‖/h² from rounding (1e-7 ‖τ‖); 1e-5
    # of the jet's scale holds both with room, and a wrong term in the jet is O(1).
    rng = np.random.default_rng(n)
    c = crosscheck.random_spatial_chain(rng, n)
    q_jet = _q_jet(rng, n)
    factorial = np.array([1.0, 1.0, 2.0, 6.0, 24.0])

    def along(t: float) -> np.ndarray:
        powers = t ** np.arange(5)
        q = (q_jet / factorial[:, None] * powers[:, None]).sum(axis=0)
        dq = (q_jet[1:] / factorial[:4, None] * powers[:4, None]).sum(axis=0)
        ddq = (q_jet[2:] / factorial[:3, None] * powers[:3, None]).sum(axis=0)
        return spatial.rnea_k(c, q, dq, ddq)

    jet = spatial.torque_jet(c, q_jet)
    _close(jet[0], along(0.0), "τ")
    scale = float(np.abs(jet).max())
    errors = []
    for h in (1e-3, 1e-4):
        first = (along(h) - along(-h)) / (2 * h)
        second = (along(h) - 2 * along(0.0) + along(-h)) / (h * h)
        errors.append((np.abs(jet[1] - first).max(), np.abs(jet[2] - second).max()))
    assert max(errors[1]) <= 1e-5 * scale
    # and what is left is the differences' own truncation: it shrinks as h² (100× for 10×)
    for coarse, fine in zip(*errors, strict=True):
        assert 50.0 <= coarse / fine <= 200.0
