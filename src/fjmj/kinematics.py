"""Planar forward kinematics in MuJoCo's world frame: joint and tip positions, tip-force torques.

The arm moves in the world x-z plane; every hinge axis is -y. A link at absolute angle phi
(from the horizontal, `dynamics.absolute_angles`) points along (cos phi, 0, sin phi). These are
pure functions of (params, q), batchable over leading axes, and never import MuJoCo; the tests
compare them with MuJoCo's site positions and with qfrc_applied.
"""

from __future__ import annotations

import numpy as np

from fjmj import dynamics as dyn
from fjmj.params import RobotParams

AXIS = np.array([0.0, -1.0, 0.0])  # every joint's hinge axis in the world frame


def link_directions(params: RobotParams, q: np.ndarray) -> np.ndarray:
    """Unit vector of each link in the world frame, shape (..., n, 3)."""
    model = dyn.ChainModel.from_params(params)
    c, s = dyn._direction(model, np.asarray(q, dtype=np.float64))
    return np.stack([c, np.zeros_like(c), s], axis=-1)


def joint_positions(params: RobotParams, q: np.ndarray) -> np.ndarray:
    """World positions of joint 1..n and of the last tip, shape (..., n + 1, 3), m.

    Row i (i < n) is the axis point of joint i + 1 (the base of link i + 1); row i + 1 is the
    tip of link i + 1. Joint 1 sits at the world origin.
    """
    segments = params.length[:, None] * link_directions(params, q)
    zero = np.zeros((*segments.shape[:-2], 1, 3))
    return np.concatenate([zero, np.cumsum(segments, axis=-2)], axis=-2)


def tip_force_torque(params: RobotParams, q: np.ndarray, link: int,
                     force: np.ndarray) -> np.ndarray:
    """Joint torques (n,) N·m of a world-frame force (3,) N at the tip of `link` (0-based).

    tau_j = ((p_tip - p_j) x F) · axis for j <= link and 0 beyond: J_tip^T F in generalised
    coordinates. The force's y part (out of the plane) does no work and gives no torque.
    """
    p = joint_positions(params, q)
    lever = p[link + 1] - p[: link + 1]  # (link + 1, 3)
    tau = np.zeros(params.n)
    tau[: link + 1] = np.cross(lever, np.asarray(force, dtype=np.float64)) @ AXIS
    return tau


def tip_forces_torque(params: RobotParams, q: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Joint torques (n,) N·m of world-frame forces (n, 3) N, one at each link's tip."""
    tau = np.zeros(params.n)
    for link, force in enumerate(forces):
        if np.any(force):
            tau += tip_force_torque(params, q, link, force)
    return tau
