"""URDF chains (`fjmj.chain.urdf`) against Pinocchio reading the same file: M (crba), the bias
(nonLinearEffects), gravity (computeGeneralizedGravity), RNEA and the joint frames
(forwardKinematics), on random chains with random axes, joint and inertial rpy, full
inertias, fixed links on the path, fixed branches off it and a fixed mount before the first
joint; 50 random states each.

Tolerance ≤ 1e-10 relative (issue 19): two implementations of the same algorithms in double
precision differ by sums of n² ulps (1e-14 here); a misread frame (rpy order, inertia frame,
a fixed link merged in the wrong frame) is an O(1) error, and the swapped-rpy test shows the
check sees it.
"""

from __future__ import annotations

import numpy as np
import pytest

from fjmj.chain import spatial, urdf

pin = pytest.importorskip("pinocchio")
RTOL = 1e-10


def _unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _numbers(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _inertial(rng, mass: float) -> str:
    """A box's inertia (physical: MuJoCo checks the triangle inequality) in random axes."""
    a, b, c = rng.uniform(0.05, 0.4, 3)
    principal = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    R = urdf.rpy_matrix(rng.uniform(-np.pi, np.pi, 3))
    box = (R @ principal @ R.T).tolist()
    return (f'<inertial><origin xyz="{_numbers(rng.normal(0, 0.1, 3))}" '
            f'rpy="{_numbers(rng.uniform(-np.pi, np.pi, 3))}"/><mass value="{float(mass)!r}"/>'
            f'<inertia ixx="{box[0][0]!r}" ixy="{box[0][1]!r}" ixz="{box[0][2]!r}" '
            f'iyy="{box[1][1]!r}" iyz="{box[1][2]!r}" izz="{box[2][2]!r}"/></inertial>')


def random_urdf(n: int, seed: int) -> str:
    """A serial chain of n revolute joints: a fixed mount before the first, a fixed link on
    the path after every other joint, a fixed branch (a 'camera') off every third link, and
    a fixed tool at the tip; some axes along x, y or z, the rest random."""
    rng = np.random.default_rng(seed)
    links = ['<link name="world"/>', f'<link name="mount">{_inertial(rng, 0.7)}</link>']
    joints = [f'<joint name="mount_joint" type="fixed"><parent link="world"/>'
              f'<child link="mount"/><origin xyz="{_numbers(rng.normal(0, 0.2, 3))}" '
              f'rpy="{_numbers(rng.uniform(-1, 1, 3))}"/></joint>']
    parent = "mount"

    def joint(name, kind, parent, child, axis=None) -> str:
        axis_xml = "" if axis is None else f'<axis xyz="{_numbers(axis)}"/>'
        limit = '<limit lower="-3" upper="3" effort="100" velocity="10"/>' \
            if kind == "revolute" else ""
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
                f'<child link="{child}"/><origin xyz="{_numbers(rng.normal(0, 0.3, 3))}" '
                f'rpy="{_numbers(rng.uniform(-np.pi, np.pi, 3))}"/>{axis_xml}{limit}</joint>')

    for i in range(n):
        axis = np.eye(3)[i % 3] if i % 2 else _unit(rng)
        links.append(f'<link name="link{i}">{_inertial(rng, rng.uniform(0.5, 3.0))}</link>')
        joints.append(joint(f"j{i}", "revolute", parent, f"link{i}", axis))
        parent = f"link{i}"
        if i % 2 == 1:
            links.append(f'<link name="flange{i}">{_inertial(rng, 0.3)}</link>')
            joints.append(joint(f"f{i}", "fixed", parent, f"flange{i}"))
            parent = f"flange{i}"
        if i % 3 == 0:
            links.append(f'<link name="camera{i}">{_inertial(rng, 0.2)}</link>')
            joints.append(joint(f"c{i}", "fixed", parent, f"camera{i}"))
    links.append(f'<link name="tool">{_inertial(rng, 0.4)}</link>')
    joints.append(joint("tool_joint", "fixed", parent, "tool"))
    return f'<robot name="random{n}">' + "".join(links + joints) + "</robot>"


def _pinocchio(text: str):
    model = pin.buildModelFromXML(text)
    return model, model.createData()


def _close(a, b, what: str) -> None:
    scale = max(float(np.max(np.abs(b), initial=0.0)), 1e-300)
    err = float(np.max(np.abs(np.asarray(a) - b), initial=0.0)) / scale
    assert err <= RTOL, f"{what}: relative error {err:.3g}"


