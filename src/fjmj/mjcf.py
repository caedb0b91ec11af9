"""RobotParams -> MJCF text; the only place where MJCF names are made.

`to_xml_string` writes the text directly (about 0.12 ms for 2 links); `build_mjcf` builds the
same model as a dm_control.mjcf element tree (about 6 ms with its serialisation), and is the
reference the text must equal byte for byte (tests/test_mjcf.py compares them over random arms).

Names (i = 0..n-1 is the paper's joint i+1): bodies ``link_{i}`` and ``rotor_{i}``, hinges
``link_joint_{i}`` and ``rotor_joint_{i}``, fixed tendon ``spring_{i}`` (length q_i - θ_i,
stiffness K_i, springlength 0), actuator ``motor_{i}`` (gear 1 on the rotor joint), site
``tip_{i}`` at the distal end of link i, sensors ``q_{i}``/``dq_{i}`` (link jointpos/jointvel) and
``theta_{i}``/``dtheta_{i}`` (rotor).

Non-idealities, written only when nonzero (so the ideal models' MJCF is unchanged): rotor Coulomb
friction as ``frictionloss`` on ``rotor_joint_{i}``, and a hardening spring K δ + K3 δ³ as the
polynomial tendon stiffness ``stiffness="K 0 K3"`` on ``spring_{i}`` (MuJoCo ≥ 4.0: force
−(a x + b x² + c x³), x = tendon length − springlength; the cubic part lands in qfrc_spring and
its potential K3 δ⁴/4 in data.energy).

The arm moves in the world x-z plane with gravity along -z. Every hinge axis is -y, so a positive
angle turns +x towards +z (counter-clockwise when viewed from -y).
"""

from __future__ import annotations

import os
import re
from typing import TYPE_CHECKING

# dm_control picks an OpenGL backend at import; fjmj never renders through it.
os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np

from fjmj.params import RobotParams

if TYPE_CHECKING:  # imported where the element tree is built (about 0.1 s of start-up)
    from dm_control import mjcf

#: Body inertia that a "reduced" rotor body carries about each principal axis, as a fraction of
#: J. MuJoCo needs a positive inertia on every moving body; the rotor joint's armature carries
#: J minus this, so the rotor's total inertia about its axis is J (to one rounding).
ROTOR_BODY_INERTIA_FRACTION = 1e-9
#: Mass of a "reduced" rotor body, kg. Its COM lies on its own fixed axis, so it has no effect.
REDUCED_ROTOR_MASS = 1e-3

LINK_RADIUS = 0.04  # m, capsule radius used for display only
ROTOR_RADIUS = 0.08  # m, cylinder radius used for display only
ROTOR_HALF_LENGTH = 0.03  # m
ROTOR_OFFSET_Y = -0.15  # m, rotors drawn in front of the arm (towards the -y viewer)
LINK_RGBA = [0.2, 0.45, 0.8, 1.0]  # display colours of the link and rotor materials
ROTOR_RGBA = [0.85, 0.4, 0.15, 1.0]

DEFAULT_TIMESTEP = 1e-3  # s
INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")


def link_direction(params: RobotParams) -> np.ndarray:
    """Unit vector (3,) along every link at q = 0, in the world frame."""
    return np.array([0.0, 0.0, -1.0]) if params.zero_angle == "down" else np.array([1.0, 0, 0])


def _fmt(values: np.ndarray | list[float]) -> list[float]:
    return [float(v) for v in values]


