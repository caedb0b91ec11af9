"""Analytic model against MuJoCo: the checks behind ``fjmj check`` and the test suite.

Every check returns `CheckResult` rows with a tolerance stated and derived next to it:

* Pointwise quantities (M, bias, springs, damping, xfrc mapping, accelerations) are the same
  formulas evaluated two ways, so they agree to floating-point level. Tolerance:
  ``POINTWISE_RTOL = 1e-10`` relative to the quantity's scale, which is 1e5 times more than the
  rounding of O(n²) flops (n² eps ≈ 1e-14 for n = 7) and the level the foundation issue asks for.
* Accelerations divide by M, so their tolerance is POINTWISE_RTOL times cond(M).
* Rollouts with the same RK4 and dt differ only by rounding, injected at most ``c eps |x|`` per
  step and amplified at most by the flow's measured sensitivity A (from a perturbed rollout):
  ``tol = N_steps c eps max|x| A`` with c = 100 n (a generous flop count per component).
* Convergence orders: log2 of successive error ratios as dt halves; Euler is first order and
  RK4 fourth, each within 0.15, the size of the next term's contamination at ω dt <= 0.06.
* A hardening spring (K3 > 0) is MuJoCo's polynomial tendon stiffness "K 0 K3", evaluated in
  every mj_passive (so at every RK4 stage) and reported in qfrc_spring. `check_cubic` runs the
  same checks on it with the same tolerances: the spring row compares K δ + K3 δ³ with
  qfrc_spring (a few flops more on each side, far inside POINTWISE_RTOL), and the rollout bound
  needs no change, because the two integrations still differ by rounding only (the cubic's
  flops are inside the c = 100 n allowance) and the measured A already includes the cubic's
  stiffening of the flow. Its energy rows use the same RK4 bound, with ω from the stiffness
  K + 3 K3 δ² at the largest twist δ that the run's energy allows.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from fjmj import dynamics as dyn
from fjmj.params import MASS_DISTRIBUTIONS, ZERO_ANGLES, RobotParams, paper_2link
from fjmj.plant import MujocoPlant

EPS = float(np.finfo(np.float64).eps)
POINTWISE_RTOL = 1e-10


@dataclass(frozen=True)
class CheckResult:
    """One row of the cross-check table."""

    quantity: str  # what was compared
    case: str  # which robot
    max_abs: float  # largest absolute difference, in the quantity's unit
    max_rel: float  # max_abs divided by the quantity's scale (dimensionless)
    tol: float  # tolerance on max_rel (or on the order, for convergence rows)
    passed: bool  # max_rel <= tol (always True for informational rows)
    info: bool = False  # informational only (e.g. the unmodelled coupling of "mounted")
    note: str = ""  # how the tolerance or the figure was obtained

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dict."""
        return asdict(self)


def _row(quantity: str, case: str, err: np.ndarray, scale: float, tol: float, note: str = "",
         info: bool = False) -> CheckResult:
    max_abs = float(np.max(np.abs(err))) if np.size(err) else 0.0
    max_rel = max_abs / scale if scale > 0 else max_abs
    passed = True if info else bool(max_rel <= tol)
    return CheckResult(quantity, case, max_abs, max_rel, tol, passed, info, note)


def random_params(rng: np.random.Generator, n: int, *, rotor_placement: str = "reduced",
                  undamped: bool = False) -> RobotParams:
    """Random physically sensible parameters for an n-link arm (for checks and tests)."""
    dist = MASS_DISTRIBUTIONS[int(rng.integers(len(MASS_DISTRIBUTIONS)))]
    mass = rng.uniform(0.2, 3.0, n)
    length = rng.uniform(0.2, 1.5, n)
    extra = {}
    if dist == "general":
        extra = {"com": rng.uniform(0.05, 1.0, n) * length,
                 "inertia": rng.uniform(0.01, 0.3, n) * mass * length**2}
    return RobotParams(
        mass=mass,
        length=length,
        stiffness=rng.uniform(20.0, 300.0, n),
        rotor_inertia=rng.uniform(0.05, 2.0, n),
        rotor_damping=np.zeros(n) if undamped else rng.uniform(0.0, 0.5, n),
        link_damping=np.zeros(n) if undamped else rng.uniform(0.0, 0.2, n),
        mass_distribution=dist,
        gravity=9.81,
        zero_angle=ZERO_ANGLES[int(rng.integers(2))],
        rotor_placement=rotor_placement,
        **extra,
    )


