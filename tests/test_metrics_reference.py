"""`metrics.compute` against its first, plain version, bit for bit (signed zeros included).

The fast version skips copies when every value is finite, takes a time window that ends the
run as a slice, and sums only the last tip; `_reference` below is the code it replaced, kept
as the simple reference (rollout_test's ``py_rollout`` pattern). Every number of the two
`Metrics` must have the same bits, on real runs that complete, violate and diverge, and on
those runs with NaN, inf and ±0 planted in every array a metric reads.
"""

import dataclasses
import math

import numpy as np
import pytest

from fjmj import kinematics as kin
from fjmj import metrics
from fjmj.scenario import load_scenario
from tests.test_scenario import SCEN


def _reference(result, params, *, settle, observer):
    """The metrics as first written (fjmj/metrics.py before the copies were skipped)."""

    def finite_rows(a):
        return a[np.all(np.isfinite(a), axis=-1)] if a.ndim > 1 else a[np.isfinite(a)]

    def vmax(a):
        a = a[np.isfinite(a)]
        return float(a.max()) if a.size else None

    def vmin(a):
        a = a[np.isfinite(a)]
        return float(a.min()) if a.size else None

    def rms(a):
        a = finite_rows(a)
        return float(np.sqrt(np.mean(a**2))) if a.size else None

    def tip_error():
        n = params.n
        tip = kin.joint_positions(params, result["x"][:, :n])[:, -1]
        tip_d = kin.joint_positions(params, result["ref"][:, 0, :])[:, -1]
        return np.linalg.norm(tip - tip_d, axis=-1)

    with np.errstate(over="ignore", invalid="ignore"):
        t = result["t"]
        z1 = metrics.tracking_error(result)
        late = t >= settle - 1e-9 * max(settle, 1.0)
        e = (metrics.observer_error(result) if observer
             else np.full_like(result["d"], np.nan))
        last = t >= (t[-1] - metrics.OBSERVER_WINDOW) if t.size else t.astype(bool)
        u = finite_rows(result["u"])
        margin = result["margin"]
        final_e = finite_rows(e)
        tip = tip_error()[late]
        viol = result.violation
        return metrics.Metrics(
            status=str(result.status), duration=result.duration, settle=float(settle),
            max_abs_z1_after_settle=vmax(np.abs(z1[late])), rms_z1_after_settle=rms(z1[late]),
            rms_z1_all=rms(z1), rms_tip_error=rms(tip), max_tip_error=vmax(tip),
            min_margin=tuple(vmin(margin[:, j]) for j in range(4)),
            first_violation_time=None if viol is None else viol.time,
            observer_error_final=float(np.abs(final_e[-1]).max()) if final_e.size else None,
            observer_rms_last=rms(e[last]),
            max_abs_u=float(np.abs(u).max()) if u.size else None,
            integral_u2=float(np.sum(u**2) * result.dt),
            wall_time=result.wall_time,
            real_time_factor=(result.duration / result.wall_time if result.wall_time > 0
                              else 0.0))


def _bits(value):
    """A metric with its exact bits: floats as float.hex (-0.0 differs from 0.0)."""
    if isinstance(value, tuple | list):
        return tuple(_bits(v) for v in value)
    return value.hex() if isinstance(value, float) else value


def _assert_same(result, params, settle, observer, case):
    fast = metrics.compute(result, params, settle=settle, observer=observer)
    ref = _reference(result, params, settle=settle, observer=observer)
    for f in dataclasses.fields(metrics.Metrics):
        a, b = getattr(fast, f.name), getattr(ref, f.name)
        assert _bits(a) == _bits(b), (case, f.name, a, b)
    assert fast.as_dict() == ref.as_dict()


#: Short runs of the paper scenario that end each way (x0 of tests/test_strict_json.py).
RUNS = {"completed": ["run.duration=6"],
        "constraint_violated": ["run.duration=0.5", "run.x0=[10, 0, 0, 0, 0, 0, 0, 0]"],
        "diverged": ["run.duration=0.5", "run.x0=[4.99, 0, 0, 0, 0, 0, 0, 0]"],
        "late_violation": ["run.duration=1", "run.x0=[0.3, 0.1, 0.2, 0, 0.1, 0, 0, 0]"]}


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, over in RUNS.items():
        scen = load_scenario(SCEN, overrides=over)
        out[name] = (scen, scen.simulate(engine="compiled"))
    return out


