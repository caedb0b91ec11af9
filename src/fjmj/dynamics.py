"""Analytic flexible-joint model: M(q), C(q, q̇) from Christoffel symbols, G(q), and eq. (2).

This module never imports MuJoCo. Every function is a pure function of a `ChainModel` (constant
arrays computed once from `RobotParams`) and the state. The public functions accept a leading
batch shape: q of shape (..., n) gives M of shape (..., n, n); the kernels (`*_k`) take one state.

Geometry. Link a points along the absolute angle phi_a = phi0 + q_0 + ... + q_a in the vertical
plane (phi0 = 0 for "horizontal", -pi/2 for "down"); height is l sin(phi). With L_a^i = l_a for
a < i and c_i (joint-to-COM) for a = i, the COM of link i is p_i = sum_{a<=i} L_a^i e(phi_a). Then

    M_jk = sum_{a>=j} sum_{b>=k} D_ab cos(phi_a - phi_b) + sum_{i>=max(j,k)} I_i,
    D_ab = sum_{i>=max(a,b)} m_i L_a^i L_b^i,
    G_j  = g sum_{a>=j} E_a cos(phi_a),  E_a = sum_{i>=a} m_i L_a^i.

The "reduced" rotor placement gives exactly eq. (1): rotors add J to their own diagonal only.
The joint spring may harden: τ_spring = K δ + K3 δ³ with δ = q − θ (`spring_torque`); K3 = 0 is
the paper's linear spring.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from fjmj.compiled import kernel
from fjmj.params import RobotParams


class ChainArrays(NamedTuple):
    """What the kernels read of a chain: its constant floats and arrays (C-contiguous float64).

    The fields mean what the `ChainModel` fields of the same names mean; `length` (m) and
    `com` (m, joint to COM) are the link geometry of `RobotParams`.
    """

    cos0: float
    sin0: float
    gravity: float
    D: np.ndarray
    E: np.ndarray
    inertia_sum: np.ndarray
    sign: np.ndarray
    K: np.ndarray
    J: np.ndarray
    B: np.ndarray
    link_damping: np.ndarray
    K3: np.ndarray
    cubic: bool
    length: np.ndarray
    com: np.ndarray


@dataclass(frozen=True, eq=False)
class ChainModel:
    """Constant arrays of the analytic model, derived once from `RobotParams`."""

    n: int  # number of links
    phi0: float  # rad, absolute angle of link 0 at q = 0
    cos0: float  # cos(phi0), exact (0 for "down", so hanging is an exact equilibrium)
    sin0: float  # sin(phi0), exact (-1 for "down")
    gravity: float  # m/s²
    D: np.ndarray  # (n, n) kg·m², pairwise mass-length products D_ab
    E: np.ndarray  # (n,) kg·m, first mass moments E_a
    inertia_sum: np.ndarray  # (n, n) kg·m², sum_{i>=max(j,k)} I_i
    tri: np.ndarray  # (n, n) lower-triangular ones, tri[a, j] = 1 if a >= j
    sign: np.ndarray  # (n, n, n) d(phi_a - phi_b)/dq_m, indexed [m, a, b]
    K: np.ndarray  # (n,) N·m/rad, joint stiffness
    J: np.ndarray  # (n,) kg·m², rotor inertia
    B: np.ndarray  # (n,) N·m·s/rad, rotor damping
    link_damping: np.ndarray  # (n,) N·m·s/rad
    K3: np.ndarray  # (n,) N·m/rad³, cubic (hardening) spring stiffness
    cubic: bool  # any K3 > 0 (False: the cubic term is skipped, the spring is exactly K δ)
    arrays: ChainArrays  # the same, as the kernels take them

    @staticmethod
    def from_params(params: RobotParams) -> ChainModel:
        """Build (and cache per params object) the constant arrays."""
        return _chain_model(params)


@lru_cache(maxsize=128)
def _chain_model(params: RobotParams) -> ChainModel:
    n = params.n
    m, length, com, inertia = params.mass, params.length, params.com, params.inertia
    # lever[i, a] = L_a^i: l_a for a < i, c_i for a = i, 0 for a > i.
    lever = np.tril(np.broadcast_to(length, (n, n))).copy()
    lever[np.arange(n), np.arange(n)] = com
    D = np.einsum("i,ia,ib->ab", m, lever, lever)
    E = m @ lever
    idx = np.arange(n)
    inertia_sum = np.array([[inertia[max(j, k) :].sum() for k in idx] for j in idx])
    tri = (idx[:, None] >= idx[None, :]).astype(np.float64)
    # phi_a = phi0 + sum_{m<=a} q_m, so d(phi_a - phi_b)/dq_m = [m<=a] - [m<=b].
    le = (idx[:, None] <= idx[None, :]).astype(np.float64)  # le[m, a] = [m <= a]
    sign = le[:, :, None] - le[:, None, :]
    down = params.zero_angle == "down"
    phi0, cos0, sin0 = (-0.5 * np.pi, 0.0, -1.0) if down else (0.0, 1.0, 0.0)
    arrays = (D, E, inertia_sum, tri, sign)
    for arr in arrays:
        arr.setflags(write=False)

    def c(a) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64)

    cubic = bool(np.any(params.stiffness_cubic > 0.0))
    kernel_arrays = ChainArrays(
        cos0=float(cos0), sin0=float(sin0), gravity=float(params.gravity), D=c(D), E=c(E),
        inertia_sum=c(inertia_sum), sign=c(sign), K=c(params.stiffness),
        J=c(params.rotor_inertia), B=c(params.rotor_damping), link_damping=c(params.link_damping),
        K3=c(params.stiffness_cubic), cubic=cubic, length=c(params.length), com=c(params.com))
    return ChainModel(
        n=n,
        phi0=phi0,
        cos0=cos0,
        sin0=sin0,
        gravity=params.gravity,
        D=D,
        E=E,
        inertia_sum=inertia_sum,
        tri=tri,
        sign=sign,
        K=params.stiffness,
        J=params.rotor_inertia,
        B=params.rotor_damping,
        link_damping=params.link_damping,
        K3=params.stiffness_cubic,
        cubic=cubic,
        arrays=kernel_arrays,
    )


def _model(model: ChainModel | RobotParams) -> ChainModel:
    return model if isinstance(model, ChainModel) else ChainModel.from_params(model)


def _f64(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def _per_state(kern, c: ChainArrays, *arrays: np.ndarray):
    """`kern(c, *arrays)` for every state of the leading batch shape, stacked.

    The kernels work on one state (q (n,), x (4n,)): with scalar loops and no batch axis,
    their compiled twins make few temporaries. A batch is the same call per state, so it
    equals a loop of single calls bit for bit. The arrays share one batch shape.
    """
    if arrays[0].ndim == 1:
        return kern(c, *arrays)
    batch = arrays[0].shape[:-1]
    flat = [np.reshape(a, (-1, a.shape[-1])) for a in arrays]
    count = flat[0].shape[0]
    rows = [kern(c, *(f[i] for f in flat)) for i in range(count)] or \
        [kern(c, *(np.zeros(f.shape[-1]) for f in flat))]  # an empty batch: shapes only
    single = isinstance(rows[0], tuple)
    parts = list(zip(*rows, strict=True)) if single else [rows]
    out = tuple(np.stack(p)[:count].reshape(batch + p[0].shape) for p in parts)
    return out if single else out[0]


# Kernels: functions of the `ChainArrays` and one state, in the numpy subset that numba
# compiles (`fjmj.compiled`). The angle sums and directions also broadcast over leading batch
# axes (kinematics uses that over a trajectory); M, C and what uses them take one state, as
# scalar loops, and the public wrappers below loop over a batch (`_per_state`).
#
# A kernel whose result is an array has an `*_into_k` form that writes it (and its
# temporaries) into arrays the caller passes: the formula lives there, and the returning
# kernel allocates and calls it. A compiled step that keeps its arrays from one step to the
# next makes no allocation (numba's allocator costs about 50-80 ns an array); every other
# caller keeps the returning form. The `_into` forms take the chain's arrays they use, not
# the whole `ChainArrays`: compiled, every binding of a tuple of arrays to an inlined kernel's
# argument (or a `c.D` read inside a loop) is an atomic reference count per array, which costs
# more than the arithmetic of a small arm.


@kernel(inline=True)
def cumulative_into_k(q, out):
    """ψ_a = Σ_{m≤a} q_m over the last axis (a sequential cumulative sum) into `out`, q's shape.

    One state (q (n,)) is summed on scalars; a batch on whole slices (the same sums).
    """
    if q.ndim == 1:
        out[0] = q[0]
        for a in range(1, q.shape[0]):
            out[a] = out[a - 1] + q[a]
        return out
    out[...] = q
    for a in range(1, q.shape[-1]):
        out[..., a] = out[..., a - 1] + q[..., a]
    return out


@kernel
def cumulative_k(q):
    """ψ_a = Σ_{m≤a} q_m over the last axis (a sequential cumulative sum)."""
    return cumulative_into_k(q, np.empty(q.shape))


@kernel
def reverse_cumulative_k(w):
    """Σ_{a≥j} w_a over the last axis (a sequential sum from the end)."""
    out = w.copy()
    for a in range(w.shape[-1] - 2, -1, -1):
        out[..., a] = out[..., a + 1] + w[..., a]
    return out


@kernel(inline=True)
def matvec_k(A, v):
    """A v for A (n, m) and v (m,): each row summed in order from column 0."""
    n, m = A.shape
    out = np.empty(n)
    for i in range(n):
        acc = A[i, 0] * v[0]
        for j in range(1, m):
            acc = acc + A[i, j] * v[j]
        out[i] = acc
    return out


@kernel(inline=True)
def solve_spd_into_k(M, b, A, x):
    """x = M⁻¹ b (see `solve_spd_k`) into x (n,), with A (n, n) as scratch; returns x."""
    n = b.shape[0]
    for i in range(n):
        for j in range(n):
            A[i, j] = M[i, j]
        x[i] = b[i]
    for k in range(n - 1):
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(n):
                A[i, j] -= f * A[k, j]
            x[i] -= f * x[k]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s = s - A[i, j] * x[j]
        x[i] = s / A[i, i]
    return x


@kernel
def solve_spd_k(M, b):
    """x = M⁻¹ b for a symmetric positive definite M (n, n) and b (n,).

    Gaussian elimination without pivoting (backward stable for SPD matrices, like Cholesky).
    """
    n = b.shape[0]
    return solve_spd_into_k(M, b, np.empty((n, n)), np.empty(n))


@kernel(inline=True)
def rotation_k(cos0, sin0, co, si):
    """`rotated_k` with the chain's (cos φ0, sin φ0) given as numbers."""
    return cos0 * co - sin0 * si, sin0 * co + cos0 * si


