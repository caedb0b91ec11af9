"""One recorded run of a scenario: MCAP written while it runs, Rerun written from its arrays."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fjmj import deps, runner
from fjmj.recording import background, columns
from fjmj.recording.mcap.recorder import McapRecorder
from fjmj.runner import RunResult

#: How `record_scenario` writes: in a forked writer process, or in the run's own process.
WRITERS = ("process", "inline")


def metadata(scen, *, plant: str) -> dict[str, dict[str, str]]:
    """The MCAP metadata records of a run of `scen` (all values are strings)."""
    rec = scen.record
    return {
        "fjmj.scenario": {"name": scen.name, "path": scen.source, "text": scen.text,
                          "overrides": json.dumps(list(scen.overrides)),
                          "controller_table": json.dumps(scen.controller_table)},
        "fjmj.model": {"mjcf": scen.mjcf_xml()},
        "fjmj.versions": deps.versions(),
        "fjmj.run": {
            "seed": str(scen.run.seed), "plant": plant, "n": str(scen.params.n),
            "control_period": repr(scen.run.control_period),
            "timestep": repr(scen.plant.timestep), "duration": repr(scen.run.duration),
            "controller": scen.controller_kind, "display_rate": repr(rec.display_rate),
            "view_rate": repr(rec.view_rate),
            "measurement_delay": str(scen.run.measurement_delay),
            "params": json.dumps(scen.params.to_dict()),
        },
    }


def result_metadata(result: RunResult) -> dict[str, str]:
    """The closing ``fjmj.result`` record."""
    return {"status": result.status, "message": result.message,
            "violation": json.dumps(result.violation and result.violation.as_dict()),
            "wall_time": repr(result.wall_time),
            "n_samples": str(result.n_samples)}


@dataclass(frozen=True, eq=False)
class RecordedRun:
    """A finished run and the files it wrote."""

    result: RunResult
    mcap: Path | None  # run.mcap, if recorded
    rrd: Path | None  # run.rrd, if recorded
    record_time: float  # s, wall time spent closing the MCAP and writing the .rrd
    block_time: float = 0.0  # s, wall time of the recorder's per-block writes during the loop


def record_scenario(scen, out: str | Path, *, plant: str | None = None,
                    outputs: tuple[str, ...] | None = None,
                    progress: Callable[[float], None] | None = None,
                    engine: str | None = None,
                    notify: Callable[[str], None] | None = None,
                    writer: str | None = None) -> RecordedRun:
    """Run `scen`, writing ``out/run.mcap`` (and ``out/run.rrd``) while it runs.

    `engine` and `notify` go to `runner.run_closed_loop` (None: compiled where it exists).
    `writer`: "process" (a forked writer process encodes and writes each block on another
    core while the loop runs on, `background.BackgroundRecorder`) or "inline" (the MCAP in
    this process at each block, the .rrd from the arrays after the run); None: "process" where
    a process can be forked (`background.available`). Both write the same files.
    """
    import time

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    outputs = scen.record.outputs if outputs is None else outputs
    if writer not in (None, *WRITERS):
        raise ValueError(f"writer: expected one of {WRITERS}, got {writer!r}")
    # A stale recording of an earlier run in the same folder must not pass for this one: the
    # writer process removes it before it writes (here, if there is none).
    stale = tuple(out / name for name in ("run.mcap", "run.mcap.partial", "run.rrd",
                                          "run.rrd.partial"))
    kind = plant or scen.plant.kind
    wants_mcap, wants_rrd = "mcap" in outputs, "rrd" in outputs
    recorder = background_recorder = None
    on_block = None
    if wants_mcap or wants_rrd:
        controller = scen.build_controller()
        shapes = controller.diagnostic_shapes()
        layout = columns.specs(runner.allocate(0, scen.params.n, shapes), scen.params.n,
                               controller.diagnostic_units())
    if (wants_mcap or wants_rrd) and (writer or ("process" if background.available()
                                                 else "inline")) == "process":
        control_period = scen.run.control_period
        mcap_spec = background.McapSpec(
            path=out / "run.mcap", params=scen.params, layout=layout,
            control_period=control_period, display_rate=scen.record.display_rate,
            view_rate=scen.record.view_rate,
            metadata=metadata(scen, plant=kind)) if wants_mcap else None
        rrd_spec = background.RrdSpec(
            path=out / "run.rrd", params=scen.params,
            shapes={s.key: s.shape for s in layout}, dt=control_period, name=scen.name,
            scenario_text=scen.text, view_rate=scen.record.view_rate) if wants_rrd else None
        background_recorder = background.BackgroundRecorder(
            layout, block_rows=max(1, round(1.0 / control_period)),
            total_steps=round(scen.run.duration / control_period), mcap=mcap_spec,
            rrd=rrd_spec, stale=stale)
        on_block = background_recorder.write_block
    else:
        for path in stale:
            path.unlink(missing_ok=True)
        if wants_mcap:
            recorder = McapRecorder(out / "run.mcap", params=scen.params, layout=layout,
                                    control_period=scen.run.control_period,
                                    display_rate=scen.record.display_rate,
                                    view_rate=scen.record.view_rate,
                                    metadata=metadata(scen, plant=kind))
            on_block = recorder.write_block
    try:
        result = scen.simulate(plant=plant, progress=progress, on_block=on_block,
                               engine=engine, notify=notify)
    except BaseException:
        if recorder is not None:
            recorder.abort()
        if background_recorder is not None:
            background_recorder.abort()
        raise
    start = time.perf_counter()
    if background_recorder is not None:
        try:
            mcap, rrd = background_recorder.close(result_metadata(result), result.status,
                                                  result.message)
        except BaseException:
            background_recorder.abort()
            raise
        return RecordedRun(result=result, mcap=mcap, rrd=rrd,
                           record_time=time.perf_counter() - start,
                           block_time=background_recorder.block_time)
    mcap = recorder.close(result_metadata(result)) if recorder else None
    block_time = recorder.block_time if recorder else 0.0
    rrd = None
    if wants_rrd:
        from fjmj.recording.rerun.writer import write_rrd  # rerun-sdk: ~0.5 s to import

        rrd = write_rrd(result, scen.params, out / "run.rrd", name=scen.name,
                        scenario_text=scen.text, view_rate=scen.record.view_rate)
    return RecordedRun(result=result, mcap=mcap, rrd=rrd,
                       record_time=time.perf_counter() - start, block_time=block_time)


def write_recordings(scen, result: RunResult, out: Path, *, outputs: tuple[str, ...],
                     records: dict[str, dict[str, str]] | None = None) -> dict:
    """Write the recordings among `outputs` ("mcap", "rrd"; others are left to the caller)
    of a finished run of `scen` from its arrays, in this process, as `record_scenario` writes
    them; `records` adds to the MCAP's metadata records (record name -> its entries). Returns the
    names written: {"mcap": "run.mcap" or None, "rrd": "run.rrd" or None}."""
    files: dict = {"mcap": None, "rrd": None}
    if "mcap" in outputs:
        meta = metadata(scen, plant=result.plant)
        for record, entries in (records or {}).items():
            meta.setdefault(record, {}).update(entries)
        recorder = McapRecorder(out / "run.mcap", params=scen.params,
                                layout=columns.specs(result.arrays, scen.params.n),
                                control_period=result.dt, display_rate=scen.record.display_rate,
                                view_rate=scen.record.view_rate, metadata=meta)
        block = max(1, round(1.0 / result.dt))  # one simulated second, as `record_scenario`
        try:
            for start in range(0, result.n_samples, block):
                recorder.write_block(result.arrays, start, min(result.n_samples, start + block))
        except BaseException:
            recorder.abort()
            raise
        files["mcap"] = recorder.close(result_metadata(result)).name
    if "rrd" in outputs:
        from fjmj.recording.rerun.writer import write_rrd  # rerun-sdk: ~0.5 s to import

        files["rrd"] = write_rrd(result, scen.params, out / "run.rrd", name=scen.name,
                                 scenario_text=scen.text,
                                 view_rate=scen.record.view_rate).name
    return files
