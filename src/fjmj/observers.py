"""Nonlinear disturbance observers (NDO): the paper's eq. (5) as printed, and the exact form.

Both are linear in their internal state z with a state-dependent input r(x):
ż = -c z + r(x), d̂ = z + c M(q) q̇. Between control updates, x (and so r) is held and z is
advanced by the exact solution z⁺ = e^{-cΔt} z + (1 - e^{-cΔt}) r / c.

* ``"paper"`` (eq. (5), l(x) = [0, M, 0, 0], p(x) = M x2, so c = 1):
  r = -M q̇ + C q̇ + G + K(q - θ). Because l ≠ ∂p/∂x when M depends on q, its estimate obeys
  d/dt d̂ = (d - d̂) + Ṁ q̇: a bias that the paper's analysis does not have.
* ``"exact"`` (momentum-consistent, gain c): r = c(-c M q̇ - Cᵀ q̇ + G + K(q - θ)), which gives
  ė = -c e + ḋ exactly for e = d - d̂ (it uses Ṁ = C + Cᵀ, so C must be Christoffel's).
* ``"none"`` (an ablation): d̂ = 0 at every step; z stays at zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fjmj import dynamics as dyn
from fjmj.compiled import kernel
from fjmj.dynamics import matvec_k
from fjmj.search import Search

OBSERVER_KINDS = ("paper", "exact", "none")


@dataclass(frozen=True)
class ObserverParams:
    """Which observer, and its gain."""

    kind: str = "paper"  # "paper" (eq. (5) as printed, gain fixed at 1), "exact" or "none"
    gain: float = field(default=1.0, metadata={"search": Search(1.0, 300.0)})
    # 1/s, c; must be 1 for "paper" (`fjmj tune` searches it for "exact" only)

    def __post_init__(self) -> None:
        if self.kind not in OBSERVER_KINDS:
            raise ValueError(f"observer.kind: expected one of {OBSERVER_KINDS}, got {self.kind!r}")
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"observer.gain: expected a finite value > 0 1/s, got {self.gain}")
        if self.kind == "paper" and self.gain != 1.0:
            raise ValueError("observer.gain: eq. (5) as printed has gain 1 (l g2 = I)")

    @property
    def code(self) -> int:
        """The kind as the kernels take it (`KIND_CODES`)."""
        return KIND_CODES[self.kind]

    def decay(self, dt: float) -> float:
        """e^{-c dt}: how much of z survives a step of dt s (numpy's exp, outside the kernels)."""
        return float(np.exp(-self.gain * dt))


#: Integer code of each kind, as the kernels take it.
KIND_CODES = {"none": 0, "paper": 1, "exact": 2}


@kernel(inline=True)
def observer_input_into_k(kind, gain, K, x, M, C, G, r):
    """r(x) (n,) of ż = -c z + r(x) for the kind code `kind` (see `observer_input`), into r;
    K (n,) is the chain's stiffness.

    Per joint, in this order: p = M q̇ (row sums from column 0), the spring K(q - θ), and
    r = -p + C q̇ + G + spring ("paper") or c(-c p - Cᵀ q̇ + G + spring) ("exact"); zero for
    "none".
    """
    n = x.shape[-1] // 4
    if kind == 0:
        for i in range(n):
            r[i] = 0.0
        return r
    for i in range(n):
        p = M[i, 0] * x[n]
        cq = (C[i, 0] if kind == 1 else C[0, i]) * x[n]
        for j in range(1, n):
            p = p + M[i, j] * x[n + j]
            cq = cq + (C[i, j] if kind == 1 else C[j, i]) * x[n + j]
        spring = K[i] * (x[i] - x[2 * n + i])
        if kind == 1:
            r[i] = -p + cq + G[i] + spring
        else:
            r[i] = gain * (-gain * p - cq + G[i] + spring)
    return r


@kernel
def observer_input_k(c, kind, gain, x, M, C, G):
    """r(x) (n,) of ż = -c z + r(x) for the kind code `kind` (`observer_input_into_k`)."""
    return observer_input_into_k(kind, gain, c.K, x, M, C, G, np.empty(x.shape[-1] // 4))


@kernel(inline=True)
def estimate_into_k(kind, gain, z, M, dq, d_hat):
    """d̂ = z + c M q̇ (n,) into d_hat, zero for kind 0 ("none")."""
    n = z.shape[0]
    for i in range(n):
        if kind == 0:
            d_hat[i] = 0.0
            continue
        p = M[i, 0] * dq[0]
        for j in range(1, n):
            p = p + M[i, j] * dq[j]
        d_hat[i] = z[i] + gain * p
    return d_hat


@kernel
def estimate_k(kind, gain, z, M, dq):
    """d̂ = z + c M q̇ (n,), zero for kind 0 ("none")."""
    return estimate_into_k(kind, gain, z, M, dq, np.empty(z.shape[0]))


@kernel
def initial_state_k(kind, gain, M, dq, d_hat0):
    """z(0) (n,) such that d̂(0) = d_hat0 (zero for "none")."""
    if kind == 0:
        return np.zeros_like(d_hat0)
    return d_hat0 - gain * matvec_k(M, dq)


@kernel(inline=True)
def advance_into_k(z, r, decay, gain, out):
    """Exact solution of ż = -c z + r over Δt with r held, into out (n,); decay = e^{-c Δt}."""
    for i in range(z.shape[0]):
        out[i] = decay * z[i] + (1.0 - decay) * r[i] / gain
    return out


@kernel
def advance_k(z, r, decay, gain):
    """Exact solution of ż = -c z + r over Δt with r held; decay = e^{-c Δt}."""
    return advance_into_k(z, r, decay, gain, np.empty(z.shape[0]))


def observer_input(
    obs: ObserverParams,
    model: dyn.ChainModel,
    x: np.ndarray,
    M: np.ndarray,
    C: np.ndarray,
    G: np.ndarray,
) -> np.ndarray:
    """r(x) of ż = -c z + r(x), shape (n,), in N·m/s.

    Args:
        obs: observer choice.
        model: the analytic chain.
        x: (4n,) measured state.
        M, C, G: M(q) (n, n), C(q, q̇) (n, n), G(q) (n,) at that state.
    """
    return observer_input_k(model.arrays, obs.code, obs.gain, np.asarray(x, dtype=np.float64),
                            M, C, G)


def estimate(obs: ObserverParams, z: np.ndarray, M: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """d̂ = z + c M q̇, shape (n,), in N·m (zero for "none")."""
    return estimate_k(obs.code, obs.gain, z, M, dq)


def initial_state(obs: ObserverParams, M: np.ndarray, dq: np.ndarray,
                  d_hat0: np.ndarray) -> np.ndarray:
    """z(0) such that d̂(0) = d_hat0 (the paper does not give it; the default is d̂(0) = 0)."""
    return initial_state_k(obs.code, obs.gain, M, dq, np.asarray(d_hat0, dtype=np.float64))


def initial_at(obs: ObserverParams, model: dyn.ChainModel, y: np.ndarray,
               d_hat0: np.ndarray | None = None) -> np.ndarray:
    """z(0) such that d̂(0) = d_hat0 (N·m, default 0) at the measured state y (4n,) of the
    chain `model` (`initial_state` with M(q))."""
    n = model.n
    d_hat0 = np.zeros(n) if d_hat0 is None else d_hat0
    return initial_state(obs, dyn.mass_matrix(model, y[:n]), y[n : 2 * n], d_hat0)


def advance(obs: ObserverParams, z: np.ndarray, r: np.ndarray, dt: float) -> np.ndarray:
    """Exact solution of ż = -c z + r over dt with r held."""
    return advance_k(z, r, obs.decay(dt), obs.gain)
