"""``fjmj sweep``: seeded Monte Carlo and grid sweeps over any scenario key, in processes or Ray.

Each run is a ``--set`` variant of one scenario, run by the same `Scenario.simulate` as
``fjmj run`` (see `fjmj.sweep.spec` for the seeding rules and `fjmj.sweep.executors` for where
runs execute). Rows are appended to ``results.jsonl`` as they arrive (one JSON object a line,
flushed, each with its run index and the sweep's fingerprint), so an interrupted sweep keeps
what it did and ``--resume`` runs only the missing indices. At the end (or on Ctrl-C / SIGTERM)
``results.csv``, ``results.parquet``, ``sweep.md`` and ``plots/*.png`` are written atomically
from the rows, sorted by run index.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from fjmj.sweep import stats
from fjmj.sweep.executors import EXECUTORS, load, preflight
from fjmj.sweep.journal import JOURNAL, run_journaled
from fjmj.sweep.spec import SweepError, SweepSpec, fingerprint, make_spec, plan, toml_text

__all__ = ["SweepResult", "add_arguments", "cmd_sweep", "make_spec", "run_sweep"]

#: Test hook: "K:PATH,..." makes the worker process of run K kill itself (SIGKILL) unless PATH
#: exists, creating it ("K:" with no PATH: on every attempt). Never in the main process.
KILL_ENV = "FJMJ_SWEEP_TEST_KILL"


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes:
        rows: every row so far (the journal's and this call's), sorted by run index.
        total: runs in the sweep.
        out: its folder.
        fingerprint: hash of the scenario text and the sweep's arguments.
        interrupted: True when Ctrl-C or SIGTERM stopped it (the outputs are still written).
        signum: the signal that stopped it, or None.
        paths: the files written ("csv", "parquet", "md", "journal").
        steps: control steps simulated by this call.
    """

    rows: list[dict]
    total: int
    out: Path
    fingerprint: str
    interrupted: bool = False
    paths: dict[str, Path] = field(default_factory=dict)
    steps: int = 0
    signum: int | None = None


def _kill_hook() -> dict[int, str]:
    """{run index: marker} from KILL_ENV, "K:PATH,K2:" (an empty PATH: kill every attempt)."""
    out = {}
    for item in filter(None, os.environ.get(KILL_ENV, "").split(",")):
        index, _, marker = item.partition(":")
        out[int(index)] = marker
    return out


def validate(spec: SweepSpec, jobs: list, n_entries: int) -> None:
    """Load run 0's scenario with each controller, each sampled key at its distribution's
    centre, and each grid value once, before any run starts: raises the loader's one-line
    error (a bad key, or a grid value out of range). A draw out of range is not an error here
    but an "invalid" row."""
    import numpy as np

    from fjmj.sweep.spec import base_value, draw_document

    data = draw_document(spec, jobs[0].text)
    swept = {g.key: g.texts[0] for g in spec.grids}
    for s in spec.samples:
        value, d = base_value(spec, data, s.key), s.dist
        mid = d.a if d.kind == "normal" else 0.5 * d.a + 0.5 * d.b  # a + b may overflow
        if d.kind == "scale":
            centre = (np.asarray(value, dtype=np.float64) * mid).tolist()
        elif isinstance(value, list):
            centre = np.full(np.shape(value), mid).tolist()
        else:
            centre = mid
        swept[s.key] = toml_text(centre)
    seed = [] if jobs[0].run_seed is None else [f"run.seed={jobs[0].run_seed}"]

    def check(job, changes: dict) -> None:
        values = {**swept, **changes}
        load(replace(job, overrides=(*spec.sets, *(f"{k}={v}" for k, v in values.items()),
                                     *seed)))

    for job in jobs[:n_entries]:
        check(job, {})
    for g in spec.grids:
        for text in g.texts[1:]:
            check(jobs[0], {g.key: text})