def random_state(rng: np.random.Generator, n: int, *, twist: float = 0.1) -> np.ndarray:
    """A random state (4n,): q uniform on (-π, π), moderate velocities, a spring twist q − θ of
    standard deviation `twist` rad (small by default)."""
    q = rng.uniform(-np.pi, np.pi, n)
    return np.concatenate([q, rng.normal(0, 2, n), q + rng.normal(0, twist, n),
                           rng.normal(0, 2, n)])


def check_pointwise(params: RobotParams, states: np.ndarray, rng: np.random.Generator,
                    case: str) -> list[CheckResult]:
    """M, bias, spring, damping, xfrc mapping and accelerations at each of `states` (S, 4n)."""
    plant = MujocoPlant(params)
    m, d, n = plant.model, plant.data, params.n
    L, R = plant.link_dof, plant.rotor_dof
    err = {k: [] for k in ("M", "Mr", "Mc", "bias", "bias_r", "spring", "damper", "xfrc", "acc")}
    scale = {k: 0.0 for k in err}
    cond_max = 1.0
    reduced = params.rotor_placement == "reduced"
    cubic = bool(np.any(params.stiffness_cubic > 0.0))
    for x in states:
        q, dq, th, dth = dyn.split_state(x, n)
        u = rng.normal(0, 5, n)
        dist = rng.normal(0, 2, n)
        plant.reset(x)
        Mfull = plant.full_mass_matrix()
        Ma = dyn.mass_matrix(params, q)
        err["M"].append(Mfull[np.ix_(L, L)] - Ma)
        scale["M"] = max(scale["M"], np.abs(Ma).max())
        err["Mr"].append(Mfull[np.ix_(R, R)] - np.diag(params.rotor_inertia))
        scale["Mr"] = max(scale["Mr"], params.rotor_inertia.max())
        err["Mc"].append(Mfull[np.ix_(L, R)])
        scale["Mc"] = max(scale["Mc"], np.abs(Ma).max())
        bias = dyn.bias_torque(params, q, dq)
        err["bias"].append(d.qfrc_bias[L] - bias)
        err["bias_r"].append(d.qfrc_bias[R])
        scale["bias"] = max(scale["bias"], np.abs(bias).max(),
                            np.abs(dyn.gravity_vector(params, q)).max())
        scale["bias_r"] = scale["bias"]
        spring = dyn.spring_torque(params, q, th)  # K(q - θ) + K3(q - θ)³
        err["spring"].append(np.concatenate([d.qfrc_spring[L] + spring, d.qfrc_spring[R] - spring]))
        scale["spring"] = max(scale["spring"], np.abs(spring).max())
        damp = np.concatenate([-params.link_damping * dq, -params.rotor_damping * dth])
        err["damper"].append(np.concatenate([d.qfrc_damper[L], d.qfrc_damper[R]]) - damp)
        scale["damper"] = max(scale["damper"], np.abs(damp).max(), 1e-300)

        # xfrc couple: qacc with the couple in xfrc_applied == qacc with d in qfrc_applied.
        plant.set_ctrl(u)
        plant.set_joint_disturbance(dist)
        mujoco.mj_forward(m, d)
        qacc_xfrc = d.qacc.copy()
        plant.clear_disturbances()
        d.qfrc_applied[L] = dist
        mujoco.mj_forward(m, d)
        qacc_qfrc = d.qacc.copy()
        d.qfrc_applied[:] = 0.0
        err["xfrc"].append(qacc_xfrc - qacc_qfrc)
        scale["xfrc"] = max(scale["xfrc"], np.abs(qacc_qfrc).max())

        if reduced:
            ddq, ddth = dyn.accelerations(params, x, u, dist)
            err["acc"].append(np.concatenate([qacc_xfrc[L] - ddq, qacc_xfrc[R] - ddth]))
            scale["acc"] = max(scale["acc"], np.abs(ddq).max(), np.abs(ddth).max())
            cond_max = max(cond_max, float(np.linalg.cond(Ma)))

    rows = [
        _row("M link block vs mj_fullM", case, np.array(err["M"]), scale["M"], POINTWISE_RTOL,
             info=not reduced, note="" if reduced else "mounted rotor masses/inertia (unmodelled)"),
        _row("M rotor block vs diag(J)", case, np.array(err["Mr"]), scale["Mr"], POINTWISE_RTOL),
    ]
    if reduced:
        rows.append(_row("M coupling block is zero", case, np.array(err["Mc"]), scale["Mc"],
                         POINTWISE_RTOL))
    else:
        rows.append(_row("M coupling block (unmodelled)", case, np.array(err["Mc"]), scale["Mc"],
                         0.0, info=True, note="size of the mounted rotors' coupling"))
    rows += [
        _row("C q̇ + G vs qfrc_bias", case, np.array(err["bias"]), scale["bias"], POINTWISE_RTOL,
             info=not reduced),
        _row("rotor qfrc_bias is zero", case, np.array(err["bias_r"]), scale["bias_r"],
             POINTWISE_RTOL, info=not reduced),
        _row("K(q-θ) + K3(q-θ)³ vs qfrc_spring" if cubic else "K(q-θ) vs qfrc_spring", case,
             np.array(err["spring"]), scale["spring"], POINTWISE_RTOL),
        _row("damping vs qfrc_damper", case, np.array(err["damper"]), scale["damper"],
             POINTWISE_RTOL),
        _row("xfrc couple vs qfrc_applied (qacc)", case, np.array(err["xfrc"]), scale["xfrc"],
             POINTWISE_RTOL),
    ]
    if reduced:
        rows.append(_row("accelerations vs qacc", case, np.array(err["acc"]), scale["acc"],
                         POINTWISE_RTOL * cond_max,
                         note=f"tol = 1e-10 cond(M), cond <= {cond_max:.3g}"))
    return rows


