"""summary.json of a run: status, metrics, claims, versions; strict JSON written atomically."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fjmj import metrics
from fjmj.errors import with_filename


def strict(value):
    """`value` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@contextmanager
def atomic(path: str | Path, *, suffix: str = "") -> Iterator[Path]:
    """A temporary name beside `path` (``.NAME.PID.tmp`` + `suffix`) for the block to write;
    renamed onto `path` when the block ends, removed if it raises. Every output fjmj writes
    goes through here, so that a file is either the old one or the whole new one; an OSError
    (a full disk) names `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        raise with_filename(exc, path) from None
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> Path:
    """Write `text` to `path` atomically (`atomic`)."""
    with atomic(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, data) -> Path:
    """Write `data` as strict, indented JSON, atomically (see `write_text`)."""
    return write_text(path, json.dumps(strict(data), indent=2, allow_nan=False) + "\n")


def run_summary(scen, result, met: metrics.Metrics, *, versions: dict, outputs: dict,
                timings: dict | None = None) -> dict:
    """The summary of one run of `scen` (a plain dict, ready for `write_json`)."""
    return {
        "scenario": scen.source,
        "name": scen.name,
        "controller": scen.controller_kind,
        "overrides": list(scen.overrides),
        "plant": result.plant,
        "engine": result.engine,
        "status": str(result.status),
        "message": result.message,
        "violation": result.violation and result.violation.as_dict(),
        "metrics": met.as_dict(),
        "claims": [c.__dict__ for c in metrics.claims(result, met, duration=scen.run.duration)],
        "versions": versions,
        "seed": scen.run.seed,
        "outputs": outputs,
        "timings": timings or {},
    }
