"""Choose every baseline's default gains on the tuning scenarios (never on the leaderboard suite).

Each baseline law gets a small grid of arm-independent gains (its current defaults included);
every grid point runs on the tuning scenarios of the law's task through `fjmj.bench.run_bench`,
the same path as `fjmj bench`. The task is the one the law's source designs it for: Tomei's
pd_gravity is a set-point regulator (scenarios/tuning/setpoint/: move to a constant q_d and
hold); the others are tracking laws (scenarios/tuning/tracking/: a two-tone reference with a
constant disturbance). A point's score is the worst, over the tuning scenarios, of
`fjmj.metrics.rank_key` (status first, then a later stop, then RMS |z1| after settling); the best
score wins, ties going to the earlier grid point. Two laws are tuned in a second stage at the
first stage's choice: the exact NDO of feedback_linearization (its gain, at the chosen
bandwidth) and the observer gain of dsc_model (at the chosen k and omega scales). The paper's
law is not tuned: it is implemented as printed.

Writes docs/tuning.md (atomically) and prints it; it ends with the chosen defaults as Python
constant assignments, to be copied into the controller modules by hand. Deterministic: the
output depends only on the code, the scenarios and the command line (no wall times).

Usage: python scripts/tune_baselines.py [--jobs N] [--out docs/tuning.md] [--quick]
(about 2 min with --jobs 2 on the 2-core development machine; --quick runs only the current
defaults, one point per law, as a smoke test).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fjmj import bench, metrics
from fjmj.controllers import dsc_model, pd_gravity, singular_perturbation
from fjmj.controllers import feedback_linearization as fl
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
TUNING = ROOT / "scenarios" / "tuning"

# --- the grids (fixed numbers; the current module defaults are added if missing) -------------

PD_KP_RATIO = (0.1, 0.3, 1.0, 3.0, 10.0)  # 1, K_p = kp_ratio · K
PD_ZETA = (0.6, 1.2, 2.4)  # 1
SP_BANDWIDTH = (1.5, 3.0, 5.0, 8.0)  # rad/s
SP_ZETA_FAST = (0.25, 0.5, 1.0, 2.0)  # 1 (the slow-loop ζ stays at singular_perturbation.ZETA)
FL_BANDWIDTH = (2.0, 3.0, 5.0, 7.0, 10.0, 14.0, 20.0, 28.0)  # rad/s
#: 1/s, gain of the exact NDO of feedback_linearization, at the chosen bandwidth.
FL_NDO_GAIN = (3.0, 10.0, 30.0, 50.0, 100.0, 200.0, 300.0, 1000.0)
#: dsc_model: k = K_BASE · k_scale, omega = OMEGA_BASE · omega_scale (the provisional defaults).
DSC_K_BASE = (5.0, 10.0, 20.0, 20.0)  # 1/s, k_1..k_4
DSC_OMEGA_BASE = (0.008, 0.005, 0.02)  # s, ω_2..ω_4
DSC_K_SCALE = (0.5, 0.7, 1.0, 1.4)
DSC_OMEGA_SCALE = (0.5, 1.0, 2.0)
DSC_OBSERVER_GAIN = (3.0, 10.0, 30.0, 100.0)  # 1/s, at the chosen k and omega scales


def _r(x: float) -> float:
    """A grid value without binary noise (5 · 1.4 = 7.000000000000001 -> 7.0)."""
    return float(f"{x:.12g}")


def _num(x: float) -> str:
    return f"{x:g}"


def _vec(v) -> str:
    return "(" + ", ".join(_num(x) for x in v) + ")"


def _py(x) -> str:
    """A Python float literal (3.0, 0.008) or a tuple of them."""
    if isinstance(x, list | tuple):
        return "(" + ", ".join(_py(v) for v in x) + ")"
    return repr(float(x))


@dataclass(frozen=True)
class Point:
    """One grid point of a law.

    Attributes:
        values: the tuned quantities, as shown in the table (name -> number).
        table: the ``[controller]`` table the benchmark puts on each tuning scenario.
        default: whether this is the current default of the law.
    """

    values: dict
    table: dict
    default: bool = False


@dataclass
class Law:
    """A law's grid and, once run, its rows and choice."""

    name: str  # entry name, as in fjmj.bench.DEFAULT_ENTRIES
    axes: tuple[str, ...]  # the tuned quantities, table columns in order
    points: list[Point]
    note: str = ""
    task: str = "tracking"  # folder of scenarios/tuning/ it is tuned on
    rows: list[dict] | None = None  # per point: scenario -> metrics dict
    chosen: int | None = None


