"""The controller's model error: the robot a controller believes in, drawn from the run's seed.

The plant always keeps the scenario's true parameters. With a `ModelErrorSpec`, each listed
parameter of each joint is multiplied by (1 + ε), ε uniform in [-relative, +relative], from a
generator of its own stream of ``run.seed``; the controller's factory receives that robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from fjmj.params import RobotParams

#: Distinct stream of the scenario seed for the model error (sensors use 1, disturbances 0).
MODEL_ERROR_STREAM = 2
#: Parameters that may carry an error, in the order they are drawn.
PARAMETERS = ("mass", "length", "stiffness", "rotor_inertia", "rotor_damping")
_RANGE = {"low": 0.0, "high": 0.9}  # how the scenario loader checks each value


@dataclass(frozen=True)
class ModelErrorSpec:
    """Relative half-widths of the uniform error on each parameter (0: exact).

    Attributes:
        mass, length, stiffness, rotor_inertia, rotor_damping: dimensionless, in [0, 0.9].
    """

    mass: float = field(default=0.0, metadata=_RANGE)
    length: float = field(default=0.0, metadata=_RANGE)
    stiffness: float = field(default=0.0, metadata=_RANGE)
    rotor_inertia: float = field(default=0.0, metadata=_RANGE)
    rotor_damping: float = field(default=0.0, metadata=_RANGE)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (np.isfinite(value) and 0.0 <= value <= 0.9):
                raise ValueError(f"{f.name}: expected a relative error in [0, 0.9], got {value}")

    @property
    def exact(self) -> bool:
        """True when the controller gets the true parameters."""
        return all(getattr(self, name) == 0.0 for name in PARAMETERS)

    def factors(self, n: int, seed: int) -> dict[str, np.ndarray]:
        """The (n,) multipliers 1 + ε of each parameter for `seed` (all drawn, in order)."""
        rng = np.random.default_rng(np.random.SeedSequence([seed, MODEL_ERROR_STREAM]))
        return {name: 1.0 + getattr(self, name) * rng.uniform(-1.0, 1.0, n)
                for name in PARAMETERS}

    def apply(self, params: RobotParams, seed: int) -> RobotParams:
        """The robot the controller believes in (`params` itself when exact)."""
        if self.exact:
            return params
        factors = self.factors(params.n, seed)
        return params.replace(**{name: getattr(params, name) * factors[name]
                                 for name in PARAMETERS})
