"""A new compiled law is one module plus one registry line (`fjmj.controllers.law`, issue 20):
tests/pid_link.py, registered here, runs on the compiled loop and reproduces its numpy run
bit for bit (kernels use only operations whose compiled and numpy results agree exactly,
`fjmj.compiled`)."""

from pathlib import Path

import numpy as np
import pytest

from fjmj import compiled
from fjmj.compiled import kernel
from fjmj.controllers import CONTROLLERS
from fjmj.controllers.law import Law
from fjmj.scenario import load_scenario

from . import pid_link

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "suite" / "paper_down.toml"


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(CONTROLLERS, "pid_link", pid_link.LAW.spec())  # the registry line


@pytest.mark.skipif(not compiled.available(), reason="numba is not installed")
def test_a_law_declared_in_one_module_runs_compiled_as_it_runs_on_numpy(registered):
    scen = load_scenario(SCENARIO, controller={"kind": "pid_link", "kp": 30.0},
                         overrides=["run.duration=1.0"])
    a = scen.simulate(engine="numpy")
    b = scen.simulate(engine="compiled")
    assert (a.engine, b.engine) == ("numpy", "compiled")
    assert a.status == b.status and a.n_samples == b.n_samples == 1000, a.message
    for key in a.arrays:
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key], err_msg=key)
    # The law as written: u = k_p e + k_i ∫e + k_d ė at every step (the integral a left sum).
    n, dt = 2, scen.run.control_period
    e = b["diag/e"]
    q, dq = b["y"][:, :n], b["y"][:, n : 2 * n]
    np.testing.assert_array_equal(e, b["ref"][:, 0] - q)
    integral = np.vstack([np.zeros(n), np.cumsum(e * dt, axis=0)[:-1]])
    u = 30.0 * e + 1.0 * integral + 4.0 * (b["ref"][:, 1] - dq)
    # The same operations in the same order (cumsum adds left to right, as the law does), so
    # the same bits.
    np.testing.assert_array_equal(b["diag/integral"], integral)
    np.testing.assert_array_equal(b["u"], u)


@kernel
def _torque_free_k(y, ref, lower, upper, d_lower, d_upper, table, params, state):
    """u = 0 and no diagnostics."""
    return np.zeros(ref.shape[-1]), ()


@pytest.mark.skipif(not compiled.available(), reason="numba is not installed")
def test_a_law_without_diagnostics_runs_compiled(monkeypatch):
    # An empty diagnostics table is a valid declaration: the compiled step has nothing to
    # unroll (numba's literal_unroll rejects an empty tuple, so such a law has its own step).
    law = Law(kind="torque_free", summary="u = 0 (a test law)", gains=pid_link.Gains,
              kernel=_torque_free_k, params=lambda gains, model, dt: (), diagnostics={})
    monkeypatch.setitem(CONTROLLERS, "torque_free", law.spec())
    scen = load_scenario(SCENARIO, controller={"kind": "torque_free"},
                         overrides=["run.duration=0.2"])
    a = scen.simulate(engine="numpy")
    b = scen.simulate(engine="compiled")
    assert (a.engine, b.engine) == ("numpy", "compiled")
    assert a.n_samples == b.n_samples == 200, a.message
    assert not any(key.startswith("diag/") for key in b.arrays)
    for key in a.arrays:
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key], err_msg=key)
    np.testing.assert_array_equal(b["u"], 0.0)
