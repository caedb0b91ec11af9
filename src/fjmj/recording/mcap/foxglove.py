"""The arm's frames and 3D scene for Foxglove (``foxglove.FrameTransforms``, ``SceneUpdate``).

Frames form a chain: world -> link_0 -> link_1 ...; rotor_i hangs off the frame of link_{i-1}
(world for i = 0), turned by θ_i. The scene is built with Foxglove's own message classes
(`fjmj.recording.mcap.messages`).
"""

from __future__ import annotations

import math

import numpy as np

from fjmj import mjcf
from fjmj.params import RobotParams
from fjmj.recording.mcap import messages as pb


def y_rotation(angle: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w), shape (..., 4), of rotations by `angle` about the -y axis."""
    half = 0.5 * np.asarray(angle, dtype=np.float64)
    zero = np.zeros_like(half)
    return np.stack([zero, -np.sin(half), zero, np.cos(half)], axis=-1)


def frame_names(n: int) -> tuple[list[str], list[str]]:
    """(link frames, rotor frames) of an n-link arm."""
    return [f"link_{i}" for i in range(n)], [f"rotor_{i}" for i in range(n)]


def frame_offsets(params: RobotParams) -> np.ndarray:
    """Translation of frame link_i (and rotor_i) in its parent's frame, shape (n, 3), m."""
    u = mjcf.link_direction(params)
    out = np.zeros((params.n, 3))
    out[1:] = params.length[:-1, None] * u
    return out


def z_axis_to(direction: np.ndarray) -> dict:
    """Orientation that turns a primitive's +z axis onto `direction` (in the x-z plane)."""
    beta = math.atan2(float(direction[0]), float(direction[2]))
    return {"x": 0.0, "y": math.sin(beta / 2), "z": 0.0, "w": math.cos(beta / 2)}


def _pose(pos, quat: dict | None = None) -> pb.Pose:
    return pb.Pose(position=pb.Vector3(**dict(zip("xyz", map(float, pos), strict=True))),
                   orientation=pb.Quaternion(**(quat or {"x": 0.0, "y": 0.0, "z": 0.0,
                                                         "w": 1.0})))


def _color(r: float, g: float, b: float) -> pb.Color:
    return pb.Color(r=r, g=g, b=b, a=1.0)


def arm_scene(params: RobotParams) -> pb.SceneUpdate:
    """One SceneUpdate: a cylinder per link, a cylinder (with a mark) per rotor, a sphere per
    joint; each entity frame-locked to its frame (lifetime 0: forever), so the /tf messages
    move them."""
    u = mjcf.link_direction(params)
    links, rotors = frame_names(params.n)
    link_color, rotor_color = _color(0.2, 0.45, 0.8), _color(0.85, 0.4, 0.15)
    scene = pb.SceneUpdate()

    def entity(frame: str) -> pb.SceneEntity:
        e = scene.entities.add(frame_id=frame, id=frame, frame_locked=True)
        e.timestamp.SetInParent()
        e.lifetime.SetInParent()
        return e

    for i in range(params.n):
        length = float(params.length[i])
        d = 2 * mjcf.LINK_RADIUS
        link = entity(links[i])
        link.cylinders.add(pose=_pose(0.5 * length * u, z_axis_to(u)),
                           size=pb.Vector3(x=d, y=d, z=length), bottom_scale=1.0,
                           top_scale=1.0, color=link_color)
        link.spheres.add(pose=_pose([0, 0, 0]), size=pb.Vector3(x=1.5 * d, y=1.5 * d,
                                                                 z=1.5 * d),
                         color=_color(0.8, 0.8, 0.8))
        r = 2 * mjcf.ROTOR_RADIUS
        rotor = entity(rotors[i])
        rotor.cylinders.add(pose=_pose([0, mjcf.ROTOR_OFFSET_Y, 0],
                                       {"x": math.sqrt(0.5), "y": 0.0, "z": 0.0,
                                        "w": math.sqrt(0.5)}),
                            size=pb.Vector3(x=r, y=r, z=2 * mjcf.ROTOR_HALF_LENGTH),
                            bottom_scale=1.0, top_scale=1.0, color=rotor_color)
        rotor.cubes.add(pose=_pose(0.06 * u + [0, mjcf.ROTOR_OFFSET_Y - 0.035, 0]),
                        size=pb.Vector3(x=0.02, y=0.01, z=0.02), color=_color(1.0, 1.0, 1.0))
    return scene
