"""A serial chain read from a URDF: the joints from a base link to a tip link, as a
`spatial.SpatialChain`. Only inertial data and the kinematic tree are read (no visual or
collision geometry, no limits).

- Revolute and continuous joints on the path from base to tip are the chain's joints, in order.
- A fixed joint is merged: its child link's mass, COM and inertia join the link it hangs from,
  transformed into that link's frame, and its origin is composed into the next joint's. Links
  that hang by fixed joints off a link of the chain are merged the same way; a branch that
  hangs by a movable joint off the path (a gripper's fingers) is left out.
- A prismatic, floating or planar joint on the path is an error (one line).
- Links before the first movable joint belong to the fixed base: their inertia is not read.
- rpy is URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fjmj.chain.spatial import SpatialChain, chain
from fjmj.errors import UserError

MOVABLE = ("revolute", "continuous")
#: m/s², the world's gravity the chain gets unless told otherwise (URDF says nothing of it).
GRAVITY = (0.0, 0.0, -9.81)


class UrdfError(UserError):
    """A URDF that is not a serial chain of revolute joints between base and tip."""


@dataclass(frozen=True, eq=False)
class UrdfChain:
    """A chain read from a URDF.

    Attributes:
        chain: its `spatial.SpatialChain`.
        joints: the URDF names of its joints, in order.
        tip_rotation: (3, 3) the tip link's frame in the last moving link's frame.
        tip_offset: (3,) m, the tip link's origin in the last moving link's frame.
    """

    chain: SpatialChain
    joints: tuple[str, ...]
    tip_rotation: np.ndarray
    tip_offset: np.ndarray


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    rotation: np.ndarray  # (3, 3) its origin's rpy
    offset: np.ndarray  # (3,) m, its origin's xyz
    axis: np.ndarray  # (3,)


@dataclass(frozen=True)
class _Inertial:
    mass: float
    com: np.ndarray  # (3,) m in the link's frame
    inertia: np.ndarray  # (3, 3) kg·m² about the COM, in the link frame's axes


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's rotation of fixed-axis roll, pitch, yaw (rad): Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def _numbers(element, attribute: str, default: str, count: int, where: str) -> np.ndarray:
    text = default if element is None else element.get(attribute, default)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise UrdfError(f"{where}: {attribute}={text!r} is not {count} numbers") from None
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise UrdfError(f"{where}: {attribute}={text!r} is not {count} finite numbers")
    return values


def _origin(element, where: str) -> tuple[np.ndarray, np.ndarray]:
    origin = element.find("origin")
    return (rpy_matrix(_numbers(origin, "rpy", "0 0 0", 3, where)),
            _numbers(origin, "xyz", "0 0 0", 3, where))


def _inertial(link, where: str) -> _Inertial | None:
    inertial = link.find("inertial")
    if inertial is None:
        return None
    rotation, com = _origin(inertial, where)
    mass = _numbers(inertial.find("mass"), "value", "0", 1, where)[0]
    box = inertial.find("inertia")
    ixx, ixy, ixz, iyy, iyz, izz = (
        _numbers(box, key, "0", 1, where)[0]
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
    local = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if mass < 0.0:
        raise UrdfError(f"{where}: a negative mass ({mass:g} kg)")
    return _Inertial(mass=float(mass), com=com, inertia=rotation @ local @ rotation.T)


def parse(text: str, *, file: str = "<urdf>") -> tuple[dict, dict]:
    """(links: name -> `_Inertial` or None, joints: child link -> `_Joint`) of a URDF text.

    Raises:
        UrdfError: not XML, not a <robot>, or a link with two parents.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(f"{file}: not XML ({exc})") from None
    if root.tag != "robot":
        raise UrdfError(f"{file}: expected a <robot> element, got <{root.tag}>")
    links = {}
    for link in root.findall("link"):
        name = link.get("name", "")
        links[name] = _inertial(link, f"{file}: link {name!r}")
    joints: dict[str, _Joint] = {}
    for joint in root.findall("joint"):
        name = joint.get("name", "")
        where = f"{file}: joint {name!r}"
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            raise UrdfError(f"{where}: a joint needs a <parent> and a <child> link")
        child_name = child.get("link", "")
        if child_name in joints:
            raise UrdfError(f"{where}: link {child_name!r} has two parent joints")
        rotation, offset = _origin(joint, where)
        axis = _numbers(joint.find("axis"), "xyz", "1 0 0", 3, where)
        joints[child_name] = _Joint(name=name, kind=joint.get("type", ""),
                                    parent=parent.get("link", ""), child=child_name,
                                    rotation=rotation, offset=offset, axis=axis)
    return links, joints


