"""The `Controller` protocol and the registry that maps a scenario's `controller.kind` to a law.

A law is one module under `fjmj.controllers` that declares it (`fjmj.controllers.law.Law`: its
gains, its kernel, its parameters and diagnostics) and one line in `CONTROLLERS`. The scenario
loader parses ``[controller]`` from the gains dataclass's fields, so a new law never touches
the loader. External laws come in through `fjmj.controllers.plugins` (``--controller
package.module:factory`` or the ``fjmj.controllers`` entry-point group).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from fjmj.constraints import Bounds
from fjmj.dynamics import ChainModel
from fjmj.params import RobotParams


@runtime_checkable
class Controller(Protocol):
    """What the runner drives, once per control step.

    Shapes: n joints; y is the measured state (q, q̇, θ, θ̇) of shape (4n,); ref is x_d and its
    derivatives up to the 4th, shape (5, n); bounds are the constraint bounds F_j1, F_j2 and
    their rates at t, each (4, n); u has shape (n,) in N·m.
    """

    def diagnostic_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shape of each diagnostic array per control step (the joint axis last)."""
        ...

    def diagnostic_units(self) -> dict[str, tuple[str, ...]]:
        """Unit of each diagnostic: one string per row of its first axis, or one for all."""
        ...

    def reset(self, t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds) -> None:
        """Initialise the internal state at the first sample."""
        ...

    def __call__(self, t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds,
                 dt: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """u at t and the diagnostics that produced it; advances the internal state by dt."""
        ...


#: factory(params, model, gains) -> Controller. `params` is the robot the controller believes
#: in (with a model error, not the plant's), `model` its analytic chain, `gains` an instance of
#: the law's gains dataclass (or None for a plug-in without one).
Factory = Callable[[RobotParams, ChainModel, Any], Controller]


@dataclass(frozen=True)
class ControllerSpec:
    """One registered law.

    Attributes:
        gains: frozen dataclass of its parameters (first field ``n``, the number of joints);
            None when it takes none (a ``[controller]`` table then has only ``kind``).
        factory: builds a fresh controller for one run.
        summary: one line: what the law is, and its source.
    """

    gains: type | None
    factory: Factory
    summary: str = ""


def _registry() -> dict[str, ControllerSpec]:
    from fjmj.controllers import (
        dsc_model,
        feedback_linearization,
        paper,
        pd_gravity,
        singular_perturbation,
    )

    return {
        "paper": paper.LAW.spec(),
        "pd_gravity": pd_gravity.LAW.spec(),
        "singular_perturbation": singular_perturbation.LAW.spec(),
        "feedback_linearization": feedback_linearization.LAW.spec(),
        "dsc_model": dsc_model.LAW.spec(),
    }


CONTROLLERS: dict[str, ControllerSpec] = _registry()