def run_sweep(spec: SweepSpec, *, out: str | Path | None = None, jobs: int = 1,
              executor: str = "local", address: str | None = None, resume: bool = False,
              quiet: bool = True, header: list[str] | None = None, plots: bool = True,
              on_row: Callable[[dict], None] | None = None) -> SweepResult:
    """Run a sweep and write its outputs; Ctrl-C/SIGTERM end it early with the outputs written.

    Args:
        spec: the sweep (`make_spec`).
        out: its folder (default runs/sweep/<scenario name>).
        jobs: worker processes (local) or CPUs of a local Ray.
        executor: "local" or "ray".
        address: a Ray cluster to join.
        resume: keep the journal's rows and run only the missing indices.
        quiet: no progress bar.
        header: lines for the top of sweep.md (the command, by default a description).
        plots: write the histograms.
        on_row: called with each new row after it is journaled (a hook for tests).

    Raises:
        UserError: bad arguments, a scenario the loader rejects, a journal from another
            sweep, or an unusable executor; all before any run starts.
    """
    from fjmj.entries import entries as chosen

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise SweepError(f"--jobs: expected a whole number >= 1, got {jobs}")
    preflight(executor, address)
    from fjmj.scenario import resolve

    try:
        text = resolve(spec.scenario).read_text()
    except OSError as exc:
        raise SweepError(f"{spec.scenario}: cannot read: {exc.strerror}") from None
    entries = chosen(list(spec.controllers)) if spec.controllers is not None else None
    todo = plan(spec, text, entries, kill=_kill_hook())
    validate(spec, todo, len(entries) if entries else 1)
    total = len(todo)
    fp = fingerprint(spec, text)
    name = Path(spec.scenario).stem
    out = Path(out) if out is not None else Path("runs") / "sweep" / name
    from fjmj import outdir

    with outdir.claim(out, outdir.SWEEP, keep=resume):  # an earlier sweep's outputs go
        ran = run_journaled(todo, out=out, fp=fp, resume=resume, executor=executor,
                            workers=jobs, address=address, quiet=quiet, on_row=on_row)
        rows, interrupted = ran.rows, ran.interrupted
        if header is None:
            header = [f"Scenario `{spec.scenario}`."]
        header = [*header, "", *_describe(spec, fp)]
        # Interrupted: the tables at once, the histograms (seconds of matplotlib) at the end.
        paths = stats.write_outputs(rows, out, title=name, total=total, header=header,
                                    plots=plots and not interrupted)
    paths["journal"] = out / JOURNAL
    return SweepResult(rows=rows, total=total, out=out, fingerprint=fp,
                       interrupted=interrupted, paths=paths, steps=ran.steps,
                       signum=ran.signum)


def _describe(spec: SweepSpec, fp: str) -> list[str]:
    """Lines of sweep.md saying what was swept and how runs were seeded."""
    from fjmj import deps

    lines = [f"- seed {spec.seed}, fingerprint `{fp}`",
             f"- versions: {deps.describe(deps.versions())}"]
    lines += [f"- grid `{g.text}`" for g in spec.grids]
    lines += [f"- sample `{s.text}`" for s in spec.samples]
    lines += [f"- runs per grid point: {spec.runs}" if spec.grids else f"- runs: {spec.runs}"]
    if spec.sets:
        lines.append("- set " + ", ".join(f"`{a}`" for a in spec.sets))
    if spec.controllers:
        lines.append("- controllers " + ", ".join(f"`{c}`" for c in spec.controllers))
    lines.append("- run.seed of each variant from its SeedSequence child"
                 if spec.seeds_run else "- run.seed as the scenario, --set or the sweep gives it")
    return lines


