"""Matplotlib figures of a run, equivalent to the paper's Figures 2-7."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fjmj.runner import RunResult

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


def plot_recording(path: str | Path, outdir: str | Path | None = None, *,
                   title: str | None = None,
                   compare_observers: dict[str, RunResult] | None = None) -> list[Path]:
    """The figure set of a recorded run (a run folder or an MCAP, finished or partial).

    Writes into `outdir` (default: ``figures/`` beside the MCAP); returns the paths. This is
    `fjmj plot`; the paper reproduction draws its figures through it too.
    """
    from fjmj.recording import load
    from fjmj.recording.viewer import find_mcap

    mcap = find_mcap(path)
    rec = load(mcap)
    out = Path(outdir) if outdir is not None else mcap.parent / "figures"
    return plot_run(rec.result, out, title=rec.name if title is None else title,
                    compare_observers=compare_observers)


def plot_run(result: RunResult, outdir: str | Path, *, title: str = "",
             compare_observers: dict[str, RunResult] | None = None) -> list[Path]:
    """Write fig2_states_x1_x2.png ... fig7_inputs.png into outdir; returns the paths.

    Figures: 2) x1, x2 with bounds; 3) x3, x4 with bounds; 4) virtual controls α1..α3;
    5) filter states γ2..γ4; 6) d̂ against d (optionally other observers' d̂); 7) u.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    prefix = f"{title}: " if title else ""
    figs = {
        "fig2_states_x1_x2.png": _state_figure(result, (0, 1), prefix + "link states (Fig. 2)"),
        "fig3_states_x3_x4.png": _state_figure(result, (2, 3), prefix + "rotor states (Fig. 3)"),
        "fig6_disturbance.png": _disturbance_figure(result, prefix + "d̂ and d (Fig. 6)",
                                                    compare_observers),
        "fig7_inputs.png": _input_figure(result, prefix + "control input u (Fig. 7)"),
    }
    if "diag/alpha" in result.arrays:
        figs["fig4_virtual_controls.png"] = _series_figure(
            result, "diag/alpha", "\\alpha", [1, 2, 3], prefix + "virtual controls (Fig. 4)")
        figs["fig5_filters.png"] = _series_figure(
            result, "diag/gamma", "\\gamma", [2, 3, 4],
            prefix + "first-order filter states (Fig. 5)")
    paths = []
    for name, fig in sorted(figs.items()):
        path = out / name
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