def build_mjcf(
    params: RobotParams,
    *,
    timestep: float = DEFAULT_TIMESTEP,
    integrator: str = "RK4",
    ctrl_limit: np.ndarray | None = None,
    model_name: str | None = None,
) -> mjcf.RootElement:
    """Build the MJCF model of a flexible-joint arm.

    Args:
        params: the robot.
        timestep: s, physics step.
        integrator: one of "RK4" (the reference), "Euler", "implicit", "implicitfast".
        ctrl_limit: (n,) N·m, optional symmetric motor torque limits (saturation scenarios).
        model_name: the MJCF model name (default ``fj_{n}link_{placement}``).

    Returns:
        The dm_control MJCF root element.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator: expected one of {INTEGRATORS}, got {integrator!r}")
    if not (np.isfinite(timestep) and timestep > 0):
        raise ValueError(f"timestep: expected a finite value > 0 s, got {timestep}")
    from dm_control import mjcf

    n = params.n
    name = model_name or f"fj_{n}link_{params.rotor_placement}"
    root = mjcf.RootElement(model=name)
    root.compiler.angle = "radian"
    root.compiler.autolimits = True
    root.option.timestep = float(timestep)
    root.option.integrator = integrator
    root.option.gravity = [0.0, 0.0, 0.0 - params.gravity]  # 0.0 - g: no "-0" when g = 0
    root.option.flag.contact = "disable"
    root.visual.__getattr__("global").offwidth = 1280
    root.visual.__getattr__("global").offheight = 720

    root.asset.add("material", name="link_mat", rgba=LINK_RGBA)
    root.asset.add("material", name="rotor_mat", rgba=ROTOR_RGBA)
    root.worldbody.add("light", name="light", pos=[0, -3, 3], dir=[0, 1, -1])
    root.worldbody.add(
        "camera", name="front", pos=[0, -6, 0], xyaxes=[1, 0, 0, 0, 0, 1], mode="fixed"
    )

    u = link_direction(params)
    axis = [0.0, -1.0, 0.0]
    links = []
    parent = root.worldbody
    for i in range(n):
        pos = [0.0, 0.0, 0.0] if i == 0 else _fmt(params.length[i - 1] * u)
        body = parent.add("body", name=f"link_{i}", pos=pos)
        body.add(
            "joint",
            name=f"link_joint_{i}",
            type="hinge",
            axis=axis,
            damping=float(params.link_damping[i]),
        )
        inertia = float(params.inertia[i])
        # Only the moment about the hinge axis (y) acts in the plane; the other two equal it.
        body.add(
            "inertial",
            pos=_fmt(params.com[i] * u),
            mass=float(params.mass[i]),
            diaginertia=[inertia, inertia, inertia],
        )
        body.add(
            "geom",
            name=f"link_geom_{i}",
            type="capsule",
            fromto=[0.0, 0.0, 0.0, *_fmt(params.length[i] * u)],
            size=[LINK_RADIUS],
            material="link_mat",
            contype=0,
            conaffinity=0,
            mass=0,
        )
        body.add("site", name=f"tip_{i}", pos=_fmt(params.length[i] * u), size=[0.02])
        links.append(body)
        parent = body

    for i in range(n):
        _add_rotor(root, params, links, i, u, axis)

    for i in range(n):
        K, K3 = float(params.stiffness[i]), float(params.stiffness_cubic[i])
        # Polynomial stiffness "a b c" is a x + b x² + c x³; a scalar when K3 = 0 (unchanged MJCF).
        stiffness = [K, 0.0, K3] if K3 > 0.0 else K
        tendon = root.tendon.add(
            "fixed", name=f"spring_{i}", stiffness=stiffness, springlength=[0.0]
        )
        tendon.add("joint", joint=f"link_joint_{i}", coef=1.0)
        tendon.add("joint", joint=f"rotor_joint_{i}", coef=-1.0)

    for i in range(n):
        kwargs = {}
        if ctrl_limit is not None:
            lim = float(np.asarray(ctrl_limit, dtype=float)[i])
            if not (np.isfinite(lim) and lim > 0):
                raise ValueError(f"ctrl_limit[{i}]: expected a finite value > 0 N·m, got {lim}")
            kwargs = {"ctrlrange": [-lim, lim]}
        root.actuator.add(
            "motor", name=f"motor_{i}", joint=f"rotor_joint_{i}", gear=[1.0], **kwargs
        )

    for i in range(n):
        root.sensor.add("jointpos", name=f"q_{i}", joint=f"link_joint_{i}")
        root.sensor.add("jointvel", name=f"dq_{i}", joint=f"link_joint_{i}")
        root.sensor.add("jointpos", name=f"theta_{i}", joint=f"rotor_joint_{i}")
        root.sensor.add("jointvel", name=f"dtheta_{i}", joint=f"rotor_joint_{i}")
    return root


def _add_rotor(
    root: mjcf.RootElement,
    params: RobotParams,
    links: list,
    i: int,
    u: np.ndarray,
    axis: list[float],
) -> None:
    J = float(params.rotor_inertia[i])
    B = float(params.rotor_damping[i])
    friction = float(params.rotor_frictionloss[i])
    # Omitted when zero, so that the ideal models' MJCF stays byte-identical.
    extra = {"frictionloss": friction} if friction > 0.0 else {}
    offset = np.array([0.0, ROTOR_OFFSET_Y, 0.0])
    if params.rotor_placement == "reduced":
        # Its own branch off the world, at the joint's q = 0 location: no inertial coupling.
        home = np.sum(params.length[:i]) * u
        body = root.worldbody.add("body", name=f"rotor_{i}", pos=_fmt(home + offset))
        j_body = ROTOR_BODY_INERTIA_FRACTION * J
        body.add("joint", name=f"rotor_joint_{i}", type="hinge", axis=axis,
                 armature=J - j_body, damping=B, **extra)
        body.add("inertial", pos=[0.0, 0.0, 0.0], mass=REDUCED_ROTOR_MASS,
                 diaginertia=[j_body, j_body, j_body])
    else:
        # Mounted on link i-1 at joint i: a real body whose inertia J turns with the link.
        parent = root.worldbody if i == 0 else links[i - 1]
        pos = offset if i == 0 else params.length[i - 1] * u + offset
        body = parent.add("body", name=f"rotor_{i}", pos=_fmt(pos))
        body.add("joint", name=f"rotor_joint_{i}", type="hinge", axis=axis, damping=B,
                 **extra)
        body.add("inertial", pos=[0.0, 0.0, 0.0], mass=float(params.rotor_mass[i]),
                 diaginertia=[J, J, J])
    body.add(
        "geom",
        name=f"rotor_geom_{i}",
        type="cylinder",
        fromto=[0.0, -ROTOR_HALF_LENGTH, 0.0, 0.0, ROTOR_HALF_LENGTH, 0.0],
        size=[ROTOR_RADIUS],
        material="rotor_mat",
        contype=0,
        conaffinity=0,
        mass=0,
    )
    body.add("geom", name=f"rotor_mark_{i}", type="box", pos=_fmt(0.06 * u + [0, -0.035, 0]),
             size=[0.01, 0.005, 0.01],
             rgba=[1, 1, 1, 1], contype=0, conaffinity=0, mass=0)


def to_xml_string(
    params: RobotParams,
    *,
    timestep: float = DEFAULT_TIMESTEP,
    integrator: str = "RK4",
    ctrl_limit: np.ndarray | None = None,
    model_name: str | None = None,
) -> str:
    """The MJCF text for `params`; deterministic, so committed models can be compared.

    It is ``build_mjcf(...).to_xml_string(precision=17)`` (same arguments, same errors), written
    without the element tree; a model name other than letters, digits, ``_``, ``.`` and ``-``
    (which XML would escape) goes through dm_control itself.

    Raises:
        ValueError: as `build_mjcf`.
    """
    name = model_name or f"fj_{params.n}link_{params.rotor_placement}"
    if not _PLAIN_NAME.fullmatch(name):
        root = build_mjcf(params, timestep=timestep, integrator=integrator,
                          ctrl_limit=ctrl_limit, model_name=model_name)
        return root.to_xml_string(precision=17)
    return _xml_text(params, timestep=timestep, integrator=integrator, ctrl_limit=ctrl_limit,
                     name=name)


#: Model names written as they are (nothing in them that XML escapes).
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_.\-]+")


def _num(value: float) -> str:
    """A float as dm_control writes it at precision 17: ``np.savetxt`` applies ``%.17g``
    with the % operator, so this does too."""
    return "%.17g" % value  # noqa: UP031


def _nums(values) -> str:
    """Numbers separated by spaces, each as `_num`."""
    return " ".join(["%.17g" % v for v in values])  # noqa: UP031


class _El:
    """One XML element: tag, (name, text) attributes in dm_control's schema order, children."""

    __slots__ = ("attrs", "children", "tag")

    def __init__(self, tag: str, attrs: str) -> None:
        self.tag, self.attrs, self.children = tag, attrs, []

    def add(self, tag: str, attrs: str) -> _El:
        child = _El(tag, attrs)
        self.children.append(child)
        return child

    def write(self, out: list[str], indent: str) -> None:
        head = f"{indent}<{self.tag}{self.attrs}"
        if not self.children:
            out.append(head + "/>\n")
            return
        out.append(head + ">\n")
        inner = indent + "  "
        for child in self.children:
            child.write(out, inner)
        out.append(f"{indent}</{self.tag}>\n")