def _compare(text: str, n: int, seed: int, states: int = 50) -> None:
    read = urdf.read_chain(text, tip="tool")
    c = read.chain
    assert read.joints == tuple(f"j{i}" for i in range(n))
    model, data = _pinocchio(text)
    assert model.nq == n
    rng = np.random.default_rng(seed)
    for _ in range(states):
        q, dq, ddq = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n), rng.normal(0, 5, n)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T  # Pinocchio fills the upper triangle
        _close(spatial.crba_k(c, q), M, "M")
        _close(spatial.bias_k(c, q, dq), pin.nonLinearEffects(model, data, q, dq), "bias")
        _close(spatial.gravity_k(c, q), pin.computeGeneralizedGravity(model, data, q), "G")
        _close(spatial.rnea_k(c, q, dq, ddq), pin.rnea(model, data, q, dq, ddq), "RNEA")
        pin.forwardKinematics(model, data, q)
        R, p = spatial.frames_k(c, q)
        for i in range(n):
            placement = data.oMi[i + 1]
            _close(R[i], placement.rotation, f"rotation of link {i}")
            _close(p[i], placement.translation, f"origin of link {i}")
        pin.updateFramePlacements(model, data)
        tool = data.oMf[model.getFrameId("tool")]
        _close(spatial.point_k(c, q, n - 1, read.tip_offset), tool.translation, "tool")


@pytest.mark.parametrize("n", range(1, 8))
def test_a_urdf_chain_matches_pinocchio(n):
    _compare(random_urdf(n, seed=n), n, seed=10 + n)


def test_a_swapped_rpy_order_is_caught(monkeypatch):
    # Reading rpy as Rx Ry Rz instead of URDF's Rz Ry Rx misplaces every frame: the check fails.
    text = random_urdf(3, seed=3)
    _compare(text, 3, seed=0, states=2)
    monkeypatch.setattr(urdf, "rpy_matrix", lambda rpy: (
        urdf_rx(rpy[0]) @ urdf_ry(rpy[1]) @ urdf_rz(rpy[2])))
    with pytest.raises(AssertionError):
        _compare(text, 3, seed=0, states=2)


def urdf_rx(a):
    a = float(a)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def urdf_ry(a):
    a = float(a)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def urdf_rz(a):
    a = float(a)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


@pytest.mark.parametrize(("kind", "message"), [
    ("prismatic", "joint 'j1' is prismatic; a chain takes revolute, continuous and fixed"),
    ("floating", "joint 'j1' is floating; a chain takes revolute, continuous and fixed"),
])
def test_a_prismatic_or_floating_joint_is_one_line(kind, message):
    text = random_urdf(3, seed=1).replace('name="j1" type="revolute"', f'name="j1" type="{kind}"')
    with pytest.raises(urdf.UrdfError) as err:
        urdf.read_chain(text, tip="tool", file="arm.urdf")
    assert str(err.value) == f"arm.urdf: {message} joints"


def test_urdf_errors_are_one_line():
    text = random_urdf(2, seed=2)
    cases = [
        ("<robot", {}, "arm.urdf: not XML (unclosed token: line 1, column 0)"),
        (text, {"tip": "hand"}, "arm.urdf: no link 'hand' (the tip)"),
        (text, {}, "arm.urdf: 2 leaf links (camera0, tool…); name the tip"),
        (text, {"base": "link1", "tip": "camera0"},
         "arm.urdf: link 'camera0' does not hang below 'link1'"),
        (text.replace('type="revolute"', 'type="fixed"'), {"tip": "tool"},
         "arm.urdf: no revolute joint between 'world' and 'tool'"),
        (text.replace('<mass value="0.7"/>', '<mass value="-0.7"/>'), {"tip": "tool"},
         "arm.urdf: link 'mount': a negative mass (-0.7 kg)"),
    ]
    for source, kw, message in cases:
        with pytest.raises(urdf.UrdfError) as err:
            urdf.read_chain(source, file="arm.urdf", **kw)
        assert str(err.value) == message


def test_a_continuous_joint_is_a_revolute_one():
    text = random_urdf(3, seed=4)
    a = urdf.read_chain(text, tip="tool").chain
    b = urdf.read_chain(text.replace('type="revolute"', 'type="continuous"'), tip="tool").chain
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
