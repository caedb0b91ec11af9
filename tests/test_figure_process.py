"""The drawing process of `fjmj run`: the same figures as drawing them here, also when it is
gone, and the run handed over through shared memory unchanged."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest

from fjmj import figure_process, plots
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"

pytestmark = pytest.mark.skipif(not figure_process.available(), reason="no fork here")


@pytest.fixture(scope="module")
def result():
    return load_scenario(SCEN, overrides=["run.duration=0.3"]).simulate()


def test_the_run_goes_through_shared_memory_bit_for_bit(result):
    """Every array (the diagnostics are strided views of one table) and every other field of
    the RunResult come back equal, NaN and -0.0 included."""
    result.arrays["u"][3] = [np.nan, -0.0]
    fd, size, lengths = figure_process._pack(result)
    try:
        again = figure_process._unpack(fd, size, lengths)
    finally:
        os.close(fd)
    assert lengths  # the contiguous arrays went out of band
    assert again.status == result.status and again.message == result.message
    assert again.n_samples == result.n_samples and again.dt == result.dt
    assert again.arrays.keys() == result.arrays.keys()
    for key, arr in result.arrays.items():
        other = again.arrays[key]
        assert other.shape == arr.shape and other.dtype == arr.dtype, key
        assert (np.ascontiguousarray(other).view(np.uint64)
                == np.ascontiguousarray(arr).view(np.uint64)).all(), key


def test_the_drawing_process_draws_the_same_figures(result, tmp_path):
    here = plots.plot_run(result, tmp_path / "here", title="t", workers=1)
    with figure_process.started() as drawer:
        assert drawer.process is not None and drawer.process.is_alive()
        there = drawer.draw(result, tmp_path / "there", title="t")
        assert drawer.error is None
    assert drawer.process is None  # closed with the block
    assert [p.name for p in there] == [p.name for p in here]
    for a, b in zip(here, there, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_a_vanished_drawing_process_is_replaced_by_drawing_here(result, tmp_path):
    here = plots.plot_run(result, tmp_path / "here", title="t", workers=1)
    with figure_process.started() as drawer:
        os.kill(drawer.process.pid, signal.SIGKILL)
        drawer.process.join()
        there = drawer.draw(result, tmp_path / "there", title="t")
        assert drawer.error is not None and "gone" in drawer.error
    for a, b in zip(here, there, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_the_drawing_process_ignores_sigint_and_exits_with_its_pipe(tmp_path):
    with figure_process.started() as drawer:
        process = drawer.process
        os.kill(process.pid, signal.SIGINT)
        process.join(timeout=0.5)
        assert process.is_alive()  # ignored
    process.join(timeout=10)
    assert process.exitcode == 0


def test_no_process_when_not_enabled(result, tmp_path):
    with figure_process.started(enabled=False) as drawer:
        assert drawer.process is None
        paths = drawer.draw(result, tmp_path / "figs", title="t")
    assert len(paths) == 7 and all(p.exists() for p in paths)
