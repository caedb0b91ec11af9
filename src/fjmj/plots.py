"""Matplotlib figures: a run's (the paper's Figs. 2-7, generic panels for any controller) and
the leaderboard's (each scenario's episodes, the performance profile, the heat map)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fjmj import forked
from fjmj.errors import check_name_length
from fjmj.recording.columns import PAPER_DIAGNOSTICS, diagnostic_series
from fjmj.runner import RunResult, Status
from fjmj.summary import atomic

STATE_LABELS = [("x_{1%d}", "rad"), ("x_{2%d}", "rad/s"), ("x_{3%d}", "rad"), ("x_{4%d}", "rad/s")]


def _finish(fig, axes, title: str):
    """Legend and grid on every axis, time label on the bottom row, title, tight layout."""
    for ax in np.ravel(axes):
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in np.atleast_2d(axes)[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _state_figure(result: RunResult, rows: tuple[int, int], title: str):
    t, x, n = result["t"], result["x"], result["u"].shape[1]
    fig, axes = plt.subplots(2, n, figsize=(5 * n, 6), sharex=True, squeeze=False)
    for r, j in enumerate(rows):
        for i in range(n):
            ax = axes[r, i]
            label, unit = STATE_LABELS[j]
            name = "$" + label % (i + 1) + "$"
            ax.plot(t, x[:, j * n + i], label=name, lw=1.2)
            lower, upper = -result["lower"][:, j, i], result["upper"][:, j, i]
            if j == 0:
                xd = result["ref"][:, 0, i]
                ax.plot(t, xd, "k--", lw=1, label=f"$x_{{d{i + 1}}}$")
                lower, upper = xd + lower, xd + upper
            ax.plot(t, lower, "r:", lw=1, label="bounds")
            ax.plot(t, upper, "r:", lw=1)
            ax.set_ylabel(f"{name} [{unit}]")
    return _finish(fig, axes, title)


def _series_figure(result: RunResult, key: str, symbol: str, steps: list[int], title: str):
    """One panel per paper step j in `steps`, one line per joint: symbol_{j,i}."""
    t, data = result["t"], result[key]
    fig, axes = plt.subplots(len(steps), 1, figsize=(9, 2.4 * len(steps)), sharex=True,
                             squeeze=False)
    n = data.shape[-1]
    for r, j in enumerate(steps):
        ax = axes[r, 0]
        for i in range(n):
            ax.plot(t, data[:, r, i], lw=1.1, label=f"${symbol}_{{{j},{i + 1}}}$")
        ax.set_ylabel(f"${symbol}_{{{j}}}$")
    return _finish(fig, axes, title)


def _disturbance_figure(result: RunResult, title: str, extra: dict[str, RunResult] | None):
    t, d = result["t"], result["d"]
    n = d.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.6 * n), sharex=True, squeeze=False)
    for i in range(n):
        ax = axes[i, 0]
        ax.plot(t, d[:, i], "k", lw=1.5, label=f"$d_{i + 1}$")
        if "diag/d_hat" in result.arrays:
            ax.plot(t, result["diag/d_hat"][:, i], lw=1.1, label=f"$\\hat d_{i + 1}$")
        for name, other in (extra or {}).items():
            ax.plot(other["t"], other["diag/d_hat"][:, i], lw=1.0, ls="--",
                    label=f"$\\hat d_{i + 1}$ ({name})")
        ax.set_ylabel("N·m")
    return _finish(fig, axes, title)


def _input_figure(result: RunResult, title: str):
    t, u = result["t"], result["u"]
    fig, ax = plt.subplots(figsize=(9, 3.2))
    for i in range(u.shape[1]):
        ax.plot(t, u[:, i], lw=1.1, label=f"$u_{i + 1}$")
    ax.set_ylabel("N·m")
    return _finish(fig, ax, title)


def _tracking_figure(result: RunResult, title: str):
    """z1 per joint, then the margin of each constrained state (any controller)."""
    t, n = result["t"], result["u"].shape[1]
    z1 = result["x"][:, :n] - result["ref"][:, 0, :]
    fig, axes = plt.subplots(5, 1, figsize=(9, 10), sharex=True, squeeze=False)
    for i in range(n):
        axes[0, 0].plot(t, z1[:, i], lw=1.1, label=f"$z_{{1,{i + 1}}}$")
    axes[0, 0].set_ylabel("z1 [rad]")
    for j, (_, unit) in enumerate(STATE_LABELS):
        ax = axes[j + 1, 0]
        for i in range(n):
            ax.plot(t, result["margin"][:, j, i], lw=1.1, label=f"joint {i + 1}")
        ax.set_ylabel(f"margin {'z1' if j == 0 else f'x{j + 1}'} [{unit}]")
    return _finish(fig, axes, title)


def _diagnostics_figure(result: RunResult, title: str):
    """One panel per diagnostic of a controller that has not the paper's."""
    keys = sorted(k for k in result.arrays if k.startswith("diag/"))
    fig, axes = plt.subplots(len(keys), 1, figsize=(9, 2.2 * len(keys)), sharex=True,
                             squeeze=False)
    for r, key in enumerate(keys):
        ax = axes[r, 0]
        for label, series in diagnostic_series(result[key]).items():
            ax.plot(result["t"], series, lw=1.0, label=label)
        ax.set_ylabel(key.removeprefix("diag/"))
    return _finish(fig, axes, title)