def smooth_inputs(rng: np.random.Generator, n: int, *, amp: float, components: int = 4):
    """A random smooth signal t -> (n,) (sum of sinusoids below 2 Hz)."""
    freq = rng.uniform(0.1, 2.0, (n, components))
    phase = rng.uniform(0, 2 * np.pi, (n, components))
    a = rng.uniform(0.2, 1.0, (n, components)) * amp / components

    def signal(t: float) -> np.ndarray:
        return (a * np.sin(2 * np.pi * freq * t + phase)).sum(axis=1)

    return signal


def analytic_rollout(params: RobotParams, x0: np.ndarray, u_of_t, d_of_t, dt: float,
                     steps: int) -> np.ndarray:
    """Analytic RK4 rollout with u, d sampled at the start of each step; returns (steps+1, 4n)."""
    arrays = dyn.ChainModel.from_params(params).arrays
    step = dyn.rk4_stepper()
    xs = np.empty((steps + 1, 4 * params.n))
    xs[0] = x0
    for k in range(steps):
        t = k * dt
        u, d = (np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=np.float64),
                                                     (params.n,))) for v in (u_of_t(t), d_of_t(t)))
        xs[k + 1] = step(arrays, xs[k], u, d, float(dt), 1)
    return xs


def mujoco_rollout(plant: MujocoPlant, x0: np.ndarray, u_of_t, d_of_t, steps: int) -> np.ndarray:
    """MuJoCo rollout (its own integrator) with u, d held over each step; (steps+1, 4n)."""
    plant.reset(x0)
    xs = np.empty((steps + 1, 4 * plant.n))
    xs[0] = plant.state()
    for k in range(steps):
        t = k * plant.dt
        plant.set_ctrl(u_of_t(t))
        plant.set_joint_disturbance(d_of_t(t))
        plant.step()
        xs[k + 1] = plant.state()
    return xs


