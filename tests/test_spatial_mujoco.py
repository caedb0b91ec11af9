"""Spatial chains on MuJoCo (`mjcf.spatial_xml`) against the analytic algorithms
(`fjmj.chain.spatial`), and, for URDF chains, against Pinocchio reading the URDF: the three-way
check of issue 19 (`crosscheck.check_spatial`, also in `fjmj check`). Random chains n = 1..7
with random axes, rotations, offsets and full physical inertias, gravity on and off: M (the link
block of mj_fullM), the bias (qfrc_bias) and the accelerations of links and rotors (qacc, with
the springs, damping and motor torques), 10 random states each.

Tolerance ≤ 1e-10 relative (issue 19; `crosscheck.POINTWISE_RTOL`). MuJoCo composes frames
through quaternions and diagonalises each full inertia into principal axes, the analytic side
uses the matrices, so the two differ by a few ulps per operation (about 1e-14 relative here); a
wrong frame, inertia or coupling term is O(1).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fjmj import crosscheck, mjcf
from fjmj.chain import urdf


def _passed(rows) -> None:
    for row in rows:
        assert row.passed and not row.info, (row.quantity, row.case, row.max_rel)
        assert row.max_rel <= 1e-12, (row.quantity, row.max_rel)  # in fact, far inside


@pytest.mark.parametrize("n", range(1, 8))
@pytest.mark.parametrize("gravity", [9.81, 0.0])
def test_a_spatial_chain_on_mujoco_is_the_analytic_model(n, gravity):
    rng = np.random.default_rng(1000 * n + int(gravity))
    chain = crosscheck.random_spatial_chain(rng, n, gravity=gravity)
    _passed(crosscheck.check_spatial(chain, rng, f"n={n}"))


def test_a_wrong_mujoco_model_is_caught():
    # The check can fail: the model written with one joint's axis reversed is another robot.
    rng = np.random.default_rng(3)
    chain = crosscheck.random_spatial_chain(rng, 3)
    flipped = chain._replace(axis=chain.axis * np.array([[1.0], [-1.0], [1.0]]))
    xml = mjcf.spatial_xml
    try:
        mjcf.spatial_xml = lambda c, **kw: xml(flipped, **kw)
        rows = crosscheck.check_spatial(chain, rng, "flipped")
    finally:
        mjcf.spatial_xml = xml
    assert not all(row.passed for row in rows)


@pytest.mark.parametrize("n", [2, 5, 7])
def test_a_urdf_chain_three_ways(n):
    # fjmj's reading of the URDF on MuJoCo, fjmj's algorithms on it, and Pinocchio's reading
    # of the URDF itself agree.
    pin = pytest.importorskip("pinocchio")
    from .test_urdf import random_urdf

    text = random_urdf(n, seed=n)
    read = urdf.read_chain(text, tip="tool")
    rng = np.random.default_rng(n)
    _passed(crosscheck.check_spatial(read.chain, rng, f"urdf n={n}"))
    model = mujoco.MjModel.from_xml_string(mjcf.spatial_xml(
        read.chain, stiffness=100.0, rotor_inertia=1.0, rotor_damping=0.1, tip=read.tip_offset))
    data = mujoco.MjData(model)
    pmodel = pin.buildModelFromXML(text)
    pdata = pmodel.createData()
    ids = [model.joint(f"link_joint_{i}").id for i in range(n)]
    link_q, link = model.jnt_qposadr[ids], model.jnt_dofadr[ids]
    full = np.empty((model.nv, model.nv))
    for _ in range(10):
        q, dq = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n)
        data.qpos[link_q] = q
        data.qvel[link] = dq
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        Mp = pin.crba(pmodel, pdata, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        bias = pin.nonLinearEffects(pmodel, pdata, q, dq)
        np.testing.assert_allclose(full[np.ix_(link, link)], Mp, rtol=0,
                                   atol=1e-10 * np.abs(Mp).max())
        np.testing.assert_allclose(data.qfrc_bias[link], bias, rtol=0,
                                   atol=1e-10 * max(np.abs(bias).max(),
                                                    np.abs(Mp).max() * (dq @ dq)))
        # the tool frame, MuJoCo's last tip site against Pinocchio's frame
        pin.framesForwardKinematics(pmodel, pdata, q)
        tool = pdata.oMf[pmodel.getFrameId("tool")].translation
        np.testing.assert_allclose(data.site(f"tip_{n - 1}").xpos, tool, rtol=0, atol=1e-12)
