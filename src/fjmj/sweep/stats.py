"""A sweep's rows as tables and statistics: results.csv, results.parquet, sweep.md, histograms.

Statistics are per controller. For each metric: n (rows with a value), missing (rows without,
e.g. a run that stopped before the settle time), mean, sample standard deviation (ddof = 1;
n/a below two values) and the 5 %, 50 % and 95 % quantiles (numpy's default linear
interpolation). For each status: its count, rate and 95 % Wilson score interval, and the same
for "not completed" (the failure rate).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fjmj.stats import Z95, wilson
from fjmj.summary import atomic, strict, write_text
from fjmj.sweep.executors import metric_columns

__all__ = ["Z95", "columns", "csv_text", "markdown", "wilson", "write_outputs", "write_parquet"]

QUANTILES = (0.05, 0.5, 0.95)
HEAD = ("run", "scenario", "episode", "variant", "controller")  # those the rows have
TAIL = ("run.seed", "status", "message", "steps")
END = ("engine",)  # after the metrics, then the *_version columns
VOLATILE = ("wall_time", "real_time_factor")  # the only columns that differ between reruns


def numeric_columns() -> list[str]:
    """The columns summarised: steps and every metric."""
    return ["steps", *metric_columns()]


def columns(rows: list[dict]) -> list[str]:
    """Column order: run, (scenario, episode: bench's rows), variant, controller, the swept
    values (first appearance), run.seed, status, message, steps, the metrics, then engine
    and the versions that ran it (where the rows have them)."""
    fixed = {*HEAD, *TAIL, *metric_columns(), *END, "fingerprint"}
    values: dict[str, None] = {}
    tail: dict[str, None] = {}
    for row in rows:
        for key in row:
            if key.endswith("_version") or key in END:
                tail.setdefault(key)
            elif key not in fixed:
                values.setdefault(key)
    head = [h for h in HEAD if any(h in row for row in rows) or h not in ("scenario",
                                                                            "episode")]
    ends = [e for e in END if e in tail] + [k for k in tail if k not in END]
    return [*head, *values, *TAIL, *metric_columns(), *ends]


@dataclass(frozen=True)
class Summary:
    """Statistics of one metric over a group of rows (None where there is nothing to say)."""

    n: int
    missing: int
    mean: float | None
    std: float | None
    quantiles: tuple[float | None, ...]


def summarize(values: list) -> Summary:
    """`Summary` of a column (None and non-finite values are missing)."""
    ok = np.array([v for v in values if isinstance(v, int | float) and not isinstance(v, bool)
                   and math.isfinite(v)], dtype=np.float64)
    n = int(ok.size)
    if n == 0:
        return Summary(0, len(values), None, None, (None,) * len(QUANTILES))
    return Summary(n=n, missing=len(values) - n, mean=float(ok.mean()),
                   std=float(ok.std(ddof=1)) if n > 1 else None,
                   quantiles=tuple(float(q) for q in np.quantile(ok, QUANTILES)))


def status_rates(statuses: list[str]) -> list[tuple[str, int, int, tuple | None]]:
    """(status, count, n, Wilson interval) for each status seen, most frequent first, then
    "not completed"."""
    n = len(statuses)
    counts: dict[str, int] = {}
    for s in statuses:
        counts[s] = counts.get(s, 0) + 1
    out = [(s, k, n, wilson(k, n)) for s, k in sorted(counts.items(), key=lambda x: (-x[1],
                                                                                        x[0]))]
    bad = n - counts.get("completed", 0)
    out.append(("not completed", bad, n, wilson(bad, n)))
    return out


def _groups(rows: list[dict]) -> dict[str, list[dict]]:
    by: dict[str, list[dict]] = {}
    for row in rows:
        by.setdefault(row["controller"], []).append(row)
    return by


def _g(v) -> str:
    return "n/a" if v is None else f"{v:.4g}"


def _table(head: list[str], body: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return lines + ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in body]


def markdown(rows: list[dict], *, title: str, total: int, header: list[str],
             plots: dict[str, str]) -> str:
    """The text of sweep.md: outcomes with Wilson intervals and metric statistics."""
    lines = [f"# Sweep: {title}", "", *header, "",
             f"Runs in this file: {len(rows)} of {total}."
             + ("" if len(rows) == total else " **Partial**: the sweep was interrupted; "
                "`--resume` runs the rest and draws the histograms."), "",
             "Rates come with 95 % Wilson score intervals; metric statistics leave out missing "
             "values (counted in *missing*); std is the sample standard deviation; quantiles "
             "interpolate linearly.", ""]
    for name, group in _groups(rows).items():
        label = name or "the scenario's controller"
        lines += [f"## {label}: outcomes", ""]
        lines += _table(["status", "runs", "rate", "95 % interval"],
                        [[s, f"{k}/{n}", f"{k / n:.3f}", "n/a" if ci is None else
                          f"[{ci[0]:.3f}, {ci[1]:.3f}]"]
                         for s, k, n, ci in status_rates([r["status"] for r in group])])
        lines += ["", f"## {label}: metrics", ""]
        body = []
        for col in numeric_columns():
            s = summarize([r.get(col) for r in group])
            link = f"[png]({plots[col]})" if col in plots else "—"
            body.append([col, str(s.n), str(s.missing), _g(s.mean), _g(s.std),
                         *(_g(q) for q in s.quantiles), link])
        lines += _table(["metric", "n", "missing", "mean", "std", "5 %", "50 %", "95 %",
                         "histogram"], body)
        lines.append("")
    return "\n".join(lines)


def histograms(rows: list[dict], folder: Path) -> dict[str, str]:
    """One small PNG per metric (controllers overlaid) in `folder`; {column: file name}.
    PNGs there that this call does not write are removed (no stale figure survives)."""
    from matplotlib.figure import Figure

    folder.mkdir(parents=True, exist_ok=True)
    written: dict[str, str] = {}
    groups = _groups(rows)
    for col in numeric_columns():
        series = {name: np.array([v for r in g if isinstance(v := r.get(col), int | float)
                                  and math.isfinite(v)], dtype=np.float64)
                  for name, g in groups.items()}
        everything = np.concatenate([*series.values(), np.empty(0)])
        if everything.size == 0:
            continue
        edges = _edges(everything)
        fig = Figure(figsize=(4, 2.6), dpi=80, layout="constrained")
        ax = fig.add_subplot()
        for name, vals in series.items():
            if vals.size:
                ax.hist(vals, bins=edges, alpha=0.6, label=name or "runs")
        ax.set_xlabel(col)
        ax.set_ylabel("runs")
        if len(series) > 1:
            ax.legend(fontsize=7)
        name = f"{col}.png"
        with atomic(folder / name, suffix=".png") as tmp:
            fig.savefig(tmp)
        written[col] = name
    for png in folder.glob("*.png"):
        if png.name not in written.values():
            png.unlink()
    return written


def _edges(values: np.ndarray) -> np.ndarray:
    """Bin edges: about √n bins (5 to 30), or one bin around values too close to split."""
    try:
        return np.histogram_bin_edges(values, bins=int(np.clip(np.sqrt(values.size), 5, 30)))
    except ValueError:  # a range below the floats' resolution (e.g. 4.757009771062854 ± 1 ulp)
        lo, hi = float(values.min()), float(values.max())
        pad = 1e-6 * max(abs(lo), abs(hi), 1e-300)
        return np.array([lo - pad, hi + pad])


def csv_text(rows: list[dict]) -> str:
    """results.csv: one row per run, None as an empty cell."""
    cols = columns(rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if (v := strict(row.get(k))) is None else v for k in cols})
    return buf.getvalue()


def write_parquet(rows: list[dict], path: Path) -> Path:
    """results.parquet (pyarrow), written to a temporary name and renamed into place."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(rows)
    metric = set(numeric_columns())
    arrays, fields = [], []
    for col in cols:
        data = [strict(r.get(col)) for r in rows]
        if col in ("run", "episode", "variant", "steps", "run.seed"):
            typ = pa.int64()
        elif col in ("scenario", "controller", "status", "message", *END) or \
                col.endswith("_version"):
            typ = pa.string()
        elif col in metric:
            typ = pa.float64()
        else:
            typ = None
        try:
            arr = pa.array(data, type=typ)
        except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
            arr = pa.array([None if v is None else str(v) for v in data], type=pa.string())
        if arr.type == pa.null():
            arr = pa.array(data, type=pa.float64())
        arrays.append(arr)
        fields.append(pa.field(col, arr.type))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    with atomic(path) as tmp:
        pq.write_table(table, tmp)
    return path


def write_outputs(rows: list[dict], out: Path, *, title: str, total: int,
                  header: list[str], plots: bool = True) -> dict[str, Path]:
    """results.csv, results.parquet, sweep.md and plots/*.png in `out`, rows by run index."""
    out = Path(out)
    rows = sorted(rows, key=lambda r: r["run"])
    paths = {"csv": write_text(out / "results.csv", csv_text(rows)),
             "parquet": write_parquet(rows, out / "results.parquet")}
    links = {}
    if plots:
        links = {col: f"plots/{name}" for col, name in histograms(rows, out / "plots").items()}
    paths["md"] = write_text(out / "sweep.md", markdown(rows, title=title, total=total,
                                                         header=header, plots=links))
    return paths
