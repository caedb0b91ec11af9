"""Closed-loop speed against a bare MuJoCo loop: the issue's single-run and recording targets.

Every variant runs in this one process, interleaved, `--reps` times; the medians give:

* single_run_ratio: bare / closed loop, the paper scenario on the compiled path with full
  recording (MCAP during the run, .rrd after it; figures excluded), against a bare Python
  loop of mj_step on the same MJCF with ctrl written every step. Target >= 0.5: the closed
  loop runs at least at half the bare step rate.
* numpy_ratio: the same on the numpy path (reported, no target).
* n7_ratio: bare / closed loop per executed step for the 7-link arm of
  scenarios/suite/arm7.toml under the paper law (compiled, recorded), against a bare loop on
  its own MJCF (reported). The paper law leaves the bounds on that arm after a few hundred
  steps, so the run's µs/step is its loop time over the steps it actually ran (opening the
  recording and writing the .rrd are left out; the block it flushes when it stops is in),
  and the output says which law ran and how its run ended. n7_plain_ratio: the same for the
  compiled run without recording.
* recording_ratio: the compiled paper run with full recording over the same run without any
  (target <= 1.25).
* Every ratio is the median, over the repetitions, of the ratio within each repetition (its
  two variants ran one after the other, so a change of the shared machine's speed between
  repetitions cancels); the ratios of the variants' medians are printed beside them
  (``ratio_of_medians`` in the JSON).
* c_ratio: `mujoco.rollout` with one thread over the paper scenario's compiled run with full
  recording, per step, both as marginal rates: the time of a run of --duration minus that of
  a run of a fifth of it, over the steps between (which cancels the start-up, opening the
  recording and the fixed part of closing it, for both). Target >= 0.8: the closed loop with
  full recording within 1.25x of MuJoCo's own C loop.
* n7_c_ratio: `mujoco.rollout` with one thread, per step, on the 7-link arm's model, over the
  recorded 7-link run's loop time per executed step. Target >= 0.7.
* sweep_ratio: `mujoco.rollout` with 2 threads stepping the 256 sampled models of the sweep
  open loop (zero ctrl) for the whole duration, over `fjmj sweep` of the same 256 variants
  (``--sample`` over K and J, each run's seed from its child; compiled, no recording,
  ``--jobs 2``, outputs written), median of ``--sweep-reps`` (target >= 0.5). The sweep's
  wall time includes its worker processes' start-up; ``--sweep-runs 0`` skips it.

Compile time is excluded: one untimed run of each variant comes first. Usage:

    .venv/bin/python scripts/bench_speed.py [--reps 5] [--duration 20] [--sweep-runs 256]
        [--sweep-reps 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco
import numpy as np

from fjmj.recording.session import record_scenario
from fjmj.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
TARGETS = {"single_run_ratio": (">=", 0.5), "recording_ratio": ("<=", 1.10),
           "sweep_ratio": (">=", 0.8), "c_ratio": (">=", 0.8), "n7_c_ratio": (">=", 0.7)}
#: The sweep of the sweep target: K and J of each joint scaled by a factor in [0.8, 1.2].
SWEEP_SAMPLES = ("robot.stiffness=scale(0.8,1.2)", "robot.rotor_inertia=scale(0.8,1.2)")


def bare_loop(xml: str, steps: int) -> float:
    """Wall time of `steps` mj_step calls from Python with ctrl written before each, s."""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    u = np.zeros(model.nu)
    start = time.perf_counter()
    for _ in range(steps):
        data.ctrl[:] = u
        mujoco.mj_step(model, data)
    return time.perf_counter() - start


def rollout_time(xmls: list[str], steps: int, threads: int = 2, batch: int = 32) -> float:
    """Wall time of `mujoco.rollout` stepping every model of `xmls` `steps` steps from rest
    with zero ctrl, `threads` MjData (threads), `batch` rollouts per call (the state buffer
    of a call is batch × steps × nstate floats), s."""
    from mujoco import rollout

    models = [mujoco.MjModel.from_xml_string(x) for x in xmls]
    datas = [mujoco.MjData(models[0]) for _ in range(threads)]
    size = mujoco.mj_stateSize(models[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state0 = np.empty(size)
    mujoco.mj_getState(models[0], datas[0], state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    buffer = np.empty((batch, steps, size))
    start = time.perf_counter()
    for i in range(0, len(models), batch):
        chunk = models[i:i + batch]
        rollout.rollout(chunk, datas, np.tile(state0, (len(chunk), 1)),
                        np.zeros((len(chunk), steps, models[0].nu)), nstep=steps,
                        state=buffer[:len(chunk)])
    return time.perf_counter() - start


class Replay:
    """MuJoCo's own loop on a run's inputs: `mujoco.rollout` with one thread, fed the ctrl and
    xfrc_applied that the closed loop wrote at every step (so that it does the same physics:
    the disturbance's wrenches included), from the run's initial state."""

    def __init__(self, scen) -> None:
        from fjmj.disturbances import joint_couple_wrenches, tip_wrenches
        from fjmj.kinematics import tip_forces_torque_k, tip_levers_k

        run = scen.simulate(engine="compiled")
        plant = scen.build_plant()
        m = self.model = plant.model
        steps = self.steps = run.n_samples
        ctrl = np.zeros((steps, m.nu))
        ctrl[:, plant.actuators] = run["u"]
        xfrc = np.zeros((steps, m.nbody, 6))
        tip = bool(np.any(run["f_tip"]))
        for k in range(steps):
            # the joint couples of the disturbance signal (d without the tip force's J^T F)
            q = run["x"][k, :plant.n]
            signal = run["d"][k] - (tip_forces_torque_k(plant.chain, q, run["f_tip"][k])
                                    if tip else 0.0)
            joint_couple_wrenches(signal, plant.axes, plant.link_bodies, plant.parent_bodies,
                                  xfrc[k])
            if tip:
                tip_wrenches(run["f_tip"][k], tip_levers_k(plant.chain, q),
                             plant.link_bodies, xfrc[k])
        self.control = np.concatenate([ctrl, xfrc.reshape(steps, -1)], axis=1)[None]
        self.spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
        self.data = mujoco.MjData(m)
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.state0 = np.empty(mujoco.mj_stateSize(m, full))
        mujoco.mj_getState(m, self.data, self.state0, full)
        self.buffer = np.empty((1, steps, self.state0.size))
        self.time(steps)
        qpos = self.buffer[0, :-1, 1:1 + m.nq]  # state after step k = the run's x at k + 1
        link = np.abs(qpos[:, plant.link_qpos] - run["x"][1:, :plant.n]).max(initial=0.0)
        self.note = (f"mujoco.rollout, 1 thread, the run's ctrl and xfrc replayed: its link "
                     f"angles differ from the run's by at most {link:.3g} rad")

    def time(self, steps: int) -> float:
        """Wall time of the first `steps` steps, s."""
        from mujoco import rollout

        start = time.perf_counter()
        rollout.rollout(self.model, [self.data], self.state0[None],
                        self.control[:, :steps], control_spec=self.spec, nstep=steps,
                        state=self.buffer[:, :steps])
        return time.perf_counter() - start


def sweep_variants(path: Path, runs: int, duration: float):
    """The sweep spec and the MJCF of each of its variants."""
    from fjmj.sweep import make_spec
    from fjmj.sweep.executors import load
    from fjmj.sweep.spec import plan

    spec = make_spec(str(path), sample=list(SWEEP_SAMPLES), runs=runs,
                     sets=[f"run.duration={duration}"])
    jobs = plan(spec, path.read_text(), None)
    return spec, [load(job).mjcf_xml() for job in jobs]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--duration", type=float, default=20.0, help="s simulated per run")
    parser.add_argument("--sweep-runs", type=int, default=256,
                        help="variants of the sweep target (0: skip it)")
    parser.add_argument("--sweep-reps", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args()
    overrides = [f"run.duration={args.duration}"]
    paper = load_scenario(str(ROOT / "scenarios" / "paper_2link.toml"), overrides=overrides)
    short = load_scenario(str(ROOT / "scenarios" / "paper_2link.toml"),
                          overrides=[f"run.duration={args.duration / 5}"])
    arm7 = load_scenario(str(ROOT / "scenarios" / "suite" / "arm7.toml"),
                         overrides=[*overrides, 'controller.kind="paper"'])
    steps = {s.name: round(s.run.duration / s.plant.timestep) for s in (paper, arm7)}
    short_steps = round(short.run.duration / short.plant.timestep)
    xml = {s.name: s.mjcf_xml() for s in (paper, arm7)}
    times: dict[str, list[float]] = {}
    status: dict[str, str] = {}
    loop_us: dict[str, list[float]] = {}  # µs per executed step of each run's loop

    with tempfile.TemporaryDirectory(prefix="fjmj-speed-") as tmp:
        def note(scen, result, tag: str) -> None:
            law = scen.controller_kind
            status[tag] = (f"{law} law, {result.engine}: {result.status} after "
                           f"{result.n_samples} of {steps[scen.name]} steps")
            loop_us.setdefault(tag, []).append(1e6 * result.wall_time
                                               / max(result.n_samples, 1))

        def recorded(scen, engine: str, tag: str) -> float:
            start = time.perf_counter()
            run = record_scenario(scen, Path(tmp) / tag, outputs=("mcap", "rrd"), engine=engine)
            elapsed = time.perf_counter() - start
            note(scen, run.result, tag)
            return elapsed

        def plain(scen, engine: str, tag: str) -> float:
            start = time.perf_counter()
            result = scen.simulate(engine=engine)
            elapsed = time.perf_counter() - start
            note(scen, result, tag)
            return elapsed

        variants = {
            "bare_paper": lambda: bare_loop(xml[paper.name], steps[paper.name]),
            "compiled_recorded": lambda: recorded(paper, "compiled", "compiled_recorded"),
            "compiled_plain": lambda: plain(paper, "compiled", "compiled_plain"),
            "numpy_recorded": lambda: recorded(paper, "numpy", "numpy_recorded"),
            "bare_n7": lambda: bare_loop(xml[arm7.name], steps[arm7.name]),
            "n7_compiled_recorded": lambda: recorded(arm7, "compiled", "n7_compiled_recorded"),
            "n7_compiled_plain": lambda: plain(arm7, "compiled", "n7_compiled_plain"),
            "rollout_paper": lambda: replay[paper.name].time(steps[paper.name]),
            "rollout_paper_short": lambda: replay[paper.name].time(short_steps),
            "compiled_recorded_short": lambda: recorded(short, "compiled",
                                                        "compiled_recorded_short"),
            "rollout_n7": lambda: replay[arm7.name].time(replay[arm7.name].steps),
        }
        replay = {s.name: Replay(s) for s in (paper, arm7)}
        status["rollout_paper"] = status["rollout_paper_short"] = replay[paper.name].note
        status["rollout_n7"] = replay[arm7.name].note
        compile_start = time.perf_counter()
        for name in ("compiled_plain", "n7_compiled_recorded"):
            variants[name]()  # compiles (or loads) the loops; not timed
        compile_time = time.perf_counter() - compile_start
        loop_us.clear()
        for rep in range(args.reps):
            for name, run in variants.items():
                times.setdefault(name, []).append(run())
            if not args.json:
                print(f"rep {rep + 1}/{args.reps}: " + ", ".join(
                    f"{k} {v[-1]:.3f} s" for k, v in times.items()), file=sys.stderr, flush=True)

        if args.sweep_runs > 0:
            from fjmj.sweep import run_sweep

            spec, sweep_xmls = sweep_variants(ROOT / "scenarios" / "paper_2link.toml",
                                              args.sweep_runs, args.duration)
            sweep_steps = steps[paper.name]
            status["rollout_2_threads"] = (f"mujoco.rollout, 2 threads, {len(sweep_xmls)} "
                                           "models, open loop")
            for rep in range(args.sweep_reps):
                times.setdefault("rollout_2_threads", []).append(
                    rollout_time(sweep_xmls, sweep_steps))
                start = time.perf_counter()
                done = run_sweep(spec, out=Path(tmp) / "sweep", jobs=2, plots=True)
                times.setdefault("sweep_jobs_2", []).append(time.perf_counter() - start)
                status["sweep_jobs_2"] = (f"{len(done.rows)} runs, "
                                          f"{done.steps} steps simulated")
                if not args.json:
                    print(f"sweep rep {rep + 1}/{args.sweep_reps}: rollout "
                          f"{times['rollout_2_threads'][-1]:.2f} s, sweep "
                          f"{times['sweep_jobs_2'][-1]:.2f} s", file=sys.stderr, flush=True)

    med = {k: statistics.median(v) for k, v in times.items()}
    # µs per step actually run: the bare loops over their whole grid; each closed loop over
    # the steps it ran (its total time for the paper runs, which complete; the loop time for
    # n7, whose run can stop early).
    per_step = {k: 1e6 * v / (short_steps if k.endswith("_short") else
                              steps[arm7.name if "n7" in k else paper.name])
                for k, v in med.items()}
    per_step["rollout_n7"] = 1e6 * med["rollout_n7"] / replay[arm7.name].steps
    for k in ("rollout_2_threads", "sweep_jobs_2"):  # per step of one run, both threads
        if k in med:
            per_step[k] = 1e6 * med[k] / (steps[paper.name] * args.sweep_runs)
    for k in ("n7_compiled_recorded", "n7_compiled_plain"):
        per_step[k] = statistics.median(loop_us[k])
    def paired(num: str, den: str) -> float:
        """Median over the repetitions of num/den within each one (the two ran next to each
        other, so a change of the machine's speed between repetitions cancels)."""
        return statistics.median(a / b for a, b in zip(times[num], times[den], strict=True))

    def marginal(name: str) -> list[float]:
        """s per step between the short and the full run, each repetition."""
        return [(a - b) / (steps[paper.name] - short_steps) for a, b in
                zip(times[name], times[f"{name}_short"], strict=True)]

    marginal_us = {k: 1e6 * statistics.median(marginal(k))
                   for k in ("rollout_paper", "compiled_recorded")}
    out = {
        "duration": args.duration,
        "reps": args.reps,
        "warmup_s": compile_time,
        "median_s": med,
        "times_s": times,  # every repetition of every variant, in the order they ran
        "us_per_step": per_step,
        "loop_us_per_executed_step": {k: statistics.median(v) for k, v in loop_us.items()},
        "single_run_ratio": paired("bare_paper", "compiled_recorded"),
        "numpy_ratio": paired("bare_paper", "numpy_recorded"),
        "n7_ratio": per_step["bare_n7"] / per_step["n7_compiled_recorded"],
        "n7_plain_ratio": per_step["bare_n7"] / per_step["n7_compiled_plain"],
        "recording_ratio": paired("compiled_recorded", "compiled_plain"),
        "marginal_us_per_step": marginal_us,
        "c_ratio": statistics.median(a / b for a, b in zip(
            marginal("rollout_paper"), marginal("compiled_recorded"), strict=True)),
        "n7_c_ratio": per_step["rollout_n7"] / per_step["n7_compiled_recorded"],
        "sweep_ratio": (paired("rollout_2_threads", "sweep_jobs_2")
                        if "sweep_jobs_2" in med else None),
        # The same ratios from the medians of each variant (the estimator before 2026-12-13).
        "ratio_of_medians": {
            "single_run_ratio": med["bare_paper"] / med["compiled_recorded"],
            "recording_ratio": med["compiled_recorded"] / med["compiled_plain"],
            "sweep_ratio": (med["rollout_2_threads"] / med["sweep_jobs_2"]
                            if "sweep_jobs_2" in med else None)},
        "status": status,
        "device": f"{os.cpu_count()} CPUs, mujoco {mujoco.__version__}",
    }
    out["targets"] = {k: {"rule": f"{op} {v}",
                          "met": bool(out[k] >= v if op == ">=" else out[k] <= v)}
                      for k, (op, v) in TARGETS.items() if out[k] is not None}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{'variant':<22} {'median s':>10} {'µs/step':>10}  run")
        for k in med:
            print(f"{k:<22} {med[k]:>10.3f} {out['us_per_step'][k]:>10.2f}  "
                  f"{status.get(k, 'bare mj_step loop')}")
        print("(n7_*: µs/step is the run's loop time over the steps it ran)")
        print("marginal µs/step (full run minus a fifth of it): " + ", ".join(
            f"{k} {v:.2f}" for k, v in marginal_us.items()))
        for k in ("single_run_ratio", "numpy_ratio", "n7_ratio", "n7_plain_ratio",
                  "recording_ratio", "c_ratio", "n7_c_ratio", "sweep_ratio"):
            if out[k] is None:
                continue
            rule = out["targets"].get(k)
            verdict = f"  (target {rule['rule']}: {'met' if rule['met'] else 'NOT met'})" \
                if rule else ""
            print(f"{k:<22} {out[k]:>10.3f}{verdict}")
        print("(ratios: the median over the repetitions of each repetition's own ratio; from "
              "the medians instead: " + ", ".join(
                  f"{k} {v:.3f}" for k, v in out["ratio_of_medians"].items() if v is not None)
              + ")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
