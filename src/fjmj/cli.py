"""Command-line front end: a thin argparse layer over functions that the tests call directly."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

from fjmj import portable

portable.pin_dispatch()  # before numpy is imported (fjmj.portable)

from fjmj.errors import UserError, storage_message  # noqa: E402
from fjmj.interrupts import Interrupted  # noqa: E402

os.environ.setdefault("MUJOCO_GL", "disable")


def cmd_check(args: argparse.Namespace) -> int:
    """Run the analytic-vs-MuJoCo cross-check; exit 1 if any check fails."""
    from fjmj import crosscheck

    results = crosscheck.run_all(seed=args.seed, n_random=args.n_random, fast=args.fast)
    if args.json:
        print(json.dumps([r.as_dict() for r in results], indent=2))
    else:
        print(crosscheck.format_table(results))
    return 0 if all(r.passed for r in results) else 1


def _params_from_args(args: argparse.Namespace):
    from fjmj.params import PRESETS

    if args.preset not in PRESETS:
        raise UserError(f"--preset: unknown preset {args.preset!r}; known: {sorted(PRESETS)}")
    try:
        return PRESETS[args.preset](
            mass_distribution=args.mass_distribution,
            zero_angle=args.zero_angle,
            rotor_placement=args.placement,
        )
    except ValueError as exc:
        raise UserError(f"--preset {args.preset}: {exc}") from None


def _write_output(flag: str, output: str, text: str) -> None:
    """Write `text` to the file `output` (named by `flag`) atomically, or a one-line UserError
    naming what is wrong with the path."""
    from fjmj.errors import check_output_path, one_line
    from fjmj.summary import write_text

    path = check_output_path(output, flag)
    shown = f"{flag} {one_line(output, 120)}"
    try:
        write_text(path, text)
    except OSError as exc:
        raise UserError(f"{shown}: cannot write: {exc.strerror or exc}") from None


def cmd_export_model(args: argparse.Namespace) -> int:
    """Write the MJCF of a preset, or of a scenario's robot and plant."""
    import math

    from fjmj import mjcf
    from fjmj.scenario import MAX_TIMESTEP

    if args.scenario is not None:
        xml = _load(args.scenario, []).mjcf_xml()
    else:
        params = _params_from_args(args)
        if not (math.isfinite(args.timestep) and 0 < args.timestep <= MAX_TIMESTEP):
            raise UserError(f"--timestep: expected a finite value > 0 s and <= "
                            f"{MAX_TIMESTEP:g} s, got {args.timestep}")
        xml = mjcf.to_xml_string(params, timestep=args.timestep, integrator=args.integrator)
    if args.output in (None, "-"):
        sys.stdout.write(xml)
    else:
        _write_output("-o", args.output, xml)
        print(f"wrote {args.output}", file=sys.stderr)
    return 0


def _load(path: str, overrides: list[str], plugin: str | None = None):
    from fjmj.scenario import load_scenario

    return load_scenario(path, overrides=overrides, plugin=plugin)


def cmd_scenarios(args: argparse.Namespace) -> int:
    """List the shipped scenarios: the names `fjmj run NAME` accepts, and what each is."""
    from fjmj import data

    table = data.shipped()
    width = max(map(len, table))
    for name, path in table.items():
        print(f"{name:<{width}}  {data.summary(path)}")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """Check a scenario file without running it; its controller is built (the factory of a
    plug-in called, its diagnostics table checked) as a run would."""
    scen = _load(args.scenario, args.set, args.controller)
    controller = scen.build_controller()
    controller.diagnostic_shapes()
    controller.diagnostic_units()
    print(f"{args.scenario}: ok ({scen.params.n} links, {scen.plant.kind} plant, "
          f"controller {scen.controller_kind}, {scen.run.duration:g} s)")
    return 0


