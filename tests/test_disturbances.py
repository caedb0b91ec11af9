"""Disturbance signals and their exact mapping onto MuJoCo through xfrc_applied."""

import mujoco
import numpy as np
import pytest

from fjmj import crosscheck as cc
from fjmj import disturbances as dist
from fjmj import kinematics as kin
from fjmj.params import paper_2link
from fjmj.plant import MujocoPlant

from .conftest import EPS

SIGNALS = [
    dist.PaperDecay(n=3),
    dist.Constant(n=3, level=[1.0, -2.0, 0.5]),
    dist.Step(n=3, time=0.7, before=0.0, after=[1.0, 2.0, 3.0]),
    dist.Sinusoid(n=3, amplitude=[1.0, 0.5, 2.0], frequency=[0.3, 1.0, 2.0], phase=0.4),
    dist.BandLimitedNoise(n=3, std=0.5, cutoff=3.0, seed=11),
]


@pytest.mark.parametrize("signal", SIGNALS, ids=lambda s: type(s).__name__)
def test_rate_is_the_derivative_of_value(signal):
    """Central difference, h = 1e-5 s: error h²/6 |d'''| + eps|d|/h, far below 1e-6 here."""
    h = 1e-5
    for t in np.linspace(0.05, 4.0, 17):
        if isinstance(signal, dist.Step) and abs(t - signal.time) < 2 * h:
            continue
        fd = (signal.value(t + h) - signal.value(t - h)) / (2 * h)
        np.testing.assert_allclose(signal.rate(t), fd, rtol=0, atol=1e-6)
        assert signal.value(t).shape == (3,)


def test_paper_signal_values():
    s = dist.PaperDecay(n=2)
    np.testing.assert_array_equal(s.value(0.0), [2.0, 2.0])
    np.testing.assert_array_equal(s.value(1.0), [1.5, 1.5])
    np.testing.assert_array_equal(s.rate(1.0), [-0.25, -0.25])


def test_noise_is_seeded_and_has_the_requested_rms():
    a = dist.BandLimitedNoise(n=2, std=0.5, seed=3, components=64)
    b = dist.BandLimitedNoise(n=2, std=0.5, seed=3, components=64)
    c = dist.BandLimitedNoise(n=2, std=0.5, seed=4, components=64)
    ts = np.linspace(0, 200, 20001)
    va = np.array([a.value(t) for t in ts])
    np.testing.assert_array_equal(va, np.array([b.value(t) for t in ts]))
    assert not np.array_equal(va[:100], np.array([c.value(t) for t in ts[:100]]))
    # RMS of a sum of 64 unit-RMS-share sinusoids over 200 s: within 10 % of std.
    np.testing.assert_allclose(np.sqrt((va**2).mean(axis=0)), 0.5, rtol=0.1)


@pytest.mark.parametrize("placement", ["reduced", "mounted"])
@pytest.mark.parametrize("n", [1, 2, 5])
def test_torque_couple_is_exactly_d_on_link_joints(placement, n):
    rng = np.random.default_rng(n)
    p = paper_2link(rotor_placement=placement) if n == 2 else cc.random_params(
        rng, n, rotor_placement=placement)
    plant = MujocoPlant(p)
    plant.reset(cc.random_state(rng, n))
    d = rng.normal(0, 3, n)
    plant.set_joint_disturbance(d)
    mujoco.mj_forward(plant.model, plant.data)
    acc_xfrc = plant.data.qacc.copy()
    # Generalised force of the wrenches: M qacc difference against the unforced case.
    plant.clear_disturbances()
    mujoco.mj_forward(plant.model, plant.data)
    M = plant.full_mass_matrix()
    qfrc = M @ (acc_xfrc - plant.data.qacc)
    expected = np.zeros(plant.model.nv)
    expected[plant.link_dof] = d
    # Going through M⁻¹ and back loses cond(M) eps relative to |d|.
    tol = 16 * n * EPS * np.linalg.cond(M) * np.abs(d).max()
    np.testing.assert_allclose(qfrc, expected, rtol=0, atol=tol)


@pytest.mark.parametrize(("n", "link"), [(2, 0), (2, 1), (5, 3)])
def test_tip_forces_match_mj_applyFT_and_kinematics(n, link):
    rng = np.random.default_rng(10 + n + link)
    p = paper_2link() if n == 2 else cc.random_params(rng, n)
    plant = MujocoPlant(p)
    x = cc.random_state(rng, n)
    plant.reset(x)
    forces = np.zeros((n, 3))
    forces[link] = rng.normal(0, 2, 3)
    plant.set_joint_disturbance(np.zeros(n))
    plant.set_tip_forces(forces)
    mujoco.mj_forward(plant.model, plant.data)
    acc = plant.data.qacc.copy()
    plant.clear_disturbances()
    qfrc = np.zeros(plant.model.nv)
    mujoco.mj_applyFT(plant.model, plant.data, forces[link], np.zeros(3),
                      plant.data.site_xpos[plant.tip_sites[link]], plant.link_bodies[link], qfrc)
    plant.data.qfrc_applied[:] = qfrc
    mujoco.mj_forward(plant.model, plant.data)
    np.testing.assert_allclose(acc, plant.data.qacc, rtol=0, atol=64 * EPS * np.abs(acc).max())
    # MuJoCo's generalised force equals J_tip^T F of the analytic kinematics (no MuJoCo there);
    # both sum at most n products of lengths and forces: a few eps of |l||F| per term.
    tau = kin.tip_force_torque(p, x[:n], link, forces[link])
    scale = p.length.sum() * np.abs(forces).max()
    np.testing.assert_allclose(qfrc[plant.link_dof], tau, rtol=0, atol=16 * n * EPS * scale)


def test_joint_positions_match_mujoco_sites():
    rng = np.random.default_rng(3)
    for n, zero in [(2, "down"), (4, "horizontal")]:
        p = paper_2link(zero_angle=zero) if n == 2 else cc.random_params(rng, n).replace(
            zero_angle=zero)
        plant = MujocoPlant(p)
        x = cc.random_state(rng, n)
        plant.reset(x)
        pos = kin.joint_positions(p, x[:n])
        scale = p.length.sum()
        np.testing.assert_allclose(pos[1:], plant.data.site_xpos[plant.tip_sites], rtol=0,
                                   atol=16 * n * EPS * scale)
        np.testing.assert_allclose(pos[:-1], plant.data.xanchor[plant.link_joint_ids], rtol=0,
                                   atol=16 * n * EPS * scale)


def test_tip_force_window():
    f = dist.TipForce(n=2, link=2, force=[1.0, 0.0, -2.0], start=1.0, stop=2.0)
    assert np.array_equal(f.force_at(0.999), np.zeros(3))
    assert np.array_equal(f.force_at(1.0), [1.0, 0.0, -2.0])
    assert np.array_equal(f.force_at(2.0), np.zeros(3))
    total = dist.tip_forces((f, f), 2, 1.5)
    assert np.array_equal(total, [[0, 0, 0], [2.0, 0.0, -4.0]])
    with pytest.raises(ValueError, match="link"):
        dist.TipForce(n=2, link=3)
