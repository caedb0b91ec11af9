"""Disturbance signals and their exact mapping onto MuJoCo through xfrc_applied."""

import mujoco
import numpy as np
import pytest

from fjmj import crosscheck as cc
from fjmj import disturbances as dist
from fjmj import dynamics as dyn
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


def test_tip_force_wrench_matches_mj_applyFT():
    plant = MujocoPlant(paper_2link())
    plant.reset(np.array([0.4, -0.7, 0, 0, 0, 0, 0, 0]))
    force = np.array([1.5, 0.0, -2.0])
    plant.add_tip_force(1, force)
    mujoco.mj_forward(plant.model, plant.data)
    acc = plant.data.qacc.copy()
    plant.clear_disturbances()
    qfrc = np.zeros(plant.model.nv)
    body = plant.link_bodies[1]
    mujoco.mj_applyFT(plant.model, plant.data, force, np.zeros(3),
                      plant.data.site_xpos[plant.tip_sites[1]], body, qfrc)
    plant.data.qfrc_applied[:] = qfrc
    mujoco.mj_forward(plant.model, plant.data)
    np.testing.assert_allclose(acc, plant.data.qacc, rtol=0, atol=64 * EPS * np.abs(acc).max())
    # And it equals Jᵀ F of the analytic tip position: link 1 tip moves with both joints.
    q = np.array([0.4, -0.7])
    phi = dyn.absolute_angles(plant.params, q)
    lever = plant.params.length
    Jx = [-(lever[0] * np.sin(phi[0]) + lever[1] * np.sin(phi[1])), -lever[1] * np.sin(phi[1])]
    Jz = [lever[0] * np.cos(phi[0]) + lever[1] * np.cos(phi[1]), lever[1] * np.cos(phi[1])]
    tau = np.array(Jx) * force[0] + np.array(Jz) * force[2]
    np.testing.assert_allclose(qfrc[plant.link_dof], tau, rtol=0, atol=64 * EPS * 5)
