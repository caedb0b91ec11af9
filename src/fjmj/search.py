"""Search spaces of gains: a gains field's metadata declares the range `fjmj tune` searches.

A field declares ``metadata={"search": Search(low, high, log=True)}`` beside its TOML key
(``metadata["toml"]``) and bounds; `declared` collects them, so a plug-in's gains dataclass is
tuned the same way as a shipped law's. A searched field takes one number (a per-joint field
gets it on every joint), so a tuned gains file fits an arm of any n.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

#: The metadata key of a field's `Search`.
SEARCH = "search"


@dataclass(frozen=True)
class Search:
    """The range a gain is tuned over.

    Attributes:
        low, high: the bounds, in the field's units (0 < low < high when `log`).
        log: sample uniformly in log(value) (a scale-free gain) rather than in the value.
    """

    low: float
    high: float
    log: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f"Search: expected finite low < high, got {self.low}, {self.high}")
        if self.log and self.low <= 0:
            raise ValueError(f"Search: a log range needs low > 0, got {self.low}")

    def contains(self, value: float) -> bool:
        """Whether `value` lies in [low, high]."""
        return self.low <= value <= self.high

    def grid(self, points: int) -> list[float]:
        """`points` values from low to high, evenly spaced in log(value) when `log`."""
        # low·high and high - low may overflow where low and high do not: then the same
        # values are computed another way (the usual way otherwise, for the same bits).
        span = self.high - self.low
        if points <= 1:
            if self.log:
                mid = math.sqrt(self.low * self.high)
                if not math.isfinite(mid):
                    mid = math.exp(0.5 * (math.log(self.low) + math.log(self.high)))
                return [mid]
            return [0.5 * (self.low + self.high) if math.isfinite(span)
                    else 0.5 * self.low + 0.5 * self.high]
        if self.log:  # the ends exactly low and high (exp(log(x)) may round off x)
            a, b = math.log(self.low), math.log(self.high)
            inner = [math.exp(a + (b - a) * i / (points - 1)) for i in range(1, points - 1)]
            return [self.low, *(min(max(v, self.low), self.high) for v in inner), self.high]
        last = points - 1
        if math.isfinite(span):
            return [self.low + span * i / last for i in range(points)]
        return [self.low * ((last - i) / last) + self.high * (i / last) for i in range(points)]


def toml_key(field: dataclasses.Field) -> str:
    """A gains field's key in a ``[controller]`` table."""
    return field.metadata.get("toml", field.name)


def declared(gains: type) -> dict[str, Search]:
    """TOML key -> `Search` of every field of the dataclass `gains` that declares one, in the
    field order ({} for a class that is not a dataclass, or declares none)."""
    if not dataclasses.is_dataclass(gains):
        return {}
    return {toml_key(f): f.metadata[SEARCH] for f in dataclasses.fields(gains)
            if isinstance(f.metadata.get(SEARCH), Search)}