#: The part of every model that does not depend on the robot, after <option>.
_FIXED_HEAD = f"""  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>
  <default>
    <default class="/"/>
  </default>
  <asset>
    <material name="link_mat" class="/" rgba="{_nums(LINK_RGBA)}"/>
    <material name="rotor_mat" class="/" rgba="{_nums(ROTOR_RGBA)}"/>
  </asset>
"""


def _xml_text(params: RobotParams, *, timestep: float, integrator: str,
              ctrl_limit: np.ndarray | None, name: str) -> str:
    """`build_mjcf`'s model as text: the same values (computed by the same expressions), in
    the element and attribute order dm_control writes, each number as `_num`."""
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator: expected one of {INTEGRATORS}, got {integrator!r}")
    if not (np.isfinite(timestep) and timestep > 0):
        raise ValueError(f"timestep: expected a finite value > 0 s, got {timestep}")
    n = params.n
    gravity = _nums([0.0, 0.0, 0.0 - params.gravity])  # 0.0 - g: no "-0" when g = 0
    world = _El("worldbody", "")
    world.add("light", ' name="light" class="/" pos="0 -3 3" dir="0 1 -1"')
    world.add("camera", ' name="front" class="/" pos="0 -6 0" xyaxes="1 0 0 0 0 1" mode="fixed"')

    u = link_direction(params)
    axis = ' type="hinge" axis="0 -1 0"'
    links = []
    parent = world
    for i in range(n):
        pos = [0.0, 0.0, 0.0] if i == 0 else _fmt(params.length[i - 1] * u)
        body = parent.add("body", f' name="link_{i}" pos="{_nums(pos)}"')
        body.add("joint", f' name="link_joint_{i}" class="/"{axis}'
                          f' damping="{_num(float(params.link_damping[i]))}"')
        inertia = _num(float(params.inertia[i]))
        body.add("inertial", f' pos="{_nums(_fmt(params.com[i] * u))}"'
                             f' mass="{_num(float(params.mass[i]))}"'
                             f' diaginertia="{inertia} {inertia} {inertia}"')
        tip = _nums(_fmt(params.length[i] * u))
        body.add("geom", f' name="link_geom_{i}" class="/" type="capsule" contype="0"'
                         f' conaffinity="0" size="{_num(LINK_RADIUS)}" material="link_mat"'
                         f' mass="0" fromto="0 0 0 {tip}"')
        body.add("site", f' name="tip_{i}" class="/" pos="{tip}" size="0.02"')
        links.append(body)
        parent = body

    offset = np.array([0.0, ROTOR_OFFSET_Y, 0.0])
    mark = (f' contype="0" conaffinity="0" size="{_nums([0.01, 0.005, 0.01])}" mass="0"'
            f' pos="{_nums(_fmt(0.06 * u + [0, -0.035, 0]))}" rgba="1 1 1 1"')
    cylinder = (f' type="cylinder" contype="0" conaffinity="0" size="{_num(ROTOR_RADIUS)}"'
                f' material="rotor_mat" mass="0" fromto="0 {_num(-ROTOR_HALF_LENGTH)} 0 0'
                f' {_num(ROTOR_HALF_LENGTH)} 0"')
    for i in range(n):
        J = float(params.rotor_inertia[i])
        B = _num(float(params.rotor_damping[i]))
        friction = float(params.rotor_frictionloss[i])
        # Omitted when zero, so that the ideal models' MJCF stays byte-identical.
        extra = f' frictionloss="{_num(friction)}"' if friction > 0.0 else ""
        if params.rotor_placement == "reduced":
            home = np.sum(params.length[:i]) * u
            body = world.add("body", f' name="rotor_{i}" pos="{_nums(_fmt(home + offset))}"')
            j_body = ROTOR_BODY_INERTIA_FRACTION * J
            body.add("joint", f' name="rotor_joint_{i}" class="/"{axis}'
                              f' armature="{_num(J - j_body)}" damping="{B}"{extra}')
            jb = _num(j_body)
            body.add("inertial", f' pos="0 0 0" mass="{_num(REDUCED_ROTOR_MASS)}"'
                                 f' diaginertia="{jb} {jb} {jb}"')
        else:
            parent = world if i == 0 else links[i - 1]
            pos = offset if i == 0 else params.length[i - 1] * u + offset
            body = parent.add("body", f' name="rotor_{i}" pos="{_nums(_fmt(pos))}"')
            body.add("joint", f' name="rotor_joint_{i}" class="/"{axis} damping="{B}"{extra}')
            jj = _num(J)
            body.add("inertial", f' pos="0 0 0" mass="{_num(float(params.rotor_mass[i]))}"'
                                 f' diaginertia="{jj} {jj} {jj}"')
        body.add("geom", f' name="rotor_geom_{i}" class="/"{cylinder}')
        body.add("geom", f' name="rotor_mark_{i}" class="/" type="box"{mark}')

    out = [f'<mujoco model="{name}">\n',
           '  <compiler autolimits="true" angle="radian"/>\n',
           f'  <option timestep="{_num(float(timestep))}" gravity="{gravity}"'
           f' integrator="{integrator}">\n',
           '    <flag contact="disable"/>\n',
           '  </option>\n',
           _FIXED_HEAD]
    world.write(out, "  ")

    stiffness, limits = [], []
    for i in range(n):
        K, K3 = float(params.stiffness[i]), float(params.stiffness_cubic[i])
        # Polynomial stiffness "a b c" is a x + b x² + c x³; a scalar when K3 = 0 (unchanged MJCF).
        stiffness.append(_nums([K, 0.0, K3]) if K3 > 0.0 else _num(K))
        limit = ""
        if ctrl_limit is not None:
            lim = float(np.asarray(ctrl_limit, dtype=float)[i])
            if not (np.isfinite(lim) and lim > 0):
                raise ValueError(f"ctrl_limit[{i}]: expected a finite value > 0 N·m, got {lim}")
            limit = f' ctrlrange="{_num(-lim)} {_num(lim)}"'
        limits.append(limit)
    _tail(out, stiffness, limits)
    return "".join(out)