@kernel(inline=True)
def rotated_k(c, co, si):
    """(cos φ, sin φ) from (cos ψ, sin ψ) of the relative sums ψ, numbers or arrays alike:
    the rotation by the exact (cos φ0, sin φ0), so that G vanishes exactly at the hanging
    rest of the "down" convention."""
    return rotation_k(c.cos0, c.sin0, co, si)


@kernel
def direction_k(c, q):
    """cos(phi) and sin(phi) of the absolute link angles, (..., n) each (`rotated_k` of the
    relative sums psi = cumsum(q))."""
    psi = cumulative_k(q)
    return rotated_k(c, np.cos(psi), np.sin(psi))


@kernel(inline=True)
def suffix_sums_k(X):
    """Σ_{a≥j, b≥k} X_ab of X (n, n), in place: the rows summed from the end, then the columns."""
    n = X.shape[0]
    for a in range(n - 2, -1, -1):
        for b in range(n):
            X[a, b] += X[a + 1, b]
    for b in range(n - 2, -1, -1):
        for a in range(n):
            X[a, b] += X[a, b + 1]
    return X


@kernel(inline=True)
def mass_matrix_into_k(D, inertia_sum, q, psi, X, M):
    """M(q) (see `mass_matrix_k`) into M (n, n), with psi (n,) and X (n, n) as scratch; D and
    inertia_sum are the chain's (`ChainArrays`)."""
    n = q.shape[0]
    cumulative_into_k(q, psi)
    for a in range(n):
        for b in range(n):
            X[a, b] = D[a, b] * np.cos(psi[a] - psi[b])
    suffix_sums_k(X)
    # + Σ I, then symmetrised exactly (the two suffix sums round differently on each side).
    for j in range(n):
        for k in range(n):
            M[j, k] = 0.5 * ((X[j, k] + inertia_sum[j, k]) + (X[k, j] + inertia_sum[k, j]))
    return M


