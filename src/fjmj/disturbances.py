"""Disturbance signals d(t) with ḋ(t), and their mapping onto MuJoCo body wrenches (xfrc_applied).

A joint-space disturbance d_i is applied as a torque couple: +d_i·axis_i on link i and -d_i·axis_i
on its parent (nothing for the world). In generalised coordinates this is exactly d on the link
joints and zero elsewhere. A Cartesian force at a tip site becomes the equivalent wrench at the
body's COM (MuJoCo applies xfrc_applied at xipos): see `MujocoPlant.set_tip_forces`.

Signals are frozen dataclasses with ``value(t)`` and ``rate(t)``, each returning shape (n,);
`SIGNALS` is the plain-dict registry by ``kind``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from fjmj.compiled import kernel
from fjmj.params import per_joint, shaped

#: Most sinusoids per joint of `BandLimitedNoise`. Each costs n sines per control step and
#: 2n floats of state; by the central limit theorem a sum of K random-phase sinusoids is
#: Gaussian to about 1/sqrt(K) already, 3 % at 1024, so more buys nothing but time and memory.
MAX_NOISE_COMPONENTS = 1024


class Disturbance(Protocol):
    """A joint-space disturbance d(t) (the tip forces come separately, as `TipForce`)."""

    def value(self, t: float) -> np.ndarray:
        """d at t (s): (n,) N·m."""
        ...


@dataclass(frozen=True, eq=False, kw_only=True)
class PaperDecay:
    """The paper's d_i(t) = scale_i (1/(1+t) + 1) (Section 4, scale = 1)."""

    n: int  # number of joints
    scale: np.ndarray | float = 1.0  # (n,) N·m, multiplies the paper's signal

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", per_joint(self.scale, self.n, "scale"))

    def value(self, t: float) -> np.ndarray:
        """d(t), (n,) N·m."""
        return self.grid_value(np.array([t], dtype=np.float64))[0]

    def grid_value(self, t: np.ndarray) -> np.ndarray:
        """d at every t of a (T,) grid, (T, n) N·m."""
        return self.scale * (1.0 / (1.0 + t[:, None]) + 1.0)

    def rate(self, t: float) -> np.ndarray:
        """ḋ(t), (n,) N·m/s."""
        return -self.scale / (1.0 + t) ** 2


@dataclass(frozen=True, eq=False, kw_only=True)
class Constant:
    """d(t) = level."""

    n: int  # number of joints
    level: np.ndarray | float = 0.0  # (n,) N·m

    def __post_init__(self) -> None:
        object.__setattr__(self, "level", per_joint(self.level, self.n, "level"))

    def value(self, t: float) -> np.ndarray:
        return self.level.copy()

    def grid_value(self, t: np.ndarray) -> np.ndarray:
        """d at every t of a (T,) grid, (T, n) N·m."""
        return np.tile(self.level, (len(t), 1))

    def rate(self, t: float) -> np.ndarray:
        return np.zeros(self.n)


@dataclass(frozen=True, eq=False, kw_only=True)
class Step:
    """d(t) = before for t < time, after for t >= time (ḋ = 0 away from the jump)."""

    n: int  # number of joints
    time: float = 1.0  # s, time of the jump
    before: np.ndarray | float = 0.0  # (n,) N·m
    after: np.ndarray | float = 1.0  # (n,) N·m

    def __post_init__(self) -> None:
        object.__setattr__(self, "before", per_joint(self.before, self.n, "before"))
        object.__setattr__(self, "after", per_joint(self.after, self.n, "after"))

    def value(self, t: float) -> np.ndarray:
        return (self.after if t >= self.time else self.before).copy()

    def rate(self, t: float) -> np.ndarray:
        return np.zeros(self.n)


