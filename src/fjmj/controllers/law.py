"""A law declared once (`Law`): its gains, one kernel, its parameters, its initial state and
its diagnostics. The compiled loop's step, the numpy call, the runner's `Controller` and the
registry entry all follow from the declaration, so a new compiled law is one module (those
pieces and a ``LAW = Law(...)``) and one line in `fjmj.controllers.CONTROLLERS`.

The kernel (`fjmj.compiled`: plain numpy that numba compiles) is

    law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state) -> (u, diagnostics)

- y (4n,) the measured state (q, q̇, θ, θ̇); ref (5, n) x_d and its first four derivatives;
  lower, upper, d_lower, d_upper the bounds F_j1, F_j2, Ḟ_j1, Ḟ_j2 at t, each (4, n);
  table the row of the law's inputs that depend only on t (`Law.table`; empty for most
  laws); params the tuple `Law.params` builds (gains, the chain's arrays, numbers);
- state the tuple of arrays `Law.initial` builds, which the kernel advances in place by
  the control period (an empty tuple for a static law);
- u (n,) N·m, and the diagnostics: a tuple of arrays in the order of `Law.diagnostics`,
  each of the declared shape with the joint axis last (a 0-d array for a scalar).

`law_step_k` is the one step of the compiled loop for every law (`engine.CompiledLaw.step`):
it calls the law's kernel, bound in per law (`compiled.bound`), and copies u and each
diagnostic into the step's rows (`law_step_bare_k` for a law that declares none).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from fjmj import compiled
from fjmj.compiled import kernel, put_k, unroll
from fjmj.constraints import Bounds
from fjmj.dynamics import ChainModel

law_k = None  # each law's kernel, bound per law by compiled.bound (see Law.step)


@kernel
def law_step_k(t, y, ref, lower, upper, d_lower, d_upper, table, params, state, u_out, diag):
    """One control step of the law bound as `law_k`, in the compiled loop's form: u into
    u_out, the diagnostics flattened into diag in their declared order; the state advanced
    in place. Returns the diagnostic width written."""
    u, diagnostics = law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state)
    u_out[:] = u
    o = 0
    for a in unroll(diagnostics):
        o = put_k(diag, o, a)
    return o


@kernel
def law_step_bare_k(t, y, ref, lower, upper, d_lower, d_upper, table, params, state, u_out,
                    diag):
    """`law_step_k` of a law without diagnostics (numba cannot unroll an empty tuple): u into
    u_out, the state advanced in place; returns 0."""
    u, _ = law_k(y, ref, lower, upper, d_lower, d_upper, table, params, state)
    u_out[:] = u
    return 0


class Diagnostic(NamedTuple):
    """One diagnostic of a law.

    Attributes:
        shape: its shape before the joint axis (() for one value per joint); None for one
            value per step, not per joint.
        units: one unit per row of its first axis, or one for all.
    """

    shape: tuple[int, ...] | None
    units: tuple[str, ...]


def no_state(t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds, gains: Any,
             model: ChainModel) -> tuple:
    """The initial state of a static law: none."""
    return ()


@dataclass(frozen=True, eq=False, kw_only=True)
class Law:
    """A compiled law, declared once.

    Attributes:
        kind: its registry name ("pd_gravity").
        summary: one line: what the law is, and its source.
        gains: its gains dataclass (first field ``n``).
        kernel: law_k, as the module says.
        diagnostics: name -> `Diagnostic`, in the order the kernel returns them.
        params: params(gains, model, dt) -> the tuple the kernel gets (dt: s, the control
            period; built once per run for the compiled loop).
        initial: initial(t, y, ref, bounds, gains, model) -> the state at the first sample,
            a tuple of arrays (a NamedTuple names them).
        table: table(gains, t) -> (len(t), m), the inputs that depend only on t (s); None:
            none (m = 0).
        step: the compiled loop's step; None (the default): `law_step_k` with the kernel
            bound. A law whose kernel copies its results out of a workspace may give a step
            that writes them into the rows directly (the paper's `paper_step_k`).
    """

    kind: str
    summary: str
    gains: type
    kernel: Callable
    diagnostics: Mapping[str, Diagnostic]
    params: Callable[[Any, ChainModel, float], tuple]
    initial: Callable = no_state
    table: Callable[[Any, np.ndarray], np.ndarray] | None = None
    step: Callable | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.step is None:
            step = law_step_k if self.diagnostics else law_step_bare_k
            object.__setattr__(self, "step", compiled.bound(step, law_k=self.kernel))

    def shapes(self) -> dict[str, tuple[int, ...] | None]:
        """Each diagnostic's shape before the joint axis (None: one value per step)."""
        return {name: d.shape for name, d in self.diagnostics.items()}

    def units(self) -> dict[str, tuple[str, ...]]:
        """Each diagnostic's units."""
        return {name: d.units for name, d in self.diagnostics.items()}

    def rows(self, gains: Any, t: np.ndarray) -> np.ndarray:
        """The table for the time grid t (s): (len(t), m), C order."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        if self.table is None:
            return np.zeros((len(t), 0))
        return np.ascontiguousarray(self.table(gains, t), dtype=np.float64)

    def evaluate(self, t: float, y: np.ndarray, ref: np.ndarray, bounds: Bounds, state: tuple,
                 gains: Any, model: ChainModel, dt: float) -> tuple[np.ndarray, tuple, dict]:
        """The law once, uncompiled (the kernel is the readable reference): u (n,) N·m, the
        state at t + dt (a new one of the same type; `state` is left as it was) and the
        diagnostics by name.

        Args:
            t: s, time; y (4n,) measured state; ref (5, n); bounds at t; state at t; gains;
            model the analytic chain the law computes with; dt s, the control period.
        """
        nxt = tuple(np.array(part, dtype=np.float64, copy=True) for part in state)
        if type(state) is not tuple:  # a NamedTuple keeps its names
            nxt = type(state)(*nxt)
        u, diag = self.kernel(np.asarray(y, dtype=np.float64), ref, bounds.lower,
                              bounds.upper, bounds.d_lower, bounds.d_upper,
                              self.rows(gains, [t])[0], self.params(gains, model, dt), nxt)
        n = model.n
        return u, nxt, {name: np.asarray(a).reshape(() if d.shape is None else (*d.shape, n))
                        for (name, d), a in zip(self.diagnostics.items(), diag, strict=True)}

    def make(self, params: Any, model: ChainModel, gains: Any):
        """The registry's factory: the law with its state, for one run (the law needs only
        the analytic chain it computes with, not the robot's parameters)."""
        from fjmj.controllers.wrapper import LawController

        return LawController(self, gains, model)

    def spec(self):
        """Its `fjmj.controllers.ControllerSpec` (the registry line)."""
        from fjmj.controllers import ControllerSpec

        return ControllerSpec(self.gains, self.make, self.summary)
