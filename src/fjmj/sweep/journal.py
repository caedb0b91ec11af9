"""The journal of a set of runs: rows appended to ``results.jsonl`` as they arrive, resumable.

`fjmj sweep` and `fjmj bench` both run their `RunJob` lists through `run_journaled`: every
row is written to the journal (one JSON object a line, flushed, with the run index and the
fingerprint of what decides the rows) the moment it arrives, so an interrupted run keeps what
it did, and ``--resume`` runs only the indices the journal lacks.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fjmj.errors import one_line, with_filename
from fjmj.summary import strict, write_text
from fjmj.sweep.executors import execute
from fjmj.sweep.spec import RunJob, SweepError

JOURNAL = "results.jsonl"


@dataclass
class Journaled:
    """What `run_journaled` did.

    Attributes:
        rows: the journal's earlier rows and this call's, sorted by run index.
        interrupted: True when Ctrl-C or SIGTERM stopped it.
        steps: control steps simulated by this call.
        new: rows this call ran.
        signum: the signal that stopped it (SIGINT for a KeyboardInterrupt), or None.
    """

    rows: list[dict]
    interrupted: bool
    steps: int
    new: int
    signum: int | None = None


def read_journal(path: Path, fp: str, what: str = "sweep",
                 planned: set[int] | None = None) -> dict[int, dict]:
    """The rows of a journal by run index; a torn last line (a kill mid-write) is dropped and
    the file rewritten without it.

    Args:
        planned: the run indices of the plan (None: any); a row of another index is refused.

    Raises:
        SweepError: the journal cannot be read (a folder, not UTF-8), or a line is not a row
            of this fingerprint (another sweep's journal) or not a whole row (edited by hand:
            a key missing, a value of the wrong type, a run index outside the plan).
    """
    if not path.exists():
        return {}
    try:
        text = path.read_text(encoding="utf-8")
    except IsADirectoryError:
        raise SweepError(f"--resume: {path}: is a folder, not the journal") from None
    except UnicodeDecodeError as exc:
        raise SweepError(f"--resume: {path}: not UTF-8 text (byte {exc.start}); leave out "
                         "--resume to start over") from None
    except OSError as exc:
        raise SweepError(f"--resume: {path}: cannot read: {exc.strerror}") from None
    from fjmj.sweep.executors import metric_columns

    lines = text.split("\n")
    rows: dict[int, dict] = {}
    good = []
    metrics = metric_columns()  # what every row holds, computed once for the whole journal
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, RecursionError):
            if number == len(lines):  # the torn last line
                continue
            raise SweepError(f"--resume: {path}: line {number} is not JSON") from None
        if not isinstance(row, dict) or not _is_index(row.get("run")):
            raise SweepError(f"--resume: {path}: line {number} is not a {what} row")
        if row.get("fingerprint") != fp:
            raise SweepError(f"--resume: {path} belongs to another {what} (fingerprint "
                             f"{one_line(repr(row.get('fingerprint')), 40)}, this {what} {fp}); "
                             "use another --out, or leave out --resume to start over")
        why = _row_problem(row, planned, metrics)
        if why is not None:
            raise SweepError(f"--resume: {path}: line {number} is not a whole {what} row "
                             f"({why}); leave out --resume to start over")
        rows.setdefault(row["run"], {k: v for k, v in row.items() if k != "fingerprint"})
        good.append(line)
    if len(good) != sum(1 for line in lines if line.strip()):
        write_text(path, "".join(f"{line}\n" for line in good))
    return rows


def _is_index(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _row_problem(row: dict, planned: set[int] | None, metrics: list[str]) -> str | None:
    """What makes `row` other than a row `make_row` wrote for this plan (its metric columns
    `metrics`), or None."""
    if planned is not None and row["run"] not in planned:
        return f"run {one_line(repr(row['run']), 30)} is not one of the plan's runs"
    for key, kind in (("status", str), ("message", str)):
        if not isinstance(row.get(key), kind):
            return f"{key!r} must be a string"
    if not _is_index(row.get("steps")):
        return "'steps' must be a whole number >= 0"
    for col in metrics:
        value = row.get(col, None)
        if col not in row:
            return f"no {col!r}"
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            return f"{col!r} must be a number or null"
    return None


class Stopped(KeyboardInterrupt):
    """SIGTERM during `run_journaled`, raised where a KeyboardInterrupt would be."""

    signum = signal.SIGTERM


def _raise_interrupt(signum, frame):
    raise Stopped


def run_journaled(todo: list[RunJob], *, out: Path, fp: str, resume: bool,
                  executor: str = "local", workers: int = 1, address: str | None = None,
                  quiet: bool = True, unit: str = "run", what: str = "sweep",
                  on_row: Callable[[dict], None] | None = None) -> Journaled:
    """Run `todo` through `execute`, journaling every row in ``out/results.jsonl``.

    Without `resume` the journal starts empty (the caller has cleared the folder); with it,
    its rows are kept and only the missing run indices run. Ctrl-C (and SIGTERM, in the main
    thread) stops the runs; what finished stays in the journal and in the result.

    Args:
        todo: every run, each with a distinct `RunJob.index`.
        out: the folder of the journal (it exists).
        fp: the fingerprint every row carries.
        resume: keep the journal's rows.
        executor, workers, address: see `fjmj.sweep.executors.execute`.
        quiet: no progress bar.
        unit: the progress bar's unit.
        what: what the journal belongs to, in its errors ("sweep", "bench").
        on_row: called with each new row after it is journaled (a hook for tests).

    Raises:
        SweepError: a journal from another fingerprint (with `resume`).
    """
    from tqdm import tqdm

    journal = out / JOURNAL
    done = read_journal(journal, fp, what, {j.index for j in todo}) if resume else {}
    if not resume:
        journal.unlink(missing_ok=True)
    left = [j for j in todo if j.index not in done]
    new: list[dict] = []
    counted = {"steps": 0}
    bar = tqdm(total=len(done) + len(left), initial=len(done), unit=unit, disable=quiet,
               dynamic_ncols=True)
    start = time.perf_counter()
    interrupted, signum = False, None
    # Unbuffered: each row is on disk when take returns, and closing has nothing to flush
    # (on a full disk the row's own write fails, naming the journal).
    with open(journal, "ab", buffering=0) as fh:
        def take(row: dict) -> None:
            line = (json.dumps(strict({"fingerprint": fp, **row}), allow_nan=False)
                    + "\n").encode()
            try:
                view = memoryview(line)
                while view:
                    view = view[fh.write(view):]
            except OSError as exc:
                raise with_filename(exc, journal) from None
            new.append(row)
            counted["steps"] += row["steps"]
            bar.update(1)
            rate = counted["steps"] / max(time.perf_counter() - start, 1e-9)
            bar.set_postfix_str(f"{rate:.3g} steps/s, last: {row['status']}")
            if on_row is not None:
                on_row(row)

        old_term = None
        if threading.current_thread() is threading.main_thread():
            old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
        try:
            execute(left, executor=executor, workers=workers, address=address, on_row=take)
        except KeyboardInterrupt as exc:
            interrupted, signum = True, int(getattr(exc, "signum", signal.SIGINT))
        finally:
            bar.close()
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
    rows = sorted([*done.values(), *new], key=lambda r: r["run"])
    return Journaled(rows=rows, interrupted=interrupted, steps=counted["steps"], new=len(new),
                     signum=signum)
