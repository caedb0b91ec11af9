"""Physical parameters of a planar n-link flexible-joint arm, and its presets (the paper's Table 1,
Quanser's rotary flexible joint)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fjmj.errors import brief

MAX_LINKS = 10

#: A "point" link is a point mass at the distal end. MuJoCo's compiler rejects a moving body whose
#: principal inertias are not all above mjMINVAL (1e-15), so a point link carries a rotational
#: inertia of POINT_INERTIA_FRACTION * m * l**2 about its COM. The analytic model uses the same
#: value, so MuJoCo and the equations describe one system; the textbook closed form differs from
#: it by at most n * POINT_INERTIA_FRACTION * max(m l^2).
POINT_INERTIA_FRACTION = 1e-12

MASS_DISTRIBUTIONS = ("point", "rod", "general")
ZERO_ANGLES = ("down", "horizontal")
ROTOR_PLACEMENTS = ("reduced", "mounted")


def _described(value: object) -> str:
    """How a value of the wrong shape looks in a message: the number itself, how many values a
    list has ("3"), or "a nested list of shape (1, 2)"."""
    shape = np.shape(value)
    if len(shape) == 0:
        return brief(value)
    if len(shape) == 1:
        return str(shape[0])
    return f"a nested list of shape {shape}"


def _floats(name: str, value: object, expected: str) -> np.ndarray:
    """`value` as a float64 array, or a ValueError naming `name` and what was `expected`."""
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name}: expected {expected}, got {brief(value)}") from None


def _finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: every value must be finite, got {brief(arr.tolist())}")


def _vector(name: str, value: object, n: int | None) -> np.ndarray:
    """Return `value` as a read-only float64 vector, checking its length against n (a number
    is one value; a nested list is refused, not flattened)."""
    expected = f"{n} values (one per joint)" if n is not None else "a list of per-joint values"
    arr = _floats(name, value, expected)
    if arr.ndim > 1:
        raise ValueError(f"{name}: expected {expected}, got {_described(value)}")
    arr = arr.reshape(-1)
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name}: expected {expected}, got {arr.shape[0]}")
    _finite(name, arr)
    arr.setflags(write=False)
    return arr


def shaped(value: object, shape: tuple[int, ...], name: str, expected: str) -> np.ndarray:
    """`value` broadcast to `shape` as a read-only float64 array (a copy), or a ValueError
    naming `name`, what was `expected` (e.g. "a number or 3 numbers (N)") and what was given."""
    arr = _floats(name, value, expected)
    try:
        arr = np.broadcast_to(arr, shape).copy()
    except ValueError:
        raise ValueError(f"{name}: expected {expected}, got {_described(value)}") from None
    _finite(name, arr)
    arr.setflags(write=False)
    return arr


def per_joint(value: object, n: int, name: str) -> np.ndarray:
    """A scalar or n values as a read-only (n,) float64 vector, or a ValueError naming `name`."""
    return shaped(value, (n,), name, f"a scalar or {n} values (one per joint)")


def _positive(name: str, arr: np.ndarray) -> None:
    if np.any(arr <= 0.0):
        raise ValueError(f"{name}: every value must be > 0, got {brief(arr.tolist())}")


def _nonnegative(name: str, arr: np.ndarray) -> None:
    if np.any(arr < 0.0):
        raise ValueError(f"{name}: every value must be >= 0, got {brief(arr.tolist())}")


@dataclass(frozen=True, eq=False, kw_only=True)
class RobotParams:
    """A planar n-link flexible-joint arm moving in a vertical plane (paper eq. (1)).

    Index i = 0..n-1 here is joint/link i+1 in the paper. Every per-joint field has shape (n,).
    Joint angles q_i are relative (link i against link i-1); positive q turns the link
    counter-clockwise as seen with gravity pointing down the page.

    Two non-idealities of real elastic joints, both zero by default (the paper's ideal joint):

    * ``rotor_frictionloss``: Coulomb friction on each rotor, MuJoCo's joint ``frictionloss``
      (a soft constraint). The analytic model has no such term, so the analytic plant refuses it.
    * ``stiffness_cubic``: a hardening spring, τ_spring = K δ + K3 δ³ with δ = q − θ. The
      analytic model carries it; MuJoCo (>= 4.0) has it natively, as the spring tendon's
      polynomial stiffness "K 0 K3".
    """

    mass: np.ndarray  # (n,) kg, link masses m_i
    length: np.ndarray  # (n,) m, joint-to-joint link lengths l_i
    stiffness: np.ndarray  # (n,) N·m/rad, joint spring stiffness K_i
    rotor_inertia: np.ndarray  # (n,) kg·m², rotor inertia J_i about its axis
    rotor_damping: np.ndarray  # (n,) N·m·s/rad, rotor viscous damping B_i
    mass_distribution: str = "point"  # "point" (distal point mass), "rod" (uniform) or "general"
    com: np.ndarray | None = None  # (n,) m, joint-to-COM distance along the link ("general" only)
    inertia: np.ndarray | None = None  # (n,) kg·m², link inertia about its COM ("general" only)
    link_damping: np.ndarray | None = None  # (n,) N·m·s/rad, link-side viscous damping (default 0)
    rotor_frictionloss: np.ndarray | None = None  # (n,) N·m, rotor Coulomb friction (default 0)
    stiffness_cubic: np.ndarray | None = None  # (n,) N·m/rad³, hardening spring K3 (default 0)
    gravity: float = 9.8  # m/s², magnitude of gravity, acting down in the arm's plane
    zero_angle: str = "down"  # "down": q = 0 hangs straight down; "horizontal": q = 0 is level
    rotor_placement: str = "reduced"  # "reduced": paper eq. (1) exactly; "mounted": rotor on link
    rotor_mass: np.ndarray | None = None  # (n,) kg, rotor body mass (only "mounted" feels it)
    n: int = field(init=False)  # number of links, from the length of `mass`

    def __post_init__(self) -> None:
        mass = _vector("mass", self.mass, None)
        n = int(mass.shape[0])
        if not 1 <= n <= MAX_LINKS:
            raise ValueError(f"mass: expected 1 to {MAX_LINKS} values (one per link), got {n}")
        object.__setattr__(self, "n", n)
        _positive("mass", mass)
        object.__setattr__(self, "mass", mass)
        for name in ("length", "stiffness", "rotor_inertia"):
            arr = _vector(name, getattr(self, name), n)
            _positive(name, arr)
            object.__setattr__(self, name, arr)
        damping = _vector("rotor_damping", self.rotor_damping, n)
        _nonnegative("rotor_damping", damping)
        object.__setattr__(self, "rotor_damping", damping)

        link_damping = np.zeros(n) if self.link_damping is None else self.link_damping
        link_damping = _vector("link_damping", link_damping, n)
        _nonnegative("link_damping", link_damping)
        object.__setattr__(self, "link_damping", link_damping)

        for name in ("rotor_frictionloss", "stiffness_cubic"):
            value = getattr(self, name)
            arr = _vector(name, np.zeros(n) if value is None else value, n)
            _nonnegative(name, arr)
            object.__setattr__(self, name, arr)

        rotor_mass = np.full(n, 0.5) if self.rotor_mass is None else self.rotor_mass
        rotor_mass = _vector("rotor_mass", rotor_mass, n)
        _positive("rotor_mass", rotor_mass)
        object.__setattr__(self, "rotor_mass", rotor_mass)

        self._resolve_mass_distribution()

        if not np.isfinite(self.gravity) or self.gravity < 0.0:
            raise ValueError(f"gravity: expected a finite value >= 0 m/s², got {self.gravity}")
        object.__setattr__(self, "gravity", float(self.gravity))
        if self.zero_angle not in ZERO_ANGLES:
            raise ValueError(f"zero_angle: expected one of {ZERO_ANGLES}, got {self.zero_angle!r}")
        if self.rotor_placement not in ROTOR_PLACEMENTS:
            raise ValueError(
                f"rotor_placement: expected one of {ROTOR_PLACEMENTS}, got {self.rotor_placement!r}"
            )

    def _resolve_mass_distribution(self) -> None:
        n, m, length = self.n, self.mass, self.length
        kind = self.mass_distribution
        if kind not in MASS_DISTRIBUTIONS:
            raise ValueError(
                f"mass_distribution: expected one of {MASS_DISTRIBUTIONS}, got {kind!r}"
            )
        if kind == "general":
            if self.com is None or self.inertia is None:
                raise ValueError("com, inertia: both are required when mass_distribution='general'")
            com = _vector("com", self.com, n)
            inertia = _vector("inertia", self.inertia, n)
            _nonnegative("com", com)
            _positive("inertia", inertia)
        else:
            if self.com is not None or self.inertia is not None:
                raise ValueError(
                    f"com, inertia: given only with mass_distribution='general', not {kind!r}"
                )
            with np.errstate(over="ignore", under="ignore"):
                if kind == "point":
                    com = length.copy()
                    inertia = POINT_INERTIA_FRACTION * m * length**2
                else:  # uniform rod
                    com = 0.5 * length
                    inertia = m * length**2 / 12.0
            if not np.all(np.isfinite(inertia)):
                raise ValueError(f"length: expected links whose inertia (from m l²) is finite, "
                                 f"got {brief(inertia.tolist())} kg·m²")
            com = _vector("com", com, n)
            inertia = _vector("inertia", inertia, n)
        object.__setattr__(self, "com", com)
        object.__setattr__(self, "inertia", inertia)

    def replace(self, **changes: object) -> RobotParams:
        """Return a copy with some fields changed (com/inertia reset unless 'general')."""
        fields = {
            name: getattr(self, name)
            for name in (
                "mass", "length", "stiffness", "rotor_inertia", "rotor_damping",
                "mass_distribution", "link_damping", "rotor_frictionloss", "stiffness_cubic",
                "gravity", "zero_angle", "rotor_placement", "rotor_mass",
            )
        }
        if self.mass_distribution == "general":
            fields["com"], fields["inertia"] = self.com, self.inertia
        fields.update(changes)
        if fields["mass_distribution"] != "general":
            fields.pop("com", None)
            fields.pop("inertia", None)
        return RobotParams(**fields)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, object]:
        """Plain-Python description (lists and scalars), e.g. for recording metadata."""
        out: dict[str, object] = {}
        for name in (
            "mass", "length", "com", "inertia", "stiffness", "rotor_inertia", "rotor_damping",
            "link_damping", "rotor_mass", "rotor_frictionloss", "stiffness_cubic",
        ):
            out[name] = getattr(self, name).tolist()
        out.update(
            mass_distribution=self.mass_distribution,
            gravity=self.gravity,
            zero_angle=self.zero_angle,
            rotor_placement=self.rotor_placement,
        )
        return out

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> RobotParams:
        """Inverse of `to_dict` (com and inertia are derived unless the distribution is
        "general"; a dict written before rotor_frictionloss/stiffness_cubic existed gives zeros)."""
        data = dict(data)
        if data.get("mass_distribution") != "general":
            data.pop("com", None)
            data.pop("inertia", None)
        return cls(**data)


def paper_2link(
    *,
    mass_distribution: str = "point",
    zero_angle: str = "down",
    rotor_placement: str = "reduced",
) -> RobotParams:
    """The two-link arm of the paper's Table 1 (Section 4).

    m = l = 1, J = 1 kg·m², B = 0.1 N·m·s/rad, K = 100 N·m/rad, g = 9.8 m/s². The paper takes
    M, C and G from its ref. [43] without printing them. Defaults chosen here, and why:

    * ``mass_distribution="point"``: the textbook form with point masses at the distal ends.
    * ``zero_angle="down"``: q = 0 hangs straight down, so the paper's x(0) = 0 is a rest state.
    * ``rotor_placement="reduced"``: MuJoCo then integrates exactly eq. (1).
    * no link-side damping (eq. (1) has none).
    """
    return RobotParams(
        mass=[1.0, 1.0],
        length=[1.0, 1.0],
        stiffness=[100.0, 100.0],
        rotor_inertia=[1.0, 1.0],
        rotor_damping=[0.1, 0.1],
        mass_distribution=mass_distribution,
        gravity=9.8,
        zero_angle=zero_angle,
        rotor_placement=rotor_placement,
    )


#: Quanser rotary flexible joint, as commonly quoted from its manual (see `quanser_rotflex`).
QUANSER_STIFFNESS = 1.61  # N·m/rad, joint stiffness Ks
QUANSER_HUB_INERTIA = 0.0021  # kg·m², hub (rotor side) inertia
QUANSER_LINK_INERTIA = 0.0059  # kg·m², link inertia about the joint axis
QUANSER_DAMPING = 0.004  # N·m·s/rad, chosen here (see `quanser_rotflex`)
QUANSER_LINK_MASS = 0.065  # kg, chosen split of the link inertia (see `quanser_rotflex`)
QUANSER_LINK_LENGTH = 0.3  # m, chosen
QUANSER_LINK_COM = 0.15  # m, chosen (mid-link)


def quanser_rotflex(
    *,
    mass_distribution: str = "general",
    zero_angle: str = "horizontal",
    rotor_placement: str = "reduced",
) -> RobotParams:
    """A single-link arm with the parameters of the Quanser rotary flexible joint module.

    Source: Quanser Inc., "Rotary Flexible Joint — User Manual" and the SRV02 + FLEXGAGE /
    Rotary Flexible Joint workbook. The numbers are those commonly quoted from that manual (not
    re-read from the manual for this preset): joint stiffness Ks ≈ 1.61 N·m/rad, hub (rotor)
    inertia ≈ 0.0021 kg·m², link inertia ≈ 0.0059 kg·m² about the joint axis. The arm turns in
    a horizontal plane, so gravity = 0 and zero_angle = "horizontal".

    Choices made here, not taken from the manual:

    * B = 0.004 N·m·s/rad, a small rotor viscous damping (hub time constant J/B ≈ 0.5 s):
      the figures quoted above give no damping, and none was checked against the manual.
    * The link: mass 0.065 kg, length 0.3 m, COM at 0.15 m and, for the default "general"
      distribution, I_c = 0.0059 − 0.065·0.15² = 0.0044375 kg·m² about the COM, so that
      m c² + I_c = 0.0059 kg·m² (I_c lumps the arm's own inertia and the load it carries).
      With one link and no gravity only m c² + I_c enters the dynamics, so "point"
      (m = 0.0059/l²) and "rod" (m = 3·0.0059/l²) are offered with the same 0.0059 kg·m²
      about the joint (to 1e-12 relative for "point", see POINT_INERTIA_FRACTION).
    """
    inertia = QUANSER_LINK_INERTIA
    length = QUANSER_LINK_LENGTH
    extra: dict[str, object] = {}
    if mass_distribution == "general":
        mass, com = QUANSER_LINK_MASS, QUANSER_LINK_COM
        extra = {"com": [com], "inertia": [inertia - mass * com**2]}
    elif mass_distribution == "point":
        mass = inertia / length**2
    elif mass_distribution == "rod":
        mass = 3.0 * inertia / length**2
    else:
        mass = QUANSER_LINK_MASS  # RobotParams names the bad distribution
    return RobotParams(
        mass=[mass],
        length=[length],
        stiffness=[QUANSER_STIFFNESS],
        rotor_inertia=[QUANSER_HUB_INERTIA],
        rotor_damping=[QUANSER_DAMPING],
        mass_distribution=mass_distribution,
        gravity=0.0,
        zero_angle=zero_angle,
        rotor_placement=rotor_placement,
        **extra,
    )


PRESETS = {"paper_2link": paper_2link, "quanser_rotflex": quanser_rotflex}
