"""The benchmark: a suite of scenarios × controllers -> results table, leaderboard.md and plots.

Every run goes through the same `Scenario.simulate` that `fjmj run` uses; a suite scenario holds
no controller, each entry here supplies one as a ``[controller]`` table (or a plug-in path).
Runs are independent, so ``jobs`` processes give the same rows as one (only wall times differ);
rows are ordered by scenario, then by controller, whatever order they finish in.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fjmj import data, deps, metrics
from fjmj.errors import UserError
from fjmj.summary import strict, write_json, write_text

#: Samples kept per run for the comparison plots (every k-th control step).
PLOT_STRIDE = 10


@dataclass(frozen=True)
class Entry:
    """One controller of the leaderboard.

    Attributes:
        name: its column in the leaderboard.
        table: the ``[controller]`` table put on every scenario (None for a plug-in).
        plugin: ``package.module:factory`` of a controller outside fjmj, or None.
        summary: what it is, one line.
    """

    name: str
    table: dict | None = None
    plugin: str | None = None
    summary: str = ""


#: The shipped controllers with their default gains, and the paper law's ablations.
DEFAULT_ENTRIES = (
    Entry("paper", {"kind": "paper"}, summary="the paper's law as printed, its NDO eq. (5)"),
    Entry("paper_exact_ndo", {"kind": "paper", "observer": {"kind": "exact"}},
          summary="the paper's law with the momentum-consistent NDO (gain 1)"),
    Entry("paper_no_ndo", {"kind": "paper", "observer": {"kind": "none"}},
          summary="the paper's law with d̂ = 0"),
    Entry("pd_gravity", {"kind": "pd_gravity"},
          summary="motor-side PD + gravity at the set point (Tomei 1991)"),
    Entry("singular_perturbation", {"kind": "singular_perturbation"},
          summary="composite control: rigid computed torque + fast damping (Spong 1987)"),
    Entry("feedback_linearization", {"kind": "feedback_linearization"},
          summary="exact linearisation (Spong 1987), d̂ = 0"),
    Entry("feedback_linearization_ndo",
          {"kind": "feedback_linearization", "observer": {"kind": "exact", "gain": 50.0}},
          summary="exact linearisation (Spong 1987) with the exact NDO, c = 50 1/s"),
    Entry("dsc_model", {"kind": "dsc_model"},
          summary="the paper's SDF and filters with model cancellation (DSC) and the exact NDO"),
)


class BenchError(UserError, ValueError):
    """A bad suite or controller list: one line."""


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


def entries(names: list[str] | None, plugins: list[str] = ()) -> list[Entry]:
    """The entries named (default: all of DEFAULT_ENTRIES), plus one per plug-in path.

    A name is a default entry's name or any registered controller kind (default gains).
    """
    from fjmj.controllers import plugins as plug

    by_name = {e.name: e for e in DEFAULT_ENTRIES}
    out = []
    for name in (names if names is not None else list(by_name)):
        if name in by_name:
            out.append(by_name[name])
        elif plug.lookup(name) is not None:
            out.append(Entry(name, {"kind": name}))
        else:
            known = sorted({*by_name, *plug.known_kinds()})
            raise BenchError(f"--controllers: unknown controller {name!r}; known: "
                             f"{', '.join(known)}")
    for path in plugins:
        plug.load_path(path)  # fail here, once, with the user's one-line error
        out.append(Entry(path, plugin=path, summary="plug-in"))
    if not out:
        raise BenchError("--controllers: no controller to run")
    return out


@dataclass(frozen=True)
class Job:
    """One run: a scenario file with one entry, and where its folder goes."""

    scenario: str
    entry: Entry
    out: str | None  # run folder (summary.json, and the recording with `record`)
    record: bool = False


@dataclass
class RunRow:
    """What one run gives the leaderboard."""

    scenario: str
    controller: str
    metrics: dict
    message: str
    engine: str  # the loop's path that ran: "numpy" or "compiled"
    t: np.ndarray = field(repr=False)  # s, every PLOT_STRIDE-th sample
    z1_norm: np.ndarray = field(repr=False)  # rad, ‖z1‖ at those samples


def run_job(job: Job) -> RunRow:
    """Run one scenario × controller (in a worker process or in this one)."""
    from fjmj.deps import versions
    from fjmj.recording.session import record_scenario
    from fjmj.scenario import load_scenario
    from fjmj.summary import run_summary

    scen = load_scenario(job.scenario, controller=job.entry.table, plugin=job.entry.plugin)
    out = Path(job.out) if job.out else None
    if job.record and out is not None:
        result = record_scenario(scen, out, outputs=("mcap", "rrd")).result
    else:
        result = scen.simulate()
    met = metrics.of_run(scen, result)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "summary.json", run_summary(
            scen, result, met, versions=versions(),
            outputs={"mcap": "run.mcap" if job.record else None,
                     "rrd": "run.rrd" if job.record else None, "figures": []}))
    n = scen.params.n
    z1 = np.linalg.norm(result["x"][:, :n] - result["ref"][:, 0, :], axis=1)
    return RunRow(scenario=scen.name, controller=job.entry.name, metrics=met.as_dict(),
                  message=result.message, engine=result.engine, t=result["t"][::PLOT_STRIDE].copy(),
                  z1_norm=z1[::PLOT_STRIDE].copy())


def run_bench(files: list[Path], chosen: list[Entry], *, jobs: int = 1,
              out: str | Path | None = None, record: bool = False,
              progress: Callable[[RunRow], None] | None = None) -> list[RunRow]:
    """Every scenario × entry, in `jobs` processes; rows in (scenario, entry) order."""
    run_root = Path(out) / "runs" if out is not None else None
    todo = [Job(str(f), e, str(run_root / f.stem / _slug(e.name)) if run_root else None, record)
            for f in files for e in chosen]
    rows: list[RunRow | None] = [None] * len(todo)
    if jobs <= 1:
        for i, job in enumerate(todo):
            rows[i] = run_job(job)
            if progress:
                progress(rows[i])
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_job, job): i for i, job in enumerate(todo)}
            from concurrent.futures import as_completed

            for fut in as_completed(futures):
                rows[futures[fut]] = fut.result()
                if progress:
                    progress(rows[futures[fut]])
    return [r for r in rows if r is not None]


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


# --- the leaderboard -------------------------------------------------------------------------

#: Columns of results.csv after scenario and controller, in order (metrics flattened).
MARGIN_NAMES = ("z1", "x2", "x3", "x4")


def flat_row(row: RunRow, versions: dict) -> dict:
    """One results.csv/json row: scenario, controller, every metric, the versions
    (``fjmj_version``, ``mujoco_version``, … as `fjmj.deps.versions` names them)."""
    out = {"scenario": row.scenario, "controller": row.controller}
    for key, value in row.metrics.items():
        if key == "min_margin":
            for name, v in zip(MARGIN_NAMES, value, strict=True):
                out[f"min_margin_{name}"] = v
        else:
            out[key] = value
    out["message"] = row.message
    out["engine"] = row.engine
    for name, version in versions.items():
        out[f"{name.replace('-', '_')}_version"] = version
    return out


def flat_rows(rows: list[RunRow], versions: dict | None = None) -> list[dict]:
    """`flat_row` of every row, with this interpreter's versions by default."""
    if versions is None:
        versions = deps.versions()
    return [flat_row(r, versions) for r in rows]