class _Body:
    """The mass of one moving link and what is merged into it, about its frame's origin."""

    def __init__(self) -> None:
        self.mass = 0.0
        self.moment = np.zeros(3)  # Σ m c
        self.inertia = np.zeros((3, 3))  # about the frame's origin

    def add(self, piece: _Inertial | None, rotation: np.ndarray, offset: np.ndarray) -> None:
        """Add `piece` (in a frame at `rotation`, `offset` in this body's frame)."""
        if piece is None:
            return
        c = offset + rotation @ piece.com
        self.mass += piece.mass
        self.moment += piece.mass * c
        self.inertia += rotation @ piece.inertia @ rotation.T + piece.mass * (
            (c @ c) * np.eye(3) - np.outer(c, c))

    def result(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(mass kg, COM m, inertia about the COM kg·m²)."""
        if self.mass <= 0.0:
            return 0.0, np.zeros(3), self.inertia.copy()
        com = self.moment / self.mass
        return self.mass, com, self.inertia - self.mass * ((com @ com) * np.eye(3)
                                                           - np.outer(com, com))


def read_chain(text: str, *, base: str | None = None, tip: str | None = None,
               file: str = "<urdf>", gravity=GRAVITY) -> UrdfChain:
    """The chain of a URDF text from `base` (None: the root link) to `tip` (None: the only
    leaf), with `gravity` (m/s², world frame).

    Raises:
        UrdfError: a link that is not there, a tip not below the base, a joint on the path
            that is neither revolute, continuous nor fixed, no movable joint, or (tip None) a
            tree with several leaves.
    """
    links, joints = parse(text, file=file)
    roots = [name for name in links if name not in joints]
    if base is None:
        if len(roots) != 1:
            raise UrdfError(f"{file}: {len(roots)} root links; name the base")
        base = roots[0]
    children: dict[str, list[_Joint]] = {}
    for joint in joints.values():
        children.setdefault(joint.parent, []).append(joint)
    if tip is None:
        leaves = [name for name in links if name not in children]
        if len(leaves) != 1:
            shown = ", ".join(sorted(leaves)[:6])
            raise UrdfError(f"{file}: {len(leaves)} leaf links ({shown}…); name the tip")
        tip = leaves[0]
    for name, what in ((base, "base"), (tip, "tip")):
        if name not in links:
            raise UrdfError(f"{file}: no link {name!r} (the {what})")
    path: list[_Joint] = []
    link = tip
    while link != base:
        if link not in joints:
            raise UrdfError(f"{file}: link {tip!r} does not hang below {base!r}")
        path.append(joints[link])
        link = joints[link].parent
    path.reverse()
    on_path = {j.child for j in path} | {base}
    for joint in path:
        if joint.kind not in (*MOVABLE, "fixed"):
            raise UrdfError(f"{file}: joint {joint.name!r} is {joint.kind or 'untyped'}; a "
                            "chain takes revolute, continuous and fixed joints")
    if not any(j.kind in MOVABLE for j in path):
        raise UrdfError(f"{file}: no revolute joint between {base!r} and {tip!r}")

    def merge_fixed(body: _Body, name: str, rotation, offset) -> None:
        """Merge the links hanging by fixed joints off link `name` (not on the path)."""
        for joint in children.get(name, []):
            if joint.kind == "fixed" and joint.child not in on_path:
                r, p = rotation @ joint.rotation, offset + rotation @ joint.offset
                body.add(links[joint.child], r, p)
                merge_fixed(body, joint.child, r, p)

    parts = {key: [] for key in ("rotation", "offset", "axis", "mass", "com", "inertia")}
    body: _Body | None = None  # the moving link being built (None: still the fixed base)
    rotation, offset = np.eye(3), np.zeros(3)  # the current frame in the body's (or base's)
    names = []

    def finish() -> None:
        mass, com, inertia = body.result()
        parts["mass"].append(mass)
        parts["com"].append(com)
        parts["inertia"].append(inertia)

    for joint in path:
        r, p = rotation @ joint.rotation, offset + rotation @ joint.offset
        if joint.kind == "fixed":
            rotation, offset = r, p
            if body is not None:
                body.add(links[joint.child], r, p)
                merge_fixed(body, joint.child, r, p)
            continue
        if body is not None:
            finish()
        parts["rotation"].append(r)
        parts["offset"].append(p)
        parts["axis"].append(joint.axis)
        names.append(joint.name)
        body = _Body()
        rotation, offset = np.eye(3), np.zeros(3)
        body.add(links[joint.child], rotation, offset)
        merge_fixed(body, joint.child, rotation, offset)
    finish()
    built = chain(np.array(parts["rotation"]), np.array(parts["offset"]),
                  np.array(parts["axis"]), np.array(parts["mass"]), np.array(parts["com"]),
                  np.array(parts["inertia"]), gravity)
    return UrdfChain(chain=built, joints=tuple(names), tip_rotation=rotation, tip_offset=offset)


def read_file(path: str | Path, **kw) -> UrdfChain:
    """`read_chain` of a URDF file.

    Raises:
        UrdfError: the file cannot be read, or `read_chain`'s errors.
    """
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise UrdfError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return read_chain(text, file=str(path), **kw)
