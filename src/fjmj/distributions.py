"""Distributions over scenario values: the ``uniform(lo,hi)``, ``normal(mu,sigma)`` and
``scale(lo,hi)`` grammar of ``fjmj sweep --sample`` and of a scenario's ``[episodes]`` table,
and one seeded draw of each.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from fjmj.errors import UserError

_DIST = re.compile(r"^\s*([A-Za-z_]\w*)\s*\((.*)\)\s*$")
DISTRIBUTIONS = ("uniform", "normal", "scale")
USAGE = "uniform(lo,hi), normal(mu,sigma) or scale(lo,hi)"


class DistributionError(UserError, ValueError):
    """A distribution that does not parse: one line."""


@dataclass(frozen=True)
class Distribution:
    """One distribution over a scenario value.

    Attributes:
        kind: "uniform" (a, b the bounds), "normal" (a the mean, b the standard deviation) or
            "scale" (the current value times a factor uniform in [a, b]).
        a, b: its two parameters, in the key's units (dimensionless factors for scale).
    """

    kind: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator, current: Any) -> Any:
        """A value shaped like `current` (a number or a nested list): a draw per element."""
        shape = np.shape(current) if isinstance(current, list) else ()
        if self.kind == "uniform":
            value = rng.uniform(self.a, self.b, size=shape)
        elif self.kind == "normal":
            value = rng.normal(self.a, self.b, size=shape)
        else:
            value = np.asarray(current, dtype=np.float64) * rng.uniform(self.a, self.b,
                                                                         size=shape)
        return value.tolist() if shape else float(value)


def parse_distribution(text: str, where: str,
                       error: type[UserError] = DistributionError) -> Distribution:
    """``uniform(lo,hi)``, ``normal(mu,sigma)`` or ``scale(lo,hi)``.

    Args:
        text: the distribution as written.
        where: what the error message names first (a flag or a key path).
        error: the one-line error type to raise.

    Raises:
        error: not one of the forms, not two finite numbers, lo > hi or sigma < 0.
    """
    bad = error(f"{where}: expected {USAGE}, got {text!r}")
    m = _DIST.match(text)
    if not m or m.group(1) not in DISTRIBUTIONS:
        raise bad
    args = [a.strip() for a in m.group(2).split(",")]
    if len(args) != 2:
        raise error(f"{where}: {m.group(1)} takes two numbers ({USAGE}), got {text!r}")
    try:
        a, b = (float(x) for x in args)
    except ValueError:
        raise bad from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise error(f"{where}: expected finite numbers, got {text!r}")
    kind = m.group(1)
    if kind == "normal" and b < 0:
        raise error(f"{where}: normal(mu,sigma) needs sigma >= 0, got {text!r}")
    if kind != "normal" and a > b:
        raise error(f"{where}: {kind}(lo,hi) needs lo <= hi, got {text!r}")
    if kind != "normal" and not math.isfinite(b - a):  # numpy's uniform draws lo + (hi-lo)·U
        raise error(f"{where}: {kind}(lo,hi) needs hi - lo to be a finite number (at most "
                    f"{sys.float_info.max:.6g}), got {text!r}")
    return Distribution(kind, a, b)
