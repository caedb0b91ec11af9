"""The benchmark: suite scenarios × entries × episodes -> the leaderboard and its tables.

Each suite scenario declares how its episodes vary (its ``[episodes]`` table: a count and
distributions over ``--set`` keys; `fjmj.scenario.EpisodesConfig`). Episode i of a scenario
gets the same draws and the same run.seed for every entry (common random numbers), so every
comparison between two entries is paired. The episodes are planned as a sweep of the
scenario (`fjmj.sweep.spec.plan`, with ``--runs`` = the episode count and a seed of the
scenario's own: a word of ``SeedSequence([seed, crc32(name)])``, so a scenario's draws do not
depend on which other scenarios the suite holds) and run through sweep's executors and journal
(`fjmj.sweep.journal.run_journaled`): one pool for bench and sweep, ``--jobs`` processes or Ray,
an interrupted bench resumes with ``--resume``. Rows depend only on their run, so executors
and job counts give the same rows.

``--episodes 1`` runs each scenario once as written (no draws, its own run.seed): the quick
single-run table.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

from fjmj import data, deps
from fjmj.entries import DEFAULT_ENTRIES, Entry, EntryError, entries, slug, tuned_entries
from fjmj.errors import UserError
from fjmj.summary import strict, write_json, write_text

__all__ = ["DEFAULT_ENTRIES", "BenchError", "BenchResult", "Entry", "EntryError", "Plan",
           "compare_with", "entries", "plan", "run_bench", "suite_files", "suite_label",
           "tuned_entries", "write_outputs"]

#: Bumped when the meaning of a fingerprinted input changes.
FORMAT = 1


class BenchError(UserError, ValueError):
    """A bad suite or bench argument: one line."""


def suite_files(suite: str | Path | None) -> list[Path]:
    """The scenario files of a suite folder (None: the shipped suite), sorted by name."""
    folder = data.SUITE if suite is None else Path(suite)
    if not folder.is_dir():
        raise BenchError(f"--suite {folder}: not a folder")
    files = sorted(folder.glob("*.toml"))
    if not files:
        raise BenchError(f"--suite {folder}: no scenario files (*.toml) in it")
    return files


def suite_label(suite: str | Path | None) -> str:
    """How the leaderboard names a suite: ``scenarios/suite`` for the shipped one (its name in
    a checkout), else the folder as given (relative to here when below it)."""
    if suite is None or Path(suite).resolve() == data.SUITE.resolve():
        return "scenarios/suite"
    rel = os.path.relpath(suite)
    return str(suite) if rel.startswith("..") else rel


# --- planning --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Plan:
    """Every run of a bench, and what decides its rows.

    Attributes:
        jobs: the runs, indexed 0… in (scenario, episode, entry) order.
        scenarios: scenario name -> (file, the loaded scenario without a controller).
        entries: the entries, in their order.
        episodes: episodes per scenario (name -> count).
        nominal: True for ``--episodes 1``: each scenario as written, no draws.
        seed: the bench's root seed.
        fingerprint: a hash of the scenario texts, the entries, the episodes and the seed.
    """

    jobs: list
    scenarios: dict
    entries: list[Entry]
    episodes: dict[str, int]
    nominal: bool
    seed: int
    fingerprint: str


def scenario_seed(seed: int, name: str) -> int:
    """The sweep seed of a scenario's episodes: a word of ``SeedSequence([seed, crc32(name)])``
    (independent of the other scenarios of the suite)."""
    import numpy as np

    return int(np.random.SeedSequence([seed, zlib.crc32(name.encode())]).generate_state(1)[0])


def run_folder(root: Path, scenario: str, entry: str, episode: int) -> Path:
    """Where one run's summary.json goes: ROOT/runs/SCENARIO/ENTRY/episode-NNN."""
    return root / "runs" / scenario / slug(entry) / f"episode-{episode:03d}"