def check_rollout(params: RobotParams, rng: np.random.Generator, case: str, *,
                  duration: float = 1.0, dt: float = 1e-3, twist: float = 0.1) -> CheckResult:
    """Open-loop MuJoCo RK4 vs analytic RK4 with the same dt and held random smooth inputs
    (`twist`: the initial spring twist's standard deviation, rad)."""
    n = params.n
    steps = round(duration / dt)
    x0 = random_state(rng, n, twist=twist)
    x0[n:2 * n] *= 0.5
    u_of_t = smooth_inputs(rng, n, amp=5.0)
    d_of_t = smooth_inputs(rng, n, amp=2.0)
    plant = MujocoPlant(params, timestep=dt, integrator="RK4")
    xm = mujoco_rollout(plant, x0, u_of_t, d_of_t, steps)
    xa = analytic_rollout(params, x0, u_of_t, d_of_t, dt, steps)
    # Sensitivity of the flow: a rollout from a perturbed start, in its linear regime.
    delta0 = 1e-8 * max(1.0, np.abs(x0).max())
    direction = rng.normal(size=4 * n)
    direction /= np.abs(direction).max()
    xp = analytic_rollout(params, x0 + delta0 * direction, u_of_t, d_of_t, dt, steps)
    amplification = max(1.0, float(np.abs(xp - xa).max() / delta0))
    scale = float(np.abs(xa).max())
    tol_abs = steps * 100 * n * EPS * scale * amplification
    return _row(f"RK4 rollout {duration:g} s, dt {dt:g} s", case, xm - xa, scale, tol_abs / scale,
                note=f"tol = N c eps |x| A, A = {amplification:.3g}")


def check_convergence(params: RobotParams, integrator: str, case: str) -> CheckResult:
    """Empirical order of MuJoCo's Euler or RK4 against a fine-step RK4 reference.

    Constant u and d (so holding them adds no error), T = 0.5 s from a twisted, moving state.
    The error of each dt is the max over the trajectory, sampled every 8 ms (a final-state error
    alone can cancel by chance). max_rel reports the worst |order - expected|; tolerance 0.15.
    """
    n = params.n
    duration, sample = 0.5, 8e-3
    x0 = np.concatenate([np.full(n, 0.4), np.full(n, -0.5), np.full(n, 0.3), np.full(n, 0.8)])
    u = np.full(n, 1.0)
    dist = np.full(n, 0.5)

    def samples(integ: str, dt: float) -> np.ndarray:
        plant = MujocoPlant(params, timestep=dt, integrator=integ)
        xs = mujoco_rollout(plant, x0, lambda t: u, lambda t: dist, round(duration / dt))
        return xs[:: round(sample / dt)]

    reference = samples("RK4", sample / 128)
    if integrator == "Euler":
        dts, expected = [2e-3, 1e-3, 5e-4], 1.0
    else:
        dts, expected = [4e-3, 2e-3, 1e-3], 4.0
    errors = [float(np.abs(samples(integrator, h) - reference).max()) for h in dts]
    orders = [float(np.log2(errors[i] / errors[i + 1])) for i in range(len(errors) - 1)]
    worst = max(abs(o - expected) for o in orders)
    return CheckResult(
        quantity=f"{integrator} convergence order (expect {expected:g})",
        case=case,
        max_abs=errors[-1],
        max_rel=worst,
        tol=0.15,
        passed=worst <= 0.15,
        note="orders " + ", ".join(f"{o:.3f}" for o in orders) + f" at dt {dts}",
    )


