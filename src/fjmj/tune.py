"""``fjmj tune``: equal-budget gain tuning of leaderboard entries on the tuning set, with Optuna.

Every entry is tuned the same way, by construction:

- **The search space** is what its gains dataclass declares (`fjmj.search.Search` in each
  field's metadata; an observer's gain joins when the entry's observer is the exact NDO), so a
  plug-in's gains are tuned like a shipped law's.
- **The budget** is N evaluations for every entry. The first is the entry as published (its
  own gains), so a tuned entry is never worse than the published one on the tuning set; the
  sampler (Optuna's TPE, CMA-ES, random, or a grid of the most p points per dimension with
  p^d <= N − 1, fewer evaluations then) proposes the rest, from `seed`.
- **The objective** is `OBJECTIVE_RULE`: the leaderboard's score (`fjmj.metrics.scores`) over
  the tuning set's episodes, which `fjmj bench` plans from each tuning scenario's
  ``[episodes]`` table exactly as it plans the suite's: every trial sees the same draws.
  Tuning never sees the suite.

A study in ``--storage sqlite:///FILE`` resumes: its finished trials count against the budget.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import io
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from fjmj.entries import Entry, slug
from fjmj.errors import UserError
from fjmj.search import Search, declared

SAMPLERS = ("tpe", "cmaes", "random", "grid")
#: How a trial is scored (quoted in the report).
OBJECTIVE_RULE = ("the worst tuning scenario's median score over its episodes (the "
                  "leaderboard's score: a completed episode scores its RMS |z1| after settling, "
                  "a failure more than any completion); lower is better")


class TuneError(UserError, ValueError):
    """A bad tuning argument: one line."""


def space_of(entry: Entry) -> dict[str, Search]:
    """Key path -> `Search` of the entry's tunable gains: its gains dataclass's declared
    fields, and ``observer.gain`` when the entry's observer is the exact NDO.

    Raises:
        TuneError: the entry's gains declare no search space.
    """
    from fjmj import observers
    from fjmj.controllers import plugins

    spec = plugins.load_path(entry.plugin) if entry.plugin else \
        plugins.lookup(str((entry.table or {}).get("kind")))
    gains = getattr(spec, "gains", None)
    out = dict(declared(gains)) if gains is not None else {}
    if gains is not None and dataclasses.is_dataclass(gains):
        for f in dataclasses.fields(gains):
            if f.name != "observer":
                continue
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING \
                else f.default
            kind = ((entry.table or {}).get("observer") or {}).get("kind", default.kind)
            if kind == "exact":
                out.update({f"observer.{k}": s
                            for k, s in declared(observers.ObserverParams).items()})
    if not out:
        raise TuneError(f"{entry.name}: its gains declare no search space (give a gains field "
                        "metadata={'search': fjmj.search.Search(low, high)})")
    return out


def published(entry: Entry, space: dict[str, Search]) -> dict[str, float]:
    """The entry's own value of every searched key: from its table, else its gains
    dataclass's default (a per-joint default must be one number to be a point of the
    space)."""
    from fjmj.controllers import plugins

    spec = plugins.load_path(entry.plugin) if entry.plugin else \
        plugins.lookup(str((entry.table or {}).get("kind")))
    fields = {f.metadata.get("toml", f.name): f for f in dataclasses.fields(spec.gains)}
    out = {}
    for key in space:
        node: object = entry.table or {}
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is None:
            head, _, rest = key.partition(".")
            f = fields[head]
            node = f.default_factory() if f.default_factory is not dataclasses.MISSING \
                else f.default
            if rest:
                node = getattr(node, rest)
        out[key] = float(node)
    return out


def with_values(table: dict | None, values: dict[str, float]) -> dict:
    """A copy of the ``[controller]`` table with each key path set to its value."""
    out = copy.deepcopy(table or {})
    for key, value in values.items():
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = float(value)
    return out


@dataclass
class Evaluation:
    """One trial's outcome.

    Attributes:
        objective: `OBJECTIVE_RULE`'s value.
        worst: the tuning scenario that set it.
        medians: scenario -> its median score.
        completed: scenario -> episodes completed.
        episodes: scenario -> episodes run.
    """

    objective: float
    worst: str
    medians: dict[str, float]
    completed: dict[str, int]
    episodes: dict[str, int]


class Evaluator:
    """Scores gains tables on the tuning set: its episodes planned once, run in one process
    pool kept for every trial (its workers keep their imports and compiled loops)."""

    def __init__(self, entry: Entry, files: list[Path], *, episodes: int | None, seed: int,
                 jobs: int) -> None:
        from fjmj import bench

        self.entry = entry
        self.plan = bench.plan(files, [entry], episodes=episodes, seed=seed)
        self.jobs = jobs
        self.pool = None

    def __enter__(self) -> Evaluator:
        if self.jobs > 1:
            from fjmj.sweep.executors import LocalPool

            self.pool = LocalPool(self.jobs)
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.__exit__(*exc)

    def __call__(self, table: dict) -> Evaluation:
        import numpy as np

        from fjmj import metrics
        from fjmj.sweep.executors import execute

        rows: list[dict] = []
        jobs = [replace(j, table=table) for j in self.plan.jobs]
        execute(jobs, workers=self.jobs, on_row=rows.append, pool=self.pool)
        medians, completed, episodes = {}, {}, {}
        for name, (_, scen) in self.plan.scenarios.items():
            mine = [r for r in rows if r["scenario"] == name]
            outcomes = [(r["status"], r.get("duration") or 0.0, r.get("rms_z1_after_settle"))
                        for r in mine]
            scores = metrics.scores(outcomes, duration=scen.run.duration,
                                    bound=metrics.z1_bound(scen.constraints, scen.run.duration))
            medians[name] = float(np.median(scores))
            completed[name] = sum(1 for r in mine if r["status"] == "completed")
            episodes[name] = len(mine)
        worst = max(medians, key=lambda s: (medians[s], s))
        return Evaluation(objective=medians[worst], worst=worst, medians=medians,
                          completed=completed, episodes=episodes)


def _sampler(name: str, seed: int, space: dict[str, Search], budget: int):
    import optuna

    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    points = grid_points(budget - 1, len(space))
    return optuna.samplers.GridSampler({k: s.grid(points) for k, s in space.items()},
                                       seed=seed)


def trial_seed(seed: int, number: int) -> int:
    """The sampler's seed for trial `number`: a word of ``SeedSequence([seed, number])``."""
    import numpy as np

    return int(np.random.SeedSequence([seed, number]).generate_state(1)[0])


