"""The committed leaderboard is what the committed code produces: a sample of its cells,
regenerated here, matches docs/leaderboard/results.json.

Tolerance: 1e-9 relative on every number (statuses and messages exactly). A regeneration on
another machine differs by up to about 5e-11 relative (numba compiles for the host CPU), and
MuJoCo 4.0.1 against 4.2.0 by 3e-12 in x; any change to a law, a scenario or a metric moves
these numbers by many orders more.
"""

import json
from pathlib import Path

import pytest

from fjmj import bench, data, deps

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "leaderboard" / "results.json"
TOLERANCE = 1e-9

#: (scenario, entry): completed runs of five laws on five families (ideal and noisy sensors,
#: model error, a tip force, three links).
CELLS = [("paper_down", "paper"), ("paper_down", "feedback_linearization_ndo"),
         ("arm3", "dsc_model"), ("sensor_noise", "singular_perturbation"),
         ("model_error", "pd_gravity"), ("tip_push", "feedback_linearization")]


@pytest.fixture(scope="module")
def committed() -> dict:
    rows = json.loads(RESULTS.read_text())
    return {(r["scenario"], r["controller"]): r for r in rows}


def test_the_committed_tables_were_made_with_the_locked_mujoco(committed):
    made = {r["mujoco_version"] for r in committed.values()}
    assert made == {deps.installed("mujoco")}, \
        f"docs/leaderboard was made with MuJoCo {made}: regenerate it (make leaderboard)"


@pytest.mark.parametrize(("scenario", "entry"), CELLS)
def test_a_committed_cell_regenerates(committed, scenario, entry):
    chosen = {e.name: e for e in bench.DEFAULT_ENTRIES}[entry]
    row = bench.run_job(bench.Job(str(data.SUITE / f"{scenario}.toml"), chosen, None))
    new = bench.flat_rows([row])[0]
    old = committed[(scenario, entry)]
    assert new["status"] == old["status"] == "completed"
    assert set(new) == set(old)
    diff, column = bench.row_differences(new, old)
    assert diff <= TOLERANCE, f"{column}: {new[column]!r} now, {old[column]!r} committed"