@dataclass(frozen=True, eq=False, kw_only=True)
class Sinusoid:
    """d(t) = offset + amplitude sin(2π f t + phase)."""

    n: int  # number of joints
    amplitude: np.ndarray | float = 1.0  # (n,) N·m
    frequency: np.ndarray | float = 0.5  # (n,) Hz
    phase: np.ndarray | float = 0.0  # (n,) rad
    offset: np.ndarray | float = 0.0  # (n,) N·m

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency", "phase", "offset"):
            object.__setattr__(self, name, per_joint(getattr(self, name), self.n, name))

    def value(self, t: float) -> np.ndarray:
        return self.grid_value(np.array([t], dtype=np.float64))[0]

    def grid_value(self, t: np.ndarray) -> np.ndarray:
        """d at every t of a (T,) grid, (T, n) N·m."""
        w = 2.0 * np.pi * self.frequency
        return self.offset + self.amplitude * np.sin(w * t[:, None] + self.phase)

    def rate(self, t: float) -> np.ndarray:
        w = 2.0 * np.pi * self.frequency
        return self.amplitude * w * np.cos(w * t + self.phase)


@dataclass(frozen=True, eq=False, kw_only=True)
class BandLimitedNoise:
    """Seeded band-limited noise: a sum of sinusoids with random frequencies below a cutoff.

    d_i(t) = sum_k a sin(2π f_ik t + φ_ik), with f_ik ~ U(0, cutoff], φ_ik ~ U[0, 2π) and
    a = std·sqrt(2/components), so each component has RMS `std` over long windows. Smooth, so ḋ
    is exact; the same seed gives the same signal.
    """

    n: int  # number of joints
    std: np.ndarray | float = 0.5  # (n,) N·m, RMS of each joint's signal
    cutoff: float = 2.0  # Hz, highest frequency present
    components: int = 16  # number of sinusoids per joint
    seed: int = 0  # seed of the numpy Generator that draws frequencies and phases
    _freq: np.ndarray = field(init=False, repr=False)  # (n, components) Hz
    _phase: np.ndarray = field(init=False, repr=False)  # (n, components) rad

    def __post_init__(self) -> None:
        object.__setattr__(self, "std", per_joint(self.std, self.n, "std"))
        if not (np.isfinite(self.cutoff) and self.cutoff > 0):
            raise ValueError(f"cutoff: expected a finite value > 0 Hz, got {self.cutoff}")
        if not 1 <= self.components <= MAX_NOISE_COMPONENTS:
            raise ValueError(f"components: expected 1 to {MAX_NOISE_COMPONENTS} sinusoids per "
                             f"joint, got {self.components}")
        rng = np.random.default_rng(self.seed)
        freq = self.cutoff * (1.0 - rng.random((self.n, self.components)))
        phase = 2.0 * np.pi * rng.random((self.n, self.components))
        object.__setattr__(self, "_freq", freq)
        object.__setattr__(self, "_phase", phase)

    def _amp(self) -> np.ndarray:
        return self.std * np.sqrt(2.0 / self.components)

    def value(self, t: float) -> np.ndarray:
        w = 2.0 * np.pi * self._freq
        return self._amp() * np.sin(w * t + self._phase).sum(axis=1)

    def rate(self, t: float) -> np.ndarray:
        w = 2.0 * np.pi * self._freq
        return self._amp() * (w * np.cos(w * t + self._phase)).sum(axis=1)


@dataclass(frozen=True, eq=False, kw_only=True)
class TipForce:
    """A Cartesian force at the tip of one link, world frame, on for start <= t < stop.

    On MuJoCo it is applied as a force at the tip site (the equivalent COM wrench in
    xfrc_applied); its joint-space effect is J_tip^T F (`kinematics.tip_force_torque`).
    """

    n: int  # number of joints
    link: int = 1  # 1-based link whose tip is pushed
    force: np.ndarray | float = 0.0  # (3,) N, world frame (x, y, z); the arm moves in x-z
    start: float = 0.0  # s, switched on
    stop: float = float("inf")  # s, switched off

    def __post_init__(self) -> None:
        if not 1 <= self.link <= self.n:
            raise ValueError(f"link: expected 1..{self.n}, got {self.link}")
        object.__setattr__(self, "force", shaped(self.force, (3,), "force",
                                                 "a number or 3 numbers (N; world x, y, z)"))
        if not self.start < self.stop:
            raise ValueError(f"start: expected start < stop, got {self.start} >= {self.stop}")

    def force_at(self, t: float) -> np.ndarray:
        """F(t), (3,) N."""
        return self.force.copy() if self.start <= t < self.stop else np.zeros(3)


