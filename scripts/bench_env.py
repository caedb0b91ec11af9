"""Environment steps per second against a bare mj_step loop on the same MJCF.

Every variant runs in this one process, interleaved, `--reps` times, and the medians are
printed (steps/s; the ratio of each to the bare loop's rate within the same repetition; and the
env-step ratio, the wall time of an env step over that of one bare step, the issue-21 target
being <= 3):

* bare: `bench_speed.bare_loop`, a Python loop of mj_step with ctrl written before each, one
  control period (control_period / timestep physics steps) per step.
* gym: `fjmj.envs.FjmjEnv.step` with a constant action (zero torque), episodes restarted by
  reset() when they end (resets are outside the timed steps).
* gym_policy: the same driven by `fjmj.envs.ControllerPolicy` (the scenario's controller on
  the observations; the numpy path of ``fjmj run``).
* dm: `fjmj.envs.DmEnv.step`, zero torque.

Usage (time it only on an otherwise idle machine):

    .venv/bin/python scripts/bench_env.py [--scenario scenarios/paper_2link.toml]
        [--steps 2000] [--reps 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_speed import bare_loop

from fjmj.envs import ControllerPolicy, DmEnv, FjmjEnv

ROOT = Path(__file__).resolve().parent.parent


def gym_steps(env: FjmjEnv, steps: int, policy=None) -> float:
    """Wall time of `steps` env.step calls (a zero action, or `policy`'s), s; resets outside."""
    zero = np.zeros(env.action_space.shape)
    total, done = 0.0, 0
    while done < steps:
        obs, _ = env.reset()
        start = time.perf_counter()
        while done < steps:
            obs, _, terminated, truncated, _ = env.step(zero if policy is None else policy(obs))
            done += 1
            if terminated or truncated:
                break
        total += time.perf_counter() - start
    return total


def dm_steps(env: DmEnv, steps: int) -> float:
    """Wall time of `steps` DmEnv.step calls with zero torque, s; resets outside."""
    zero = np.zeros(env.action_spec().shape)
    total, done = 0.0, 0
    while done < steps:
        env.reset()
        start = time.perf_counter()
        while done < steps:
            step = env.step(zero)
            done += 1
            if step.last():
                break
        total += time.perf_counter() - start
    return total


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_2link.toml"))
    parser.add_argument("--steps", type=int, default=2000, help="control steps per variant")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args()
    if args.steps < 1 or args.reps < 1:
        parser.error("--steps and --reps must be >= 1")
    gym = FjmjEnv(args.scenario)
    dm = DmEnv(args.scenario)
    policy = ControllerPolicy(gym)
    substeps = round(gym.core.control_period / gym.core.plant.dt)
    xml = gym.core.scenario.mjcf_xml()
    variants = {
        "bare": lambda: bare_loop(xml, args.steps * substeps),
        "gym": lambda: gym_steps(gym, args.steps),
        "gym_policy": lambda: gym_steps(gym, args.steps, policy),
        "dm": lambda: dm_steps(dm, args.steps),
    }
    for run in variants.values():  # warm-up (numba kernels, caches), untimed
        run()
    rates: dict[str, list[float]] = {name: [] for name in variants}
    ratios: dict[str, list[float]] = {name: [] for name in variants if name != "bare"}
    costs: dict[str, list[float]] = {name: [] for name in variants if name != "bare"}
    for _ in range(args.reps):
        times = {name: run() for name, run in variants.items()}
        for name, seconds in times.items():
            rates[name].append(args.steps / seconds)
            if name != "bare":
                ratios[name].append(times["bare"] / seconds)
                costs[name].append(seconds / times["bare"])
    result = {
        "scenario": args.scenario, "steps": args.steps, "reps": args.reps,
        "substeps": substeps,
        "steps_per_s": {name: statistics.median(v) for name, v in rates.items()},
        "ratio_to_bare": {name: statistics.median(v) for name, v in ratios.items()},
        "env_step_ratio": {name: statistics.median(v) for name, v in costs.items()},
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{Path(args.scenario).name}: {args.steps} control steps ({substeps} mj_step each), "
          f"median of {args.reps}")
    for name, rate in result["steps_per_s"].items():
        ratio = result["ratio_to_bare"].get(name)
        cost = result["env_step_ratio"].get(name)
        tail = "" if ratio is None else \
            f"  (rate env/bare = {ratio:.3f}; env step = {cost:.2f} × a bare step)"
        print(f"  {name:<11} {rate:>10.0f} steps/s  {1e6 / rate:8.1f} µs/step{tail}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