#: Columns that differ between regenerations of the same results (machine load).
VOLATILE = frozenset({"wall_time", "real_time_factor"})


def row_differences(new: dict, old: dict) -> tuple[float, str]:
    """(largest relative difference, its column) between two rows of the same cell over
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
            diff = 0.0 if value == other else float("inf")
        if diff > worst:
            worst, where = diff, key
    return worst, where


def compare_with(path: Path, flat: list[dict]) -> list[str]:
    """Warnings on how `flat` (results.json rows) compares with the earlier results at
    `path`: another MuJoCo made them, and how many of the shared cells differ, by how much."""
    import json

    notes = [deps.other_mujoco(path, str(path))]
    try:
        old = {(r["scenario"], r["controller"]): r for r in json.loads(path.read_text())}
    except (OSError, ValueError, TypeError, KeyError):
        return [n for n in notes if n] + [f"{path}: not a results.json; not compared"]
    differ, worst, at = 0, 0.0, ""
    shared = [r for r in flat if (r["scenario"], r["controller"]) in old]
    for row in shared:
        diff, column = row_differences(row, old[(row["scenario"], row["controller"])])
        if diff > 0:
            differ += 1
            if diff > worst:
                worst, at = diff, f"{column} of {row['scenario']} × {row['controller']}"
    if differ:
        notes.append(f"{differ} of {len(shared)} rows differ from {path}, by up to "
                     f"{worst:.2g} relative ({at})")
    return [n for n in notes if n]


def ranked(rows: list[RunRow]) -> dict[str, list[RunRow]]:
    """Rows by scenario (suite order), each list sorted by the ranking rule (ties: name)."""
    by: dict[str, list[RunRow]] = {}
    for row in rows:
        by.setdefault(row.scenario, []).append(row)
    return {s: sorted(rs, key=lambda r: (metrics.rank_key(_as_metrics(r.metrics)), r.controller))
            for s, rs in by.items()}


def _as_metrics(d: dict) -> metrics.Metrics:
    d = dict(d)
    d["min_margin"] = tuple(d["min_margin"])
    return metrics.Metrics(**d)


def overall(table: dict[str, list[RunRow]], controllers: list[str]) -> list[dict]:
    """Mean rank and completed count per controller, best mean rank first."""
    stats = {c: {"ranks": [], "completed": 0} for c in controllers}
    for rows in table.values():
        for rank, row in enumerate(rows, start=1):
            stats[row.controller]["ranks"].append(rank)
            stats[row.controller]["completed"] += row.metrics["status"] == "completed"
    out = [{"controller": c, "mean_rank": float(np.mean(s["ranks"])), "completed": s["completed"],
            "runs": len(s["ranks"])} for c, s in stats.items()]
    return sorted(out, key=lambda r: (r["mean_rank"], -r["completed"], r["controller"]))


def _md_table(head: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in body]
    return "\n".join(lines)


def _time(v) -> str:
    return "—" if v is None else f"{v:.3g} s"


def leaderboard_markdown(rows: list[RunRow], chosen: list[Entry], *, suite: str,
                         versions: dict, command: str, plots: dict[str, str]) -> str:
    """The text of leaderboard.md."""
    fmt = metrics.fmt
    table = ranked(rows)
    names = [e.name for e in chosen]
    lines = [
        "# fjmj leaderboard",
        "",
        f"Generated by `{command}`; do not edit by hand. Suite: `{suite}` "
        f"({len(table)} scenarios × {len(names)} controllers = {len(rows)} runs). "
        f"Versions: {deps.describe(versions)}; engine: "
        f"{', '.join(sorted({r.engine for r in rows}))} (the compiled loop gives the numpy "
        "path's bits, `tests/test_engine.py`).",
        "",
        f"**Ranking rule:** {metrics.RANKING_RULE}. Runs that stop early stay in the tables "
        "with their status; nothing is dropped. Metrics after settling use each scenario's "
        "settle time (its `[metrics] settle`, else 25 % of the duration); \"n/a\" marks an "
        "empty window. Wall time is the only column that changes between regenerations.",
        "",
        "## Overall",
        "",
        _md_table(["controller", "mean rank", "completed", "what it is"],
                  [[r["controller"], f"{r['mean_rank']:.2f}", f"{r['completed']}/{r['runs']}",
                    next(e.summary for e in chosen if e.name == r["controller"])]
                   for r in overall(table, names)]),
        "",
    ]
    lines += ["Each controller runs with its default gains: the paper's as printed (H = 2), "
              "the baselines' as chosen by `scripts/tune_baselines.py` on `scenarios/tuning/` "
              "(never on this suite); [controllers.md](controllers.md) gives every law, its "
              "source and its gains, and [tuning.md](tuning.md) how they were found.", ""]
    if "heatmap" in plots:
        lines += [f"![status and RMS error]({plots['heatmap']})", ""]
    for scenario, srows in table.items():
        lines += [f"## {scenario}", ""]
        body = []
        for rank, r in enumerate(srows, start=1):
            m = r.metrics
            mm = m["min_margin"]
            body.append([
                str(rank), r.controller, m["status"], f"{m['duration']:.3g} s",
                fmt(m["rms_z1_after_settle"]), fmt(m["max_abs_z1_after_settle"]),
                fmt(m["rms_tip_error"]), fmt(m["max_abs_u"]), fmt(m["integral_u2"]),
                " / ".join(fmt(v, ".2g") for v in mm), _time(m["first_violation_time"]),
                fmt(m["observer_error_final"]), f"{m['wall_time']:.2f} s",
            ])
        lines += [_md_table(["rank", "controller", "status", "ran", "RMS z1 [rad]",
                             "max z1 [rad]", "RMS tip [m]", "max u [N·m]", "∫u² [N²m²s]",
                             "min margin z1/x2/x3/x4", "first violation", "final d−d̂ [N·m]",
                             "wall"], body), ""]
        if scenario in plots:
            lines += [f"![{scenario}]({plots[scenario]})", ""]
    return "\n".join(lines)


def write_outputs(rows: list[RunRow], chosen: list[Entry], out: str | Path, *, suite: str,
                  command: str, plot_dir: str = "leaderboard") -> dict[str, Path]:
    """leaderboard.md, results.csv, results.json and the PNGs into `out`."""
    from fjmj import plots
    from fjmj.deps import versions as get_versions

    out = Path(out)
    (out / plot_dir).mkdir(parents=True, exist_ok=True)
    versions = get_versions()
    flat = flat_rows(rows, versions)
    write_json(out / "results.json", flat)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(flat[0]), lineterminator="\n")
    writer.writeheader()
    for row in flat:
        writer.writerow({k: "" if v is None else v for k, v in strict(row).items()})
    write_text(out / "results.csv", buf.getvalue())

    table = ranked(rows)
    names = [e.name for e in chosen]
    plot_paths: dict[str, str] = {}
    for scenario in table:
        series = {r.controller: (r.t, r.z1_norm, r.metrics["status"])
                  for r in sorted(table[scenario], key=lambda r: names.index(r.controller))}
        name = f"{plot_dir}/{scenario}_tracking.png"
        plots.plot_comparison(series, out / name, title=f"{scenario}: ‖z1‖ of each controller")
        plot_paths[scenario] = name
    rms = np.array([[_nan(next(r for r in table[s] if r.controller == c)
                          .metrics["rms_z1_after_settle"]) for c in names] for s in table])
    status = [[next(r for r in table[s] if r.controller == c).metrics["status"] for c in names]
              for s in table]
    plots.plot_heatmap(rms, status, list(table), names, out / plot_dir / "heatmap.png")
    plot_paths["heatmap"] = f"{plot_dir}/heatmap.png"
    text = leaderboard_markdown(rows, chosen, suite=suite, versions=versions, command=command,
                                plots=plot_paths)
    write_text(out / "leaderboard.md", text)
    return {"leaderboard": out / "leaderboard.md", "csv": out / "results.csv",
            "json": out / "results.json"}


def _nan(v) -> float:
    return float("nan") if v is None else float(v)

