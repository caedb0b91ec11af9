"""The leaderboard as data: per-cell statistics over episodes, tied ranks, the overall table.

`fjmj bench` turns its episode rows into a `Leaderboard`; leaderboard.md and leaderboard.html
are two renderings of the same object, so they can never disagree.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from fjmj.entries import slug
from fjmj.stats import Interval


@dataclass(frozen=True)
class Cell:
    """One scenario × entry over its episodes.

    Attributes:
        entry: the entry's name.
        episodes: episodes run.
        completed: episodes that completed.
        completion: the completion rate with its 95 % Wilson interval.
        rms_z1, max_z1, rms_tip, integral_u2: the median over the completed episodes with a
            95 % bootstrap interval: RMS |z1| after settling (rad), max |z1| after settling
            (rad), RMS tip error (m), ∫u² dt (N²·m²·s).
        statuses: status -> episodes that ended with it.
        violations: s, the first-violation times of the episodes that left the bounds, sorted.
        score: the median over episodes of the ranking score (lower is better; see
            `fjmj.metrics.score`).
        rank: the competition rank within the scenario (1 is best; tied entries share it).
        tied: whether another entry shares the rank.
        p_next: Holm-adjusted p-value of the paired test against the entry ranked just below
            (None for the last).
        folder: the cell's run folder, relative to the leaderboard (None when not written).
        wall_time: s, the wall time of all its episodes together.
    """

    entry: str
    episodes: int
    completed: int
    completion: Interval
    rms_z1: Interval
    max_z1: Interval
    rms_tip: Interval
    integral_u2: Interval
    statuses: dict[str, int]
    violations: tuple[float, ...]
    score: float
    rank: int
    tied: bool
    p_next: float | None
    folder: str | None
    wall_time: float

    @property
    def rank_text(self) -> str:
        """"3", or "=3" when tied."""
        return f"={self.rank}" if self.tied else str(self.rank)


@dataclass(frozen=True)
class ScenarioTable:
    """One scenario's table.

    Attributes:
        name: the scenario (its file name without .toml).
        summary: the first sentence of its header.
        varies: what its episodes vary, one line (e.g. "run.seed; reference.phase ~
            uniform(0, 6.283)").
        cells: every entry, best rank first.
        plot: its comparison figure, relative to the leaderboard (None when not drawn).
    """

    name: str
    summary: str
    varies: str
    cells: tuple[Cell, ...]
    plot: str | None = None


@dataclass(frozen=True)
class OverallRow:
    """One entry over the whole suite.

    Attributes:
        entry: its name.
        group: "as published" or "tuned, budget N".
        summary: what it is, one line.
        mean_rank: the mean over scenarios of its rank by median score, with a 95 % bootstrap
            interval over scenarios and episodes.
        best_alone: scenarios where it is ranked first alone (significantly best).
        best_tied: scenarios where it shares the first rank.
        completion: completed episodes over all episodes, with a 95 % Wilson interval.
        completed, episodes: the counts behind `completion`.
    """

    entry: str
    group: str
    summary: str
    mean_rank: Interval
    best_alone: int
    best_tied: int
    completion: Interval
    completed: int
    episodes: int


@dataclass(frozen=True)
class Leaderboard:
    """Everything leaderboard.md and leaderboard.html show.

    Attributes:
        title: the page's title.
        header: paragraphs (markdown) under the title: what made it, the versions, the suite.
        rule: the ranking rule, stated in full (markdown).
        overall: one row per entry, in the overall order.
        scenarios: one table per scenario, in suite order.
        figures: name -> file relative to the leaderboard ("profile", "heatmap").
        notes: paragraphs (markdown) after the overall table.
    """

    title: str
    header: tuple[str, ...]
    rule: str
    overall: tuple[OverallRow, ...]
    scenarios: tuple[ScenarioTable, ...]
    figures: dict[str, str] = field(default_factory=dict)
    notes: tuple[str, ...] = ()


# --- building it from a bench's rows ---------------------------------------------------------

#: How the overall table orders the entries, and why (quoted in the leaderboard).
OVERALL_RULE = (
    "entries are ordered by their mean rank over the scenarios, each scenario ranking "
    "the entries by their median score (exact ties share the average rank), with a 95 % "
    "bootstrap interval that resamples scenarios and, within each, episodes (paired). We "
    "report the mean rank because it weighs every scenario equally and does not let one "
    "scenario's scale dominate, unlike a mean error; \"best\" counts the scenarios where an "
    "entry is ranked first alone (significantly better than the next) or shares the first "
    "rank, and the performance profile shows how far from the best each entry is, scenario "
    "by scenario. Other rules order the entries differently (completion first, head-to-head "
    "wins); the per-scenario tables hold what they need.")

#: The single-run table's rule (``--episodes 1``).
SINGLE_RULE = ("Each scenario runs once as written (no draws); entries are ranked by the score "
               "of that run, and entries whose scores agree to 1e-9 relative share a rank "
               "(no test: one run cannot say whether two entries differ).")

#: Scores closer than this (relative) are the same score: below the results' reproducibility.
RTOL = 1e-9


def _cost(row: dict) -> float:
    """The performance profile's cost of one episode: its RMS |z1| after settling, ∞ for an
    episode that did not complete (or has no settled window)."""
    from fjmj.runner import Status

    rms = row.get("rms_z1_after_settle")
    return float(rms) if row["status"] == Status.COMPLETED and isinstance(rms, int | float) \
        else math.inf


def _outcome(row: dict) -> tuple[str, float, float | None]:
    ran = row.get("duration")
    return row["status"], float(ran) if isinstance(ran, int | float) else 0.0, \
        row.get("rms_z1_after_settle")


def _single_ranks(scores: dict[str, list[float]]):
    """Competition ranks by the one score of each entry; scores within RTOL share a rank."""
    from fjmj.stats import RankedEntry

    order = sorted(scores, key=lambda e: scores[e][0])  # stable: the entries' own order
    out, start = [], 0
    for i, name in enumerate(order):
        if i and not math.isclose(scores[name][0], scores[order[i - 1]][0], rel_tol=RTOL,
                                  abs_tol=0.0):
            start = i
        out.append([name, start + 1])
    sizes = {r: sum(1 for _, q in out if q == r) for _, r in out}
    return [RankedEntry(name=n, rank=r, tied=sizes[r] > 1, median=scores[n][0], p_next=None,
                        p_next_raw=None) for n, r in out]


def _cell(name: str, rows: list[dict], score: float, ranked, folder: str | None) -> Cell:
    from fjmj import stats
    from fjmj.runner import Status

    done = [r for r in rows if r["status"] == Status.COMPLETED]

    def med(key: str) -> stats.Interval:
        return stats.median_interval([r.get(key) for r in done])

    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    violations = sorted(r["first_violation_time"] for r in rows
                        if isinstance(r.get("first_violation_time"), int | float))
    return Cell(entry=name, episodes=len(rows), completed=len(done),
                completion=stats.rate(len(done), len(rows)), rms_z1=med("rms_z1_after_settle"),
                max_z1=med("max_abs_z1_after_settle"), rms_tip=med("rms_tip_error"),
                integral_u2=med("integral_u2"), statuses=statuses,
                violations=tuple(float(v) for v in violations), score=score,
                rank=ranked.rank, tied=ranked.tied, p_next=ranked.p_next, folder=folder,
                wall_time=float(sum(r.get("wall_time") or 0.0 for r in rows)))


def build(bench, rows: list[dict], *, out: Path, suite: str, command: str,
          plot_dir: str = "leaderboard") -> Leaderboard:
    """The leaderboard of a bench's rows (every run of `bench`, a `fjmj.bench.Plan`), its
    figures drawn into OUT/`plot_dir`.

    Raises:
        ValueError: `rows` lack runs of the plan (an interrupted bench is not ranked).
    """
    import numpy as np

    from fjmj import data, deps, metrics, plots, stats

    if len(rows) != len(bench.jobs):
        raise ValueError(f"{len(rows)} rows for {len(bench.jobs)} runs: an incomplete bench "
                         "is not ranked")
    names = [e.name for e in bench.entries]
    (out / plot_dir).mkdir(parents=True, exist_ok=True)
    by_scenario: dict[str, list[dict]] = {s: [] for s in bench.scenarios}
    for row in rows:
        by_scenario[row["scenario"]].append(row)
    tables, nested, medians = [], {}, {}
    for name, srows in by_scenario.items():
        _, scen = bench.scenarios[name]
        score_of = metrics.scores([_outcome(r) for r in srows], duration=scen.run.duration,
                                  bound=metrics.z1_bound(scen.constraints, scen.run.duration))
        per: dict[str, list[tuple[int, float, dict]]] = {e: [] for e in names}
        for row, s in zip(srows, score_of, strict=True):
            per[row["controller"]].append((row.get("episode", 0), s, row))
        for e in names:
            per[e].sort(key=lambda item: item[0])
        scores = {e: [s for _, s, _ in per[e]] for e in names}
        nested[name] = scores
        ranked = _single_ranks(scores) if bench.nominal else stats.tied_ranks(scores,
                                                                                rtol=RTOL)
        cells = []
        for r in ranked:
            folder = out / "runs" / name / slug(r.name)
            rel = os.path.relpath(folder, out) if folder.is_dir() else None
            cells.append(_cell(r.name, [row for _, _, row in per[r.name]],
                               float(np.median(scores[r.name])), r, rel))
        medians[name] = {e: float(np.median([_cost(row) for _, _, row in per[e]]))
                         for e in names}
        plot = f"{plot_dir}/{name}.png"
        traces = {e: _trace(out / "runs" / name / slug(e) / "episode-000") for e in names}
        plots.plot_episodes(traces, {e: [row for _, _, row in per[e]] for e in names},
                            out / plot, title=f"{name}: ‖z1‖ of episode 0, and RMS |z1| "
                                              "of every episode")
        tables.append(ScenarioTable(name=name, summary=data.summary(bench.scenarios[name][0]),
                                    varies="as written (run.seed included)" if bench.nominal
                                    else scen.episodes.varies(),
                                    cells=tuple(cells), plot=plot))
    intervals = stats.mean_rank_interval(nested)
    overall = []
    for e in bench.entries:
        firsts = [t for t in tables if any(c.entry == e.name and c.rank == 1 for c in t.cells)]
        alone = sum(1 for t in firsts if sum(1 for c in t.cells if c.rank == 1) == 1)
        done = sum(c.completed for t in tables for c in t.cells if c.entry == e.name)
        total = sum(c.episodes for t in tables for c in t.cells if c.entry == e.name)
        overall.append(OverallRow(entry=e.name, group=e.group, summary=e.summary,
                                  mean_rank=intervals[e.name], best_alone=alone,
                                  best_tied=len(firsts) - alone,
                                  completion=stats.rate(done, total), completed=done,
                                  episodes=total))
    overall.sort(key=lambda r: r.mean_rank.estimate)
    figures = {"profile": f"{plot_dir}/profile.png", "heatmap": f"{plot_dir}/heatmap.png"}
    taus, rho = stats.performance_profile(medians)
    plots.plot_profile(taus, rho, out / figures["profile"])
    plots.plot_heatmap_cells(tables, names, out / figures["heatmap"])
    versions = next((v for v in (_row_versions(r) for r in rows) if v), deps.versions())
    engines = sorted({str(r.get("engine")) for r in rows if r.get("engine")})
    episodes = sorted(set(bench.episodes.values()))
    counts = (f"{len(tables)} scenarios × {len(names)} entries × "
              f"{'/'.join(map(str, episodes))} episode{'s' if episodes != [1] else ''} = "
              f"{len(rows)} runs")
    header = (
        f"Generated by `{command}`; do not edit by hand. Suite: `{suite}` ({counts}). "
        f"Versions: {deps.describe(versions)}; engine: {', '.join(engines) or 'n/a'}.",
        "Episodes: each scenario's `[episodes]` table says what varies from one episode to "
        "the next; episode i draws the same values and the same run.seed for every entry "
        f"(common random numbers, root seed {bench.seed}), so every comparison is paired."
        if not bench.nominal else "One run per cell (`--episodes 1`): each scenario as "
        "written.",
        "Cells: the completion rate with its 95 % Wilson interval; medians over the completed "
        "episodes with 95 % percentile-bootstrap intervals (seed 0, 9999 resamples).",
        "Reproducibility: a regeneration with the same versions gives the same bytes apart "
        "from the wall-time column. The `fjmj` command pins numpy's SIMD dispatch to its "
        "baseline (`fjmj.portable`): numpy's AVX2/AVX-512 kernels were the one CPU-dependent "
        "part found (they moved metrics by up to 2e-13 relative), while numba's code for this "
        "CPU and for a generic one gave the same bits; `tests/test_committed.py` regenerates "
        "committed runs and holds them to 1e-9 relative.",
    )
    rule = f"**Score:** {metrics.SCORE_RULE}.\n\n" + (
        f"**Ranks:** {SINGLE_RULE}" if bench.nominal else
        f"**Ranks within a scenario:** {stats.RANK_RULE}.") + f"\n\n**Overall:** {OVERALL_RULE}"
    groups = sorted({e.group for e in bench.entries})
    notes = (f"Groups: {', '.join(groups)}. \"as published\" is the paper's law as printed "
             "(H = 2) and the baselines' default gains; a tuned entry's gains come from "
             "`fjmj tune` on `scenarios/tuning/` (never this suite) with the same budget and "
             "sampler for every law ([tuning.md](tuning.md)).",)
    return Leaderboard(title="fjmj leaderboard", header=header, rule=rule,
                       overall=tuple(overall), scenarios=tuple(tables), figures=figures,
                       notes=notes)


def _row_versions(row: dict) -> dict[str, str]:
    return {k.removesuffix("_version").replace("_", "-"): str(v) for k, v in row.items()
            if k.endswith("_version")}


def _trace(folder: Path):
    """(t, ‖z1‖) from a run folder's trace.npz, or None."""
    import numpy as np

    try:
        with np.load(folder / "trace.npz") as npz:
            return npz["t"], npz["z1"]
    except (OSError, KeyError, ValueError):
        return None


# --- leaderboard.md --------------------------------------------------------------------------

def _md_table(head: list[str], body: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return lines + ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |"
                    for row in body]


def violations_text(cell: Cell) -> str:
    """"3 of 10, 0.29–0.32 s", or "—" when no episode left its bounds."""
    v = cell.violations
    if not v:
        return "—"
    span = f"{v[0]:.3g} s" if v[0] == v[-1] else f"{v[0]:.3g}–{v[-1]:.3g} s"
    return f"{len(v)} of {cell.episodes}, {span}"


def completion_text(cell: Cell) -> str:
    """"10/10 [0.72, 1]"."""
    ci = cell.completion
    bounds = "" if ci.low is None else f" [{ci.low:.2g}, {ci.high:.2g}]"
    return f"{cell.completed}/{cell.episodes}{bounds}"


def markdown(board: Leaderboard) -> str:
    """The text of leaderboard.md."""
    lines = [f"# {board.title}", ""]
    for paragraph in board.header:
        lines += [paragraph, ""]
    lines += [board.rule, "", "## Overall", ""]
    lines += _md_table(
        ["entry", "group", "mean rank [95 %]", "best alone / tied", "completed", "what it is"],
        [[r.entry, r.group, r.mean_rank.text(".2f"), f"{r.best_alone} / {r.best_tied}",
          f"{r.completed}/{r.episodes}"
          + ("" if r.completion.low is None else
             f" [{r.completion.low:.2f}, {r.completion.high:.2f}]"), r.summary]
         for r in board.overall])
    lines.append("")
    for paragraph in board.notes:
        lines += [paragraph, ""]
    for key, label in (("profile", "performance profile"), ("heatmap", "median RMS and "
                                                                       "completion")):
        if key in board.figures:
            lines += [f"![{label}]({board.figures[key]})", ""]
    for table in board.scenarios:
        lines += [f"## {table.name}", "", table.summary, "", f"Episodes vary: {table.varies}.",
                  ""]
        lines += _md_table(
            ["rank", "entry", "completed [95 %]", "RMS z1 [rad]", "max z1 [rad]", "RMS tip [m]",
             "∫u² [N²m²s]", "left the bounds", "p vs next", "wall"],
            [[c.rank_text, c.entry, completion_text(c), c.rms_z1.text(), c.max_z1.text(),
              c.rms_tip.text(), c.integral_u2.text(), violations_text(c),
              "—" if c.p_next is None else f"{c.p_next:.2g}", f"{c.wall_time:.2f} s"]
             for c in table.cells])
        lines.append("")
        if table.plot:
            lines += [f"![{table.name}]({table.plot})", ""]
    return "\n".join(lines)
