"""Recording overhead: the paper scenario with full MCAP + Rerun recording vs recording off.

Both variants run in this one process, interleaved, REPEATS times each; the script prints each
time, the medians and their ratio against the issue's target (<= 1.25). Figure rendering is
excluded (it is not part of the recording). Usage:

    .venv/bin/python scripts/bench_recording.py [--repeats 5] [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

from fjmj.recording.session import record_scenario
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
TARGET = 1.25


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=None, help="s (default: scenario's)")
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_2link.toml"))
    args = parser.parse_args()
    overrides = [] if args.duration is None else [f"run.duration={args.duration}"]
    scen = load_scenario(args.scenario, overrides=overrides)
    off, on = [], []
    with tempfile.TemporaryDirectory(prefix="fjmj-bench-") as tmp:
        for i in range(args.repeats):
            start = time.perf_counter()
            scen.simulate()
            off.append(time.perf_counter() - start)
            start = time.perf_counter()
            record_scenario(scen, Path(tmp) / f"rep{i}", outputs=("mcap", "rrd"))
            on.append(time.perf_counter() - start)
            print(f"repeat {i + 1}: recording off {off[-1]:.3f} s, on {on[-1]:.3f} s",
                  flush=True)
    m_off, m_on = statistics.median(off), statistics.median(on)
    ratio = m_on / m_off
    print(f"{scen.name}, {scen.run.duration:g} s simulated, median of {args.repeats}:")
    print(f"  recording off: {m_off:.3f} s")
    print(f"  MCAP + Rerun : {m_on:.3f} s")
    print(f"  ratio        : {ratio:.3f} (target <= {TARGET}) -> "
          f"{'met' if ratio <= TARGET else 'NOT met'}")
    return 0 if ratio <= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
