"""The committed leaderboard is what the committed code produces: a sample of its runs,
regenerated here, matches docs/leaderboard/results.json.

Tolerance: 1e-9 relative on every number (statuses and messages exactly). A regeneration on
another machine of the same versions differs by up to about 5e-11 relative (docs/leaderboard.md,
"Reproducibility"), and MuJoCo 4.0.1 against 4.2.0 by 3e-12 in x; any change to a law, a
scenario, the episodes' draws or a metric moves these numbers by many orders more.
"""

import json
from dataclasses import replace
from pathlib import Path

import pytest

from fjmj import bench, data, deps
from fjmj.sweep.executors import run_one

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "leaderboard" / "results.json"
TOLERANCE = 1e-9

#: (scenario, entry, episode): five laws as published and one tuned, on six families (ideal
#: and noisy sensors, model error, a tip force, three links, a step), early and late episodes.
CELLS = [("paper_down", "paper", 0), ("paper_down", "feedback_linearization_ndo", 7),
         ("arm3", "dsc_model", 3), ("sensor_noise", "singular_perturbation", 9),
         ("model_error", "pd_gravity", 5), ("tip_push", "feedback_linearization", 2),
         ("step_disturbance", "dsc_model_tuned", 4)]


@pytest.fixture(scope="module")
def committed() -> dict:
    rows = json.loads(RESULTS.read_text())
    return {(r["scenario"], r["controller"], r["episode"]): r for r in rows}


def test_the_committed_tables_were_made_with_the_locked_versions(committed):
    made = {(r["mujoco_version"], r["numba_version"]) for r in committed.values()}
    assert made == {(deps.installed("mujoco"), deps.installed("numba"))}, \
        f"docs/leaderboard was made with {made}: regenerate it (make leaderboard)"


@pytest.mark.parametrize(("scenario", "entry", "episode"), CELLS)
def test_a_committed_run_regenerates(committed, scenario, entry, episode):
    chosen = bench.entries([entry], tuned=bench.tuned_entries(data.TUNED))
    plan = bench.plan([data.SUITE / f"{scenario}.toml"], chosen)
    (job,) = [j for j in plan.jobs if j.variant == episode]
    old = committed[(scenario, entry, episode)]
    new = run_one(replace(job, index=old["run"]), hooks=False)
    assert set(new) == set(old)
    assert new["status"] == old["status"]
    diff, column = bench.row_differences(new, old)
    assert diff <= TOLERANCE, f"{column}: {new[column]!r} now, {old[column]!r} committed"