def _tail(out: list[str], stiffness: list[str], limits: list[str]) -> None:
    """The spring tendons (each joint's stiffness text), the motors (each one's ctrlrange
    attribute or "") and the sensors of every model, and its end, onto `out`."""
    out.append("  <tendon>\n")
    for i, text in enumerate(stiffness):
        out.append(f'    <fixed name="spring_{i}" class="/" springlength="0"'
                   f' stiffness="{text}">\n'
                   f'      <joint joint="link_joint_{i}" coef="1"/>\n'
                   f'      <joint joint="rotor_joint_{i}" coef="-1"/>\n'
                   '    </fixed>\n')
    out.append("  </tendon>\n  <actuator>\n")
    for i, limit in enumerate(limits):
        out.append(f'    <motor name="motor_{i}" class="/"{limit} gear="1"'
                   f' joint="rotor_joint_{i}"/>\n')
    out.append("  </actuator>\n  <sensor>\n")
    for i in range(len(stiffness)):
        out.append(f'    <jointpos name="q_{i}" joint="link_joint_{i}"/>\n'
                   f'    <jointvel name="dq_{i}" joint="link_joint_{i}"/>\n'
                   f'    <jointpos name="theta_{i}" joint="rotor_joint_{i}"/>\n'
                   f'    <jointvel name="dtheta_{i}" joint="rotor_joint_{i}"/>\n')
    out.append("  </sensor>\n</mujoco>\n")