def plot_recording(source, outdir: str | Path | None = None, *,
                   title: str | None = None,
                   compare_observers: dict[str, RunResult] | None = None,
                   allow_damaged: bool = False) -> list[Path]:
    """The figure set of a recorded run: `source` is a run folder or an MCAP (finished or
    partial), or a `fjmj.recording.Recording` already loaded.

    Writes into `outdir` (default: ``figures/`` beside the MCAP); returns the paths. This is
    `fjmj plot`; the paper reproduction draws its figures through it too.

    Raises:
        fjmj.recording.mcap.reader.RecordingError: no such file, not an fjmj recording, or a
            damaged one (unless `allow_damaged`: then the lost steps are gaps).
        UserError: `outdir` is not a folder or cannot be written.
    """
    from fjmj.errors import UserError
    from fjmj.recording import Recording, load
    from fjmj.recording.rerun.viewer import find_mcap

    rec = source if isinstance(source, Recording) else load(find_mcap(source),
                                                            allow_damaged=allow_damaged)
    out = check_name_length(outdir, "--out") if outdir is not None else \
        rec.path.parent / "figures"
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: not a folder (the figures go into a folder)")
    try:
        return plot_run(rec.result, out, title=rec.name if title is None else title,
                        compare_observers=compare_observers)
    except OSError as exc:
        raise UserError(f"{out}: cannot write the figures: {exc.strerror}") from None


#: Largest magnitude a figure draws: matplotlib's tick layout overflows on axis spans near the
#: float64 limit (a run from x0 = 1e308), and nothing physical here comes near it.
DRAW_LIMIT = 1e100


def drawable(result: RunResult) -> tuple[RunResult, bool]:
    """`result` with every value beyond ±`DRAW_LIMIT` replaced by NaN (not drawn), and whether
    there was one."""
    arrays, hidden = {}, False
    for key, arr in result.arrays.items():
        if arr.dtype.kind == "f":
            with np.errstate(invalid="ignore"):
                huge = np.abs(arr) > DRAW_LIMIT
            if huge.any():
                arr = np.where(huge, np.nan, arr)
                hidden = True
        arrays[key] = arr
    if not hidden:
        return result, False
    import dataclasses

    return dataclasses.replace(result, arrays=arrays), True


