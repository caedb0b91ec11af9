"""One run of a scenario, from the scenario to its folder: plant + controller → writers →
metrics → summary → figures.

`run` runs a scenario and writes its folder; `write` writes the folder of a run that was
stepped elsewhere (an environment's episode). ``fjmj run`` (`fjmj.cli`), the workers of
``fjmj sweep``, ``fjmj bench`` and ``fjmj tune`` (`fjmj.sweep.executors.run_one`) and the
environments' recorder (`fjmj.envs.recording`) all go through them, so a run's folder is the
same whoever made it: the recordings of `Finished.outputs`, figures/ when asked for, and
summary.json, written last, so that a folder with summary.json holds one complete run.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fjmj import metrics
from fjmj.recording.writer import WRITERS, formats
from fjmj.runner import RunResult, Status

#: Every TRACE_STRIDE-th control step goes into trace.npz (the leaderboard's figures).
TRACE_STRIDE = 10


@dataclass(frozen=True, eq=False)
class Finished:
    """A finished run and what was written of it.

    Attributes:
        result: the run.
        metrics: its metrics.
        summary: summary.json's content (also when no folder was written).
        folder: where it was written (None: nowhere).
    """

    result: RunResult
    metrics: metrics.Metrics
    summary: dict
    folder: Path | None


def run(scen, out: str | Path | None, *, outputs: tuple[str, ...] | None = None,
        plant: str | None = None, engine: str | None = None,
        progress: Callable[[float], None] | None = None,
        notify: Callable[[str], None] | None = None, claim: bool = False,
        timings: bool = False, trace: bool = False, finish_interrupted: bool = True) -> Finished:
    """Run `scen` and write its folder `out`.

    Args:
        scen: the scenario.
        out: the run's folder (None: write nothing; the run is only simulated).
        outputs: what to write of "mcap", "rrd", "figures" (None: the scenario's
            ``[record] outputs``); summary.json always.
        plant, engine, progress, notify: as `runner.run_closed_loop` takes them.
        claim: claim `out` first (`outdir.claim`: checked, locked against a second run into
            it, emptied of an earlier run's outputs); a signal or a `UserError` before the
            loop ran then leaves nothing behind.
        timings: put the run's timings (s) in the summary: compile (compile_source says
            "compiled", "cache" or "memory", null on the numpy path), loop (with the
            recorder's per-block work), recording (that work plus finishing the files),
            recording_close, figures and total.
        trace: also write trace.npz, |z1| every TRACE_STRIDE-th step.
        finish_interrupted: a run ended by a signal (status ``interrupted``) is finished and
            written like any other; False: nothing is written and KeyboardInterrupt is raised
            (a sweep's worker: the run has no row and runs again on --resume).

    Raises:
        outdir.OutputError: `out` cannot be claimed.
        interrupts.Interrupted: a signal before the loop started.
        KeyboardInterrupt: an interrupted run, with `finish_interrupted` False.
    """
    from fjmj import figure_process, interrupts, outdir
    from fjmj.errors import UserError

    outputs = tuple(scen.record.outputs if outputs is None else outputs)
    folder = None if out is None else Path(out)
    if folder is None:
        outputs = ()
    claim = claim and folder is not None
    # Forked first (a small process yet): it imports matplotlib on the other core while this
    # one starts the run.
    with figure_process.started("figures" in outputs) as drawer, \
            contextlib.ExitStack() as claimed:
        if claim:
            existed = folder.exists()
            folder = claimed.enter_context(outdir.claim(folder))
        began = time.perf_counter()
        try:
            result, files, record_times = _record(scen, folder, outputs, plant=plant,
                                                  engine=engine, progress=progress,
                                                  notify=notify)
        except (interrupts.Interrupted, UserError):  # the loop never ran: nothing is kept
            if claim:
                outdir.clear(folder)
                if not existed:
                    with contextlib.suppress(OSError):
                        folder.rmdir()
            raise
        if result.status == Status.INTERRUPTED and not finish_interrupted:
            raise KeyboardInterrupt
        times = {"compile": result.compile_time, "compile_source": result.compile_source,
                 "loop": result.wall_time, **record_times} if timings else None
        return _finish(scen, result, folder, outputs, files, drawer, began=began, times=times,
                       trace=trace)


def _record(scen, out: Path | None, outputs: tuple[str, ...], *, plant, engine, progress,
            notify) -> tuple[RunResult, dict, dict]:
    """The run, recorded into `out` as `outputs` ask: (its result, the names of the files
    written, by format, the recording's timings)."""
    names = {name: None for name in WRITERS}
    if out is None or not formats(outputs):
        result = scen.simulate(plant=plant, progress=progress, engine=engine, notify=notify)
        return result, names, {"recording": 0.0, "recording_close": 0.0}
    from fjmj.recording.session import record_scenario

    recorded = record_scenario(scen, out, plant=plant, outputs=outputs, progress=progress,
                               engine=engine, notify=notify)
    return (recorded.result, {**names, **{k: p.name for k, p in recorded.files.items()}},
            {"recording": recorded.block_time + recorded.record_time,
             "recording_close": recorded.record_time})


def write(scen, result: RunResult, out: str | Path, *, outputs: tuple[str, ...],
          records: dict[str, dict[str, str]] | None = None) -> Finished:
    """Write the folder `out` of a run that was stepped elsewhere (its `result`), as `run`
    writes one: the recordings of `outputs` from the result's arrays, figures when asked for,
    summary.json last. `records` adds to the MCAP's metadata records
    (`session.write_recordings`)."""
    from fjmj import figure_process
    from fjmj.recording.session import write_recordings

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = write_recordings(scen, result, out, outputs=outputs, records=records)
    with figure_process.started(False) as drawer:  # drawn here: there is no run to overlap
        return _finish(scen, result, out, outputs, files, drawer, began=time.perf_counter(),
                       times=None, trace=False)


def _finish(scen, result: RunResult, out: Path | None, outputs: tuple[str, ...], files: dict,
            drawer, *, began: float, times: dict | None, trace: bool) -> Finished:
    """Metrics, figures, trace.npz and summary.json (last) of a finished run."""
    from fjmj import deps
    from fjmj.summary import run_summary, write_json

    met = metrics.of_run(scen, result)
    figures = []
    figures_start = time.perf_counter()
    if out is not None and "figures" in outputs:
        figures = drawer.draw(result, out / "figures", title=scen.name)
    if times is not None:
        times = {**times, "figures": time.perf_counter() - figures_start,
                 "total": time.perf_counter() - began}
    summary = run_summary(scen, result, met, versions=deps.versions(),
                          outputs={**files, "figures": [f"figures/{p.name}" for p in figures]},
                          timings=times)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if trace:
            _write_trace(scen, result, out)
        write_json(out / "summary.json", summary)
    return Finished(result=result, metrics=met, summary=summary, folder=out)


def _write_trace(scen, result: RunResult, out: Path) -> None:
    """trace.npz: t and |z1| = ‖q - x_d‖ every TRACE_STRIDE-th control step."""
    import numpy as np

    from fjmj.summary import atomic

    n = scen.params.n
    z1 = np.linalg.norm(result["x"][:, :n] - result["ref"][:, 0, :], axis=1)
    with atomic(out / "trace.npz", suffix=".npz") as tmp:
        np.savez(tmp, t=result["t"][::TRACE_STRIDE], z1=z1[::TRACE_STRIDE])