def run_to_dir(scen, out: Path, *, plant: str | None = None, show_progress: bool = True,
               engine: str | None = None) -> dict:
    """`pipeline.run` into the claimed folder `out` with a progress bar and its timings;
    summary.json's content.

    Raises:
        outdir.OutputError: `out` cannot be used (see `outdir.claim`).
        interrupts.Interrupted: a signal before the loop started.
    """
    from tqdm import tqdm

    from fjmj import deps, pipeline
    from fjmj.errors import check_name_length

    check_name_length(out, "--out")
    _warn("run", deps.other_mujoco(Path(out) / "summary.json", f"the earlier run in {out}"))
    bars: list = []  # the bar, made at the run's first progress (after the folder's claim)
    state = {"last": 0.0}

    def bar():
        if not bars:
            bars.append(tqdm(total=scen.run.duration, unit="sim s", disable=not show_progress,
                             bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s "
                                        "[{elapsed}<{remaining}, {postfix}]"))
        return bars[0]

    def progress(t: float) -> None:
        bar().update(t - state["last"])
        state["last"] = t
        elapsed = bar().format_dict["elapsed"] or 1e-9
        bar().set_postfix_str(f"RTF {t / elapsed:.2f}x")

    def notify(message: str) -> None:
        if show_progress:
            bar().write(message, file=sys.stderr)

    try:
        return pipeline.run(scen, out, plant=plant, engine=engine, progress=progress,
                            notify=notify, claim=True, timings=True).summary
    finally:
        for made in bars:
            made.close()