def grid_points(budget: int, dims: int) -> int:
    """Points per dimension of a grid: the most p with p^dims <= budget (at least 1)."""
    p = max(1, math.floor(budget ** (1.0 / dims) + 1e-9))
    while (p + 1) ** dims <= budget:
        p += 1
    while p > 1 and p ** dims > budget:
        p -= 1
    return p


@dataclass
class TuneResult:
    """One entry's tuning.

    Attributes:
        entry: the entry tuned.
        space: its search space.
        budget, sampler, seed: as asked.
        trials: (number, values, Evaluation) of every finished trial, by number.
        best: the best trial's number (the earliest of equal objectives).
        seconds: wall time of this call.
        study: the Optuna study (for the parameter importances).
        fingerprint: what the study name carries.
    """

    entry: Entry
    space: dict[str, Search]
    budget: int
    sampler: str
    seed: int
    trials: list[tuple[int, dict[str, float], Evaluation]]
    best: int
    seconds: float
    study: object = field(repr=False)
    fingerprint: str = ""

    @property
    def best_trial(self) -> tuple[int, dict[str, float], Evaluation]:
        """The best trial."""
        return next(t for t in self.trials if t[0] == self.best)

    def gains_table(self) -> dict:
        """The best trial's ``[controller]`` table."""
        return with_values(self.entry.table, self.best_trial[1])


