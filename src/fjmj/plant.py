"""The plants a controller runs on: the `Plant` protocol, `MujocoPlant` and `AnalyticPlant`.

`MujocoPlant` compiles the MJCF, resolves names once, reads sensors, writes ctrl/xfrc and steps
MuJoCo; `AnalyticPlant` integrates eq. (2) by RK4 with the same dt and held inputs (the paper's
own kind of simulation). Both address the state in the paper's order x = (q, q̇, θ, θ̇).
"""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np

from fjmj import dynamics as dyn
from fjmj import kinematics as kin
from fjmj import mjcf
from fjmj.disturbances import joint_couple_wrenches, tip_wrenches
from fjmj.errors import UserError
from fjmj.params import RobotParams

PLANT_KINDS = ("mujoco", "analytic")
#: Names of MuJoCo's warnings, by index of data.warning.
WARNING_NAMES = tuple(name for name, member in sorted(mujoco.mjtWarning.__members__.items(),
                                                      key=lambda item: int(item[1]))
                      if name != "mjNWARNING")


class Plant(Protocol):
    """What the runner steps. Inputs written before `step` are held over all its substeps."""

    params: RobotParams
    dt: float  # s, physics timestep

    @property
    def n(self) -> int: ...

    def reset(self, x0: np.ndarray | None = None, *, time: float = 0.0) -> None: ...

    def state(self) -> np.ndarray: ...

    def set_ctrl(self, u: np.ndarray) -> None: ...

    def set_joint_disturbance(self, d: np.ndarray) -> None: ...

    def set_tip_forces(self, forces: np.ndarray) -> None: ...

    def step(self, nstep: int = 1, *, forward: bool = True) -> None: ...

    def warnings(self) -> dict[str, int]: ...