# --- command line ----------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``fjmj sweep`` arguments."""
    parser.add_argument("scenario", help="the scenario file, or a shipped scenario's name")
    parser.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                        help="sweep KEY over these TOML values (repeatable: the cartesian "
                             "product)")
    parser.add_argument("--sample", action="append", default=[], metavar="KEY=DIST",
                        help="draw KEY from uniform(lo,hi), normal(mu,sigma) or scale(lo,hi) "
                             "(a factor on the current value), per element of an array "
                             "(repeatable)")
    parser.add_argument("--runs", type=int, default=None,
                        help="variants with --sample, repeats of each grid point with --grid "
                             "(default 1)")
    parser.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a key for every run (repeatable)")
    parser.add_argument("--controllers", default=None, metavar="A,B,...",
                        help="run each variant with each of these fjmj bench entries or "
                             "controller kinds (default: the scenario's controller)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="worker processes, or CPUs of a local Ray (rows do not depend "
                             "on it)")
    parser.add_argument("--executor", default="local", metavar="|".join(EXECUTORS),
                        help="local processes (default) or Ray tasks")
    parser.add_argument("--oversubscribe", action="store_true",
                        help="start --jobs processes even beyond the cores available")
    parser.add_argument("--address", default=None, metavar="HOST:PORT",
                        help="join this Ray cluster (with --executor ray; default: start a "
                             "local one)")
    parser.add_argument("--out", default=None,
                        help="output folder (default runs/sweep/<scenario name>)")
    parser.add_argument("--resume", action="store_true",
                        help="keep the rows of OUT/results.jsonl and run only the missing runs")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def command_line(args: argparse.Namespace, out: Path) -> str:
    """The ``fjmj sweep`` command that reproduces `args` (writing into `out`)."""
    parts = ["fjmj", "sweep", args.scenario]
    for flag, values in (("--grid", args.grid), ("--sample", args.sample), ("--set", args.set)):
        for v in values:
            parts += [flag, v]
    if args.runs is not None:
        parts += ["--runs", str(args.runs)]
    if args.seed != 0:
        parts += ["--seed", str(args.seed)]
    if args.controllers is not None:
        parts += ["--controllers", args.controllers]
    if args.jobs != 1:
        parts += ["--jobs", str(args.jobs)]
    if args.executor != "local":
        parts += ["--executor", args.executor]
    if args.address is not None:
        parts += ["--address", args.address]
    parts += ["--out", str(out)]
    return shlex.join(parts)


def cmd_sweep(args: argparse.Namespace, *, on_row: Callable[[dict], None] | None = None) -> int:
    """Run a sweep from parsed arguments: 0 when every run is done, 128 + the signal's number
    when SIGINT (130) or SIGTERM (143) stopped it."""
    spec = make_spec(args.scenario, grid=args.grid, sample=args.sample, runs=args.runs,
                     seed=args.seed, sets=args.set, controllers=args.controllers)
    out = Path(args.out) if args.out else Path("runs") / "sweep" / Path(args.scenario).stem
    command = command_line(args, out)
    if isinstance(args.jobs, int) and args.jobs > 1:
        from fjmj.sweep.executors import capped_jobs

        args.jobs, note = capped_jobs(args.jobs, oversubscribe=args.oversubscribe,
                                      executor=args.executor, address=args.address)
        if note:
            print(f"fjmj sweep: warning: {note}", file=sys.stderr)
    result = run_sweep(spec, out=out, jobs=args.jobs, executor=args.executor,
                       address=args.address, resume=args.resume, quiet=args.quiet,
                       header=[f"Generated by `{command}`."], on_row=on_row)
    if result.interrupted:
        print(f"fjmj sweep: interrupted: {len(result.rows)} of {result.total} runs done, kept "
              f"in {result.paths['journal']}; resume with: {command} --resume",
              file=sys.stderr)
        return 128 + (result.signum or 2)
    counts: dict[str, int] = {}
    for row in result.rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    tally = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    print(f"{result.total} runs ({tally}); wrote {result.paths['csv']}, "
          f"{result.paths['parquet'].name}, {result.paths['md'].name} and "
          f"{result.out / 'plots'}/*.png")
    return 0
