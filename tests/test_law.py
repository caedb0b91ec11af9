"""A new compiled law is one module plus one registry line (`fjmj.controllers.law`, issue 20):
tests/pid_link.py, registered here, runs on the compiled loop and reproduces its numpy run
bit for bit (kernels use only operations whose compiled and numpy results agree exactly,
`fjmj.compiled`)."""

from pathlib import Path

import numpy as np
import pytest

from fjmj import compiled
from fjmj.controllers import CONTROLLERS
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