def test_real_runs_give_the_reference_bits(runs):
    statuses = set()
    for name, (scen, result) in runs.items():
        statuses.add(str(result.status))
        for settle in (0.0, 0.25, 5.0, scen.metrics.settle_time(scen.run.duration), 1e9):
            for observer in (True, False):
                _assert_same(result, scen.params, settle, observer, (name, settle, observer))
        assert metrics.of_run(scen, result).as_dict() == _reference(
            result, scen.params, settle=scen.metrics.settle_time(scen.run.duration),
            observer=True).as_dict()
    assert statuses == {"completed", "constraint_violated", "diverged"}


KEYS = ("x", "ref", "u", "d", "diag/d_hat", "margin", "t")


@pytest.mark.parametrize("seed", range(12))
def test_planted_nan_inf_and_signed_zeros_give_the_reference_bits(runs, seed):
    """Every run, with NaN, ±inf, ±0 and huge values planted at random in the arrays the
    metrics read (a few elements, or whole rows, or a whole column), and margins whose
    minimum is a zero of either sign."""
    rng = np.random.default_rng(seed)
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, -1e300])
    for name, (scen, result) in runs.items():
        for _ in range(4):
            arrays = {k: v.copy() for k, v in result.arrays.items()}
            for key in rng.choice(KEYS[:-1], size=int(rng.integers(1, 4)), replace=False):
                a = arrays[key].reshape(arrays[key].shape[0], -1)
                kind = int(rng.integers(3))
                if kind == 0:  # scattered elements
                    k = int(rng.integers(1, 6))
                    a[rng.integers(0, a.shape[0], k), rng.integers(0, a.shape[1], k)] = \
                        rng.choice(specials, k)
                elif kind == 1:  # whole rows (the last one sometimes)
                    rows = rng.integers(0, a.shape[0], int(rng.integers(1, 4)))
                    if rng.random() < 0.5:
                        rows = np.append(rows, a.shape[0] - 1)
                    a[rows] = rng.choice(specials)
                else:  # a whole column
                    a[:, int(rng.integers(a.shape[1]))] = rng.choice(specials)
            if rng.random() < 0.5:  # a margin block whose minimum is a signed zero
                m = arrays["margin"]
                j = int(rng.integers(4))
                m[:, j] = np.abs(m[:, j]) + 1.0
                idx = rng.integers(0, m.shape[0], 3)
                m[idx, j, int(rng.integers(m.shape[2]))] = rng.choice([0.0, -0.0], 3)
            planted = dataclasses.replace(result, arrays=arrays)
            settle = float(rng.choice([0.0, 0.1, 5.0, 1e9]))
            _assert_same(planted, scen.params, settle, bool(rng.integers(2)), (name, seed))


def test_short_and_empty_runs_give_the_reference_bits(runs):
    """One sample, a handful, and none (every window empty)."""
    scen, result = runs["completed"]
    for k in (0, 1, 2, 7):
        arrays = {key: v[:k].copy() for key, v in result.arrays.items()}
        short = dataclasses.replace(result, arrays=arrays, n_samples=k)
        for settle in (0.0, 0.001, 5.0):
            for observer in (True, False):
                _assert_same(short, scen.params, settle, observer, (k, settle))


def test_a_time_grid_that_is_not_sorted_uses_the_mask(runs):
    """A window that is not a suffix (t out of order) selects by mask, as the reference."""
    scen, result = runs["completed"]
    arrays = {k: v.copy() for k, v in result.arrays.items()}
    arrays["t"] = arrays["t"][::-1].copy()
    flipped = dataclasses.replace(result, arrays=arrays)
    _assert_same(flipped, scen.params, 5.0, True, "reversed t")
    assert math.isfinite(metrics.compute(flipped, scen.params, settle=5.0).rms_z1_after_settle)