def _with_default(points: list[Point], default: Point) -> list[Point]:
    """Mark the current default in the grid, or append it when the grid lacks it."""
    out, found = [], False
    for p in points:
        is_default = p.table == default.table
        found |= is_default
        out.append(Point(p.values, p.table, is_default))
    if not found:
        out.append(Point(default.values, default.table, True))
    return out


def _product(law: str, axes: dict[str, tuple], make: Callable[..., dict],
             default: dict) -> list[Point]:
    """Grid points over the product of the axes (the first axis slowest)."""
    names = list(axes)
    combos: list[dict] = [{}]
    for name in names:
        combos = [{**c, name: _r(v)} for c in combos for v in axes[name]]
    points = [Point(c, {"kind": law, **make(**c)}) for c in combos]
    return _with_default(points, Point(default, {"kind": law, **make(**default)}))


def pd_law(quick: bool) -> Law:
    def make(kp_ratio, zeta):
        return {"kp_ratio": kp_ratio, "zeta": zeta}

    default = {"kp_ratio": _r(pd_gravity.KP_RATIO), "zeta": _r(pd_gravity.ZETA)}
    axes = ({k: (v,) for k, v in default.items()} if quick
            else {"kp_ratio": PD_KP_RATIO, "zeta": PD_ZETA})
    return Law("pd_gravity", ("kp_ratio", "zeta"), _product("pd_gravity", axes, make, default),
               note="A set-point regulator (Tomei 1991): tuned on scenarios/tuning/setpoint/.",
               task="setpoint")


def sp_law(quick: bool) -> Law:
    zeta = _r(singular_perturbation.ZETA)

    def make(bandwidth, zeta_fast):
        return {"bandwidth": bandwidth, "zeta": zeta, "zeta_fast": zeta_fast}

    default = {"bandwidth": _r(singular_perturbation.BANDWIDTH),
               "zeta_fast": _r(singular_perturbation.ZETA_FAST)}
    axes = ({k: (v,) for k, v in default.items()} if quick
            else {"bandwidth": SP_BANDWIDTH, "zeta_fast": SP_ZETA_FAST})
    return Law("singular_perturbation", ("bandwidth", "zeta_fast"),
               _product("singular_perturbation", axes, make, default),
               note=f"The slow-loop damping ratio is fixed at zeta = {_num(zeta)}.")


def fl_law(quick: bool) -> Law:
    def make(bandwidth):
        return {"bandwidth": bandwidth}

    default = {"bandwidth": _r(fl.DEFAULT_BANDWIDTH)}
    axes = {"bandwidth": (default["bandwidth"],) if quick else FL_BANDWIDTH}
    return Law("feedback_linearization", ("bandwidth",),
               _product("feedback_linearization", axes, make, default),
               note="No observer (d̂ = 0); the NDO variant is tuned below at the chosen bandwidth.")


def _bench_ndo_gain() -> float:
    entry = next(e for e in bench.DEFAULT_ENTRIES if e.name == "feedback_linearization_ndo")
    return _r(entry.table["observer"]["gain"])


def fl_ndo_law(quick: bool, bandwidth: float) -> Law:
    def make(gain):
        return {"bandwidth": bandwidth, "observer": {"kind": "exact", "gain": gain}}

    default = {"gain": _bench_ndo_gain()}
    axes = {"gain": (default["gain"],) if quick else FL_NDO_GAIN}
    return Law("feedback_linearization_ndo", ("gain",),
               _product("feedback_linearization", axes, make, default),
               note=f"Exact NDO, gain c in 1/s, at the chosen bandwidth {_num(bandwidth)} rad/s. "
                    f"The default point is the gain of `fjmj.bench.DEFAULT_ENTRIES`.")


def _dsc_make(k_scale, omega_scale, gain):
    return {"k": [_r(k_scale * k) for k in DSC_K_BASE],
            "omega": [_r(omega_scale * w) for w in DSC_OMEGA_BASE],
            "observer": {"kind": "exact", "gain": gain}}