def committed_models() -> dict[str, str]:
    """File name -> MJCF text of every model committed under models/ (`fjmj.data.MODELS`)."""
    from fjmj.params import paper_2link

    return {
        "paper_2link.xml": to_xml_string(paper_2link(), model_name="paper_2link"),
        "paper_2link_mounted.xml": to_xml_string(
            paper_2link(rotor_placement="mounted"), model_name="paper_2link_mounted"
        ),
    }


def rotation_quaternion(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation matrix (3, 3), by MuJoCo's own
    ``mju_mat2Quat``."""
    import mujoco

    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return quat


def spatial_xml(chain, *, stiffness, rotor_inertia, rotor_damping, tip=None,
                timestep: float = DEFAULT_TIMESTEP, integrator: str = "RK4",
                name: str = "spatial_chain") -> str:
    """MJCF text of a spatial chain (`fjmj.chain.spatial.SpatialChain`) with reduced rotors:
    the names of the planar models (``link_{i}``, ``link_joint_{i}``, ``rotor_joint_{i}``,
    ``spring_{i}``, ``motor_{i}``, ``tip_{i}``, the four sensors per joint).

    Body ``link_{i}`` sits at the chain's offset and rotation in its parent and turns about
    its axis; its inertial is the link's mass, COM and full inertia. Each rotor is a body on
    its own fixed axis (z) in the world, its inertia J carried as the joint's armature as in
    the planar models, coupled to its link by the spring tendon. Site ``tip_{i}`` is the next
    joint's origin, and for the last link `tip` (3,) m in its frame (default its origin).

    Args:
        chain: the chain; its gravity becomes the model's.
        stiffness, rotor_inertia, rotor_damping: (n,) K N·m/rad, J kg·m², B N·m·s/rad.
        tip: the last tip site in the last link's frame.
        timestep, integrator: as `to_xml_string`.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator: expected one of {INTEGRATORS}, got {integrator!r}")
    n = chain.mass.shape[0]
    K, J, B = (np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)) for v in
               (stiffness, rotor_inertia, rotor_damping))
    tip = np.zeros(3) if tip is None else np.asarray(tip, dtype=np.float64)
    world = _El("worldbody", "")
    parent = world
    for i in range(n):
        body = parent.add("body", f' name="link_{i}" pos="{_nums(chain.offset[i])}"'
                                  f' quat="{_nums(rotation_quaternion(chain.rotation[i]))}"')
        body.add("joint", f' name="link_joint_{i}" class="/" type="hinge"'
                          f' axis="{_nums(chain.axis[i])}"')
        inertia = chain.inertia[i]
        full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                inertia[1, 2]]
        body.add("inertial", f' pos="{_nums(chain.com[i])}" mass="{_num(chain.mass[i])}"'
                             f' fullinertia="{_nums(full)}"')
        site = chain.offset[i + 1] if i + 1 < n else tip
        body.add("site", f' name="tip_{i}" class="/" pos="{_nums(site)}" size="0.02"')
        parent = body
    for i in range(n):
        body = world.add("body", f' name="rotor_{i}" pos="{_nums([0.3 * i, -1.0, -1.0])}"')
        j_body = ROTOR_BODY_INERTIA_FRACTION * J[i]
        body.add("joint", f' name="rotor_joint_{i}" class="/" type="hinge" axis="0 0 1"'
                          f' armature="{_num(J[i] - j_body)}" damping="{_num(B[i])}"')
        body.add("inertial", f' pos="0 0 0" mass="{_num(REDUCED_ROTOR_MASS)}"'
                             f' diaginertia="{_nums([j_body] * 3)}"')
    out = [f'<mujoco model="{name}">\n',
           '  <compiler autolimits="true" angle="radian"/>\n',
           f'  <option timestep="{_num(float(timestep))}" gravity="{_nums(chain.gravity)}"'
           f' integrator="{integrator}">\n',
           '    <flag contact="disable"/>\n',
           '  </option>\n',
           _FIXED_HEAD]
    world.write(out, "  ")
    _tail(out, [_num(k) for k in K], [""] * n)
    return "".join(out)
