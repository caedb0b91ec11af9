"""The stateful wrapper that turns a declared law (`fjmj.controllers.law.Law`) into a
`Controller` for the runner: it holds the gains, the model and the law's state between calls,
and builds the law's compiled path for the loop."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from fjmj.constraints import Bounds
from fjmj.dynamics import ChainModel

if TYPE_CHECKING:
    from fjmj.controllers.law import Law
    from fjmj.engine import CompiledLaw


class LawController:
    """A law with its state, driven by the runner (one instance per run).

    Attributes:
        name: the law's registry kind.
        law: the declaration.
        gains: the law's gains dataclass instance.
        model: the analytic chain the law computes with.
        state: the law's state (None before `reset`).
    """

    def __init__(self, law: Law, gains: Any, model: ChainModel) -> None:
        if getattr(gains, "n", model.n) != model.n:
            raise ValueError(f"n: expected {model.n} (the model's joints), got {gains.n}")
        self.name, self.law = law.kind, law
        self.gains, self.model = gains, model
        self.state = None

    def diagnostic_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shape of each diagnostic per control step: the law's per-joint shape, n last
        (None in the law's table marks a scalar)."""
        n = self.model.n
        return {k: (() if v is None else (*v, n)) for k, v in self.law.shapes().items()}

    def diagnostic_units(self) -> dict[str, tuple[str, ...]]:
        """Unit of each diagnostic, one per row of its first axis (or one for all)."""
        return self.law.units()

    def reset(self, t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds) -> None:
        """Initialise the law's state at the first sample."""
        self.state = self.law.initial(t, y, ref, bounds, self.gains, self.model)

    def __call__(self, t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds,
                 dt: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """u at t and the diagnostics that produced it; advances the state by dt."""
        if self.state is None:
            raise RuntimeError(f"{self.name}: reset() before the first call")
        u, self.state, diag = self.law.evaluate(t, y, ref, bounds, self.state, self.gains,
                                                self.model, dt)
        return u, diag

    def compiled(self, t: np.ndarray, dt: float) -> CompiledLaw:
        """The law's compiled path from the current state; t is the time grid, s."""
        from fjmj.engine import CompiledLaw

        if self.state is None:
            raise RuntimeError(f"{self.name}: reset() before compiled()")
        law = self.law
        return CompiledLaw(name=f"the {law.kind} law", step=law.step,
                           params=law.params(self.gains, self.model, dt),
                           state=tuple(np.array(part, dtype=np.float64, copy=True)
                                       for part in self.state),
                           table=law.rows(self.gains, t))
