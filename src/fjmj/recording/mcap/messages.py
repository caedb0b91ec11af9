"""The MCAP's protobuf messages: Foxglove's official ones, and fjmj's own defined once here.

Foxglove recognises ``foxglove.JointStates``, ``foxglove.FrameTransforms`` and
``foxglove.SceneUpdate`` by name; their classes (and the schemas written into the MCAP) come
from the ``foxglove-schemas-protobuf`` package. fjmj's display topics (``fjmj.State`` …) are
declared in `FJMJ_MESSAGES` below; the file descriptor built from that table is both what the
MCAP carries as their schema and what the message classes are made from, so the two cannot
disagree. A schema record's data is the ``FileDescriptorSet`` of the message and every file it
depends on (`schema_data`, mcap-protobuf-support's ``build_file_descriptor_set``).
"""

from __future__ import annotations

from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointState_pb2 import JointState
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2
from mcap_protobuf.schema import build_file_descriptor_set

__all__ = ["Color", "CubePrimitive", "CylinderPrimitive", "FrameTransform", "FrameTransforms",
           "JointState", "JointStates", "Pose", "Quaternion", "SceneEntity", "SceneUpdate",
           "SpherePrimitive", "Vector3"]

PACKAGE = "fjmj"
FILE = "fjmj/recording.proto"
TIMESTAMP = ".google.protobuf.Timestamp"
DOUBLES = "repeated double"  # a packed array of float64, one value per joint unless noted

#: fjmj's own messages: name -> fields (name, type, unit or meaning), numbered from 1 in this
#: order. A type is DOUBLES, TIMESTAMP or the name of another message here.
FJMJ_MESSAGES: dict[str, list[tuple[str, str, str]]] = {
    "JointVectors": [
        ("q", DOUBLES, "link angles, rad"), ("dq", DOUBLES, "link velocities, rad/s"),
        ("theta", DOUBLES, "rotor angles, rad"), ("dtheta", DOUBLES, "rotor velocities, rad/s"),
    ],
    "State": [
        ("timestamp", TIMESTAMP, "simulated time"),
        ("q", DOUBLES, "link angles, rad"), ("dq", DOUBLES, "link velocities, rad/s"),
        ("theta", DOUBLES, "rotor angles, rad"), ("dtheta", DOUBLES, "rotor velocities, rad/s"),
        ("measured", "JointVectors", "the same four as the controller saw them (sensor model)"),
    ],
    "Reference": [
        ("timestamp", TIMESTAMP, "simulated time"),
        ("x_d", DOUBLES, "rad"), ("dx_d", DOUBLES, "rad/s"), ("ddx_d", DOUBLES, "rad/s^2"),
        ("d3x_d", DOUBLES, "rad/s^3"), ("d4x_d", DOUBLES, "rad/s^4"),
    ],
    "Control": [
        ("timestamp", TIMESTAMP, "simulated time"), ("u", DOUBLES, "motor torques, N·m"),
    ],
    "Disturbance": [
        ("timestamp", TIMESTAMP, "simulated time"),
        ("d", DOUBLES, "true joint-space disturbance, N·m"),
        ("d_hat", DOUBLES, "observer estimate, N·m (empty for a law without an observer)"),
        ("f_tip", DOUBLES, "Cartesian force at each link tip, N: 3 values (x, y, z) per link"),
    ],
    "Bound": [
        ("value", DOUBLES, "the constrained quantity, unit of the state"),
        ("min", DOUBLES, "-F_j1"), ("max", DOUBLES, "F_j2"),
        ("margin", DOUBLES, "distance to the nearer bound"),
    ],
    "Constraints": [
        ("timestamp", TIMESTAMP, "simulated time"),
        ("z1", "Bound", "x1 - x_d, rad"), ("x2", "Bound", "link velocity, rad/s"),
        ("x3", "Bound", "rotor angle, rad"), ("x4", "Bound", "rotor velocity, rad/s"),
    ],
}


def _file_proto() -> descriptor_pb2.FileDescriptorProto:
    """`FJMJ_MESSAGES` as a proto3 file (package fjmj, importing Timestamp)."""
    fdp = descriptor_pb2.FileDescriptorProto(name=FILE, package=PACKAGE, syntax="proto3",
                                             dependency=[timestamp_pb2.DESCRIPTOR.name])
    F = descriptor_pb2.FieldDescriptorProto
    for name, fields in FJMJ_MESSAGES.items():
        message = fdp.message_type.add(name=name)
        for number, (field, kind, _meaning) in enumerate(fields, start=1):
            if kind == DOUBLES:
                message.field.add(name=field, number=number, type=F.TYPE_DOUBLE,
                                  label=F.LABEL_REPEATED)
            else:
                type_name = kind if kind.startswith(".") else f".{PACKAGE}.{kind}"
                message.field.add(name=field, number=number, type=F.TYPE_MESSAGE,
                                  label=F.LABEL_OPTIONAL, type_name=type_name)
    return fdp


def _classes() -> dict[str, type]:
    pool = descriptor_pool.Default()
    try:
        pool.FindFileByName(FILE)
    except KeyError:
        pool.AddSerializedFile(_file_proto().SerializeToString())
    return {name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{name}"))
            for name in FJMJ_MESSAGES}


_FJMJ = _classes()
State, Reference, Control = _FJMJ["State"], _FJMJ["Reference"], _FJMJ["Control"]
Disturbance, Constraints = _FJMJ["Disturbance"], _FJMJ["Constraints"]
JointVectors, Bound = _FJMJ["JointVectors"], _FJMJ["Bound"]


def field_names(message: str) -> tuple[str, ...]:
    """The fields of fjmj message `message` in number order, its timestamp left out."""
    return tuple(name for name, kind, _ in FJMJ_MESSAGES[message] if kind != TIMESTAMP)


def schema_data(cls: type) -> bytes:
    """The MCAP schema record's data of a message class: its serialized FileDescriptorSet."""
    return build_file_descriptor_set(cls).SerializeToString()


def field_number(cls: type, name: str) -> int:
    """The number of field `name` of message class `cls`."""
    return cls.DESCRIPTOR.fields_by_name[name].number
