"""A serial chain of revolute joints in 3D and its rigid-body dynamics: CRBA for the mass matrix
M(q), RNEA for the inverse dynamics τ = M(q) q̈ + C(q, q̇) q̇ + G(q), and so the bias C q̇ + G and
gravity G alone (Featherstone, Rigid Body Dynamics Algorithms, 2008, ch. 5 and 6), and the
torque jet τ, τ̇, τ̈ along a trajectory of q by RNEA on truncated Taylor series (`torque_jet`).

Frames. Link i's frame is its joint's frame turned by q_i about `axis[i]` (a unit vector in
that frame). At q = 0 the joint's frame is the parent link's frame (the world's, for link 0)
turned by `rotation[i]` and moved by `offset[i]`, given in the parent's frame: for a URDF joint,
its origin's rpy and xyz. Link i's mass sits at `com[i]` in its frame, with the rotational
inertia `inertia[i]` about the COM in its frame's axes. `gravity` is the world's gravity
vector (m/s²).

The algorithms work in world coordinates with spatial vectors (angular part first, the linear
part that of the point at the world origin): joint i's motion subspace is S_i = (z_i, o_i × z_i)
for its world axis z_i through its origin o_i, and body i's spatial inertia about the origin is

    I_i = [[Ī_i + m_i [c_i]× [c_i]×ᵀ, m_i [c_i]×], [m_i [c_i]×ᵀ, m_i 1]]

with c_i its world COM and Ī_i = R_i inertia[i] R_iᵀ. CRBA: M_jk = S_jᵀ (Σ_{i ≥ max(j, k)} I_i)
S_k. RNEA: v_i = v_{i-1} + S_i q̇_i, a_i = a_{i-1} + S_i q̈_i + v_i ×ₘ S_i q̇_i from a base
acceleration a_{-1} = (0, -gravity); f_i = I_i a_i + v_i ×f I_i v_i; τ_i = S_iᵀ Σ_{k ≥ i} f_k.

The kernels are in the compiled subset (`fjmj.compiled`): loops over small arrays, no BLAS.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjmj.compiled import kernel


class SpatialChain(NamedTuple):
    """A serial chain of n revolute joints (C-contiguous float64 arrays; see the module).

    Attributes:
        rotation: (n, 3, 3) each joint frame's rotation in its parent's frame at q = 0.
        offset: (n, 3) m, each joint frame's origin in its parent's frame.
        axis: (n, 3) unit joint axes, each in its own link's frame.
        mass: (n,) kg.
        com: (n, 3) m, each link's COM in its frame.
        inertia: (n, 3, 3) kg·m², each link's rotational inertia about its COM, its frame's axes.
        gravity: (3,) m/s², the world's gravity vector.
    """

    rotation: np.ndarray
    offset: np.ndarray
    axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gravity: np.ndarray


def chain(rotation, offset, axis, mass, com, inertia, gravity) -> SpatialChain:
    """A `SpatialChain` of the given arrays (shapes as its fields; the axes normalised).

    Raises:
        ValueError: shapes that do not fit n joints, or a zero axis.
    """
    mass = np.ascontiguousarray(mass, dtype=np.float64).reshape(-1)
    n = mass.shape[0]
    shapes = {"rotation": (n, 3, 3), "offset": (n, 3), "axis": (n, 3), "com": (n, 3),
              "inertia": (n, 3, 3), "gravity": (3,)}
    arrays = {}
    for name, value in (("rotation", rotation), ("offset", offset), ("axis", axis),
                        ("com", com), ("inertia", inertia), ("gravity", gravity)):
        arr = np.ascontiguousarray(value, dtype=np.float64)
        if arr.shape != shapes[name]:
            raise ValueError(f"{name}: expected shape {shapes[name]}, got {arr.shape}")
        arrays[name] = arr
    norm = np.sqrt((arrays["axis"] ** 2).sum(axis=1))
    if np.any(norm == 0.0):
        raise ValueError("axis: every joint axis must be non-zero")
    arrays["axis"] = np.ascontiguousarray(arrays["axis"] / norm[:, None])
    return SpatialChain(mass=mass, **arrays)


def from_planar(params) -> SpatialChain:
    """The planar arm of `params` (`fjmj.params.RobotParams`) as a spatial chain: links in the
    world's x-z plane (z up), every joint turning about (0, -1, 0) (`kinematics.AXIS`), link i's
    frame along the link (its tip at (l_i, 0, 0)), link 0 at q = 0 at the angle of the
    arm's zero (`dynamics.ChainModel.phi0`, with its exact cosine and sine).

    Only the inertia about the hinge axis acts in a planar chain; the link's frame gets the
    inertia about its COM on all three axes.
    """
    from fjmj.dynamics import ChainModel

    model = ChainModel.from_params(params)
    n = params.n
    cos0, sin0 = model.cos0, model.sin0
    rotation = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    # turning by φ0 about (0, -1, 0): x̂ -> (cos φ0, 0, sin φ0), ẑ -> (-sin φ0, 0, cos φ0)
    rotation[0] = [[cos0, 0.0, -sin0], [0.0, 1.0, 0.0], [sin0, 0.0, cos0]]
    offset = np.zeros((n, 3))
    offset[1:, 0] = params.length[:-1]
    com = np.zeros((n, 3))
    com[:, 0] = params.com
    inertia = np.zeros((n, 3, 3))
    for a in range(3):
        inertia[:, a, a] = params.inertia
    return chain(rotation, offset, np.broadcast_to([0.0, -1.0, 0.0], (n, 3)), params.mass,
                 com, inertia, [0.0, 0.0, -float(params.gravity)])


@kernel(inline=True)
def axis_rotation_into_k(a, angle, out):
    """The rotation by `angle` (rad) about the unit axis a (3,) (Rodrigues) into out (3, 3)."""
    c = np.cos(angle)
    s = np.sin(angle)
    v = 1.0 - c
    x, y, z = a[0], a[1], a[2]
    out[0, 0] = c + x * x * v
    out[0, 1] = x * y * v - z * s
    out[0, 2] = x * z * v + y * s
    out[1, 0] = y * x * v + z * s
    out[1, 1] = c + y * y * v
    out[1, 2] = y * z * v - x * s
    out[2, 0] = z * x * v - y * s
    out[2, 1] = z * y * v + x * s
    out[2, 2] = c + z * z * v
    return out


@kernel(inline=True)
def matmul3_into_k(A, B, out):
    """A B of two (3, 3) into out."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return out