@kernel
def mass_matrix_k(c, q):
    """M(q) (n, n) at one state q (n,), symmetric (see `mass_matrix`)."""
    n = q.shape[0]
    return mass_matrix_into_k(c.D, c.inertia_sum, q, np.empty(n), np.empty((n, n)),
                              np.empty((n, n)))


@kernel(inline=True)
def mass_matrix_derivative_into_k(D, sign, q, psi, S, X, dM):
    """dM/dq_m (see `mass_matrix_derivative_k`) into dM (n, n, n), with psi (n,), S and X
    (n, n) as scratch; D and sign are the chain's."""
    n = q.shape[0]
    cumulative_into_k(q, psi)
    for a in range(n):
        for b in range(n):
            S[a, b] = -D[a, b] * np.sin(psi[a] - psi[b])
    for m in range(n):
        for a in range(n):
            for b in range(n):
                X[a, b] = S[a, b] * sign[m, a, b]
        suffix_sums_k(X)
        for j in range(n):
            for k in range(n):
                dM[m, j, k] = 0.5 * (X[j, k] + X[k, j])
    return dM


@kernel
def mass_matrix_derivative_k(c, q):
    """dM/dq_m (n, n, n) indexed [m, j, k] at one state q (n,) (see `mass_matrix_derivative`)."""
    n = q.shape[0]
    return mass_matrix_derivative_into_k(c.D, c.sign, q, np.empty(n), np.empty((n, n)),
                                         np.empty((n, n)), np.empty((n, n, n)))