def _dsc_default_table() -> dict:
    return {"kind": "dsc_model", "k": [_r(k) for k in dsc_model.K_DEFAULT],
            "omega": [_r(w) for w in dsc_model.OMEGA_DEFAULT],
            "observer": {"kind": "exact", "gain": _r(dsc_model.OBSERVER_GAIN)}}


def _dsc_default_values() -> dict | None:
    """(k_scale, omega_scale) of the current defaults when they are the bases scaled."""
    ks = {_r(a / b) for a, b in zip(dsc_model.K_DEFAULT, DSC_K_BASE, strict=True)}
    ws = {_r(a / b) for a, b in zip(dsc_model.OMEGA_DEFAULT, DSC_OMEGA_BASE, strict=True)}
    if len(ks) == 1 and len(ws) == 1:
        return {"k_scale": ks.pop(), "omega_scale": ws.pop()}
    return None


def dsc_law(quick: bool) -> Law:
    gain = _r(dsc_model.OBSERVER_GAIN)
    default_scales = _dsc_default_values()
    default_table = _dsc_default_table()
    if quick:
        points = [Point(default_scales or {"k_scale": math.nan, "omega_scale": math.nan},
                        default_table, True)]
    else:
        points = [Point({"k_scale": _r(a), "omega_scale": _r(b)},
                        {"kind": "dsc_model", **_dsc_make(_r(a), _r(b), gain)})
                  for a in DSC_K_SCALE for b in DSC_OMEGA_SCALE]
        points = _with_default(points, Point(default_scales or {"k_scale": math.nan,
                                                                "omega_scale": math.nan},
                                             default_table))
    return Law("dsc_model", ("k_scale", "omega_scale"), points,
               note=f"k = {_vec(DSC_K_BASE)} · k_scale (1/s), omega = {_vec(DSC_OMEGA_BASE)} · "
                    f"omega_scale (s), exact NDO gain {_num(gain)} 1/s.")


def dsc_observer_law(quick: bool, chosen: Law) -> Law:
    table = chosen.points[chosen.chosen].table

    def make(gain):
        return {"k": table["k"], "omega": table["omega"],
                "observer": {"kind": "exact", "gain": gain}}

    default = {"gain": _r(dsc_model.OBSERVER_GAIN)}
    axes = {"gain": (default["gain"],) if quick else DSC_OBSERVER_GAIN}
    return Law("dsc_model_observer", ("gain",), _product("dsc_model", axes, make, default),
               note=f"Exact NDO gain c in 1/s, at the chosen k = {_vec(table['k'])}, "
                    f"omega = {_vec(table['omega'])}.")


# --- running and scoring ---------------------------------------------------------------------


def _key(table: dict) -> str:
    return json.dumps(table, sort_keys=True)


def run_laws(laws: list[Law], files: dict[str, list[Path]], jobs: int, cache: dict) -> None:
    """Run every new (point, scenario) of `laws` on its task's files; fill each law's rows."""
    for task in sorted({law.task for law in laws}):
        _run_task([law for law in laws if law.task == task], files[task], jobs,
                  cache.setdefault(task, {}))


def _run_task(laws: list[Law], files: list[Path], jobs: int, cache: dict) -> None:
    todo: dict[str, dict] = {}
    for law in laws:
        for p in law.points:
            if _key(p.table) not in cache:
                todo.setdefault(_key(p.table), p.table)
    if todo:
        keys = list(todo)
        entries = [bench.Entry(f"c{i}", todo[k]) for i, k in enumerate(keys)]
        done = [0]
        total = len(entries) * len(files)

        def progress(row):
            done[0] += 1
            print(f"\r  {done[0]}/{total} runs", end="", file=sys.stderr, flush=True)

        rows = bench.run_bench(files, entries, jobs=jobs, progress=progress)
        print(file=sys.stderr)
        for row in rows:
            cache.setdefault(keys[int(row.controller[1:])], {})[row.scenario] = row.metrics
    for law in laws:
        law.rows = [cache[_key(p.table)] for p in law.points]
        scores = [score(r) for r in law.rows]
        law.chosen = min(range(len(scores)), key=lambda i: (scores[i], i))


def _as_metrics(d: dict) -> metrics.Metrics:
    return metrics.Metrics(**{**d, "min_margin": tuple(d["min_margin"])})


def score(row: dict) -> tuple:
    """The worst rank key over the tuning scenarios (smaller is better)."""
    return max(metrics.rank_key(_as_metrics(m)) for m in row.values())