def tip_forces(parts: tuple, n: int, t: float) -> np.ndarray:
    """Sum of the `TipForce` parts at t, per link: (n, 3) N."""
    out = np.zeros((n, 3))
    for part in parts:
        out[part.link - 1] += part.force_at(t)
    return out


#: Cartesian disturbances, by ``kind`` (kept apart from the joint-space `SIGNALS`).
CARTESIAN = {"tip_force": TipForce}

SIGNALS = {
    "paper": PaperDecay,
    "constant": Constant,
    "step": Step,
    "sinusoid": Sinusoid,
    "noise": BandLimitedNoise,
}


@dataclass(frozen=True, eq=False)
class Sum:
    """The sum of several signals (a scenario's list of joint-space disturbances)."""

    parts: tuple  # of signals, each with value(t) and rate(t) of shape (n,)
    n: int  # number of joints

    def value(self, t: float) -> np.ndarray:
        out = np.zeros(self.n)
        for part in self.parts:
            out += part.value(t)
        return out

    def grid_value(self, t: np.ndarray) -> np.ndarray:
        """d at every t of a (T,) grid, (T, n) N·m (each part by its own grid where it has one)."""
        out = np.zeros((len(t), self.n))
        for part in self.parts:
            fast = getattr(part, "grid_value", None)
            out += fast(t) if fast is not None else np.array([part.value(tk) for tk in t.tolist()]
                                                             ).reshape(len(t), self.n)
        return out

    def rate(self, t: float) -> np.ndarray:
        out = np.zeros(self.n)
        for part in self.parts:
            out += part.rate(t)
        return out


@kernel(inline=True)
def joint_couple_wrenches(d, axes, link_bodies, parent_bodies, xfrc):
    """Write the torque couples of a joint-space disturbance into an xfrc_applied array.

    Args:
        d: (n,) N·m, disturbance torque on each link joint.
        axes: (n, 3) unit joint axes in the world frame (for the planar arms of fjmj every
            hinge axis is exactly `kinematics.AXIS`).
        link_bodies: (n,) body id of link i.
        parent_bodies: (n,) body id of link i's parent (0, the world, is skipped).
        xfrc: (nbody, 6) array to fill in place ([force, torque] per body); overwritten for the
            bodies involved (torque part), untouched elsewhere.
    """
    n = d.shape[0]
    for i in range(n):
        for a in range(3):
            xfrc[link_bodies[i], 3 + a] = d[i] * axes[i, a]
    for i in range(n):  # parents are distinct bodies, all written above (or the world)
        if parent_bodies[i] > 0:
            for a in range(3):
                xfrc[parent_bodies[i], 3 + a] -= d[i] * axes[i, a]


@kernel(inline=True)
def tip_wrenches(forces, levers, link_bodies, xfrc):
    """Forces (n, 3) N at the link tips as COM wrenches: force F, torque lever × F added.

    Call after `joint_couple_wrenches` (which overwrites the torque part); `levers` (n, 3) m
    is each tip site minus its link's COM (`kinematics.tip_levers_k`).
    """
    for i in range(forces.shape[0]):
        b = link_bodies[i]
        F = forces[i]
        r = levers[i]
        xfrc[b, 0] = F[0]
        xfrc[b, 1] = F[1]
        xfrc[b, 2] = F[2]
        xfrc[b, 3] += r[1] * F[2] - r[2] * F[1]
        xfrc[b, 4] += r[2] * F[0] - r[0] * F[2]
        xfrc[b, 5] += r[0] * F[1] - r[1] * F[0]