@kernel(inline=True)
def coriolis_into_k(D, sign, q, dq, psi, S, X, dM, C):
    """C(q, q̇) (see `coriolis_k`) into C (n, n), with psi (n,), S, X (n, n) and dM (n, n, n)
    as scratch (dM holds dM/dq afterwards); D and sign are the chain's."""
    mass_matrix_derivative_into_k(D, sign, q, psi, S, X, dM)
    n = q.shape[0]
    # C_kj = ½ Σ_i T[i, k, j] q̇_i, T[i, k, j] = dM[i, k, j] + dM[j, k, i] - dM[k, i, j],
    # summed over i in order from 0.
    for k in range(n):
        for j in range(n):
            acc = 0.0 + (dM[0, k, j] + dM[j, k, 0] - dM[k, 0, j]) * dq[0]
            for i in range(1, n):
                acc = acc + (dM[i, k, j] + dM[j, k, i] - dM[k, i, j]) * dq[i]
            C[k, j] = 0.5 * acc
    return C


@kernel
def coriolis_k(c, q, dq):
    """C(q, q̇) (n, n) from the Christoffel symbols at one state (see `coriolis_matrix`)."""
    n = q.shape[0]
    return coriolis_into_k(c.D, c.sign, q, dq, np.empty(n), np.empty((n, n)), np.empty((n, n)),
                           np.empty((n, n, n)), np.empty((n, n)))