def plot_run(result: RunResult, outdir: str | Path, *, title: str = "",
             compare_observers: dict[str, RunResult] | None = None,
             workers: int | None = None) -> list[Path]:
    """Write fig2_states_x1_x2.png ... fig7_inputs.png into outdir; returns the paths.

    Figures: 2) x1, x2 with bounds; 3) x3, x4 with bounds; 4) virtual controls α1..α3;
    5) filter states γ2..γ4; 6) d̂ against d (optionally other observers' d̂); 7) u; and for
    any controller tracking_margins.png (z1 and every margin). A controller without the
    paper's diagnostics gets diagnostics.png (one panel each) instead of Figs. 4 and 5.

    Drawing is mostly matplotlib's text layout, one core per figure: with `workers` = 2
    (the default where a process can be forked and there are two cores) a forked process and
    this one take the figures from one queue, dearest first, until none is left; a figure the
    forked process did not write is drawn here. Each PNG is written to a temporary name and
    renamed into place; the bytes do not depend on which process drew them.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    result, hidden = drawable(result)
    compare_observers = {k: drawable(v)[0] for k, v in (compare_observers or {}).items()} \
        or None
    prefix = f"{title}: " if title else ""
    if hidden:
        title = f"{title} " if title else ""
        prefix = f"{title}(values beyond ±{DRAW_LIMIT:.0e} not drawn): "
    figs = {
        "fig2_states_x1_x2.png": lambda: _state_figure(result, (0, 1),
                                                       prefix + "link states (Fig. 2)"),
        "fig3_states_x3_x4.png": lambda: _state_figure(result, (2, 3),
                                                       prefix + "rotor states (Fig. 3)"),
        "fig6_disturbance.png": lambda: _disturbance_figure(result, prefix + "d̂ and d (Fig. 6)",
                                                            compare_observers),
        "fig7_inputs.png": lambda: _input_figure(result, prefix + "control input u (Fig. 7)"),
        "tracking_margins.png": lambda: _tracking_figure(result,
                                                         prefix + "tracking error and margins"),
    }
    paper = all(key in result.arrays for key in PAPER_DIAGNOSTICS)
    if not paper and any(k.startswith("diag/") for k in result.arrays):
        figs["diagnostics.png"] = lambda: _diagnostics_figure(result,
                                                              prefix + "controller diagnostics")
    if paper:
        figs["fig4_virtual_controls.png"] = lambda: _series_figure(
            result, "diag/alpha", "\\alpha", [1, 2, 3], prefix + "virtual controls (Fig. 4)")
        figs["fig5_filters.png"] = lambda: _series_figure(
            result, "diag/gamma", "\\gamma", [2, 3, 4],
            prefix + "first-order filter states (Fig. 5)")
    names = sorted(figs)
    paths = [out / name for name in names]
    for path in paths:
        path.unlink(missing_ok=True)
    order = sorted(names, key=lambda name: -_DRAW_COST.get(
        name.removesuffix(".png").split("_")[0], 1.0))
    queue = _Queue(len(order))
    child = _fork_drawing(figs, order, out, workers, queue)
    _draw_queued(figs, order, out, queue)
    if child is not None:
        child.join()
        for name in order:
            if not (out / name).exists():  # the child failed on it: draw it here
                _save(figs[name](), out / name)
    queue.close()
    return paths


#: Relative drawing time of each figure (by the first part of its name; measured on the
#: paper's 2-link run, about 0.17-0.41 s each): the two drawing processes take the figures
#: from one queue, dearest first, so that they finish about together.
_DRAW_COST = {"tracking": 4.0, "fig2": 3.7, "fig3": 3.5, "fig5": 3.0, "fig4": 2.9,
              "diagnostics": 2.9, "fig6": 2.0, "fig7": 1.7}


class _Queue:
    """The indices 0..count-1 in a pipe, one byte each: each drawing process takes the next
    one with a read of one byte (atomic), so every figure is drawn once, by whichever process
    is free first."""

    def __init__(self, count: int) -> None:
        self.read_end, write_end = os.pipe()
        os.write(write_end, bytes(range(count)))
        os.close(write_end)  # an empty pipe now reads as the end

    def take(self) -> int | None:
        """The next index, or None when every one is taken."""
        data = os.read(self.read_end, 1)
        return data[0] if data else None

    def close(self) -> None:
        os.close(self.read_end)


def _draw_queued(figs: dict, order: list[str], out: Path, queue: _Queue) -> None:
    """Draw the figures `queue` hands out until it is empty."""
    while (index := queue.take()) is not None:
        _save(figs[order[index]](), out / order[index])


def _draw_quietly(figs: dict, order: list[str], out: Path, queue: _Queue) -> None:
    """`_draw_queued` in the forked process: a failure ends it without a traceback (the
    parent draws every figure it did not write, and reports the failure if it fails too)."""
    try:
        _draw_queued(figs, order, out, queue)
    except BaseException:
        os._exit(1)


def _save(fig, path: Path) -> None:
    """Write `fig` as a PNG at `path` atomically (a temporary name, then a rename); an OSError
    names the file (matplotlib's does not)."""
    try:
        with atomic(path) as tmp:
            fig.savefig(tmp, dpi=90, format="png")
    finally:
        plt.close(fig)


def _fork_drawing(figs: dict, order: list[str], out: Path, workers: int | None,
                  queue: _Queue):
    """A started forked process drawing figures from `queue` (`forked.start`), or None (one
    worker, or no fork here)."""
    if workers is None:
        workers = 2 if (os.cpu_count() or 1) >= 2 else 1
    if workers < 2 or len(order) < 2 or not forked.available():
        return None
    child, conn = forked.start(lambda _: _draw_quietly(figs, order, out, queue), "fjmj-figures")
    conn.close()  # it draws from the queue: nothing goes through the pipe
    return child


def _styles(count: int) -> list[tuple]:
    """(colour, line style) for `count` series, distinct up to 40: tab20's colours, then the
    same with dashes."""
    colours = plt.get_cmap("tab20").colors
    return [(colours[(2 * i) % 20 + (i // 10) % 2], "-" if i < 20 else "--")
            for i in range(count)]


def plot_episodes(traces: dict, rows: dict[str, list[dict]], path: str | Path, *,
                  title: str) -> Path:
    """One scenario of the leaderboard: ‖z1‖(t) of every entry's episode 0 (left, log scale)
    and each entry's RMS |z1| after settling in every episode (right, log scale; an episode
    that did not complete is a red cross at the top).

    Args:
        traces: entry -> (t (T,) s, ‖z1‖ (T,) rad) of its episode 0, or None.
        rows: entry -> its episode rows (status, rms_z1_after_settle).
        path: the PNG to write.
        title: figure title.
    """
    names = list(rows)
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 3.8),
                                      gridspec_kw={"width_ratios": [3, 2]})
    positive = []
    for name, (colour, style) in zip(names, _styles(len(names)), strict=True):
        trace = traces.get(name)
        if trace is None:
            continue
        t, z1 = trace
        left.semilogy(t, np.maximum(z1, 1e-12), lw=1.0, label=name, color=colour, ls=style)
        positive.append(z1[np.isfinite(z1) & (z1 > 0)])
    values = np.concatenate(positive) if positive else np.zeros(0)
    if values.size:  # the start (z1 = 0 at t = 0) must not stretch the axis
        left.set_ylim(bottom=max(0.5 * np.percentile(values, 1), 1e-12))
    left.set_ylabel("‖z1‖ [rad]")
    left.set_xlabel("t [s]")
    left.grid(alpha=0.3)
    if positive:
        left.legend(fontsize=6, loc="upper right")
    done = [r.get("rms_z1_after_settle") for e in names for r in rows[e]
            if r["status"] == Status.COMPLETED and r.get("rms_z1_after_settle")]
    top = 2 * max(done) if done else 1.0
    for i, name in enumerate(names):
        ok = [r["rms_z1_after_settle"] for r in rows[name] if r["status"] == Status.COMPLETED
              and r.get("rms_z1_after_settle")]
        bad = sum(1 for r in rows[name] if r["status"] != Status.COMPLETED)
        jitter = np.linspace(-0.2, 0.2, len(ok)) if len(ok) > 1 else np.zeros(len(ok))
        right.scatter(np.full(len(ok), i) + jitter, ok, s=10, color="tab:blue")
        if bad:
            right.scatter(np.full(bad, i) + np.linspace(-0.2, 0.2, bad) * (bad > 1),
                          np.full(bad, top), marker="x", s=18, color="red")
    right.set_yscale("log")
    right.set_xticks(range(len(names)), names, rotation=40, ha="right", fontsize=7)
    right.set_ylabel("RMS |z1| per episode [rad]")
    right.grid(alpha=0.3, axis="y")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    try:
        with atomic(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)
    return Path(path)


def plot_profile(taus: np.ndarray, rho: dict[str, np.ndarray], path: str | Path) -> Path:
    """Dolan–Moré performance profiles: ρ(τ), the fraction of scenarios where an entry's
    median RMS |z1| is within τ times the best entry's (a failure is ∞), against τ on a log
    axis."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    if taus.size:
        end = max(2.0 * float(taus[-1]), 2.0)
        for (name, values), (colour, style) in zip(rho.items(), _styles(len(rho)),
                                                   strict=True):
            ax.step(np.append(taus, end), np.append(values, values[-1] if values.size else 0),
                    where="post", lw=1.2, label=name, color=colour, ls=style)
        ax.set_xscale("log", base=2)
        ax.set_xlim(1.0, end)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("τ (median RMS |z1| relative to the best entry of the scenario)")
    ax.set_ylabel("ρ(τ): fraction of scenarios")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("performance profile (failures = ∞)")
    fig.tight_layout()
    try:
        with atomic(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)
    return Path(path)


def plot_heatmap_cells(tables, entries: list[str], path: str | Path) -> Path:
    """log10 of the median RMS |z1| of each scenario × entry over its completed episodes,
    labelled with the median and the completion count; cells with a failed episode are
    hatched (`tables`: the leaderboard's `ScenarioTable`s)."""
    fig, ax = plt.subplots(figsize=(1.1 * len(entries) + 3, 0.45 * len(tables) + 2))
    rms = np.full((len(tables), len(entries)), np.nan)
    labels = [["" for _ in entries] for _ in tables]
    for r, table in enumerate(tables):
        for cell in table.cells:
            c = entries.index(cell.entry)
            est = cell.rms_z1.estimate
            if est is not None and est > 0:
                rms[r, c] = est
            value = "n/a" if est is None else f"{est:.1e}"
            labels[r][c] = f"{value}\n{cell.completed}/{cell.episodes}"
            if cell.completed < cell.episodes:
                ax.add_patch(plt.Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, hatch="//",
                                           edgecolor="red", lw=0))
    im = ax.imshow(np.log10(rms), cmap="viridis", aspect="auto")
    for r in range(len(tables)):
        for c in range(len(entries)):
            ax.text(c, r, labels[r][c], ha="center", va="center", fontsize=5.5,
                    color="white" if np.isfinite(rms[r, c]) else "black")
    ax.set_xticks(range(len(entries)), entries, rotation=35, ha="right", fontsize=7)
    ax.set_yticks(range(len(tables)), [t.name for t in tables], fontsize=8)
    fig.colorbar(im, ax=ax, label="log10 median RMS |z1| after settling [rad]")
    ax.set_title("median RMS |z1| (completed episodes) and completion; hatched: a failure")
    fig.tight_layout()
    try:
        with atomic(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)
    return Path(path)