def energy_drift_bound(params: RobotParams, x0: np.ndarray, duration: float, dt: float, *,
                       configurations: np.ndarray | None = None) -> float:
    """Bound (J) on RK4's energy drift for an undamped, unforced run.

    RK4's local error on the linearised flow is the Taylor remainder (ω dt)^5/5! of |x|, so after
    N = T/dt steps the relative drift is at most T ω (ω dt)^4 / 120, ω the stiffest mode. M(q)
    changes along the run, so ω is the largest stiffest frequency over x0's configuration and
    the visited `configurations` (k, n) when given. The
    energy scale is the kinetic plus spring energy plus the range of the potential, and we allow
    a factor 10 for the nonlinearity on top of the linearised bound. A hardening spring is
    stiffest at the largest twist the energy allows, ½Kδ² + ¼K3δ⁴ = E_scale (a quadratic in δ²),
    so ω is taken with the stiffness K + 3 K3 δ² there.
    """
    n = params.n
    q = x0[:n]
    model = dyn.ChainModel.from_params(params)
    potential_range = 2 * params.gravity * float(np.abs(model.E).sum())
    scale = abs(float(dyn.energy(params, x0) - dyn.potential_energy(params, q))) + potential_range
    stiffest = params
    if model.cubic:
        K, K3 = params.stiffness, params.stiffness_cubic
        twist2 = np.where(K3 > 0.0, (np.sqrt(K * K + 4.0 * K3 * scale) - K)
                          / np.where(K3 > 0.0, K3, 1.0), 0.0)
        stiffest = params.replace(stiffness=K + 3.0 * K3 * twist2)
    visited = [q] if configurations is None else [q, *configurations]
    omega = max(dyn.stiffest_frequency(stiffest, qq) for qq in visited)
    return 10.0 * duration * omega * (omega * dt) ** 4 / 120.0 * scale


def check_energy(params: RobotParams, case: str, *, duration: float = 2.0,
                 dt: float = 1e-3) -> list[CheckResult]:
    """Undamped, unforced energy conservation on the analytic RK4 and on MuJoCo RK4."""
    n = params.n
    x0 = np.concatenate([np.full(n, 0.6), np.full(n, 1.0), np.full(n, 0.5), np.full(n, -1.0)])
    steps = round(duration / dt)
    zero = np.zeros(n)
    e0 = float(dyn.energy(params, x0))
    xa = analytic_rollout(params, x0, lambda t: zero, lambda t: zero, dt, steps)
    bound = energy_drift_bound(params, x0, duration, dt, configurations=xa[::20, :n])
    ea = dyn.energy(params, xa) - e0
    plant = MujocoPlant(params, timestep=dt, integrator="RK4")
    plant.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    plant.reset(x0)
    em = []
    for _ in range(steps):
        plant.step()  # refreshes data.energy, which mj_step leaves at its last RK stage
        em.append(float(np.sum(plant.data.energy)))
    plant.reset(x0)
    em = np.array(em) - float(np.sum(plant.data.energy))
    note = f"bound = 10 T ω (ω dt)^4/120 E_scale = {bound:.3g} J"
    return [
        _row("energy drift, analytic RK4", case, ea, bound, 1.0, note=note),
        _row("energy drift, MuJoCo RK4", case, em, bound, 1.0, note=note),
    ]


def check_warnings(params: RobotParams, case: str, *, duration: float = 2.0) -> CheckResult:
    """Compile and step `duration` seconds with a random torque; MuJoCo must raise no warning."""
    plant = MujocoPlant(params)
    rng = np.random.default_rng(7)
    plant.reset(random_state(rng, params.n))
    for _ in range(round(duration / plant.dt)):
        plant.set_ctrl(rng.normal(0, 2, params.n))
        plant.step()
    count = sum(plant.warnings().values())
    finite = bool(np.all(np.isfinite(plant.state())))
    return CheckResult(f"MuJoCo warnings in {duration:g} s", case, float(count), float(count), 0.0,
                       count == 0 and finite, note=str(plant.warnings()) if count else "")


