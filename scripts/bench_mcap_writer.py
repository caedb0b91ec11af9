"""CPU time and size of the MCAP writer alone: the paper scenario's 20 s of recorded arrays
written block by block (one simulated second each) by `McapRecorder`, median of `--repeats`.

Prints the writer's CPU time per run (process time around the block writes, so the loop and
the .rrd are left out), the file size, and the uncompressed bytes of each topic's messages.
It uses only McapRecorder's constructor, write_block and close, so the same script measures an
older checkout too (``PYTHONPATH=<checkout>/src``), which is how docs/recording.md compares the
protobuf messages with the JSON ones they replaced. Usage:

    .venv/bin/python scripts/bench_mcap_writer.py [--repeats 7] [--scenario PATH]
        [--zstd-level L]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

from mcap.reader import make_reader

from fjmj import runner
from fjmj.recording import columns, session
from fjmj.recording.mcap.recorder import McapRecorder
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_2link.toml"))
    parser.add_argument("--zstd-level", type=int, default=None,
                        help="compress at this level instead of the recorder's ZSTD_LEVEL")
    args = parser.parse_args()
    if args.zstd_level is not None:
        from fjmj.recording.mcap import recorder

        if not hasattr(recorder, "ZSTD_LEVEL"):
            parser.error("--zstd-level: this checkout's recorder has a fixed level (3)")
        recorder.ZSTD_LEVEL = args.zstd_level
    scen = load_scenario(args.scenario, overrides=[f"run.duration={args.duration}"])
    result = scen.simulate()
    ctrl = scen.build_controller()
    n = scen.params.n
    layout = columns.specs(runner.allocate(0, n, ctrl.diagnostic_shapes()), n,
                           ctrl.diagnostic_units())
    block = max(1, round(1.0 / scen.run.control_period))
    steps = result.n_samples
    times = []
    with tempfile.TemporaryDirectory(prefix="fjmj-mcap-") as tmp:
        path = Path(tmp) / "run.mcap"
        for _ in range(args.repeats):
            path.unlink(missing_ok=True)
            recorder = McapRecorder(path, params=scen.params, layout=layout,
                                    control_period=scen.run.control_period,
                                    display_rate=scen.record.display_rate,
                                    view_rate=scen.record.view_rate,
                                    metadata=session.metadata(scen, plant="mujoco"))
            start = time.process_time()
            for k in range(0, steps, block):
                recorder.write_block(result.arrays, k, min(steps, k + block))
            times.append(time.process_time() - start)
            recorder.close(session.result_metadata(result))
        sizes: dict[str, list[int]] = {}
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages():
                sizes.setdefault(channel.topic, []).append(len(message.data))
        total = path.stat().st_size
    print(f"{scen.name}: {steps} steps, writer CPU {1e3 * statistics.median(times):.1f} ms "
          f"(median of {args.repeats}), file {total / 1e6:.2f} MB")
    for topic, lengths in sizes.items():
        print(f"  {topic:<14} {len(lengths):>6} messages {sum(lengths) / 1e3:>10.1f} kB "
              f"uncompressed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
