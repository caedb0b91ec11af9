"""Frames of an episode for ``render_mode="rgb_array"``: MuJoCo's offscreen `mujoco.Renderer`.

Headless machines render through EGL or OSMesa, which MuJoCo picks from ``MUJOCO_GL`` when it is
first imported: ``MUJOCO_GL=egl`` (Mesa's libEGL with its software driver, or a GPU's) or
``MUJOCO_GL=osmesa`` (libOSMesa). fjmj's command line sets ``MUJOCO_GL=disable`` when it is
unset, and a process started so cannot render; set the variable before Python starts.
"""

from __future__ import annotations

import numpy as np

#: Frame size in pixels (the MJCF's offscreen buffer is 1280 × 720).
WIDTH, HEIGHT = 640, 480
#: The camera's view reaches this many times the arm's reach from its base.
FRAME_MARGIN = 1.1


class Frames:
    """Renders the true state of an episode's last observation, from a free camera that looks
    at the arm's plane (x–z) from −y, centred on the base, at the distance where a circle of
    `FRAME_MARGIN` × the reach (the sum of the link lengths) fills the vertical field of view:
    the arm stays in the frame in every configuration.

    It keeps its own `mujoco.MjData` (the plant's is never touched), compiled from the
    episode's MJCF, so the analytic plant renders the same way.
    """

    def __init__(self, xml: str, params, *, width: int = WIDTH, height: int = HEIGHT) -> None:
        """Raises: EnvError (MuJoCo's rendering is off, or its GL backend cannot start)."""
        import mujoco

        from fjmj.envs.core import EnvError

        if not hasattr(mujoco, "GLContext"):
            raise EnvError("render(): MuJoCo's rendering is off (MUJOCO_GL=disable); start "
                           "Python with MUJOCO_GL=egl (or osmesa) to render rgb_array frames")
        self.xml = xml
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        n = params.n
        adr = self.model.jnt_qposadr
        names = [f"link_joint_{i}" for i in range(n)] + [f"rotor_joint_{i}" for i in range(n)]
        self._qpos = np.array([adr[self.model.joint(name).id] for name in names])
        try:
            self.renderer = mujoco.Renderer(self.model, height, width)
        except Exception as exc:  # the GL backend's own error (a missing libEGL, no display)
            raise EnvError(f"render(): MuJoCo cannot start its GL backend: "
                           f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                           "; set MUJOCO_GL=egl or osmesa and install its library") from None
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = 0.0
        self.camera.azimuth, self.camera.elevation = 90.0, 0.0
        reach = float(np.sum(params.length))
        half = np.deg2rad(self.model.vis.global_.fovy) / 2
        self.camera.distance = FRAME_MARGIN * reach / np.tan(half)

    def frame(self, x: np.ndarray) -> np.ndarray:
        """(HEIGHT, WIDTH, 3) uint8 RGB of the robot at the true state `x` (4n,)."""
        import mujoco

        n = len(x) // 4
        self.data.qpos[self._qpos] = np.concatenate([x[:n], x[2 * n : 3 * n]])
        mujoco.mj_kinematics(self.model, self.data)
        self.renderer.update_scene(self.data, self.camera)
        return self.renderer.render()

    def close(self) -> None:
        """Free the GL context."""
        self.renderer.close()
