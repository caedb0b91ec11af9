"""fjmj bench: episodes with common random numbers, rows independent of --jobs, resume, the
leaderboard's tables and ranks, the single-run table, bad input."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fjmj import bench, cli, metrics
from fjmj.entries import Entry
from fjmj.runner import Status

from .conftest import default_sigint, session_processes

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT / "scenarios" / "suite"
VOLATILE = ("wall_time", "real_time_factor")
DRAWN = ("robot.stiffness[0]", "robot.stiffness[1]", "reference.amplitude")


def _short(name: str, episodes: int | None = None) -> str:
    """A suite scenario cut to 1.5 s (settle 0.5 s, the step at 0.6-1.0 s)."""
    text = (SUITE / f"{name}.toml").read_text()
    text = text.replace("duration = 20.0", "duration = 1.5").replace("settle = 5.0",
                                                                      "settle = 0.5")
    text = text.replace('"uniform(6.0, 10.0)"', '"uniform(0.6, 1.0)"')
    if episodes is not None:
        text = text.replace("count = 10", f"count = {episodes}")
    return text


@pytest.fixture(scope="module")
def mini_suite(tmp_path_factory):
    """Two suite scenarios cut to 1.5 s with 3 episodes each, as their own suite folder."""
    folder = tmp_path_factory.mktemp("suite")
    for name in ("paper_down", "step_disturbance"):
        (folder / f"{name}.toml").write_text(_short(name, 3))
    return folder


def _stable(rows):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


def _strip_wall(text: str) -> str:
    """The leaderboard without its wall-time column (the last cell of each scenario row)."""
    return re.sub(r"\| [0-9.]+ s \|$", "|", text, flags=re.MULTILINE)


def _bench(suite, names, out, *, jobs=1, episodes=None, resume=False, on_row=None):
    chosen = bench.entries(names)
    plan = bench.plan(bench.suite_files(suite), chosen, episodes=episodes, out=out)
    return bench.run_bench(plan, out=out, jobs=jobs, resume=resume, on_row=on_row)


def test_episodes_share_their_draws_across_entries_and_rows_do_not_depend_on_jobs(
        mini_suite, tmp_path):
    one = _bench(mini_suite, ["paper", "pd_gravity"], tmp_path / "a")
    two = _bench(mini_suite, ["paper", "pd_gravity"], tmp_path / "b", jobs=2)
    assert not one.interrupted and len(one.rows) == 2 * 3 * 2
    assert _stable(one.rows) == _stable(two.rows)  # bit for bit: floats compared with ==
    rows = [r for r in one.rows if r["scenario"] == "paper_down"]
    assert [(r["episode"], r["controller"]) for r in rows] == [
        (e, c) for e in range(3) for c in ("paper", "pd_gravity")]
    by_episode = {}
    for r in rows:  # common random numbers: the same draws and seed for every entry
        by_episode.setdefault(r["episode"], set()).add(
            tuple(r[k] for k in (*DRAWN, "run.seed")))
    assert all(len(v) == 1 for v in by_episode.values())
    draws = [next(iter(v)) for v in by_episode.values()]
    assert len(set(draws)) == 3  # and every episode its own
    for stiffness in (d[0] for d in draws):  # scale(0.9, 1.1) of K = 100 N·m/rad
        assert 90.0 <= stiffness <= 110.0
    a = bench.write_outputs(one, tmp_path / "a", suite="mini", command="test")
    b = bench.write_outputs(two, tmp_path / "b", suite="mini", command="test")
    text_a, text_b = a["leaderboard"].read_text(), b["leaderboard"].read_text()
    assert _strip_wall(text_a) == _strip_wall(text_b)
    html_a = re.sub(r"\d+\.\d+ s<", "", a["html"].read_text())
    html_b = re.sub(r"\d+\.\d+ s<", "", b["html"].read_text())
    assert re.sub(r'data-sort="[^"]*"', "", html_a) == re.sub(r'data-sort="[^"]*"', "", html_b)
    assert metrics.SCORE_RULE in text_a and "## Overall" in text_a
    for name in ("heatmap.png", "profile.png", "paper_down.png", "step_disturbance.png"):
        assert (tmp_path / "a" / "leaderboard" / name).stat().st_size > 5000
    with open(a["csv"]) as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 12 and {"scenario", "episode", "controller", "run.seed", *DRAWN,
                                 "rms_z1_after_settle", "mujoco_version"} <= set(table[0])
    assert json.loads(a["json"].read_text())[0]["status"] == Status.COMPLETED
    assert (tmp_path / "a" / "runs" / "paper_down" / "paper" / "episode-000" /
            "summary.json").exists()
    assert (tmp_path / "a" / "runs" / "paper_down" / "paper" / "episode-000" /
            "trace.npz").exists()


def test_an_interrupted_bench_ranks_nothing_and_resumes_to_the_same_rows(mini_suite,
                                                                        tmp_path):
    whole = _bench(mini_suite, ["paper"], tmp_path / "whole")
    seen = []

    def stop_after_two(row):
        seen.append(row)
        if len(seen) == 2:
            raise KeyboardInterrupt

    cut = _bench(mini_suite, ["paper"], tmp_path / "cut", on_row=stop_after_two)
    assert cut.interrupted and len(cut.rows) == 2
    with pytest.raises(ValueError, match="an incomplete bench is not ranked"):
        bench.write_outputs(cut, tmp_path / "cut", suite="mini", command="test")
    resumed = _bench(mini_suite, ["paper"], tmp_path / "cut", resume=True)
    assert not resumed.interrupted
    assert _stable(resumed.rows) == _stable(whole.rows)
    other = _bench(mini_suite, ["pd_gravity"], tmp_path / "other")
    assert other.rows
    with pytest.raises(bench.UserError, match="belongs to another bench"):
        _bench(mini_suite, ["paper"], tmp_path / "other", resume=True)


def test_one_episode_runs_each_scenario_as_written(mini_suite, tmp_path):
    result = _bench(mini_suite, ["paper", "paper_no_ndo", "pd_gravity"], tmp_path / "o",
                    episodes=1)
    assert {r["run.seed"] for r in result.rows} == {0}  # the file's seed, no draws
    assert not any(k in result.rows[0] for k in DRAWN)
    board_md = bench.write_outputs(result, tmp_path / "o", suite="mini",
                                   command="test")["leaderboard"].read_text()
    assert "(no test: one run cannot say whether two entries differ)" in board_md
    assert "2 scenarios × 3 entries × 1 episode = 6 runs" in board_md


def test_identical_entries_tie_and_a_clearly_better_one_ranks_first(tmp_path):
    """paper and an identical copy of it tie (equal bits in every episode); dsc_model, whose
    RMS |z1| on the paper's scenario is an order of magnitude smaller in every one of 10
    episodes, ranks first alone (exact Wilcoxon p = 2/1024 for 10/10, Holm over 2
    neighbour pairs: 0.0039 < 0.05)."""
    folder = tmp_path / "suite"
    folder.mkdir()
    (folder / "paper_down.toml").write_text(_short("paper_down", 10))
    chosen = [*bench.entries(["paper", "dsc_model"]),
              Entry("paper_copy", {"kind": "paper"}, summary="the same table again")]
    plan = bench.plan(bench.suite_files(folder), chosen, out=tmp_path / "out")
    result = bench.run_bench(plan, out=tmp_path / "out", jobs=2)
    from fjmj import leaderboard

    board = leaderboard.build(plan, result.rows, out=tmp_path / "out", suite="t",
                              command="test")
    cells = {c.entry: c for c in board.scenarios[0].cells}
    assert (cells["dsc_model"].rank, cells["dsc_model"].tied) == (1, False)
    assert (cells["paper"].rank, cells["paper"].tied) == (2, True)
    assert (cells["paper_copy"].rank, cells["paper_copy"].tied) == (2, True)
    assert cells["dsc_model"].p_next == pytest.approx(2 * 2 / 1024, rel=1e-12)
    assert cells["dsc_model"].completion.estimate == 1.0
    assert board.overall[0].entry == "dsc_model"
    assert board.overall[0].best_alone == 1 and board.overall[1].best_tied == 0


def test_scores_order_status_then_stop_time_then_error():
    outcomes = [(Status.DIVERGED, 9.0, None), (Status.COMPLETED, 20.0, 0.3),
                (Status.CONSTRAINT_VIOLATED, 3.0, None), (Status.COMPLETED, 20.0, 0.01),
                (Status.CONSTRAINT_VIOLATED, 12.0, 0.5), (Status.COMPLETED, 20.0, None),
                ("error", 0.0, None)]
    s = metrics.scores(outcomes, duration=20.0, bound=5.0)
    assert sorted(range(len(s)), key=s.__getitem__) == [3, 1, 5, 4, 2, 0, 6]
    assert s[3] == 0.01 and s[5] == 5.0  # a completion scores its RMS; a missing one M/2
    # M = 2 × 5 rad: violated at 12 s of 20 s scores 10·(2 + 0.4)
    assert s[4] == pytest.approx(24.0, rel=1e-15)


def test_bad_bench_input_is_one_line_and_exit_2(tmp_path, capsys, mini_suite):
    assert cli.main(["bench", "--suite", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no scenario files (*.toml)" in err
    cases = [
        (["--controllers", "paper,nope"], "unknown controller 'nope'"),
        (["--suite", str(tmp_path / "missing")], "not a folder"),
        (["--suite", str(mini_suite), "--episodes", "0"], "--episodes: expected a whole number"),
        (["--suite", str(mini_suite), "--jobs", "0"], "--jobs: expected a whole number >= 1"),
        (["--suite", str(mini_suite), "--seed", "-1"], "--seed: expected a whole number >= 0"),
        (["--gains", str(tmp_path / "none")], "--gains"),
    ]
    for args, message in cases:
        assert cli.main(["bench", *args, "--quiet", "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x.toml").write_text(_short("paper_down", 2).replace(
        '"reference.amplitude"', '"reference.amplitud"'))
    assert cli.main(["bench", "--suite", str(bad), "--quiet", "--out",
                     str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "reference.amplitud" in err


def test_jobs_are_capped_at_the_cores_unless_oversubscribed(tmp_path, capsys, mini_suite):
    from fjmj.sweep.executors import available_cores, capped_jobs

    cores = available_cores()
    assert capped_jobs(cores) == (cores, "")
    assert capped_jobs(cores + 998) == (cores, f"--jobs {cores + 998}: capped at the {cores} "
                                               "cores available (--oversubscribe starts them "
                                               "all)")
    assert capped_jobs(cores + 998, oversubscribe=True) == (cores + 998, "")
    assert capped_jobs(cores + 998, executor="ray", address="10.0.0.1:6379") == \
        (cores + 998, "")  # a cluster brings its own CPUs
    assert cli.main(["bench", "--suite", str(mini_suite), "--controllers", "paper",
                     "--episodes", "1", "--jobs", "1000", "--quiet",
                     "--out", str(tmp_path / "o")]) == 0
    assert f"fjmj bench: warning: --jobs 1000: capped at the {cores} cores" in \
        capsys.readouterr().err
    assert cli.main(["bench", "--episodes", "100000", "--quiet", "--out",
                     str(tmp_path / "o2")]) == 2
    assert capsys.readouterr().err == ("fjmj bench: error: --episodes: expected a whole number "
                                       "in 1..10000, got 100000\n")


def test_gains_files_become_tuned_entries(tmp_path):
    (tmp_path / "pd_gravity.toml").write_text(
        '[tuning]\nentry = "pd_gravity"\nbudget = 60\n\n[controller]\nkind = "pd_gravity"\n'
        "kp_ratio = 0.5\n")
    (entry,) = bench.tuned_entries(tmp_path)
    assert (entry.name, entry.group, entry.table) == (
        "pd_gravity_tuned", "tuned, budget 60", {"kind": "pd_gravity", "kp_ratio": 0.5})
    assert [e.name for e in bench.entries(None, tuned=[entry])][-1] == "pd_gravity_tuned"


def test_an_episodes_table_with_a_key_inside_another_is_refused():
    from fjmj.scenario import ScenarioError, loads

    text = _short("paper_down").split("[episodes]")[0] + (
        '[episodes]\nsample = { "robot.stiffness" = "scale(0.9, 1.1)", '
        '"robot.stiffness.0" = "scale(0.9, 1.1)" }\n')
    with pytest.raises(ScenarioError) as err:
        loads(text, file="x.toml")
    assert str(err.value) == ("x.toml: episodes.sample.robot.stiffness.0: expected a key "
                              "outside robot.stiffness, which varies too (one would hide the "
                              "other)")


@pytest.mark.parametrize("verb", ["bench", "sweep"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_bench_and_sweep_at_once_ranking_nothing(tmp_path, verb, sig):
    """SIGINT or SIGTERM while runs are in flight: exit 128 + the signal within 2 s, no worker
    left after 5 s, every journal row a whole finished run, and no table ranks a cut run."""
    out = tmp_path / "out"
    scenario = SUITE / "paper_down.toml"
    args = (["bench", "--controllers", "paper,pd_gravity", "--episodes", "5"] if verb == "bench"
            else ["sweep", str(scenario), "--sample", "robot.stiffness=scale(0.9,1.1)",
                  "--runs", "40", "--controllers", "paper,pd_gravity"])
    proc = subprocess.Popen([sys.executable, "-m", "fjmj.cli", *args, "--jobs", "2", "--quiet",
                             "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=default_sigint,
                            env={**os.environ, "MUJOCO_GL": "disable"})
    journal = out / "results.jsonl"
    deadline = time.monotonic() + 120
    while not (journal.exists() and journal.read_text().count("\n") >= 3):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    sent = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - sent < 2.0
    assert proc.returncode == 128 + sig, err
    rows = [json.loads(line) for line in journal.read_text().splitlines()]
    assert 3 <= len(rows) < 200  # finished runs only: none cut short, none "interrupted"
    assert {r["status"] for r in rows} <= {"completed", "constraint_violated", "diverged"}
    assert "--resume" in err.strip().splitlines()[-1]
    if verb == "bench":
        assert not (out / "leaderboard.md").exists() and not (out / "results.csv").exists()
    else:  # a sweep's tables say they are partial
        assert "**Partial**" in (out / "sweep.md").read_text()
    deadline = time.monotonic() + 5
    while session_processes(proc.pid):
        assert time.monotonic() < deadline, "a worker outlived its bench or sweep"
        time.sleep(0.1)


@pytest.mark.parametrize("verb", ["bench", "sweep"])
def test_workers_die_with_a_killed_bench_or_sweep(tmp_path, verb):
    """SIGKILL, which no handler sees: the kernel ends the pool's workers (PR_SET_PDEATHSIG)
    and multiprocessing's resource tracker follows; nothing of the session lives 5 s on."""
    out = tmp_path / "out"
    args = (["bench", "--controllers", "paper,pd_gravity", "--episodes", "5"] if verb == "bench"
            else ["sweep", str(SUITE / "paper_down.toml"), "--sample",
                  "robot.stiffness=scale(0.9,1.1)", "--runs", "40"])
    proc = subprocess.Popen([sys.executable, "-m", "fjmj.cli", *args, "--jobs", "2", "--quiet",
                             "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=default_sigint,
                            env={**os.environ, "MUJOCO_GL": "disable"})
    journal = out / "results.jsonl"
    deadline = time.monotonic() + 120
    while not (journal.exists() and journal.read_text().count("\n") >= 2):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    assert len(session_processes(proc.pid)) >= 3  # fjmj, two workers (and the tracker)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 5
    while session_processes(proc.pid):
        assert time.monotonic() < deadline, f"left running: {session_processes(proc.pid)}"
        time.sleep(0.1)