def cmd_run(args: argparse.Namespace) -> int:
    """Run a scenario headless; exit 0 whatever the physical outcome (3 with --strict), 2
    when a plug-in controller broke the protocol (status controller_error, files finished).

    SIGINT and SIGTERM end the run alike (`fjmj.interrupts`): the loop stops at its next step
    boundary and every output is finished (summary.json says ``interrupted``; a signal that
    comes while the outputs are finished, or a second one, is ignored); the exit code is then
    130 after SIGINT and 143 after SIGTERM (128 + the signal's number), whatever the status.
    A signal before the loop starts stops at once with the same code and writes nothing.
    SIGKILL leaves ``run.mcap.partial`` in the output folder (no summary.json) for
    ``fjmj recover``. A second run into a folder in use exits 2 (`outdir.claim`).
    """
    from fjmj import interrupts

    with interrupts.handled() as stop:
        try:
            scen = _load(args.scenario, args.set, args.controller)
            if args.plant is not None:
                scen.check_plant(args.plant)  # before the output folder is touched
            if args.engine == "compiled" and scen.run.controller_budget is not None:
                raise UserError("--engine compiled: run.controller_budget times each "
                                "controller call, which needs the numpy path; give one of them")
            out = Path(args.out) if args.out else Path("runs") / scen.name
            summary = run_to_dir(scen, out, plant=args.plant, show_progress=not args.quiet,
                                 engine=args.engine)
        finally:
            interrupts.ignore_at_exit()  # registered after the writer's stop: runs first
        from fjmj.metrics import fmt

        met = summary["metrics"]
        print(f"{scen.name} ({scen.controller_kind}, {summary['engine']} engine): "
              f"{summary['status']}: {summary['message']}")
        print(f"  RMS |z1| (t >= {met['settle']:g} s) "
              f"{fmt(met['rms_z1_after_settle'], '.4g')} rad, "
              f"max {fmt(met['max_abs_z1_after_settle'], '.4g')} rad, final |d - d̂| "
              f"{fmt(met['observer_error_final'], '.4g')} N·m, max |u| "
              f"{fmt(met['max_abs_u'], '.4g')} N·m, real-time factor "
              f"{met['real_time_factor']:.2f}")
        written = [name for name in (summary["outputs"]["mcap"], summary["outputs"]["rrd"])
                   if name]
        written += ["summary.json"] + (["figures/"] if summary["outputs"]["figures"] else [])
        print(f"  wrote {', '.join(str(out / w) for w in written)}", flush=True)
    if stop.signum is not None:
        return 128 + stop.signum
    if summary["status"] == "controller_error":  # a plug-in broke the protocol: its message
        print(f"fjmj run: error: {summary['message']}", file=sys.stderr)
        return 2
    if args.strict and summary["status"] != "completed":
        return 3
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the suite × entries × episodes and write the leaderboard."""
    import shlex

    from fjmj import bench, data, outdir

    files = bench.suite_files(args.suite)  # the shipped suite when None
    gains = None if args.gains is None else (data.TUNED if args.gains == "" else args.gains)
    tuned = bench.tuned_entries(gains) if gains is not None else []
    names = [c.strip() for c in args.controllers.split(",") if c.strip()] \
        if args.controllers is not None else None
    chosen = bench.entries(names, args.controller, tuned)
    out = Path(args.out)
    planned = bench.plan(files, chosen, episodes=args.episodes, seed=args.seed, out=out,
                         record=args.record)
    bench.check_executor(args.jobs, args.executor, args.address)
    args.jobs = _capped_jobs("bench", args)
    with outdir.claim(out, outdir.BENCH, keep=args.resume):  # after every check
        result = bench.run_bench(planned, out=out, jobs=args.jobs, executor=args.executor,
                                 address=args.address, resume=args.resume, quiet=args.quiet)
        if result.interrupted:
            again = shlex.join(["fjmj", *args.argv] + ([] if args.resume else ["--resume"]))
            print(f"fjmj bench: interrupted after {len(result.rows)} of {len(planned.jobs)} "
                  f"runs (kept in {out / 'results.jsonl'}); nothing was ranked; `{again}` "
                  "runs the rest", file=sys.stderr)
            return 128 + (result.signum or 2)
        earlier = Path(args.against) if args.against else None
        notes = bench.compare_with(earlier, result.rows) if earlier and earlier.is_file() \
            else []
        paths = bench.write_outputs(result, out, suite=bench.suite_label(args.suite),
                                    command=args.command_line or "fjmj bench")
    print(f"{len(result.rows)} runs; wrote {paths['leaderboard']}, {paths['html'].name}, "
          f"{paths['csv'].name}, {paths['parquet'].name}, {paths['json'].name} and "
          f"{out / 'leaderboard'}/*.png")
    for note in notes:
        _warn("bench", note)
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """Tune entries with one budget, sampler and seed; write their gains files and the
    report."""
    import shlex

    from fjmj import bench, data, tune
    from fjmj.entries import slug
    from fjmj.summary import write_text

    items = [e.strip() for e in args.entries.split(",") if e.strip()]
    if not items:
        raise UserError("ENTRIES: expected entry names or plug-in paths, e.g. paper,pd_gravity")
    chosen = bench.entries([e for e in items if ":" not in e], [e for e in items if ":" in e])
    folder = Path(args.tuning_set) if args.tuning_set else data.TUNING
    if not folder.is_dir():
        raise UserError(f"--tuning-set {folder}: not a folder")
    files = sorted(folder.rglob("*.toml"))
    if not files:
        raise UserError(f"--tuning-set {folder}: no scenario files (*.toml) in it")
    for entry in chosen:  # every space, before anything runs
        tune.space_of(entry)
    if isinstance(args.jobs, bool) or args.jobs < 1:
        raise UserError(f"--jobs: expected a whole number >= 1, got {args.jobs}")
    args.jobs = _capped_jobs("tune", args)
    out = Path(args.out)
    results = []
    command = args.command_line or shlex.join(["fjmj", *args.argv])
    label = "scenarios/tuning" if args.tuning_set is None else str(args.tuning_set)
    report = Path(args.report) if args.report else out / "tuning.md"
    csv_dir = report.parent / report.stem
    for folder in (out, csv_dir):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"{folder}: cannot create: {exc.strerror}") from None
    for entry in chosen:
        def progress(number: int, objective: float, name=entry.name) -> None:
            if not args.quiet:
                print(f"{name}: trial {number}: objective {objective:.4g}", file=sys.stderr,
                      flush=True)

        result = tune.tune(entry, files, budget=args.budget, sampler=args.sampler,
                           seed=args.seed, jobs=args.jobs, episodes=args.episodes,
                           storage=args.storage, progress=progress)
        results.append(result)
        name = slug(entry.name)
        write_text(out / f"{name}.toml",
                   tune.gains_text(result, command=command, tuning_set=label))
        write_text(csv_dir / f"{name}.csv", tune.trials_csv(result))
        number, _, ev = result.best_trial
        print(f"{entry.name}: best trial {number} of {len(result.trials)}: objective "
              f"{ev.objective:.4g} (as published {result.trials[0][2].objective:.4g}); wrote "
              f"{out / (name + '.toml')}", flush=True)
    write_text(report, tune.report(results, command=command, tuning_set=label, files=files,
                                   csv_dir=csv_dir.name))
    print(f"wrote {report} and {csv_dir}/*.csv")
    return 0


def _capped_jobs(verb: str, args: argparse.Namespace) -> int:
    """--jobs, at most the cores here unless --oversubscribe (a warning line says so)."""
    from fjmj.sweep.executors import capped_jobs

    jobs, note = capped_jobs(args.jobs, oversubscribe=args.oversubscribe,
                             executor=getattr(args, "executor", "local"),
                             address=getattr(args, "address", None))
    _warn(verb, note)
    return jobs


def _warn(verb: str, note: str) -> None:
    """One warning line on stderr (nothing for an empty note)."""
    if note:
        print(f"fjmj {verb}: warning: {note}", file=sys.stderr)


def cmd_view(args: argparse.Namespace) -> int:
    """Show a recorded run in Rerun (building run.rrd from run.mcap if needed)."""
    import shlex
    import signal

    from fjmj.recording.rerun import viewer

    rrd, note = viewer.ensure_rrd(args.path, allow_damaged=args.allow_damaged)
    _warn("view", note)
    if args.save:
        print(f"wrote {viewer.save_rrd(rrd, args.save)}")
        return 0
    port, port_note = (viewer.choose_port(args.port, viewer.WEB_PORT, flag="--port")
                       if args.web else (None, ""))
    grpc, grpc_note = viewer.choose_port(args.grpc_port, viewer.GRPC_PORT, flag="--grpc-port",
                                         taken=(port,) if port else ())
    for line in (port_note, grpc_note):
        _warn("view", line)
    if args.web:
        cmd = viewer.viewer_command(rrd, web=True, port=port, grpc_port=grpc)
        ready = (port, grpc)
    else:
        cmd, ready = viewer.viewer_command(rrd, grpc_port=grpc), (grpc,)
        print(f"opening {rrd} in the Rerun viewer", flush=True)

    def opened() -> None:
        if args.web:  # the viewer runs in the browser, which the viewer API does not reach
            print(f"serving {rrd} on Rerun's web viewer: {viewer.web_url(port, grpc)}",
                  flush=True)
        else:
            _warn("view", viewer.pause_at_start(grpc))

    try:
        code = viewer.spawn_viewer(cmd, ready_ports=ready, on_ready=opened)
    except viewer.ViewerStopped as exc:
        print(f"fjmj view: stopped by {signal.Signals(exc.signum).name}; the Rerun viewer is "
              "closed", file=sys.stderr)
        return 128 + exc.signum
    if code != 0:
        advice = "its messages are above" if args.web else \
            "without a display, use --web or --save FILE.rrd"
        raise UserError(f"the Rerun viewer exited with code {code} ({shlex.join(cmd)}); "
                        f"{advice}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """Write the figure set (Figs. 2-7) of a recorded run."""
    from fjmj import plots
    from fjmj.recording import load
    from fjmj.recording.rerun.viewer import find_mcap

    rec = load(find_mcap(args.path), allow_damaged=args.allow_damaged)
    _warn("plot", rec.damage_note)
    paths = plots.plot_recording(rec, args.out)
    print(f"wrote {len(paths)} figures in {paths[0].parent if paths else args.out}")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """Turn a killed run's partial MCAP into a valid, indexed MCAP."""
    from fjmj.recording.mcap.reader import recover

    report = recover(args.file, args.output)
    tail = ("the input was complete" if report.complete
            else f"the input ended early: {report.stopped}" if report.stopped
            else "the input ended after a whole record (nothing of it was cut)")
    print(f"wrote {args.output}: {report.messages} messages, {report.blocks} full-rate blocks "
          f"({report.steps} control steps); {tail}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Reproduce the paper's Section 4: figures and the claims table."""
    from fjmj import deps
    from fjmj.reproduction import DEFAULT_SCENARIO, reproduce

    report = Path(args.out) / "reproduction.md"
    _warn("reproduce", deps.other_mujoco(report, str(report)))
    data = reproduce(args.out, scenario=args.scenario or DEFAULT_SCENARIO)
    print(data["markdown"].split("## Figures")[0])
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, its errors on one line as every user error (argparse prints its usage
    first): "fjmj VERB: error: MESSAGE (fjmj VERB --help)", exit 2. Its subparsers are this
    class too (argparse makes them of the parent's class)."""

    def error(self, message: str):
        from fjmj.errors import one_line

        self.exit(2, f"{self.prog}: error: {one_line(message, 240)} ({self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser for every verb."""
    from fjmj import mjcf
    from fjmj.params import MASS_DISTRIBUTIONS, ROTOR_PLACEMENTS, ZERO_ANGLES

    parser = _Parser(prog="fjmj", description=__doc__)
    sub = parser.add_subparsers(dest="verb", required=True)

    p = sub.add_parser("check", help="cross-check the analytic model against MuJoCo")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--seed", type=int, default=0, help="seed of the random arms and states")
    p.add_argument("--n-random", type=int, default=6, choices=range(0, 8), metavar="0..7",
                   help="how many random arms (distinct n in 1..7)")
    p.add_argument("--fast", action="store_true", help="shorter rollouts")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("export-model", help="write the MJCF for a preset or a scenario")
    p.add_argument("--preset", default="paper_2link")
    p.add_argument("--placement", default="reduced", choices=ROTOR_PLACEMENTS)
    p.add_argument("--zero-angle", default="down", choices=ZERO_ANGLES)
    p.add_argument("--mass-distribution", default="point", choices=MASS_DISTRIBUTIONS)
    p.add_argument("--timestep", type=float, default=mjcf.DEFAULT_TIMESTEP, help="s")
    p.add_argument("--integrator", default="RK4", choices=mjcf.INTEGRATORS)
    p.add_argument("--scenario", default=None, help="take robot and plant from this TOML file")
    p.add_argument("-o", "--output", default=None, help="output file (default: stdout)")
    p.set_defaults(func=cmd_export_model)

    p = sub.add_parser("scenarios", help="list the shipped scenarios (fjmj run NAME runs one)")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("validate", help="check a scenario file without running it")
    p.add_argument("scenario", help="a scenario file, or a shipped scenario's name")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key, e.g. controller.H=5 (repeatable)")
    p.add_argument("--controller", default=None, metavar="MODULE:FACTORY",
                   help="run a controller from outside fjmj (package.module:factory) instead of "
                        "the scenario's; --set controller.KEY=VALUE sets its gains")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("run", help="run a scenario headless")
    p.add_argument("scenario", help="a scenario file, or a shipped scenario's name "
                                    "(fjmj scenarios lists them)")
    p.add_argument("--out", default=None, help="output folder (default runs/<scenario name>)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key, e.g. controller.H=5 (repeatable)")
    p.add_argument("--plant", choices=["mujoco", "analytic"], default=None,
                   help="run on this plant instead of the scenario's")
    p.add_argument("--controller", default=None, metavar="MODULE:FACTORY",
                   help="run a controller from outside fjmj (package.module:factory) instead of "
                        "the scenario's; --set controller.KEY=VALUE sets its gains")
    p.add_argument("--engine", choices=["numpy", "compiled"], default=None,
                   help="the loop's path (default: compiled where the controller has one; a "
                        "controller without one runs on numpy)")
    p.add_argument("--strict", action="store_true", help="exit 3 unless the run completed")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("bench", help="run the suite × entries × episodes, write a leaderboard")
    p.add_argument("--suite", default=None,
                   help="folder of scenario files (default: the shipped suite)")
    p.add_argument("--controllers", default=None, metavar="A,B,...",
                   help="comma-separated entries or controller kinds (default: every shipped "
                        "controller, the paper law's ablations and every --gains entry)")
    p.add_argument("--controller", action="append", default=[], metavar="MODULE:FACTORY",
                   help="add a controller from outside fjmj (repeatable)")
    p.add_argument("--gains", nargs="?", const="", default=None, metavar="DIR",
                   help="add a tuned entry per gains file in DIR (what fjmj tune writes; "
                        "without DIR: the shipped tuned gains)")
    p.add_argument("--episodes", type=int, default=None, metavar="N",
                   help="episodes per scenario (default: each scenario's [episodes] count; "
                        "1: each scenario once as written)")
    p.add_argument("--seed", type=int, default=0, help="root seed of the episodes' draws")
    p.add_argument("--jobs", type=int, default=1, help="processes (the results do not depend "
                                                       "on it)")
    p.add_argument("--executor", default="local", choices=["local", "ray"],
                   help="where runs execute (as fjmj sweep)")
    p.add_argument("--oversubscribe", action="store_true",
                   help="start --jobs processes even beyond the cores available")
    p.add_argument("--address", default=None, help="a Ray cluster to join (--executor ray)")
    p.add_argument("--resume", action="store_true",
                   help="keep the runs of OUT/results.jsonl and run only the missing ones")
    p.add_argument("--out", default="runs/bench", help="output folder")
    p.add_argument("--record", action="store_true", help="write MCAP and Rerun files per run")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--against", default=None, metavar="RESULTS.json",
                   help="earlier results to compare with: warns when they came from another "
                        "MuJoCo and counts the rows that differ")
    p.add_argument("--command-line", default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_bench)

    from fjmj import tune

    p = sub.add_parser("tune", help="tune entries' gains on the tuning set, one budget for all")
    p.add_argument("entries", metavar="ENTRY[,ENTRY...]",
                   help="entries (e.g. paper,pd_gravity) or plug-in paths (module:factory)")
    p.add_argument("--budget", type=int, required=True, help="evaluations per entry")
    p.add_argument("--sampler", default="tpe", choices=tune.SAMPLERS,
                   help="Optuna's sampler (grid: floor(N^(1/d)) points per dimension)")
    p.add_argument("--seed", type=int, default=0, help="the sampler's and the episodes' seed")
    p.add_argument("--jobs", type=int, default=1, help="processes for each trial's episodes")
    p.add_argument("--oversubscribe", action="store_true",
                   help="start --jobs processes even beyond the cores available")
    p.add_argument("--storage", default=None, metavar="URL",
                   help="an Optuna storage, e.g. sqlite:///tune.db: resumes a study")
    p.add_argument("--tuning-set", default=None, metavar="DIR",
                   help="folder of tuning scenarios (default: the shipped scenarios/tuning)")
    p.add_argument("--episodes", type=int, default=None, metavar="N",
                   help="episodes per tuning scenario (default: each one's [episodes] count)")
    p.add_argument("--out", default="runs/tune", help="folder for the gains files")
    p.add_argument("--report", default=None, metavar="FILE.md",
                   help="the report (default OUT/tuning.md); every trial goes to a CSV in the "
                        "folder named after it")
    p.add_argument("--quiet", action="store_true", help="no per-trial progress")
    p.add_argument("--command-line", default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_tune)

    from fjmj import sweep

    p = sub.add_parser("sweep", help="seeded Monte Carlo and grid sweeps over any scenario key")
    sweep.add_arguments(p)
    p.set_defaults(func=sweep.cmd_sweep)

    from fjmj.recording.rerun import viewer

    damaged_help = ("read an MCAP that fails its CRC checks by skipping the damaged chunks "
                    "(their steps are NaN; a warning says which)")
    p = sub.add_parser("view", help="show a recorded run in Rerun")
    p.add_argument("path", help="run folder, run.mcap or run.rrd")
    p.add_argument("--save", default=None, metavar="FILE.rrd",
                   help="write the Rerun recording to FILE.rrd instead of opening a viewer")
    p.add_argument("--web", action="store_true",
                   help="serve Rerun's web viewer on 127.0.0.1 and print its URL")
    p.add_argument("--port", type=int, default=None,
                   help=f"web viewer (HTTP) port, with --web (default {viewer.WEB_PORT}; a free "
                        "port if that one is in use)")
    p.add_argument("--grpc-port", type=int, default=None,
                   help=f"port of the viewer's gRPC server (the web viewer reads the recording "
                        f"from it; default {viewer.GRPC_PORT}; a free port if that one is in "
                        "use)")
    p.add_argument("--allow-damaged", action="store_true", help=damaged_help)
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("plot", help="write the figure set (Figs. 2-7) of a recorded run")
    p.add_argument("path", help="run folder or .mcap")
    p.add_argument("--out", default=None, help="folder for the PNGs (default: figures/ beside)")
    p.add_argument("--allow-damaged", action="store_true", help=damaged_help)
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("recover", help="restore a killed run's partial MCAP")
    p.add_argument("file", help="e.g. runs/NAME/run.mcap.partial")
    p.add_argument("-o", "--output", required=True, help="the recovered .mcap")
    p.set_defaults(func=cmd_recover)

    p = sub.add_parser("reproduce", help="reproduce the paper's Section 4 (figures + claims)")
    p.add_argument("--out", default="docs", help="folder for reproduction.md and figures/")
    p.add_argument("--scenario", default=None, help="default scenarios/paper_2link.toml")
    p.set_defaults(func=cmd_reproduce)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fjmj`` console script; returns the exit code."""
    from fjmj import deps

    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except (KeyboardInterrupt, Exception) as exc:  # a signal in the start-up (interrupts.early)
        signum = _signalled(exc)
        if signum is None:
            raise
        return _interrupted(None, signum)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # as given, for the reports
    try:
        deps.check(extras=("ray",) if getattr(args, "executor", None) == "ray" else ())
        return int(args.func(args))
    except UserError as exc:
        print(f"fjmj {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:  # fjmj run: SIGINT or SIGTERM before its loop started
        print(f"fjmj {args.verb}: interrupted by {exc} before the loop started; nothing was "
              "written", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt as exc:  # interrupts.Signalled (the console script), or Ctrl-C
        return _interrupted(args.verb, int(getattr(exc, "signum", signal.SIGINT)))
    except OSError as exc:
        message = storage_message(exc)  # a full or read-only file system: the user's to fix
        if message is None:
            return _internal(args, exc)
        print(f"fjmj {args.verb}: error: {message}", file=sys.stderr)
        if os.environ.get("FJMJ_DEBUG"):
            raise
        return 2
    except Exception as exc:
        return _internal(args, exc)


def _interrupted(verb: str | None, signum: int) -> int:
    """A command that a signal ended outside its own handling (the start-up, before `verb` is
    known: None; its set-up, or the writing of its tables): one line, exit 128 + the signal's
    number. A sweep or bench says how to go on: its journal keeps every finished run, and
    --resume writes the tables from it."""
    how = ("; the same command with --resume goes on from its journal and writes its tables"
           if verb in ("sweep", "bench") else "")
    who = f"fjmj {verb}" if verb else "fjmj"
    print(f"{who}: interrupted by {signal.Signals(signum).name}{how}", file=sys.stderr)
    return 128 + signum


def _signalled(exc: BaseException) -> int | None:
    """The signal behind `exc`: a KeyboardInterrupt's (`interrupts.Signalled` has its number;
    Ctrl-C is SIGINT), or one that another exception came from (an import that a signal cut
    short fails with ImportError); None for any other error."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, KeyboardInterrupt):
            return int(getattr(exc, "signum", signal.SIGINT))
        exc = exc.__cause__ or exc.__context__
    return None


def _internal(args: argparse.Namespace, exc: Exception) -> int:
    """An internal error (a bug): its first line, exit 1; FJMJ_DEBUG=1 raises it (the
    traceback, and the writer process's, which a WriterError's later lines hold). An error
    that a signal caused is that signal's exit instead (128 + its number)."""
    signum = _signalled(exc)
    if signum is not None:
        return _interrupted(args.verb, signum)
    first = str(exc).split("\n", 1)[0]
    print(f"fjmj {args.verb}: internal error: {type(exc).__name__}: {first}", file=sys.stderr)
    if os.environ.get("FJMJ_DEBUG"):
        raise exc
    return 1


def entry() -> None:
    """The ``fjmj`` console script (and ``python -m fjmj.cli``): `main`, then a quick exit.

    After the exit handlers (the recording writer's stop, multiprocessing's and Ray's
    finalizers) the process ends without the interpreter's teardown of its modules (numba,
    LLVM, matplotlib: about 0.3 s of a 3 s `fjmj run`), unless a non-daemon thread is still
    running, which a normal exit would wait for. Every file fjmj writes is closed by then.
    """
    import atexit
    import threading

    from fjmj import interrupts, stdio

    interrupts.early()
    try:
        refused = stdio.guard()
        if refused is not None:
            print(f"fjmj: error: {refused}", file=sys.stderr)
            stdio.flush()
            os._exit(2)
        interrupts.console()
        code = main()
        interrupts.ignore_now()  # the command is over: a later signal changes nothing
    except KeyboardInterrupt as exc:  # a signal between two of main's own handlers
        interrupts.ignore_now()
        code = _interrupted(None, _signalled(exc) or signal.SIGINT)
    others = [t for t in threading.enumerate()
              if t is not threading.current_thread() and not t.daemon]
    if others:
        stdio.flush()
        sys.exit(code)
    atexit._run_exitfuncs()
    stdio.flush()
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