def tune(entry: Entry, files: list[Path], *, budget: int, sampler: str = "tpe", seed: int = 0,
         jobs: int = 1, episodes: int | None = None, storage: str | None = None,
         progress=None) -> TuneResult:
    """Tune one entry (see the module).

    Raises:
        TuneError: a bad budget, sampler or storage; an entry without a search space.
    """
    import optuna
    from sqlalchemy.exc import SQLAlchemyError

    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise TuneError(f"--budget: expected a whole number >= 1, got {budget}")
    if sampler not in SAMPLERS:
        raise TuneError(f"--sampler: expected one of {', '.join(SAMPLERS)}, got {sampler!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise TuneError(f"--seed: expected a whole number >= 0, got {seed}")
    space = space_of(entry)
    start = time.perf_counter()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with Evaluator(entry, files, episodes=episodes, seed=seed, jobs=jobs) as evaluate:
        fp = hashlib.sha256(json.dumps(
            {"plan": evaluate.plan.fingerprint, "sampler": sampler, "seed": seed,
             "space": {k: dataclasses.astuple(s) for k, s in space.items()},
             "table": entry.table, "plugin": entry.plugin}, sort_keys=True).encode()
        ).hexdigest()[:12]
        try:
            study = optuna.create_study(study_name=f"fjmj-{entry.name}-{fp}", storage=storage,
                                        sampler=_sampler(sampler, seed, space, budget),
                                        direction="minimize", load_if_exists=True)
        except (ValueError, ImportError, SQLAlchemyError) as exc:  # the URL the user gave
            raise TuneError(f"--storage {storage}: {type(exc).__name__}: "
                            f"{' '.join(str(exc).split())[:150]}") from None
        done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
        todo = budget - len(done)
        if sampler == "grid":  # the published point, then the grid
            todo = min(todo, 1 + grid_points(budget - 1, len(space)) ** len(space) - len(done))
        if not study.trials:  # the entry as published is the first evaluation
            study.enqueue_trial(published(entry, space))
        def objective(trial) -> float:
            values = {k: trial.suggest_float(k, s.low, s.high, log=s.log)
                      for k, s in space.items()}
            result = evaluate(with_values(entry.table, values))
            for key, value in (("worst", result.worst), ("medians", result.medians),
                               ("completed", result.completed),
                               ("episodes", result.episodes)):
                trial.set_user_attr(key, value)
            if progress is not None:
                progress(trial.number, result.objective)
            return result.objective

        def reseed(study, _trial) -> None:
            # A sampler seeded from (seed, trial number) for each trial: a trial's proposal
            # depends on the study's history and its number only, so a resumed study asks
            # what an uninterrupted one would have asked.
            # The grid is already so: its order is a permutation of the seed, trial i
            # evaluates point i of it.
            number = len(study.trials)
            study.sampler = _sampler(sampler, seed if sampler == "grid" else
                                     trial_seed(seed, number), space, budget)

        reseed(study, None)
        if todo > 0:
            study.optimize(objective, n_trials=todo, callbacks=[reseed])
    trials = []
    for t in sorted(study.trials, key=lambda t: t.number):
        if t.state != optuna.trial.TrialState.COMPLETE:
            continue
        a = t.user_attrs
        trials.append((t.number, dict(t.params), Evaluation(
            objective=float(t.value), worst=a["worst"], medians=a["medians"],
            completed=a["completed"], episodes=a["episodes"])))
    best = min(trials, key=lambda t: (t[2].objective, t[0]))[0]
    return TuneResult(entry=entry, space=space, budget=budget, sampler=sampler, seed=seed,
                      trials=trials, best=best, seconds=time.perf_counter() - start,
                      study=study, fingerprint=fp)


# --- outputs ---------------------------------------------------------------------------------

def _toml_value(value) -> str:
    from fjmj.sweep.spec import toml_text

    return toml_text(value)


def gains_text(result: TuneResult, *, command: str, tuning_set: str) -> str:
    """The gains file of a tuned entry: a header, ``[tuning]`` (what made it) and the
    ``[controller]`` table `fjmj bench --gains` and a scenario use."""
    from fjmj import deps

    number, _, ev = result.best_trial
    first = result.trials[0][2].objective if result.trials else float("nan")
    lines = [f"# Tuned by `{command}` on {tuning_set}; do not edit by hand.",
             f"# {result.entry.name}: objective {ev.objective:.6g} at trial {number} of "
             f"{len(result.trials)} (trial 0, as published: {first:.6g}).",
             f"# Versions: {deps.describe(deps.versions())}.",
             "",
             "[tuning]",
             f"entry = {_toml_value(result.entry.name)}",
             *([f"plugin = {_toml_value(result.entry.plugin)}"] if result.entry.plugin else []),
             f"budget = {result.budget}",
             f"sampler = {_toml_value(result.sampler)}",
             f"seed = {result.seed}",
             f"trials = {len(result.trials)}",
             f"best_trial = {number}",
             f"objective = {_toml_value(ev.objective)}",
             f"worst = {_toml_value(ev.worst)}",
             "",
             "[controller]"]
    table = result.gains_table()
    nested = {k: v for k, v in table.items() if isinstance(v, dict)}
    lines += [f"{k} = {_toml_value(v)}" for k, v in table.items() if k not in nested]
    for key, sub in nested.items():
        lines += ["", f"[controller.{key}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in sub.items()]
    return "\n".join(lines) + "\n"


def trials_csv(result: TuneResult) -> str:
    """Every trial: number, the values, the objective, the worst scenario, each scenario's
    median score and completed episodes."""
    scenarios = sorted(result.trials[0][2].medians) if result.trials else []
    head = ["trial", *result.space, "objective", "worst",
            *(f"median {s}" for s in scenarios), *(f"completed {s}" for s in scenarios)]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(head)
    for number, values, ev in result.trials:
        writer.writerow([number, *(repr(values[k]) for k in result.space), repr(ev.objective),
                         ev.worst, *(repr(ev.medians[s]) for s in scenarios),
                         *(ev.completed[s] for s in scenarios)])
    return buf.getvalue()


def importances(result: TuneResult) -> dict[str, float]:
    """Optuna's parameter importances (fANOVA) of the study, {} when they cannot be told
    (one trial, or every objective equal)."""
    import optuna

    if len(result.space) == 1:
        return dict.fromkeys(result.space, 1.0)
    try:
        return optuna.importance.get_param_importances(result.study)
    except (RuntimeError, ValueError, ZeroDivisionError):
        return {}


def report(results: list[TuneResult], *, command: str, tuning_set: str, files: list[Path],
           csv_dir: str) -> str:
    """The text of tuning.md."""
    from fjmj import deps

    episodes = sorted({n for r in results for n in r.trials[0][2].episodes.values()}) \
        if results and results[0].trials else []
    lines = [
        "# Gain tuning", "",
        f"Generated by `{command}`; do not edit by hand. Versions: "
        f"{deps.describe(deps.versions())}.", "",
        f"Every entry is tuned with the same budget, sampler and seed on `{tuning_set}` "
        f"({len(files)} scenarios: {', '.join(f'`{f.stem}`' for f in files)}; "
        f"{'/'.join(map(str, episodes))} episodes each, drawn from their `[episodes]` "
        "tables, the same for every trial), never on the leaderboard's suite. The search "
        "space of each entry is what its gains dataclass declares (`fjmj.search.Search`); "
        "trial 0 is the entry as published. The objective: "
        f"{OBJECTIVE_RULE}. The best trial is the earliest with the smallest objective. "
        "Parameter importances are Optuna's (fANOVA).", "",
        "| entry | sampler | budget | seed | trials | as published | tuned | best trial | "
        "worst scenario | wall |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        number, _, ev = r.best_trial
        lines.append(f"| {r.entry.name} | {r.sampler} | {r.budget} | {r.seed} | "
                     f"{len(r.trials)} | {r.trials[0][2].objective:.4g} | {ev.objective:.4g} | "
                     f"{number} | {ev.worst} | {r.seconds:.0f} s |")
    lines.append("")
    for r in results:
        number, values, ev = r.best_trial
        lines += [f"## {r.entry.name}", "",
                  f"Budget {r.budget}, sampler {r.sampler}, seed {r.seed}: best trial {number} "
                  f"(objective {ev.objective:.4g}, worst scenario `{ev.worst}`); all trials "
                  f"in [{csv_dir}/{slug(r.entry.name)}.csv]({csv_dir}/{slug(r.entry.name)}.csv)"
                  ".", ""]
        imp = importances(r)
        published_values = r.trials[0][1]
        lines += ["| key | search range | as published | tuned | importance |",
                  "|---|---|---|---|---|"]
        for key, s in r.space.items():
            scale = "log" if s.log else "linear"
            lines.append(f"| {key} | [{s.low:g}, {s.high:g}] ({scale}) | "
                         f"{published_values[key]:.4g} | {values[key]:.4g} | "
                         f"{imp.get(key, float('nan')):.2f} |")
        lines += ["", "| scenario | as published: median score, completed | tuned |",
                  "|---|---|---|"]
        first = r.trials[0][2]
        for s in sorted(ev.medians):
            lines.append(f"| {s} | {first.medians[s]:.4g}, {first.completed[s]}/"
                         f"{first.episodes[s]} | {ev.medians[s]:.4g}, {ev.completed[s]}/"
                         f"{ev.episodes[s]} |")
        lines.append("")
    return "\n".join(lines)
