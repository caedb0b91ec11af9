"""SIGINT and SIGTERM end `fjmj run` at a step boundary, with every output finished once."""

from pathlib import Path

import numpy as np
import pytest

from fjmj.recording import background, columns, load
from fjmj.recording.session import metadata, result_metadata
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios" / "paper_2link.toml"


class _InterruptedAfterSend:
    """The writer's pipe, with a KeyboardInterrupt raised once right after the block that
    starts at `at` was sent: as a signal handled between the send and `write_block` noting it
    (the race behind "block at step 9000 does not continue step 10000")."""

    def __init__(self, conn, at: int) -> None:
        self.conn, self.at, self.raised = conn, at, False

    def send(self, message) -> None:
        self.conn.send(message)
        if message[0] == "block" and message[2] == self.at and not self.raised:
            self.raised = True
            raise KeyboardInterrupt

    def __getattr__(self, name):
        return getattr(self.conn, name)


def test_a_block_handed_over_twice_is_written_once(tmp_path):
    """The runner hands the block again after an interrupt that came just after it was sent;
    the writer process writes it once: the MCAP loads, and equals the run bit for bit."""
    if not background.available():
        pytest.skip("no fork here")
    from fjmj import runner

    scen = load_scenario(SCEN, overrides=["run.duration=3", "record.outputs=['mcap']"])
    controller = scen.build_controller()
    layout = columns.specs(runner.allocate(0, 2, controller.diagnostic_shapes()), 2,
                           controller.diagnostic_units())
    spec = background.McapSpec(path=tmp_path / "run.mcap", params=scen.params, layout=layout,
                               control_period=1e-3, display_rate=scen.record.display_rate,
                               view_rate=scen.record.view_rate,
                               metadata=metadata(scen, plant="mujoco"))
    recorder = background.BackgroundRecorder(layout, block_rows=1000, total_steps=3000,
                                             mcap=spec, rrd=None)
    recorder._conn = racy = _InterruptedAfterSend(recorder._conn, 1000)
    result = scen.simulate(on_block=recorder.write_block)
    assert racy.raised
    # The interrupt reached the runner inside the block callback: the run stops there, and
    # its last flush hands rows 1000..1999 over again.
    assert result.status == "interrupted" and result.n_samples == 2000
    recorder.close(result_metadata(result), result.status, result.message)
    got = load(tmp_path / "run.mcap").result
    assert got.n_samples == 2000 and got.status == "interrupted"
    for key, arr in result.arrays.items():
        assert np.array_equal(got.arrays[key], arr, equal_nan=True), key
