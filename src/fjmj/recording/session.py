"""One recorded run of a scenario: its recordings (`writer.WRITERS`) written while it runs, or
from the arrays of a run stepped elsewhere."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fjmj import deps, runner
from fjmj.recording import background, columns
from fjmj.recording.writer import WRITERS, Target, files, formats
from fjmj.runner import RunResult

#: How `record_scenario` writes: in a forked writer process, or in the run's own process.
MODES = ("process", "inline")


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
    files: dict[str, Path]  # format (`writer.WRITERS`) -> the file written
    record_time: float  # s, wall time spent closing the files after the loop
    block_time: float = 0.0  # s, wall time of the recorder's per-block work during the loop

    @property
    def mcap(self) -> Path | None:
        """run.mcap, if recorded."""
        return self.files.get("mcap")

    @property
    def rrd(self) -> Path | None:
        """run.rrd, if recorded."""
        return self.files.get("rrd")


def target(scen, out: Path, layout: list, *, plant: str) -> Target:
    """What the writers of a run of `scen` into `out` are opened from."""
    return Target(folder=out, params=scen.params, layout=layout,
                  control_period=scen.run.control_period,
                  display_rate=scen.record.display_rate, view_rate=scen.record.view_rate,
                  metadata=metadata(scen, plant=plant), name=scen.name,
                  scenario_text=scen.text)


class InProcess:
    """The writers of `names`, opened from `target`, in this process: the same calls as a
    `background.BackgroundRecorder` (`write_block` is the runner's block callback)."""

    def __init__(self, names: tuple[str, ...], target: Target) -> None:
        self.writers = {}
        self.closed: dict[str, Path] = {}
        self.block_time = 0.0  # s, wall time of write_block
        try:
            for name in names:
                self.writers[name] = WRITERS[name].open(target)
        except BaseException:
            self.abort()
            raise

    def write_block(self, arrays: dict, start: int, stop: int) -> None:
        """Write rows start..stop-1 of every array into every file."""
        import time

        began = time.perf_counter()
        block = {key: arr[start:stop] for key, arr in arrays.items()}
        for each in self.writers.values():
            each.write_rows(block, start)
        self.block_time += time.perf_counter() - began

    def close(self, meta: dict[str, str], status: str, message: str) -> dict[str, Path]:
        """Finish every file (`Writer.close`); their paths, by format."""
        for name, each in self.writers.items():
            if name not in self.closed:
                self.closed[name] = each.close(meta, status, message)
        return dict(self.closed)

    def abort(self) -> None:
        """Abort every file not closed yet."""
        for name, each in self.writers.items():
            if name not in self.closed:
                each.abort()


def record_scenario(scen, out: str | Path, *, plant: str | None = None,
                    outputs: tuple[str, ...] | None = None,
                    progress: Callable[[float], None] | None = None,
                    engine: str | None = None,
                    notify: Callable[[str], None] | None = None,
                    writer: str | None = None) -> RecordedRun:
    """Run `scen`, writing the recordings among `outputs` (`writer.WRITERS`; None: the
    scenario's) into `out` while it runs.

    `engine` and `notify` go to `runner.run_closed_loop` (None: compiled where it exists).
    `writer`: "process" (a forked writer process encodes and writes each block on another
    core while the loop runs on, `background.BackgroundRecorder`) or "inline" (each block in
    this process, `InProcess`); None: "process" where a process can be forked
    (`background.available`). Both write the same files.
    """
    import time

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if writer not in (None, *MODES):
        raise ValueError(f"writer: expected one of {MODES}, got {writer!r}")
    names = formats(scen.record.outputs if outputs is None else outputs)
    # A stale recording of an earlier run in the same folder must not pass for this one: the
    # writer process removes it before it writes (here, if there is none).
    stale = tuple(out / name for name in files())
    recorder = None
    in_process = (writer or ("process" if background.available() else "inline")) == "inline"
    if not names or in_process:
        for path in stale:
            path.unlink(missing_ok=True)
    if names:
        controller = scen.build_controller()
        layout = columns.specs(runner.allocate(0, scen.params.n,
                                               controller.diagnostic_shapes()),
                               scen.params.n, controller.diagnostic_units())
        opened = target(scen, out, layout, plant=plant or scen.plant.kind)
        if in_process:
            recorder = InProcess(names, opened)
        else:
            control_period = scen.run.control_period
            recorder = background.BackgroundRecorder(
                layout, block_rows=max(1, round(1.0 / control_period)),
                total_steps=round(scen.run.duration / control_period), target=opened,
                names=names, stale=stale)
    try:
        result = scen.simulate(plant=plant, progress=progress,
                               on_block=recorder and recorder.write_block, engine=engine,
                               notify=notify)
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    start = time.perf_counter()
    if recorder is None:
        return RecordedRun(result=result, files={}, record_time=0.0)
    try:
        paths = recorder.close(result_metadata(result), result.status, result.message)
    except BaseException:
        recorder.abort()
        raise
    return RecordedRun(result=result, files=paths, record_time=time.perf_counter() - start,
                       block_time=recorder.block_time)


def write_recordings(scen, result: RunResult, out: Path, *, outputs: tuple[str, ...],
                     records: dict[str, dict[str, str]] | None = None) -> dict:
    """Write the recordings among `outputs` (`writer.WRITERS`; others are left to the
    caller) of a finished run of `scen` from its arrays, in this process, as `record_scenario`
    writes them (`InProcess`, one simulated second a block); `records` adds to the MCAP's
    metadata records (record name -> its entries). Returns the names written, by format
    (None: not written)."""
    names = formats(outputs)
    written: dict = {name: None for name in WRITERS}
    if not names:
        return written
    opened = target(scen, out, columns.specs(result.arrays, scen.params.n), plant=result.plant)
    for record, entries in (records or {}).items():
        opened.metadata.setdefault(record, {}).update(entries)
    recorder = InProcess(names, opened)
    block = max(1, round(1.0 / result.dt))
    try:
        for start in range(0, result.n_samples, block):
            recorder.write_block(result.arrays, start, min(result.n_samples, start + block))
        paths = recorder.close(result_metadata(result), result.status, result.message)
    except BaseException:
        recorder.abort()
        raise
    return {**written, **{name: path.name for name, path in paths.items()}}