#: The hardening-spring case of `fjmj check`: the paper arm with K3 = 1000 N·m/rad³ per joint,
#: from states with a spring twist of 0.3 rad (std), where K3 δ³ ≈ 27 N·m rivals K δ = 30 N·m.
CUBIC_K3 = 1000.0
CUBIC_TWIST = 0.3


def check_cubic(*, seed: int = 0, states: int = 10, duration: float = 1.0) -> list[CheckResult]:
    """Spring torque, accelerations, a rollout, warnings and energy for the paper arm with a
    hardening spring K3 = CUBIC_K3; its own generator, so the other cases' draws are unchanged."""
    rng = np.random.default_rng([seed, 3])
    params = paper_2link().replace(stiffness_cubic=[CUBIC_K3] * 2)
    case = f"paper_2link K3={CUBIC_K3:g}"
    xs = np.array([random_state(rng, params.n, twist=CUBIC_TWIST) for _ in range(states)])
    rows = [r for r in check_pointwise(params, xs, rng, case)
            if r.quantity.startswith(("K(q", "accelerations"))]
    rows.append(check_rollout(params, rng, case, duration=duration, twist=CUBIC_TWIST))
    rows.append(check_warnings(params, case))
    rows += check_energy(params.replace(rotor_damping=[0.0, 0.0]), f"{case} undamped")
    return rows


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A random rotation (3, 3): a random angle about a random axis."""
    from fjmj.chain.spatial import axis_rotation_into_k

    return axis_rotation_into_k(_unit(rng), rng.uniform(-np.pi, np.pi), np.empty((3, 3)))


def random_spatial_chain(rng: np.random.Generator, n: int, *, gravity: float = 9.81):
    """A random spatial chain (`fjmj.chain.spatial`): random joint rotations, offsets and axes;
    each link a box of random size and mass (so its inertia is physical: MuJoCo checks the
    triangle inequality) in random axes, its COM off the joint."""
    from fjmj.chain import spatial

    mass = rng.uniform(0.5, 3.0, n)
    inertia = np.empty((n, 3, 3))
    for i in range(n):
        a, b, c = rng.uniform(0.05, 0.4, 3)
        box = mass[i] / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        R = random_rotation(rng)
        inertia[i] = R @ box @ R.T
    return spatial.chain(np.array([random_rotation(rng) for _ in range(n)]),
                         rng.normal(0, 0.3, (n, 3)), rng.normal(size=(n, 3)), mass,
                         rng.normal(0, 0.2, (n, 3)), inertia, [0.0, 0.0, -gravity])


def check_spatial(chain, rng: np.random.Generator, case: str, *,
                  states: int = 10) -> list[CheckResult]:
    """A spatial chain on MuJoCo (`mjcf.spatial_xml`, reduced rotors) against CRBA and RNEA:
    M (the link block of mj_fullM), the bias (qfrc_bias) and qacc of links and rotors (springs,
    rotor damping, motor torques), at `states` random states. Each relative to the largest
    value of its quantity; the bias to its terms' size ‖M‖ ‖q̇‖² + ‖G‖ (a one-joint chain
    without gravity has none)."""
    import mujoco

    from fjmj import mjcf
    from fjmj.chain import spatial

    n = chain.mass.shape[0]
    K, J, B = rng.uniform(50, 500, n), rng.uniform(0.1, 2.0, n), rng.uniform(0.0, 0.5, n)
    model = mujoco.MjModel.from_xml_string(mjcf.spatial_xml(
        chain, stiffness=K, rotor_inertia=J, rotor_damping=B))
    data = mujoco.MjData(model)

    def addresses(kind: str):
        ids = [model.joint(f"{kind}_joint_{i}").id for i in range(n)]
        return model.jnt_qposadr[ids], model.jnt_dofadr[ids]

    (link_q, link_v), (rotor_q, rotor_v) = addresses("link"), addresses("rotor")
    full = np.empty((model.nv, model.nv))
    errors = {"M": [], "bias": [], "qacc": []}
    scales = {"M": 0.0, "bias": 0.0, "qacc": 0.0}
    for _ in range(states):
        q, dq = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n)
        theta, dtheta, u = q + rng.normal(0, 0.05, n), rng.normal(0, 2, n), rng.normal(0, 5, n)
        data.qpos[link_q], data.qvel[link_v] = q, dq
        data.qpos[rotor_q], data.qvel[rotor_v] = theta, dtheta
        data.ctrl[:] = u
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        M, bias = spatial.crba_k(chain, q), spatial.bias_k(chain, q, dq)
        spring = K * (q - theta)
        qacc = np.concatenate([np.linalg.solve(M, -spring - bias), (u - B * dtheta + spring) / J])
        errors["M"].append((full[np.ix_(link_v, link_v)] - M).ravel())
        errors["bias"].append(data.qfrc_bias[link_v] - bias)
        errors["qacc"].append(data.qacc[np.concatenate([link_v, rotor_v])] - qacc)
        size = float(np.abs(M).max() * (dq @ dq) + np.abs(spatial.gravity_k(chain, q)).max())
        for key, value in (("M", np.abs(M).max()), ("bias", max(np.abs(bias).max(), size)),
                           ("qacc", np.abs(qacc).max())):
            scales[key] = max(scales[key], float(value))
    note = "CRBA/RNEA against MuJoCo; rounding of quaternion frames and principal axes"
    return [_row(f"spatial {key} (analytic vs MuJoCo)", case, np.concatenate(errors[key]),
                 scales[key], POINTWISE_RTOL, note) for key in ("M", "bias", "qacc")]


def run_all(*, seed: int = 0, n_random: int = 6, states_per_case: int = 10,
            fast: bool = False) -> list[CheckResult]:
    """Every cross-check: the paper preset (both placements) and random arms with n in 1..7."""
    rng = np.random.default_rng(seed)
    results: list[CheckResult] = []
    cases = [("paper_2link", paper_2link()),
             ("paper_2link/horizontal/rod", paper_2link(zero_angle="horizontal",
                                                        mass_distribution="rod"))]
    ns = rng.permutation(np.arange(1, 8))[:n_random]
    for n in ns:
        p = random_params(rng, int(n))
        cases.append((f"random n={n} ({p.mass_distribution}, {p.zero_angle})", p))
    for name, p in cases:
        states = np.array([random_state(rng, p.n) for _ in range(states_per_case)])
        results += check_pointwise(p, states, rng, name)
        results.append(check_rollout(p, rng, name, duration=0.5 if fast else 1.0))
        results.append(check_warnings(p, name))
    mounted = paper_2link(rotor_placement="mounted")
    results += check_pointwise(mounted, np.array([random_state(rng, 2) for _ in range(5)]), rng,
                               "paper_2link_mounted")
    results.append(check_warnings(mounted, "paper_2link_mounted"))
    for integ in ("Euler", "RK4"):
        results.append(check_convergence(paper_2link(), integ, "paper_2link"))
    undamped = paper_2link().replace(rotor_damping=[0.0, 0.0])
    results += check_energy(undamped, "paper_2link undamped")
    results += check_energy(random_params(rng, 4, undamped=True), "random n=4 undamped")
    results += check_cubic(seed=seed, states=states_per_case, duration=0.5 if fast else 1.0)
    results += check_engines(duration=0.5 if fast else 2.0)
    for n in range(1, 8):
        gravity = 9.81 if n % 2 else 0.0
        results += check_spatial(random_spatial_chain(rng, n, gravity=gravity), rng,
                                 f"random spatial n={n}, g={gravity:g}",
                                 states=states_per_case)
    return results


def format_table(results: list[CheckResult]) -> str:
    """Fixed-width table: quantity, case, max abs error, max rel error, tolerance, pass."""
    header = f"{'quantity':<38} {'case':<34} {'max abs':>10} {'max rel':>10} {'tol':>10}  pass"
    lines = [header, "-" * len(header)]
    for r in results:
        status = "info" if r.info else ("ok" if r.passed else "FAIL")
        lines.append(f"{r.quantity:<38.38} {r.case:<34.34} {r.max_abs:>10.3e} {r.max_rel:>10.3e} "
                     f"{r.tol:>10.3e}  {status}")
    failed = sum(not r.passed for r in results)
    lines.append(f"{len(results) - failed} passed, {failed} failed")
    return "\n".join(lines)


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max(|a|, 1), elementwise over all samples (0 for empty arrays).

    Equal entries (the same infinity, or NaN in both) count 0; any other non-finite pair inf.
    """
    if a.size == 0:
        return 0.0
    with np.errstate(invalid="ignore", over="ignore"):
        rel = np.abs(a - b) / np.maximum(np.abs(a), 1.0)
    rel = np.where((a == b) | (np.isnan(a) & np.isnan(b)), 0.0, rel)
    return float(np.max(np.nan_to_num(rel, nan=np.inf)))


