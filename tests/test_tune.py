"""fjmj tune: declared search spaces, a known optimum of a synthetic plug-in, resume from the
study's storage, the gains file as a bench entry, and the shipped laws' spaces."""

import dataclasses
import json
import textwrap

import pytest

from fjmj import bench, cli, tune
from fjmj.entries import DEFAULT_ENTRIES, Entry
from fjmj.search import Search

#: A law that adds a constant torque (bias − 3) N·m to every motor and does nothing else. On
#: the paper's arm hanging at rest (q = 0, where gravity needs no torque) with x_d = 0, bias = 3
#: leaves the arm exactly at rest (RMS |z1| = 0), any other bias moves it: the optimum is 3.
PLUGIN = '''
from dataclasses import dataclass, field

import numpy as np

from fjmj.search import Search


@dataclass(frozen=True, kw_only=True)
class Gains:
    n: int
    bias: float = field(default=1.0, metadata={"search": Search(1.0, 5.0, log=False)})


class Biased:
    def __init__(self, params, gains):
        self.n, self.bias = params.n, gains.bias

    def diagnostic_shapes(self):
        return {}

    def diagnostic_units(self):
        return {}

    def reset(self, t, y, ref, bounds):
        pass

    def __call__(self, t, y, ref, bounds, dt):
        return np.full(self.n, self.bias - 3.0), {}


def make(params, model, gains):
    return Biased(params, gains)


make.gains = Gains
'''

SCENARIO = '''
[robot]
preset = "paper_2link"
zero_angle = "down"

[plant]
kind = "mujoco"

[reference]
kind = "constant"
value = 0.0

[constraints]
kind = "constant"
lower = 5.0
upper = 5.0

[run]
duration = 0.3

[metrics]
settle = 0.1

[episodes]
count = 2
'''