@kernel(inline=True)
def gravity_into_k(cos0, sin0, gravity, E, q, psi, G):
    """G(q) (see `gravity_k`) into G (n,), with psi (n,) as scratch; cos0, sin0, gravity and
    E are the chain's."""
    n = q.shape[0]
    cumulative_into_k(q, psi)
    acc = 0.0
    for a in range(n - 1, -1, -1):
        cos_phi, _ = rotation_k(cos0, sin0, np.cos(psi[a]), np.sin(psi[a]))
        w = gravity * E[a] * cos_phi
        acc = w if a == n - 1 else acc + w
        G[a] = acc
    return G


@kernel
def gravity_k(c, q):
    """G(q) = dV/dq (n,) at one state q (n,) (see `gravity_vector`): G_j = Σ_{a≥j} g E_a cos φ_a,
    summed from the last link."""
    n = q.shape[0]
    return gravity_into_k(c.cos0, c.sin0, c.gravity, c.E, q, np.empty(n), np.empty(n))


@kernel(inline=True)
def chain_terms_k(c, y):
    """What a law reads first from the measured state y (4n,): the views q, q̇, θ, θ̇ and the
    chain's M(q) (n, n), C(q, q̇) (n, n) and G(q) (n,)."""
    n = c.K.shape[0]
    q = y[:n]
    dq = y[n : 2 * n]
    return (q, dq, y[2 * n : 3 * n], y[3 * n :], mass_matrix_k(c, q), coriolis_k(c, q, dq),
            gravity_k(c, q))


@kernel
def bias_k(c, q, dq):
    """C(q, q̇) q̇ + G(q), (..., n)."""
    return matvec_k(coriolis_k(c, q, dq), dq) + gravity_k(c, q)


@kernel
def spring_k(c, q, theta):
    """τ_s = K δ + K3 δ³, δ = q − θ, (..., n) (see `spring_torque`)."""
    delta = q - theta
    tau = c.K * delta
    if c.cubic:
        tau = tau + c.K3 * (delta * delta * delta)
    return tau


@kernel
def accelerations_k(c, x, u, d):
    """q̈ and θ̈ of eq. (1), each (..., n) (see `accelerations`)."""
    n = x.shape[-1] // 4
    q = x[..., :n]
    dq = x[..., n : 2 * n]
    theta = x[..., 2 * n : 3 * n]
    dtheta = x[..., 3 * n :]
    spring = spring_k(c, q, theta)
    rhs = d - bias_k(c, q, dq) - spring - c.link_damping * dq
    ddq = solve_spd_k(mass_matrix_k(c, q), rhs)
    ddtheta = (u - c.B * dtheta + spring) / c.J
    return ddq, ddtheta


@kernel
def state_derivative_k(c, x, u, d):
    """ẋ of eq. (2), (..., 4n)."""
    n = x.shape[-1] // 4
    ddq, ddtheta = accelerations_k(c, x, u, d)
    out = np.empty_like(x)
    out[..., :n] = x[..., n : 2 * n]
    out[..., n : 2 * n] = ddq
    out[..., 2 * n : 3 * n] = x[..., 3 * n :]
    out[..., 3 * n :] = ddtheta
    return out


@kernel
def rk4_k(c, x, u, d, dt):
    """One classical RK4 step of eq. (2) with u and d held (see `rk4_step`)."""
    k1 = state_derivative_k(c, x, u, d)
    k2 = state_derivative_k(c, x + 0.5 * dt * k1, u, d)
    k3 = state_derivative_k(c, x + 0.5 * dt * k2, u, d)
    k4 = state_derivative_k(c, x + dt * k3, u, d)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@kernel
def rk4_steps_k(c, x, u, d, dt, nstep):
    """`nstep` RK4 steps from x (4n,) with u and d held."""
    for _ in range(nstep):
        x = rk4_k(c, x, u, d, dt)
    return x


def absolute_angles(model: ChainModel | RobotParams, q: np.ndarray) -> np.ndarray:
    """Absolute link angles phi (..., n) in rad, measured from the horizontal."""
    model = _model(model)
    return model.phi0 + np.cumsum(q, axis=-1)


