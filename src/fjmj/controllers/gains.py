"""Validation of controller gains: the joint count, per-joint vectors and per-step tables of
positive values, and `PerJointGains`, the base of a law whose gains are all per joint."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from fjmj.params import per_joint


def positive_per_joint(value: object, n: int, name: str) -> np.ndarray:
    """A scalar or n values as a read-only (n,) vector of finite values > 0.

    Raises:
        ValueError: "name: expected ..., got ..." for a wrong length, a non-finite value or a
            value <= 0.
    """
    arr = per_joint(value, n, name)
    if np.any(arr <= 0.0):
        raise ValueError(f"{name}: expected values > 0, got {arr.tolist()}")
    return arr


def positive_table(value: object, rows: int, n: int, name: str) -> np.ndarray:
    """A read-only (rows, n) table from a scalar, `rows` values (one per row, shared by the
    joints), a (rows, 1) column or the full table; every value finite and > 0.

    Raises:
        ValueError: "name: expected ..., got ..." for a wrong shape or a bad value.
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == rows:
        arr = arr[:, None]
    accepted = arr.ndim == 0 or (arr.ndim == 2 and arr.shape[0] == rows
                                 and arr.shape[1] in (1, n))
    if not accepted:
        raise ValueError(f"{name}: expected a scalar, {rows} values or a {rows}x{n} table, "
                         f"got shape {arr.shape}")
    arr = np.broadcast_to(arr, (rows, n)).copy()
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{name}: expected finite values > 0, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def check_joints(n: object) -> None:
    """The check of every gains dataclass's first field ``n``, the number of joints.

    Raises:
        ValueError: n is not an integer >= 1.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected an integer >= 1, got {n!r}")


@dataclass(frozen=True, eq=False, kw_only=True)
class PerJointGains:
    """Gains whose every field after ``n`` takes a scalar or one value per joint, each finite
    and > 0 (read-only (n,) vectors once made)."""

    n: int  # number of joints

    def __post_init__(self) -> None:
        check_joints(self.n)
        for f in fields(self)[1:]:
            object.__setattr__(self, f.name, positive_per_joint(getattr(self, f.name), self.n,
                                                                f.name))