@pytest.fixture
def biased(tmp_path, monkeypatch):
    """The synthetic plug-in (importable as biasplug:make) and a one-scenario tuning set."""
    (tmp_path / "biasplug.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    tuning = tmp_path / "tuning"
    tuning.mkdir()
    (tuning / "rest.toml").write_text(textwrap.dedent(SCENARIO))
    return Entry("biasplug:make", plugin="biasplug:make"), sorted(tuning.glob("*.toml"))


def test_the_grid_finds_the_known_optimum_exactly(biased):
    entry, files = biased
    assert tune.space_of(entry) == {"bias": Search(1.0, 5.0, log=False)}
    result = tune.tune(entry, files, budget=6, sampler="grid", seed=0)
    assert sorted(values["bias"] for _, values, _ in result.trials) == [1.0, 1.0, 2.0, 3.0, 4.0,
                                                                          5.0]
    number, values, ev = result.best_trial
    assert values == {"bias": 3.0} and ev.objective == 0.0  # the arm never moves: exactly 0
    others = [t[2].objective for t in result.trials if t[0] != number]
    assert min(others) > 1e-3  # 1 N·m on the paper arm moves it by far more than rounding


def test_tpe_starts_from_the_published_gains_and_gets_close(biased):
    entry, files = biased
    result = tune.tune(entry, files, budget=14, sampler="tpe", seed=0)
    assert result.trials[0][1] == {"bias": 1.0}  # trial 0: the gains as published
    _, values, ev = result.best_trial
    assert abs(values["bias"] - 3.0) < 0.3 and ev.objective < result.trials[0][2].objective


def test_a_study_resumes_from_its_storage_as_if_never_stopped(biased, tmp_path):
    entry, files = biased
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    first = tune.tune(entry, files, budget=3, sampler="tpe", seed=4, storage=storage)
    resumed = tune.tune(entry, files, budget=5, sampler="tpe", seed=4, storage=storage)
    straight = tune.tune(entry, files, budget=5, sampler="tpe", seed=4)
    assert len(first.trials) == 3 and len(resumed.trials) == 5
    assert [(n, v, e.objective) for n, v, e in resumed.trials] == \
        [(n, v, e.objective) for n, v, e in straight.trials]


def test_the_cli_writes_a_gains_file_that_bench_runs(biased, tmp_path, capsys):
    _, files = biased
    out = tmp_path / "tuned"
    assert cli.main(["tune", "biasplug:make", "--budget", "6", "--sampler", "grid",
                     "--tuning-set", str(files[0].parent), "--out", str(out), "--quiet"]) == 0
    assert "biasplug:make: best trial" in capsys.readouterr().out
    (tuned,) = bench.tuned_entries(out)
    assert (tuned.plugin, tuned.table, tuned.group) == ("biasplug:make", {"bias": 3.0},
                                                        "tuned, budget 6")
    report = (out / "tuning.md").read_text()
    assert "| bias | [1, 5] (linear) | 1 | 3 | 1.00 |" in report
    assert (out / "tuning" / "biasplug_make.csv").read_text().count("\n") == 7
    plan = bench.plan(files, [tuned], episodes=1)
    result = bench.run_bench(plan, out=tmp_path / "b")
    assert result.rows[0]["status"] == "completed"
    assert result.rows[0]["rms_z1_after_settle"] == 0.0


def test_bad_tune_input_is_one_line_and_exit_2(tmp_path, capsys, biased):
    (tmp_path / "nospace.py").write_text(PLUGIN.replace(
        ', metadata={"search": Search(1.0, 5.0, log=False)}', ""))
    cases = [(["paper", "--budget", "0"], "--budget: expected a whole number >= 1"),
             (["nope", "--budget", "3"], "unknown controller 'nope'"),
             (["nospace:make", "--budget", "3"], "its gains declare no search space"),
             (["paper", "--budget", "3", "--tuning-set", str(tmp_path / "x")], "not a folder"),
             ([",", "--budget", "3"], "ENTRIES: expected entry names"),
             (["pd_gravity", "--budget", "3", "--seed", "-1"],
              "--seed: expected a whole number >= 0"),
             (["pd_gravity", "--budget", "2", "--storage", "nourl"],
              "--storage nourl: ArgumentError: Could not parse SQLAlchemy URL")]
    for args, message in cases:
        assert cli.main(["tune", *args, "--out", str(tmp_path / "o"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err


@pytest.mark.parametrize("entry", [e for e in DEFAULT_ENTRIES if e.name in (
    "paper", "pd_gravity", "singular_perturbation", "feedback_linearization",
    "feedback_linearization_ndo", "dsc_model")], ids=lambda e: e.name)
def test_every_shipped_law_declares_a_space_holding_its_published_gains(entry):
    space = tune.space_of(entry)
    values = tune.published(entry, space)
    assert set(values) == set(space)
    for key, s in space.items():
        assert s.contains(values[key]), (key, values[key], s)
    if entry.name == "paper":  # Section 4 sets k, r, l, ω and λ; H is not given
        assert set(space) == {"H", "lambda", "k_scale", "omega_scale", "r_scale", "l_scale"}
    if entry.name in ("feedback_linearization_ndo", "dsc_model"):
        assert "observer.gain" in space  # the exact NDO's gain is tuned with the law
    if entry.name == "feedback_linearization":
        assert "observer.gain" not in space  # d̂ = 0: no observer to tune


def test_scaled_tables_equal_the_tables_scaled():
    """k_scale = 1 leaves the printed table's bits alone; another scale multiplies it."""
    from fjmj.controllers.paper import SECTION4_K, PaperGains

    assert (PaperGains(n=2).k == SECTION4_K).all()
    assert (PaperGains(n=2, k_scale=2.0).k == 2.0 * SECTION4_K).all()
    assert dataclasses.replace(PaperGains(n=2), H=3.0).H == 3.0
    assert json.dumps(tune.with_values({"kind": "x", "observer": {"kind": "exact"}},
                                       {"observer.gain": 7.0, "H": 2.0}), sort_keys=True) == \
        '{"H": 2.0, "kind": "x", "observer": {"gain": 7.0, "kind": "exact"}}'


def test_search_grids_do_not_overflow_on_large_finite_bounds():
    """low·high and high - low overflow for bounds near the float64 limit (issue 22, item 14:
    a midpoint overflowed); the grid is then computed another way, finite and in range."""
    import math

    from fjmj.search import Search

    for s in (Search(-1e308, 1e308, log=False), Search(1e-300, 1e308), Search(1e300, 1e308)):
        for points in (1, 2, 5):
            values = s.grid(points)
            assert len(values) == points and all(math.isfinite(v) and s.contains(v)
                                                 for v in values), (s, values)
    assert Search(-1e308, 1e308, log=False).grid(1) == [0.0]
    assert Search(-1e308, 1e308, log=False).grid(3) == [-1e308, 0.0, 1e308]
    assert Search(1e300, 1e308).grid(1) == [pytest.approx(1e304, rel=1e-12)]
    assert Search(1.0, 4.0, log=False).grid(4) == [1.0, 2.0, 3.0, 4.0]
