"""Run figures: the same PNG bytes whichever process draws them."""

from __future__ import annotations

from pathlib import Path

import pytest

from fjmj import plots
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("controller", ["paper", "pd_gravity"])
def test_figures_drawn_in_two_processes_equal_one(tmp_path, controller):
    table = None if controller == "paper" else {"kind": controller}
    scen = load_scenario(str(ROOT / "scenarios" / "paper_2link.toml"), controller=table,
                         overrides=["run.duration=0.3"])
    result = scen.simulate(engine="numpy")
    one = plots.plot_run(result, tmp_path / "one", title=scen.name, workers=1)
    two = plots.plot_run(result, tmp_path / "two", title=scen.name, workers=2)
    assert [p.name for p in one] == [p.name for p in two]
    expected = 7 if controller == "paper" else 6  # Figs. 4-5 or diagnostics.png
    assert len(one) == expected
    for a, b in zip(one, two, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert not list((tmp_path / "two").glob(".*.tmp"))  # no temporary file left


def test_figures_the_drawing_process_fails_on_are_drawn_here(tmp_path, monkeypatch):
    """The forked drawing process dies on the first figure it takes from the queue: this
    process draws that one (and the rest), every PNG equals the one-process drawing."""
    import os

    scen = load_scenario(str(ROOT / "scenarios" / "paper_2link.toml"),
                         overrides=["run.duration=0.3"])
    result = scen.simulate(engine="numpy")
    one = plots.plot_run(result, tmp_path / "one", title=scen.name, workers=1)
    here, save = os.getpid(), plots._save
    drawn_here = []

    lost = tmp_path / "lost.txt"

    def failing_save(fig, path):
        if os.getpid() != here:
            lost.write_text(path.name)
            os._exit(1)  # the forked process dies with the figure unwritten
        drawn_here.append(path.name)
        save(fig, path)

    monkeypatch.setattr(plots, "_save", failing_save)
    two = plots.plot_run(result, tmp_path / "two", title=scen.name, workers=2)
    assert lost.read_text() in drawn_here  # the forked process took one, and lost it
    assert sorted(drawn_here) == sorted(p.name for p in one)
    for a, b in zip(one, two, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_a_run_from_a_huge_initial_state_still_gets_its_figures(tmp_path):
    """x0 = ±1e308 (finite, legal, outside the bounds: one sample) overflowed matplotlib's
    tick layout, and the figure process took summary.json with it (issue 22, item 12).
    Values beyond ±DRAW_LIMIT are not drawn, and the titles say so."""
    scen = load_scenario(ROOT / "scenarios" / "paper_2link.toml",
                         overrides=["run.duration=0.01", "run.x0=[1e308,-1e308,0,0,0,0,0,0]"])
    res = scen.simulate()
    assert res.status == "constraint_violated" and res.n_samples == 1
    shown, hidden = plots.drawable(res)
    assert hidden and shown["x"][0, 0] != shown["x"][0, 0] and shown["x"][0, 2] == 0.0
    assert res["x"][0, 0] == 1e308  # the result itself is untouched
    paths = plots.plot_run(res, tmp_path, title="huge", workers=1)
    assert len(paths) == 7 and all(p.stat().st_size > 1000 for p in paths)
    assert plots.drawable(load_scenario(ROOT / "scenarios" / "paper_2link.toml",
                                        overrides=["run.duration=0.01"]).simulate())[1] is False
