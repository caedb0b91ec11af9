"""The `Writer` protocol of a run's recordings and the `WRITERS` registry of their formats.

A format is one module (its writer) and one line in `WRITERS`: its name (a ``[record] outputs``
entry), its file in the run's folder and how its writer is opened from a `Target`. Every list
of outputs derives from the registry: the scenario's outputs, the files a run folder may hold
(`files`), what `session` and the writer process (`background`) write and what an environment
can record.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from fjmj.params import RobotParams
from fjmj.recording.columns import ArraySpec

#: The name a recording has while it is written (renamed to its own on `Writer.close`).
PARTIAL_SUFFIX = ".partial"


class Writer(Protocol):
    """One recording of one run, written block by block."""

    def write_rows(self, block: dict[str, np.ndarray], start: int) -> None:
        """Write a block whose arrays hold steps start, start + 1, …"""
        ...

    def close(self, meta: dict[str, str], status: str, message: str) -> Path:
        """Finish the file with the run's outcome (`session.result_metadata`, its status
        and message) and rename it into place; its path."""
        ...

    def abort(self) -> None:
        """Stop without finishing (the file stays ``.partial``, or is removed where it
        cannot be recovered)."""
        ...


@dataclass(frozen=True, eq=False)
class Target:
    """What the writers of one run are opened from.

    Attributes:
        folder: the run's folder.
        params: the robot.
        layout: the recorded arrays (`columns.specs`).
        control_period: s, one recorded step.
        display_rate: Hz, the display messages' rate.
        view_rate: Hz, the 3D view's rate.
        metadata: the MCAP's metadata records (`session.metadata`).
        name: the scenario's name.
        scenario_text: the scenario's TOML.
    """

    folder: Path
    params: RobotParams
    layout: list[ArraySpec]
    control_period: float
    display_rate: float
    view_rate: float
    metadata: dict[str, dict[str, str]]
    name: str
    scenario_text: str


@dataclass(frozen=True)
class Format:
    """One recording format.

    Attributes:
        file: its file's name in the run's folder.
        open: opens its `Writer` for a `Target`.
        recoverable: its ``.partial`` of a run that died can be recovered (kept), or not
            (removed).
    """

    file: str
    open: Callable[[Target], Writer]
    recoverable: bool


def _open_mcap(target: Target) -> Writer:
    from fjmj.recording.mcap.recorder import McapRecorder

    return McapRecorder(target.folder / "run.mcap", params=target.params, layout=target.layout,
                        control_period=target.control_period,
                        display_rate=target.display_rate, view_rate=target.view_rate,
                        metadata=target.metadata)


def _open_rrd(target: Target) -> Writer:
    from fjmj.recording.rerun.writer import RrdWriter  # rerun-sdk: ~0.5 s to import

    return RrdWriter(target.folder / "run.rrd", target.params,
                     shapes={s.key: s.shape for s in target.layout}, dt=target.control_period,
                     name=target.name, scenario_text=target.scenario_text,
                     view_rate=target.view_rate)


#: The formats, by their ``[record] outputs`` name.
WRITERS: dict[str, Format] = {
    "mcap": Format("run.mcap", _open_mcap, recoverable=True),  # `fjmj recover`
    "rrd": Format("run.rrd", _open_rrd, recoverable=False),
}


def files() -> tuple[str, ...]:
    """Every file the writers may leave in a run's folder: each format's, and its partial."""
    return tuple(name for fmt in WRITERS.values()
                 for name in (fmt.file, fmt.file + PARTIAL_SUFFIX))


def formats(outputs) -> tuple[str, ...]:
    """The formats among `outputs` (``[record] outputs`` entries), in `WRITERS`' order."""
    return tuple(name for name in WRITERS if name in outputs)