@kernel(inline=True)
def matvec3_into_k(A, x, out):
    """A x of a (3, 3) and a (3,) into out."""
    for i in range(3):
        out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]
    return out


@kernel(inline=True)
def cross_into_k(a, b, out):
    """a × b of two (3,) into out (not one of them)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@kernel
def frames_k(c, q):
    """World rotation (n, 3, 3) and origin (n, 3) m of every link frame at q (n,)."""
    n = q.shape[0]
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    turn = np.empty((3, 3))
    fixed = np.empty((3, 3))
    moved = np.empty(3)
    for i in range(n):
        if i == 0:
            fixed[:, :] = c.rotation[0]
            p[0, :] = c.offset[0]
        else:
            matmul3_into_k(R[i - 1], c.rotation[i], fixed)
            matvec3_into_k(R[i - 1], c.offset[i], moved)
            for a in range(3):
                p[i, a] = p[i - 1, a] + moved[a]
        axis_rotation_into_k(c.axis[i], q[i], turn)
        matmul3_into_k(fixed, turn, R[i])
    return R, p


@kernel
def point_k(c, q, link, local):
    """The world position (3,) m of the point `local` (3,) of link `link`'s frame at q."""
    R, p = frames_k(c, q)
    out = np.empty(3)
    matvec3_into_k(R[link], local, out)
    for a in range(3):
        out[a] = out[a] + p[link, a]
    return out


@kernel
def subspaces_k(c, q):
    """The world motion subspaces S (n, 6) of the joints and the spatial inertias (n, 6, 6)
    of the links about the world origin, at q (see the module)."""
    n = q.shape[0]
    R, p = frames_k(c, q)
    S = np.empty((n, 6))
    inertias = np.zeros((n, 6, 6))
    z = np.empty(3)
    moment = np.empty(3)
    com = np.empty(3)
    RI = np.empty((3, 3))
    for i in range(n):
        matvec3_into_k(R[i], c.axis[i], z)
        cross_into_k(p[i], z, moment)
        for a in range(3):
            S[i, a] = z[a]
            S[i, 3 + a] = moment[a]
        matvec3_into_k(R[i], c.com[i], com)
        for a in range(3):
            com[a] = com[a] + p[i, a]
        matmul3_into_k(R[i], c.inertia[i], RI)
        m = c.mass[i]
        X = inertias[i]
        for a in range(3):
            for b in range(3):
                # Ī = R inertia Rᵀ, plus m [c]×[c]×ᵀ = m (|c|² 1 - c cᵀ)
                rot = RI[a, 0] * R[i, b, 0] + RI[a, 1] * R[i, b, 1] + RI[a, 2] * R[i, b, 2]
                shift = -m * com[a] * com[b]
                if a == b:
                    shift = shift + m * (com[0] * com[0] + com[1] * com[1] + com[2] * com[2])
                X[a, b] = rot + shift
        # m [c]× (top right) and its transpose (bottom left); m 1 (bottom right)
        X[0, 4], X[0, 5] = -m * com[2], m * com[1]
        X[1, 3], X[1, 5] = m * com[2], -m * com[0]
        X[2, 3], X[2, 4] = -m * com[1], m * com[0]
        for a in range(3):
            for b in range(3):
                X[3 + b, a] = X[a, 3 + b]
            X[3 + a, 3 + a] = m
    return S, inertias