class MujocoPlant:
    """A flexible-joint arm simulated by MuJoCo, addressed in the paper's state order.

    The state x = (q, q̇, θ, θ̇) has shape (4n,). All MuJoCo names are resolved to ids and
    addresses in the constructor; the step-time methods use only integer index arrays.

    Rotor friction (MuJoCo's ``frictionloss``) and the hardening spring (the tendon's
    polynomial stiffness "K 0 K3") are in the MJCF itself, so they act at every RK4 stage and in
    every mj_forward, with no callback.

    Attributes:
        params: the robot.
        model: the compiled MjModel (constant).
        data: the MjData (state).
    """

    def __init__(
        self,
        params: RobotParams,
        *,
        timestep: float = mjcf.DEFAULT_TIMESTEP,
        integrator: str = "RK4",
        ctrl_limit: np.ndarray | None = None,
        xml: str | None = None,
        model: mujoco.MjModel | None = None,
    ) -> None:
        if model is not None and xml is None:
            raise ValueError("model: give the MJCF text it was compiled from as xml too")
        self.params = params
        self.xml = xml or mjcf.to_xml_string(
            params, timestep=timestep, integrator=integrator, ctrl_limit=ctrl_limit
        )
        # `model`, when given, was compiled from `xml` by the caller and is not shared.
        self.model = model if model is not None else mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m, n = self.model, params.n

        def joint(name: str) -> int:
            return m.joint(name).id

        link_j = np.array([joint(f"link_joint_{i}") for i in range(n)])
        rotor_j = np.array([joint(f"rotor_joint_{i}") for i in range(n)])
        self.link_joint_ids = link_j
        self.link_qpos = m.jnt_qposadr[link_j].copy()
        self.link_dof = m.jnt_dofadr[link_j].copy()
        self.rotor_qpos = m.jnt_qposadr[rotor_j].copy()
        self.rotor_dof = m.jnt_dofadr[rotor_j].copy()
        self.link_bodies = np.array([m.body(f"link_{i}").id for i in range(n)])
        self.rotor_bodies = np.array([m.body(f"rotor_{i}").id for i in range(n)])
        self.parent_bodies = m.body_parentid[self.link_bodies].copy()
        self.tip_sites = np.array([m.site(f"tip_{i}").id for i in range(n)])
        self.actuators = np.array([m.actuator(f"motor_{i}").id for i in range(n)])

        def sensor_adr(prefix: str) -> np.ndarray:
            return np.array([m.sensor_adr[m.sensor(f"{prefix}_{i}").id] for i in range(n)])

        # Sensor addresses in the paper's state order (q, q̇, θ, θ̇).
        self.state_sensor_adr = np.concatenate(
            [sensor_adr("q"), sensor_adr("dq"), sensor_adr("theta"), sensor_adr("dtheta")]
        )
        self.dt = float(m.opt.timestep)
        self._ctrl = np.zeros(n)
        self.axes = np.tile(kin.AXIS, (n, 1))  # (n, 3) world hinge axes of the link joints
        self.chain = dyn.ChainModel.from_params(params).arrays  # the arm's geometry
        #: (mjNWARNING,) live view of data.warning[:].number
        self.warning_counts = self.data.warning.number
        mujoco.mj_forward(m, self.data)

    @property
    def n(self) -> int:
        """Number of links."""
        return self.params.n

    def __getstate__(self) -> dict:
        """For copy.deepcopy and pickle: everything but the live view into data (MjModel and
        MjData copy and pickle themselves)."""
        state = self.__dict__.copy()
        del state["warning_counts"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.warning_counts = self.data.warning.number

    def reset(self, x0: np.ndarray | None = None, *, time: float = 0.0) -> None:
        """Reset MuJoCo to the state x0 (4n,) (zero by default) and recompute derived quantities."""
        mujoco.mj_resetData(self.model, self.data)
        if x0 is not None:
            self.set_state(x0)
        self.data.time = time
        mujoco.mj_forward(self.model, self.data)

    def set_state(self, x: np.ndarray) -> None:
        """Write x = (q, q̇, θ, θ̇) into qpos/qvel (no forward pass)."""
        n = self.n
        x = np.asarray(x, dtype=np.float64)
        self.data.qpos[self.link_qpos] = x[:n]
        self.data.qvel[self.link_dof] = x[n : 2 * n]
        self.data.qpos[self.rotor_qpos] = x[2 * n : 3 * n]
        self.data.qvel[self.rotor_dof] = x[3 * n :]

    def state(self) -> np.ndarray:
        """The true state (4n,) read from qpos/qvel."""
        d = self.data
        return np.concatenate(
            [d.qpos[self.link_qpos], d.qvel[self.link_dof],
             d.qpos[self.rotor_qpos], d.qvel[self.rotor_dof]]
        )

    def measured_state(self) -> np.ndarray:
        """The state (4n,) as the jointpos/jointvel sensors report it."""
        return self.data.sensordata[self.state_sensor_adr]

    def set_ctrl(self, u: np.ndarray) -> None:
        """Write the motor torques u (n,) N·m into data.ctrl."""
        self.data.ctrl[self.actuators] = u

    def set_joint_disturbance(self, d: np.ndarray) -> None:
        """Apply the joint-space disturbance d (n,) N·m as torque couples in xfrc_applied.

        Overwrites the torque part of the link bodies' rows (and leaves forces alone). The
        couple axis is the planar arm's hinge axis, exactly `kinematics.AXIS` (MuJoCo's xaxis
        equals it to rounding), so no forward pass is needed to refresh it.
        """
        joint_couple_wrenches(np.asarray(d, dtype=np.float64), self.axes, self.link_bodies,
                              self.parent_bodies, self.data.xfrc_applied)

    def set_tip_forces(self, forces: np.ndarray) -> None:
        """Apply world-frame forces (n, 3) N at the link tips; call after set_joint_disturbance.

        Writes the force part of each link body's xfrc_applied row and adds the moment of the
        force about the body COM to its torque part (which set_joint_disturbance overwrote).
        The levers (tip site minus COM) come from the current q (`kinematics.tip_levers_k`).
        """
        q = self.data.qpos[self.link_qpos]
        tip_wrenches(np.asarray(forces, dtype=np.float64), kin.tip_levers_k(self.chain, q),
                     self.link_bodies, self.data.xfrc_applied)

    def clear_disturbances(self) -> None:
        """Zero xfrc_applied."""
        self.data.xfrc_applied[:] = 0.0

    def step(self, nstep: int = 1, *, forward: bool = True) -> None:
        """Advance MuJoCo by nstep physics steps with ctrl and xfrc_applied held.

        mj_step evaluates sensors (and energy, xaxis, site positions) before integrating, so
        afterwards they describe the previous state; the closing mj_forward (unless `forward`
        is False: the runner needs none of them) brings them to the new state without
        changing it.
        """
        mujoco.mj_step(self.model, self.data, nstep)
        if forward:
            mujoco.mj_forward(self.model, self.data)

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name (only those with a non-zero count)."""
        counts = self.warning_counts
        if not counts.any():
            return {}
        return {name: int(counts[i]) for i, name in enumerate(WARNING_NAMES) if counts[i]}

    def full_mass_matrix(self) -> np.ndarray:
        """The dense (nv, nv) MuJoCo inertia matrix at the current state (mj_fullM)."""
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        return M


class PlantError(UserError, ValueError):
    """A plant asked for something it cannot simulate (one line; a user error, exit 2)."""


class AnalyticPlant:
    """Eq. (2) integrated by classical RK4 with u and d held over each step (no MuJoCo).

    It carries the hardening spring (K3) but not rotor Coulomb friction: MuJoCo's frictionloss
    is a soft constraint with no counterpart in eq. (2), so a robot with rotor_frictionloss > 0
    is refused (`PlantError`, a ValueError).
    """

    def __init__(self, params: RobotParams, *, timestep: float) -> None:
        if np.any(params.rotor_frictionloss > 0.0):
            raise PlantError(
                "rotor_frictionloss: the analytic plant has no Coulomb friction (MuJoCo models "
                f"it as a constraint), got {params.rotor_frictionloss.tolist()} N·m; "
                "use the mujoco plant or set rotor_frictionloss to 0"
            )
        self.params = params
        self.model = dyn.ChainModel.from_params(params)
        self.dt = float(timestep)
        self._x = np.zeros(4 * params.n)
        self._u = np.zeros(params.n)
        self._d = np.zeros(params.n)
        self._tip = np.zeros(params.n)  # N·m, J_tip^T F held over the control step
        self._rk4 = None  # dynamics.rk4_stepper(), resolved at the first step

    def __getstate__(self) -> dict:
        """For copy.deepcopy and pickle: the compiled stepper is resolved again after."""
        return {**self.__dict__, "_rk4": None}

    @property
    def n(self) -> int:
        """Number of links."""
        return self.params.n

    def reset(self, x0: np.ndarray | None = None, *, time: float = 0.0) -> None:
        self._x = np.zeros(4 * self.n) if x0 is None else np.array(x0, dtype=np.float64)

    def measured_state(self) -> np.ndarray:
        return self._x.copy()

    def state(self) -> np.ndarray:
        return self._x.copy()

    def set_ctrl(self, u: np.ndarray) -> None:
        self._u = np.array(u, dtype=np.float64)

    def set_joint_disturbance(self, d: np.ndarray) -> None:
        self._d = np.array(d, dtype=np.float64)

    def set_tip_forces(self, forces: np.ndarray) -> None:
        """Tip forces (n, 3) N as joint torques J_tip^T F at the current q, held over the step."""
        self._tip = kin.tip_forces_torque(self.params, self._x[: self.n], forces)

    def step(self, nstep: int = 1, *, forward: bool = True) -> None:
        d = self._d + self._tip
        if self._rk4 is None:
            self._rk4 = dyn.rk4_stepper()
        x = np.ascontiguousarray(self._x, dtype=np.float64)
        self._x = self._rk4(self.model.arrays, x, self._u, d, self.dt, int(nstep))

    def warnings(self) -> dict[str, int]:
        return {}


def make_plant(kind: str, params: RobotParams, *, timestep: float, integrator: str = "RK4",
               ctrl_limit: np.ndarray | None = None, xml: str | None = None,
               model: mujoco.MjModel | None = None) -> Plant:
    """A plant of `kind` "mujoco" or "analytic" (`xml`: the MuJoCo plant's MJCF, if it was
    generated already from the same arguments; `model`: an MjModel compiled from `xml` that
    no one else holds, if there is one).

    Raises:
        ValueError: unknown kind, a non-RK4 analytic plant, or an analytic plant for a robot with
            rotor friction (`PlantError`).
    """
    if kind == "mujoco":
        return MujocoPlant(params, timestep=timestep, integrator=integrator,
                           ctrl_limit=ctrl_limit, xml=xml, model=model)
    if kind == "analytic":
        if integrator != "RK4":
            raise ValueError("plant: the analytic plant integrates with RK4 only")
        return AnalyticPlant(params, timestep=timestep)
    raise ValueError(f"plant: expected 'mujoco' or 'analytic', got {kind!r}")