def worst_scenario(row: dict) -> str:
    return max(sorted(row), key=lambda s: metrics.rank_key(_as_metrics(row[s])))


def tomei_column(law: Law, files: list[Path]) -> list[str]:
    """Per pd_gravity point: whether Tomei's condition λ_min > α holds on each tuning arm."""
    out = []
    for p in law.points:
        cells = []
        for f in files:
            ctrl = load_scenario(f, controller=p.table).build_controller()
            lam, alpha = pd_gravity.tomei_condition(ctrl.gains, ctrl.model)
            cells.append(f"{'yes' if lam > alpha else 'no'} ({lam:.3g}/{alpha:.3g})")
        out.append(" / ".join(cells))
    return out


# --- the report ------------------------------------------------------------------------------


def _status(m: dict) -> str:
    if m["status"] == "completed":
        return "completed"
    return f"{m['status']} at {m['duration']:.3g} s"


def _md_table(head: list[str], body: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return lines + ["| " + " | ".join(r) + " |" for r in body]


def _where(law: Law) -> str:
    """Where the chosen point lies on each axis of the grid."""
    chosen = law.points[law.chosen].values
    parts = []
    for axis in law.axes:
        values = sorted({p.values[axis] for p in law.points if not math.isnan(p.values[axis])})
        v = chosen[axis]
        if len(values) < 2 or math.isnan(v):
            continue
        where = ("lower edge" if v == values[0] else "upper edge" if v == values[-1]
                 else "interior")
        parts.append(f"{axis} = {_num(v)} ({where} of {_num(values[0])}…{_num(values[-1])})")
    return "; ".join(parts) if parts else "single point"


def _never_completes(law: Law, scenarios: list[str]) -> list[str]:
    lines = []
    for s in scenarios:
        if all(r[s]["status"] != "completed" for r in law.rows):
            i = max(range(len(law.rows)), key=lambda i: (law.rows[i][s]["duration"], -i))
            m = law.rows[i][s]
            lines.append(f"- **No grid point completes `{s}`.** The latest stop is point {i + 1} "
                         f"({m['status']} at t = {m['duration']:.3g} s); the earliest is at "
                         f"t = {min(r[s]['duration'] for r in law.rows):.3g} s.")
    return lines


def law_section(law: Law, scenarios: list[str], extra: dict[str, list[str]]) -> list[str]:
    lines = [f"## {law.name}", ""]
    if law.note:
        lines += [law.note, ""]
    head = ["#", *law.axes]
    for s in scenarios:
        head += [f"{s} status", f"{s} RMS z1 [rad]"]
    head += ["worst", *extra]
    body = []
    for i, (p, row) in enumerate(zip(law.points, law.rows, strict=True)):
        cells = [str(i + 1) + (" (default)" if p.default else ""),
                 *(_num(p.values[a]) for a in law.axes)]
        for s in scenarios:
            cells += [_status(row[s]), metrics.fmt(row[s]["rms_z1_after_settle"])]
        cells.append(worst_scenario(row))
        cells += [col[i] for col in extra.values()]
        if i == law.chosen:
            cells = [f"**{c}**" for c in cells]
        body.append(cells)
    lines += _md_table(head, body)
    lines += ["", f"Chosen: point {law.chosen + 1}, {_where(law)}.", ""]
    lines += _never_completes(law, scenarios)
    if lines[-1] != "":
        lines.append("")
    return lines


def defaults_block(laws: dict[str, Law]) -> list[str]:
    def values(name):
        return laws[name].points[laws[name].chosen].table

    pd = values("pd_gravity")
    sp = values("singular_perturbation")
    flv = values("feedback_linearization")
    ndo = values("feedback_linearization_ndo")
    dsc = values("dsc_model_observer")
    return [
        "## Chosen defaults",
        "",
        "```python",
        f"pd_gravity.KP_RATIO = {_py(pd['kp_ratio'])}",
        f"pd_gravity.ZETA = {_py(pd['zeta'])}",
        f"singular_perturbation.BANDWIDTH = {_py(sp['bandwidth'])}",
        f"singular_perturbation.ZETA = {_py(sp['zeta'])}",
        f"singular_perturbation.ZETA_FAST = {_py(sp['zeta_fast'])}",
        f"feedback_linearization.DEFAULT_BANDWIDTH = {_py(flv['bandwidth'])}",
        "# fjmj.bench.DEFAULT_ENTRIES, entry \"feedback_linearization_ndo\": "
        "observer = {\"kind\": \"exact\", \"gain\": ...}",
        f"FEEDBACK_LINEARIZATION_NDO_GAIN = {_py(ndo['observer']['gain'])}",
        f"dsc_model.K_DEFAULT = {_py(dsc['k'])}",
        f"dsc_model.OMEGA_DEFAULT = {_py(dsc['omega'])}",
        f"dsc_model.OBSERVER_GAIN = {_py(dsc['observer']['gain'])}",
        "```",
        "",
    ]


def report(laws: dict[str, Law], files: dict[str, list[Path]], command: str,
           quick: bool) -> str:
    from fjmj import deps

    v = deps.versions()
    n_runs = sum(len({_key(p.table) for law in laws.values() if law.task == task
                      for p in law.points}) * len(fs) for task, fs in files.items())
    listed = [f"`scenarios/tuning/{task}/{f.name}`" for task, fs in files.items() for f in fs]
    lines = [
        "# Baseline gain tuning",
        "",
        f"Generated by `{command}`; do not edit by hand. Versions: {deps.describe(v)}. "
        f"Tuning scenarios (not in the leaderboard "
        f"suite): {', '.join(listed)}; {n_runs} runs.",
        "",
    ]
    if quick:
        lines += ["**--quick: one point per law (the current defaults), a smoke test; these are "
                  "not tuned values.**", ""]
    lines += [
        "Every grid point runs on every tuning scenario of its law's task (set-point regulation "
        "for pd_gravity, tracking for the others) through `fjmj.bench.run_bench`, exactly "
        "as `fjmj bench` runs it. Score: the worst over the tuning scenarios of the leaderboard's "
        f"ranking key ({metrics.RANKING_RULE}); the best score is chosen (**bold**), ties going "
        "to the earlier point. \"worst\" names the scenario that sets the score. "
        "feedback_linearization_ndo is tuned at the chosen bandwidth and the dsc_model observer "
        "gain at the chosen k and omega. The paper's law is not tuned (it is implemented as "
        "printed).",
        "",
    ]
    for law in laws.values():
        extra = {}
        if law.name == "pd_gravity":
            extra["Tomei λ_min > α (λ_min/α, N·m/rad) per arm"] = tomei_column(
                law, files[law.task])
        lines += law_section(law, [f.stem for f in files[law.task]], extra)
    lines += defaults_block(laws)
    return "\n".join(lines).rstrip("\n") + "\n"


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--out", default="docs/tuning.md", help="report path (default "
                        "docs/tuning.md)")
    parser.add_argument("--quick", action="store_true",
                        help="one grid point per law (the current defaults): a smoke test")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs: expected an integer >= 1")
    argv = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "scripts/tune_baselines.py", *argv])
    files = {task: sorted((TUNING / task).glob("*.toml")) for task in ("setpoint", "tracking")}
    if not all(files.values()):
        parser.error(f"no tuning scenarios in {TUNING}/setpoint or {TUNING}/tracking")
    from fjmj import deps

    note = deps.other_mujoco(args.out, args.out)
    if note:
        print(f"tune_baselines: warning: {note}", file=sys.stderr)
    start = time.perf_counter()
    cache: dict = {}

    print("stage 1: pd_gravity, singular_perturbation, feedback_linearization, dsc_model",
          file=sys.stderr)
    first = [pd_law(args.quick), sp_law(args.quick), fl_law(args.quick), dsc_law(args.quick)]
    run_laws(first, files, args.jobs, cache)
    laws = {law.name: law for law in first}

    print("stage 2: feedback_linearization_ndo, dsc_model observer gain", file=sys.stderr)
    bandwidth = laws["feedback_linearization"].points[laws["feedback_linearization"].chosen] \
        .values["bandwidth"]
    second = [fl_ndo_law(args.quick, bandwidth), dsc_observer_law(args.quick, laws["dsc_model"])]
    run_laws(second, files, args.jobs, cache)
    pd, sp, flv, dsc = first
    ordered = {law.name: law for law in (pd, sp, flv, second[0], dsc, second[1])}

    text = report(ordered, files, command, args.quick)
    out = Path(args.out)
    write_atomic(out if out.is_absolute() else Path.cwd() / out, text)
    print(text, end="")
    print(f"wrote {args.out} in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