def check_engines(*, duration: float = 2.0, plant: str = "mujoco") -> list[CheckResult]:
    """The compiled loop against the numpy loop for every shipped law: the paper's Section 4
    run (default gains), u per step; one row per registered controller.

    The tolerance is the issue's 1e-12 relative (|Δu| <= 1e-12 max(|u|, 1) per step); the
    two paths run the same kernels, so the difference is expected to be exactly zero. A law
    without a compiled path gets an info row.
    """
    from fjmj import compiled
    from fjmj.constraints import ConstantBounds
    from fjmj.controllers import CONTROLLERS
    from fjmj.disturbances import PaperDecay
    from fjmj.dynamics import ChainModel
    from fjmj.plant import make_plant
    from fjmj.references import Sine
    from fjmj.runner import run_closed_loop

    quantity = "u compiled vs numpy (rel/step)"
    if not compiled.available():
        return [CheckResult(quantity, f"every law, {duration:g} s, {plant}", 0.0, 0.0, 1e-12,
                            True, True, "numba not installed")]
    p = paper_2link()
    model = ChainModel.from_params(p)
    rows = []
    for kind, spec in CONTROLLERS.items():
        case = f"{kind} {duration:g}s {plant}"
        results = []
        for engine in ("numpy", "compiled"):
            controller = spec.factory(p, model, spec.gains(n=2) if spec.gains else None)
            results.append(run_closed_loop(
                make_plant(plant, p, timestep=1e-3), controller,
                reference=Sine(n=2, amplitude=0.5, frequency=1.0),
                constraints=ConstantBounds(n=2, lower=5.0, upper=5.0),
                disturbance=PaperDecay(n=2), x0=np.zeros(8), duration=duration,
                control_period=1e-3, engine=engine))
        a, b = results
        if b.engine != "compiled":
            rows.append(CheckResult(quantity, case, 0.0, 0.0, 1e-12, True, True,
                                    "no compiled path"))
            continue
        same = a.status == b.status and a.n_samples == b.n_samples
        rel = relative_difference(a["u"], b["u"]) if same else float("inf")
        diff = np.abs(a["u"] - b["u"]) if same else np.array([np.inf])
        rows.append(CheckResult(quantity, case, float(np.max(diff, initial=0.0)), rel, 1e-12,
                                bool(rel <= 1e-12), False,
                                f"status {a.status}/{b.status}, {a.n_samples}/{b.n_samples} "
                                "samples"))
    return rows