@kernel
def crba_k(c, q):
    """M(q) (n, n) kg·m² by the composite-rigid-body algorithm (symmetric by construction)."""
    n = q.shape[0]
    S, inertias = subspaces_k(c, q)
    composite = np.zeros((6, 6))
    force = np.empty(6)
    M = np.empty((n, n))
    for i in range(n - 1, -1, -1):
        for a in range(6):
            for b in range(6):
                composite[a, b] = composite[a, b] + inertias[i, a, b]
        for a in range(6):
            acc = 0.0
            for b in range(6):
                acc = acc + composite[a, b] * S[i, b]
            force[a] = acc
        for j in range(i + 1):  # M_ji = S_jᵀ (Σ_{k ≥ i} I_k) S_i for j ≤ i
            acc = 0.0
            for a in range(6):
                acc = acc + S[j, a] * force[a]
            M[j, i] = acc
            M[i, j] = acc
    return M


@kernel(inline=True)
def motion_cross_into_k(v, m, out):
    """v ×ₘ m of two spatial motion vectors (6,) into out: (ω × m_ω, ω × m_v + v_O × m_ω)."""
    cross_into_k(v[:3], m[:3], out[:3])
    out[3] = v[1] * m[5] - v[2] * m[4] + v[4] * m[2] - v[5] * m[1]
    out[4] = v[2] * m[3] - v[0] * m[5] + v[5] * m[0] - v[3] * m[2]
    out[5] = v[0] * m[4] - v[1] * m[3] + v[3] * m[1] - v[4] * m[0]
    return out


@kernel(inline=True)
def force_cross_into_k(v, f, out):
    """v ×f f of a spatial motion vector and a spatial force (6,) into out: (ω × f_n + v_O × f_f,
    ω × f_f)."""
    out[0] = v[1] * f[2] - v[2] * f[1] + v[4] * f[5] - v[5] * f[4]
    out[1] = v[2] * f[0] - v[0] * f[2] + v[5] * f[3] - v[3] * f[5]
    out[2] = v[0] * f[1] - v[1] * f[0] + v[3] * f[4] - v[4] * f[3]
    cross_into_k(v[:3], f[3:], out[3:])
    return out


@kernel
def rnea_k(c, q, dq, ddq):
    """τ = M(q) q̈ + C(q, q̇) q̇ + G(q) (n,) N·m by the recursive Newton-Euler algorithm."""
    n = q.shape[0]
    S, inertias = subspaces_k(c, q)
    v = np.zeros(6)
    a = np.zeros(6)
    for k in range(3):
        a[3 + k] = -c.gravity[k]
    forces = np.empty((n, 6))
    vj = np.empty(6)
    bias = np.empty(6)
    Iv = np.empty(6)
    gyro = np.empty(6)
    for i in range(n):
        for k in range(6):
            vj[k] = S[i, k] * dq[i]
            v[k] = v[k] + vj[k]
        motion_cross_into_k(v, vj, bias)
        for k in range(6):
            a[k] = a[k] + S[i, k] * ddq[i] + bias[k]
        X = inertias[i]
        for r in range(6):
            acc_a = 0.0
            acc_v = 0.0
            for k in range(6):
                acc_a = acc_a + X[r, k] * a[k]
                acc_v = acc_v + X[r, k] * v[k]
            forces[i, r] = acc_a
            Iv[r] = acc_v
        force_cross_into_k(v, Iv, gyro)
        for r in range(6):
            forces[i, r] = forces[i, r] + gyro[r]
    tau = np.empty(n)
    total = np.zeros(6)
    for i in range(n - 1, -1, -1):
        acc = 0.0
        for k in range(6):
            total[k] = total[k] + forces[i, k]
            acc = acc + S[i, k] * total[k]
        tau[i] = acc
    return tau


@kernel
def bias_k(c, q, dq):
    """C(q, q̇) q̇ + G(q) (n,) N·m: RNEA with q̈ = 0."""
    return rnea_k(c, q, dq, np.zeros(q.shape[0]))


