"""Foxglove's well-known JSON schemas (the subset fjmj writes) and the arm's 3D scene.

Foxglove recognises a channel by its schema name (``foxglove.JointStates``,
``foxglove.FrameTransforms``, ``foxglove.SceneUpdate``); the JSON schemas here declare the fields
fjmj fills, with the types of Foxglove's definitions. Frames form a chain: world -> link_0 ->
link_1 ...; rotor_i hangs off the frame of link_{i-1} (world for i = 0), turned by θ_i.
"""

from __future__ import annotations

import json
import math

import numpy as np

from fjmj import mjcf
from fjmj.params import RobotParams


def _obj(title: str, props: dict, required: list[str] | None = None) -> dict:
    return {"title": title, "type": "object", "properties": props,
            "required": required if required is not None else list(props)}


_NUM = {"type": "number"}
TIME = _obj("time", {"sec": {"type": "integer", "minimum": 0},
                      "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_VEC3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})


def _array(items: dict) -> dict:
    return {"type": "array", "items": items}


JOINT_STATES = _obj("foxglove.JointStates", {
    "timestamp": TIME,
    "joints": _array(_obj("foxglove.JointState", {
        "name": {"type": "string"}, "position": _NUM, "velocity": _NUM, "effort": _NUM,
    }, required=["name"])),
})
FRAME_TRANSFORMS = _obj("foxglove.FrameTransforms", {
    "transforms": _array(_obj("foxglove.FrameTransform", {
        "timestamp": TIME, "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT,
    })),
})
_CYLINDER = _obj("foxglove.CylinderPrimitive", {
    "pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR})
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
SCENE_UPDATE = _obj("foxglove.SceneUpdate", {
    "deletions": _array({"type": "object"}),
    "entities": _array(_obj("foxglove.SceneEntity", {
        "timestamp": TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": _obj("duration", {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}),
        "frame_locked": {"type": "boolean"},
        "metadata": _array(_obj("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                          "value": {"type": "string"}})),
        "arrows": _array({"title": "foxglove.ArrowPrimitive", "type": "object"}),
        "cubes": _array(_CUBE), "spheres": _array(_SPHERE), "cylinders": _array(_CYLINDER),
        "lines": _array({"title": "foxglove.LinePrimitive", "type": "object"}),
        "triangles": _array({"title": "foxglove.TriangleListPrimitive", "type": "object"}),
        "texts": _array({"title": "foxglove.TextPrimitive", "type": "object"}),
        "models": _array({"title": "foxglove.ModelPrimitive", "type": "object"}),
    })),
})


def schema_bytes(schema: dict) -> bytes:
    """The schema as compact UTF-8 JSON (the MCAP schema record's data)."""
    return json.dumps(schema, separators=(",", ":")).encode()


def stamp(ns: int) -> dict:
    """Foxglove time {sec, nsec} from integer nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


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


def _pose(pos, quat: dict | None = None) -> dict:
    return {"position": dict(zip("xyz", map(float, pos), strict=True)),
            "orientation": quat or {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


#: Every primitive list of a foxglove.SceneEntity; all are written (empty where unused), since
#: Foxglove's readers expect each one to be present.
PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def _entity(frame: str, **primitives: list) -> dict:
    entity = {"timestamp": stamp(0), "frame_id": frame, "id": frame, "frame_locked": True,
              "lifetime": {"sec": 0, "nsec": 0}, "metadata": []}
    entity.update({name: primitives.get(name, []) for name in PRIMITIVES})
    return entity


def arm_scene(params: RobotParams) -> dict:
    """One SceneUpdate: a cylinder per link, a cylinder (with a mark) per rotor, a sphere per
    joint; each entity frame-locked to its frame, so the /tf messages move them."""
    u = mjcf.link_direction(params)
    links, rotors = frame_names(params.n)
    link_color = {"r": 0.2, "g": 0.45, "b": 0.8, "a": 1.0}
    rotor_color = {"r": 0.85, "g": 0.4, "b": 0.15, "a": 1.0}
    entities = []
    for i in range(params.n):
        length = float(params.length[i])
        d = 2 * mjcf.LINK_RADIUS
        entities.append(_entity(
            links[i],
            cylinders=[{"pose": _pose(0.5 * length * u, z_axis_to(u)),
                        "size": {"x": d, "y": d, "z": length}, "bottom_scale": 1.0,
                        "top_scale": 1.0, "color": link_color}],
            spheres=[{"pose": _pose([0, 0, 0]), "size": {"x": 1.5 * d, "y": 1.5 * d,
                                                         "z": 1.5 * d},
                      "color": {"r": 0.8, "g": 0.8, "b": 0.8, "a": 1.0}}],
        ))
        r = 2 * mjcf.ROTOR_RADIUS
        entities.append(_entity(
            rotors[i],
            cylinders=[{"pose": _pose([0, mjcf.ROTOR_OFFSET_Y, 0],
                                      {"x": math.sqrt(0.5), "y": 0.0, "z": 0.0,
                                       "w": math.sqrt(0.5)}),
                        "size": {"x": r, "y": r, "z": 2 * mjcf.ROTOR_HALF_LENGTH},
                        "bottom_scale": 1.0, "top_scale": 1.0, "color": rotor_color}],
            cubes=[{"pose": _pose(0.06 * u + [0, mjcf.ROTOR_OFFSET_Y - 0.035, 0]),
                    "size": {"x": 0.02, "y": 0.01, "z": 0.02},
                    "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}}],
        ))
    return {"deletions": [], "entities": entities}
