"""The recorded arrays as flat float64 columns: names, units, shapes, and (un)flattening.

A run's arrays (see `runner.run_closed_loop`) map to columns in a fixed order; each array of
per-sample shape S becomes prod(S) columns named ``key[i][j]...`` (row-major). The layout is
written into the MCAP's block schema, so a reader needs nothing but the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STATE_UNITS = ("rad", "rad/s", "rad", "rad/s")  # q, q̇, θ, θ̇ (also rows of the bound arrays)
BOUND_KEYS = ("lower", "upper", "d_lower", "d_upper", "dd_lower", "dd_upper", "margin")
#: The diagnostics that the paper's Figs. 4 and 5 draw; a controller without them gets one
#: generic panel per diagnostic instead (plots and the Rerun writer).
PAPER_DIAGNOSTICS = ("diag/alpha", "diag/gamma")
DESCRIPTIONS = {
    "t": "simulation time of the control step",
    "x": "true state (q, q̇, θ, θ̇), 4n",
    "y": "measured state the controller saw, 4n",
    "ref": "x_d and its first four time derivatives, (5, n)",
    "u": "motor torques",
    "d": "true joint-space disturbance (joint signals + J_tip^T F)",
    "f_tip": "Cartesian force at each link tip, world frame, (n, 3)",
    "lower": "F_j1, lower bound: quantity > -F_j1, (4, n)",
    "upper": "F_j2, upper bound: quantity < F_j2, (4, n)",
    "d_lower": "dF_j1/dt", "d_upper": "dF_j2/dt",
    "dd_lower": "d²F_j1/dt²", "dd_upper": "d²F_j2/dt²",
    "margin": "distance of z1, x2, x3, x4 to the nearer bound, (4, n)",
}


@dataclass(frozen=True)
class ArraySpec:
    """One recorded array: its key, per-sample shape and the unit of each column."""

    key: str  # array name, e.g. "x" or "diag/gamma"
    shape: tuple[int, ...]  # per-sample shape (() for a scalar per step)
    units: tuple[str, ...]  # one per column, row-major over `shape`

    @property
    def size(self) -> int:
        """Number of columns."""
        return math.prod(self.shape)

    def column_names(self) -> list[str]:
        """``key[i][j]`` for every index, row-major."""
        if not self.shape:
            return [self.key]
        return [self.key + "".join(f"[{i}]" for i in idx) for idx in np.ndindex(*self.shape)]


def _units(key: str, shape: tuple[int, ...], n: int, diag_units: dict) -> tuple[str, ...]:
    size = int(np.prod(shape, dtype=int))
    if key == "t":
        return ("s",)
    if key in ("x", "y"):
        return tuple(u for u in STATE_UNITS for _ in range(n))
    if key == "ref":
        return tuple("rad" if k == 0 else f"rad/s^{k}" for k in range(5) for _ in range(n))
    if key in ("u", "d"):
        return ("N·m",) * size
    if key == "f_tip":
        return ("N",) * size
    if key in BOUND_KEYS:
        per_s = {"d_": "/s", "dd": "/s^2"}.get(key[:2], "")
        return tuple(u + per_s for u in STATE_UNITS for _ in range(n))
    units = diag_units.get(key.removeprefix("diag/"), ("1",))
    rows = shape[0] if shape else 1
    if len(units) == rows:
        return tuple(u for u in units for _ in range(size // rows))
    return (units[0],) * size


def specs(arrays: dict[str, np.ndarray], n: int, diag_units: dict | None = None) -> list[ArraySpec]:
    """The column layout of a run's arrays (first axis: sample), in the arrays' order."""
    out = []
    for key, arr in arrays.items():
        shape = tuple(int(s) for s in arr.shape[1:])
        out.append(ArraySpec(key, shape, _units(key, shape, n, diag_units or {})))
    return out


def flatten(arrays: dict[str, np.ndarray], layout: list[ArraySpec], start: int,
            stop: int, *, out: np.ndarray | None = None) -> np.ndarray:
    """Rows start..stop-1 as a column-major block, shape (columns, stop - start), float64
    (written into `out` if given, e.g. a view of the bytes to be written)."""
    rows = stop - start
    if out is None:
        return np.concatenate(
            [np.asarray(arrays[s.key][start:stop], dtype=np.float64).reshape(rows, s.size).T
             for s in layout], axis=0)
    col = 0
    for s in layout:
        out[col : col + s.size] = arrays[s.key][start:stop].reshape(rows, s.size).T
        col += s.size
    return out


def unflatten(block: np.ndarray, layout: list[ArraySpec]) -> dict[str, np.ndarray]:
    """Inverse of `flatten` for a (columns, rows) block: arrays with the sample axis first."""
    out, col = {}, 0
    rows = block.shape[1]
    for s in layout:
        out[s.key] = np.ascontiguousarray(block[col : col + s.size].T).reshape(rows, *s.shape)
        col += s.size
    return out


def diagnostic_series(values: np.ndarray) -> dict[str, np.ndarray]:
    """The (T,) series of one diagnostic array (T, ...) by label: "" for a scalar, "i" for a
    joint vector (from 1), "j,i" for a (rows, n) table (both from 1)."""
    if values.ndim == 1:
        return {"value": values}
    flat = values.reshape(values.shape[0], -1)
    if values.ndim == 2:
        return {f"{i + 1}": flat[:, i] for i in range(flat.shape[1])}
    rows, cols = values.shape[1], int(np.prod(values.shape[2:]))
    return {f"{j + 1},{i + 1}": flat[:, j * cols + i] for j in range(rows) for i in range(cols)}