def plan(files: list[Path], chosen: list[Entry], *, episodes: int | None = None,
         seed: int = 0, out: Path | None = None, record: bool = False) -> Plan:
    """The runs of a bench of `files` × `chosen` × episodes.

    Args:
        files: the suite's scenario files.
        chosen: the entries.
        episodes: episodes per scenario (None: each file's ``[episodes] count``); 1 runs each
            scenario once as written.
        seed: the root seed of the draws.
        out: the bench folder (the runs' folders go under OUT/runs), or None for none.
        record: write each run's MCAP and .rrd.

    Raises:
        ScenarioError: a file, or an entry's table on it, that the loader rejects (the centre
            of every distribution is loaded too, before anything runs).
    """
    from fjmj.scenario import MAX_EPISODES, load_scenario, loads
    from fjmj.sweep.spec import MAX_RUNS, RunJob, SweepSpec, parse_sample
    from fjmj.sweep.spec import plan as plan_sweep

    if episodes is not None and not 1 <= episodes <= MAX_EPISODES:
        raise BenchError(f"--episodes: expected a whole number in 1..{MAX_EPISODES}, got "
                         f"{episodes}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise BenchError(f"--seed: expected a whole number >= 0, got {seed}")
    nominal = episodes == 1
    jobs: list[RunJob] = []
    scenarios, counts, texts = {}, {}, []
    planned = 0
    for path in files:
        text = path.read_text(encoding="utf-8")
        scen = load_scenario(path)
        planned += (episodes or scen.episodes.count) * len(chosen)
        if planned > MAX_RUNS:
            raise BenchError(f"--episodes: a bench runs at most {MAX_RUNS} runs; this one "
                             f"would run more (scenarios × entries × episodes)")
        for e in chosen:  # every entry must load on every scenario before anything runs
            loads(text, file=str(path), controller=e.table, plugin=e.plugin)
        name = scen.name
        scenarios[name] = (path, scen)
        texts.append(text)
        count = episodes or scen.episodes.count
        counts[name] = count
        if nominal:
            runs = [RunJob(index=0, variant=0, controller=e.name, table=e.table,
                           plugin=e.plugin, file=str(path), text=text, overrides=())
                    for e in chosen]
        else:
            spec = SweepSpec(scenario=str(path), runs=count, seed=scenario_seed(seed, name),
                             samples=tuple(parse_sample(f"{k}={v}")
                                           for k, v in scen.episodes.samples))
            runs = plan_sweep(spec, text, chosen)
            _check_centres(spec, text, runs[:len(chosen)])
        for job in runs:
            folder = None if out is None else \
                str(run_folder(out, name, job.controller, job.variant))
            jobs.append(replace(job, index=len(jobs), scenario=name, out=folder,
                                record=record, trace=job.variant == 0))
    blob = json.dumps({"format": FORMAT, "scenarios": texts, "seed": seed, "nominal": nominal,
                       "episodes": counts,
                       "entries": [[e.name, e.table, e.plugin] for e in chosen]},
                      sort_keys=True, ensure_ascii=True).encode()
    return Plan(jobs=jobs, scenarios=scenarios, entries=list(chosen), episodes=counts,
                nominal=nominal, seed=seed,
                fingerprint=hashlib.sha256(blob).hexdigest()[:16])


def _check_centres(spec, text: str, first: list) -> None:
    """Load the scenario with every sampled key at its distribution's centre, once per entry:
    a bad key path in ``[episodes]`` is the loader's one-line error before anything runs."""
    from fjmj.sweep import validate

    validate(spec, first, len(first))


# --- running ---------------------------------------------------------------------------------

@dataclass
class BenchResult:
    """What a bench did.

    Attributes:
        plan: its `Plan`.
        rows: one per run (the journal's and this call's), by run index.
        interrupted: True when Ctrl-C or SIGTERM stopped it (no leaderboard is written then).
        steps: control steps this call simulated.
        signum: the signal that stopped it, or None.
    """

    plan: Plan
    rows: list[dict]
    interrupted: bool
    steps: int
    signum: int | None = None


def check_executor(jobs: int, executor: str, address: str | None) -> None:
    """Refuse a bad --jobs, executor or Ray address before anything runs.

    Raises:
        UserError: one line saying what is wrong.
    """
    from fjmj.sweep.executors import preflight

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise BenchError(f"--jobs: expected a whole number >= 1, got {jobs}")
    preflight(executor, address)


def run_bench(bench: Plan, *, out: Path, jobs: int = 1, executor: str = "local",
              address: str | None = None, resume: bool = False, quiet: bool = True,
              on_row=None) -> BenchResult:
    """Run a plan through sweep's executors and journal (OUT/results.jsonl). ``fjmj bench``
    claims the folder first (`fjmj.outdir.claim` with `fjmj.outdir.BENCH`: locked, an earlier
    bench's outputs removed unless it resumes, a foreign file refused).

    Raises:
        UserError: a bad executor or --jobs, or (with `resume`) another bench's journal.
    """
    from fjmj.sweep.journal import run_journaled

    check_executor(jobs, executor, address)
    out.mkdir(parents=True, exist_ok=True)
    ran = run_journaled(bench.jobs, out=out, fp=bench.fingerprint, resume=resume,
                        executor=executor, workers=jobs, address=address, quiet=quiet,
                        what="bench", on_row=on_row)
    return BenchResult(plan=bench, rows=ran.rows, interrupted=ran.interrupted, steps=ran.steps,
                       signum=ran.signum)


# --- the tables ------------------------------------------------------------------------------

#: Columns that differ between regenerations of the same results (machine load), and the run
#: index (its place in the plan, not what ran).
VOLATILE = frozenset({"wall_time", "real_time_factor", "run"})


def row_differences(new: dict, old: dict) -> tuple[float, str]:
    """(largest relative difference, its column) between two rows of the same run over
    every column but the versions and VOLATILE; inf where a status, a message or a missing
    value differs, (0.0, "") where none does."""
    worst, where = 0.0, ""
    for key, value in new.items():
        if key in VOLATILE or key.endswith("_version"):
            continue
        other = old.get(key)
        if isinstance(value, int | float) and isinstance(other, int | float) \
                and not isinstance(value, bool):
            scale = max(abs(value), abs(other))
            diff = 0.0 if value == other else abs(value - other) / scale
        else:
            diff = 0.0 if value == other else math.inf
        if diff > worst:
            worst, where = diff, key
    return worst, where


def _cell_key(row: dict) -> tuple:
    return row.get("scenario"), row.get("controller"), row.get("episode", 0)


def compare_with(path: Path, rows: list[dict]) -> list[str]:
    """Warnings on how `rows` compare with the earlier results.json at `path`: another MuJoCo
    made them, and how many of the shared runs (scenario × entry × episode) differ, by how
    much."""
    notes = [deps.other_mujoco(path, str(path))]
    try:
        old = {_cell_key(r): r for r in json.loads(path.read_text())}
    except (OSError, ValueError, TypeError, AttributeError):
        return [n for n in notes if n] + [f"{path}: not a results.json; not compared"]
    differ, worst, at = 0, 0.0, ""
    shared = [r for r in rows if _cell_key(r) in old]
    for row in shared:
        diff, column = row_differences(row, old[_cell_key(row)])
        if diff > 0:
            differ += 1
            if diff > worst:
                episode = f" episode {row['episode']}" if "episode" in row else ""
                worst, at = diff, (f"{column} of {row['scenario']} × {row['controller']}"
                                   f"{episode}")
    if differ:
        notes.append(f"{differ} of {len(shared)} rows differ from {path}, by up to "
                     f"{worst:.2g} relative ({at})")
    return [n for n in notes if n]


def write_outputs(result: BenchResult, out: Path, *, suite: str, command: str,
                  plot_dir: str = "leaderboard") -> dict[str, Path]:
    """results.csv, results.parquet, results.json (one row per run), leaderboard.md,
    leaderboard.html and the figures in `out`."""
    from fjmj import leaderboard
    from fjmj.leaderboard_html import write_html
    from fjmj.sweep import stats

    out = Path(out)
    rows = result.rows
    paths = {"csv": write_text(out / "results.csv", stats.csv_text(rows)),
             "parquet": stats.write_parquet(rows, out / "results.parquet"),
             "json": write_json(out / "results.json", [strict(r) for r in rows])}
    board = leaderboard.build(result.plan, rows, out=out, suite=suite, command=command,
                              plot_dir=plot_dir)
    paths["leaderboard"] = write_text(out / "leaderboard.md", leaderboard.markdown(board))
    paths["html"] = write_html(board, out / "leaderboard.html")
    return paths