def _direction(model: ChainModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos(phi) and sin(phi) of the absolute link angles, (..., n) each (`direction_k`)."""
    return direction_k(model.arrays, _f64(q))


def mass_matrix(model: ChainModel | RobotParams, q: np.ndarray) -> np.ndarray:
    """Link inertia matrix M(q).

    Args:
        model: the chain (or its params).
        q: (..., n) rad, link joint angles (the paper's x1).

    Returns:
        (..., n, n) kg·m², symmetric positive definite.
    """
    return _per_state(mass_matrix_k, _model(model).arrays, _f64(q))


def mass_matrix_derivative(model: ChainModel | RobotParams, q: np.ndarray) -> np.ndarray:
    """Partial derivatives dM/dq_m, shape (..., n, n, n) indexed [..., m, j, k], in kg·m²/rad."""
    return _per_state(mass_matrix_derivative_k, _model(model).arrays, _f64(q))


def coriolis_matrix(model: ChainModel | RobotParams, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Coriolis/centrifugal matrix C(q, q̇) from the Christoffel symbols of the first kind.

    C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) q̇_i, so that Ṁ = C + Cᵀ and
    Ṁ - 2C is skew-symmetric.

    Args:
        model: the chain (or its params).
        q: (..., n) rad.
        dq: (..., n) rad/s, link velocities (the paper's x2).

    Returns:
        (..., n, n) kg·m²/s.
    """
    q, dq = np.broadcast_arrays(_f64(q), _f64(dq))
    return _per_state(coriolis_k, _model(model).arrays, q, dq)


def gravity_vector(model: ChainModel | RobotParams, q: np.ndarray) -> np.ndarray:
    """Gravity torque G(q) = dV/dq, shape (..., n), in N·m."""
    return _per_state(gravity_k, _model(model).arrays, _f64(q))


def potential_energy(model: ChainModel | RobotParams, q: np.ndarray) -> np.ndarray:
    """Gravitational potential V(q) = g sum_i m_i z_i, shape (...), in J."""
    model = _model(model)
    _, sin_phi = _direction(model, q)
    return model.gravity * np.sum(model.E * sin_phi, axis=-1)


def bias_torque(model: ChainModel | RobotParams, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """C(q, q̇) q̇ + G(q), shape (..., n), in N·m (MuJoCo's qfrc_bias on the link joints)."""
    q, dq = np.broadcast_arrays(_f64(q), _f64(dq))
    return _per_state(bias_k, _model(model).arrays, q, dq)


def spring_torque(model: ChainModel | RobotParams, q: np.ndarray,
                  theta: np.ndarray) -> np.ndarray:
    """Joint spring torque τ_s = K δ + K3 δ³, δ = q − θ, shape (..., n), in N·m.

    It pulls the link back (−τ_s on the link) and the rotor forward (+τ_s on the rotor).
    """
    return spring_k(_model(model).arrays, _f64(q), _f64(theta))


def spring_energy(model: ChainModel | RobotParams, q: np.ndarray,
                  theta: np.ndarray) -> np.ndarray:
    """Spring potential Σ (½ K δ² + ¼ K3 δ⁴), δ = q − θ, shape (...), in J (∂/∂q = τ_s)."""
    model = _model(model)
    delta2 = (q - theta) ** 2
    return np.sum(0.5 * model.K * delta2 + 0.25 * model.K3 * delta2**2, axis=-1)


def split_state(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Split x = (x1, x2, x3, x4) = (q, q̇, θ, θ̇), shape (..., 4n), into four (..., n) views."""
    return x[..., :n], x[..., n : 2 * n], x[..., 2 * n : 3 * n], x[..., 3 * n :]


def _inputs(model, x, u, d):
    x = _f64(x)
    shape = (*x.shape[:-1], _model(model).n)
    return x, np.broadcast_to(_f64(u), shape), np.broadcast_to(_f64(d), shape)


def accelerations(
    model: ChainModel | RobotParams,
    x: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Link and rotor accelerations of eq. (1) (with the erratum x4 = ẋ3 applied to eq. (2)).

    M q̈ = -C q̇ - G - τ_s - D_link q̇ + d and J θ̈ = -B θ̇ + τ_s + u, with the spring torque
    τ_s = K(q - θ) + K3(q - θ)³ (`spring_torque`; K3 = 0 in the paper).

    Args:
        model: the chain (or its params).
        x: (..., 4n) state (q, q̇, θ, θ̇) in rad and rad/s.
        u: (..., n) N·m, motor torque.
        d: (..., n) N·m, joint-space disturbance on the links.

    Returns:
        q̈ and θ̈, each (..., n) in rad/s².
    """
    return _per_state(accelerations_k, _model(model).arrays, *_inputs(model, x, u, d))


def state_derivative(
    model: ChainModel | RobotParams,
    x: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
) -> np.ndarray:
    """Right-hand side ẋ of eq. (2), shape (..., 4n)."""
    return _per_state(state_derivative_k, _model(model).arrays, *_inputs(model, x, u, d))


def rk4_step(
    model: ChainModel | RobotParams,
    x: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    dt: float,
) -> np.ndarray:
    """One classical RK4 step of eq. (2) with u and d held over the step (as MuJoCo's RK4 does)."""
    dt = float(dt)
    return _per_state(lambda c, x, u, d: rk4_k(c, x, u, d, dt), _model(model).arrays,
                      *_inputs(model, x, u, d))


def rk4_stepper():
    """`rk4_steps_k` as the plants call it: its compiled twin where numba is installed
    (bit-identical to the reference, tests/test_engine.py; compiled on first use and cached on
    disk), else the reference itself. Called as f(model.arrays, x (4n,), u, d, dt, nstep)."""
    from fjmj import compiled

    if compiled.available():
        return compiled.jit(rk4_steps_k)
    return rk4_steps_k


def energy(model: ChainModel | RobotParams, x: np.ndarray) -> np.ndarray:
    """Total energy ½q̇ᵀMq̇ + ½θ̇ᵀJθ̇ + V(q) + Σ(½Kδ² + ¼K3δ⁴), δ = q − θ, shape (...), in J."""
    model = _model(model)
    q, dq, theta, dtheta = split_state(x, model.n)
    M = mass_matrix(model, q)
    kinetic = 0.5 * np.einsum("...j,...jk,...k->...", dq, M, dq)
    kinetic = kinetic + 0.5 * np.sum(model.J * dtheta**2, axis=-1)
    return kinetic + spring_energy(model, q, theta) + potential_energy(model, q)


def stiffest_frequency(model: ChainModel | RobotParams, q: np.ndarray) -> float:
    """Highest natural frequency (rad/s) of the spring-inertia system linearised at q.

    The undamped linearisation about q has mass diag(M(q), J) and stiffness
    [[K, -K], [-K, K]] (+ gravity's Hessian, neglected: it is small against K for any
    physically sensible arm). The stiffness is the spring's linearisation at zero deflection
    δ = 0, i.e. K: a hardening spring (K3 > 0) is stiffer, K + 3 K3 δ², at a deflection δ.
    Used to check a timestep against the stiffest mode.
    """
    model = _model(model)
    n = model.n
    mass = np.zeros((2 * n, 2 * n))
    mass[:n, :n] = mass_matrix(model, np.asarray(q, dtype=np.float64))
    mass[n:, n:] = np.diag(model.J)
    Kd = np.diag(model.K)
    stiff = np.block([[Kd, -Kd], [-Kd, Kd]])
    # Generalised symmetric eigenproblem via Cholesky of the mass matrix.
    L = np.linalg.cholesky(mass)
    Linv = np.linalg.inv(L)
    eig = np.linalg.eigvalsh(Linv @ stiff @ Linv.T)
    return float(np.sqrt(max(eig.max(), 0.0)))