@kernel
def gravity_k(c, q):
    """G(q) (n,) N·m: RNEA at rest."""
    n = q.shape[0]
    return rnea_k(c, q, np.zeros(n), np.zeros(n))


# --- the torque jet: RNEA on truncated Taylor series ---------------------------------------
# Each quantity is a jet: an array whose first axis holds its value and its first two time
# derivatives along a trajectory of q. Products follow Leibniz's rule, so τ, τ̇ and τ̈ are exact
# (no finite differences). The numpy reference; the laws' compiled form is still to come.


def _leibniz(op, x, y):
    """The jet of op(x, y) for an op linear in each argument (a product)."""
    return np.stack([op(x[0], y[0]), op(x[1], y[0]) + op(x[0], y[1]),
                     op(x[2], y[0]) + 2.0 * op(x[1], y[1]) + op(x[0], y[2])])


def _matmul(A, B):
    return A @ B


def _matvec(A, x):
    return A @ x


def _scale(x, s):
    return x * s


def _constant(value) -> np.ndarray:
    value = np.asarray(value, dtype=np.float64)
    return np.stack([value, np.zeros_like(value), np.zeros_like(value)])


def _turn_jet(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """The jet of the rotation about `axis` by an angle whose jet is `angle` (3,)."""
    cross, outer = _skew(axis), np.outer(axis, axis)
    c, s = np.cos(angle[0]), np.sin(angle[0])
    R = c * np.eye(3) + s * cross + (1.0 - c) * outer
    dR = -s * np.eye(3) + c * cross + s * outer  # dR/dθ
    ddR = -c * np.eye(3) - s * cross + c * outer  # d²R/dθ²
    return np.stack([R, dR * angle[1], ddR * angle[1] * angle[1] + dR * angle[2]])


def _motion_cross(v, m):
    return np.concatenate([np.cross(v[:3], m[:3]), np.cross(v[:3], m[3:]) + np.cross(v[3:], m[:3])])


def _force_cross(v, f):
    return np.concatenate([np.cross(v[:3], f[:3]) + np.cross(v[3:], f[3:]), np.cross(v[:3], f[3:])])


def _skew(c):
    return np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])


def torque_jet(c: SpatialChain, q_jet) -> np.ndarray:
    """τ = M q̈ + C q̇ + G and its first two time derivatives along a trajectory of q, (3, n):
    RNEA on truncated Taylor series (exact derivatives).

    Args:
        c: the chain.
        q_jet: (5, n): q (rad), q̇, q̈, q⃛, q⁽⁴⁾ (rad/s^k) at one instant.
    """
    q_jet = np.asarray(q_jet, dtype=np.float64)
    n = q_jet.shape[1]
    R_prev, p_prev = _constant(np.eye(3)), _constant(np.zeros(3))
    v, a = _constant(np.zeros(6)), _constant(np.concatenate([np.zeros(3), -c.gravity]))
    subspaces, forces = [], []
    for i in range(n):
        fixed = R_prev @ c.rotation[i]
        p = p_prev + R_prev @ c.offset[i]
        R = _leibniz(_matmul, fixed, _turn_jet(c.axis[i], q_jet[0:3, i]))
        z = R @ c.axis[i]
        S = np.concatenate([z, _leibniz(np.cross, p, z)], axis=1)
        com = p + R @ c.com[i]
        rotated = _leibniz(_matmul, _leibniz(_matmul, R, _constant(c.inertia[i])),
                           np.swapaxes(R, 1, 2))
        m = c.mass[i]
        cc = _leibniz(np.outer, com, com)
        square = np.trace(cc, axis1=1, axis2=2)[:, None, None] * np.eye(3)
        skew = np.stack([m * _skew(com[k]) for k in range(3)])
        X = np.zeros((3, 6, 6))
        X[:, :3, :3] = rotated + m * (square - cc)
        X[:, :3, 3:] = skew
        X[:, 3:, :3] = np.swapaxes(skew, 1, 2)
        X[0, 3:, 3:] = m * np.eye(3)
        vj = _leibniz(_scale, S, q_jet[1:4, i])
        v = v + vj
        a = a + _leibniz(_scale, S, q_jet[2:5, i]) + _leibniz(_motion_cross, v, vj)
        f = _leibniz(_matvec, X, a) + _leibniz(_force_cross, v, _leibniz(_matvec, X, v))
        subspaces.append(S)
        forces.append(f)
        R_prev, p_prev = R, p
    tau = np.empty((3, n))
    total = np.zeros((3, 6))
    for i in range(n - 1, -1, -1):
        total = total + forces[i]
        tau[:, i] = _leibniz(np.dot, subspaces[i], total)
    return tau
