"""fjmj.envs as RL and safe-RL users train on it (issue 21): Stable-Baselines3's call pattern
without SB3, rgb_array frames rendered headless, a reward that ranks the shipped laws as the
leaderboard does, ending early never paying, episodes and seeds that are the benchmark's,
Safety-Gymnasium's step, named and normalized observations, dm_env's concatenation."""

import copy
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import dm_env
import gymnasium
import numpy as np
import pytest
import tree

import fjmj.envs as fe
from fjmj import metrics
from fjmj.bench import entries, plan
from fjmj.envs import safety
from fjmj.scenario import loads

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_2link.toml"
SUITE = ROOT / "scenarios" / "suite"
SHORT = ["run.duration=0.05"]  # 50 control steps
SHIPPED = [i for i, path in fe.IDS.items() if path is not None]


# --- SB3's call pattern, and rendering ------------------------------------------------------

def test_sb3_call_pattern_make_with_rgb_array_and_a_vector_loop():
    """What stable_baselines3.common.env_util.make_vec_env does first, without SB3:
    gymnasium.make(id, render_mode="rgb_array") (it used to raise), then a vector env
    (gymnasium's SyncVectorEnv, as DummyVecEnv steps its copies) with float32 actions sampled
    from the space for 30 steps: float32 flat observations of 27 names, finite rewards."""
    def make():
        return fe.flat(gymnasium.make("fjmj/Paper2Link-v0", render_mode="rgb_array",
                                      duration=0.02))
    env = make()
    assert env.render_mode == "rgb_array" and env.spec.max_episode_steps == fe.EPISODE_STEPS
    envs = gymnasium.vector.SyncVectorEnv([make, make])
    envs.action_space.seed(0)
    obs, infos = envs.reset(seed=[0, 1])
    assert obs.shape == (2, 27) and obs.dtype == np.float32
    assert infos["episode"].tolist() == [0, 1]
    ended = 0
    for _ in range(30):
        obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert obs.dtype == np.float32 and np.all(np.isfinite(rewards))
        ended += int(np.sum(terminated | truncated))
    assert ended >= 2  # 20-step episodes: each copy ended (and autoreset) at least once
    envs.close()
    with pytest.raises(fe.EnvError) as err:  # this suite runs with MUJOCO_GL=disable
        env.reset()
        env.render()
    assert str(err.value) == ("render(): MuJoCo's rendering is off (MUJOCO_GL=disable); start "
                              "Python with MUJOCO_GL=egl (or osmesa) to render rgb_array frames")
    plain = gymnasium.make("fjmj/Paper2Link-v0", duration=0.02)
    plain.reset()
    assert plain.render() is None


RENDER = textwrap.dedent("""
    import json, sys, warnings
    import gymnasium, numpy as np
    import fjmj.envs as fe
    from gymnasium.utils.env_checker import check_env
    try:
        import mujoco
        mujoco.GLContext(8, 8).free()
    except Exception as exc:
        print(json.dumps({"skip": f"{type(exc).__name__}: {exc}"})); sys.exit(0)
    env = gymnasium.make("fjmj/Paper2Link-v0", render_mode="rgb_array", duration=0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)  # its render check too
    env.reset()
    frame = env.render()
    lit = frame.astype(int).sum(axis=2) > 30  # the background is black (no skybox)
    rows, cols = np.nonzero(lit)
    link = (frame[..., 2] > frame[..., 0] + 40) & lit  # the links' blue (0.2, 0.45, 0.8)
    make = lambda: gymnasium.make("fjmj/Funnel-v0", render_mode="rgb_array", duration=0.02)
    vec = gymnasium.vector.SyncVectorEnv([make, make])
    vec.reset(seed=[0, 1])
    vec.step(np.zeros((2, 2), np.float32))
    frames = vec.render()
    print(json.dumps({"shape": frame.shape, "dtype": str(frame.dtype),
                      "lit": float(lit.mean()), "row": float(rows.mean()),
                      "col": float(cols.mean()), "link": float(link.mean()),
                      "vec": [list(f.shape) for f in frames]}))
""")


def test_rgb_array_frames_render_headless_through_egl():
    """A frame of the paper's arm hanging at rest, rendered by mujoco.Renderer through EGL in
    a child process (MUJOCO_GL is read once, when mujoco is imported). The camera frames a
    circle of 1.1 × the reach (2 m) in its vertical field of view, so the frame spans 4.4 m
    high and 5.87 m wide (4:3), 25.8 m². The arm shows two 1 m × 8 cm capsules (0.16 m²) and
    two rotor discs of 8 cm radius (0.04 m², 15 cm nearer the camera): 0.8 % of the frame
    lit, allowed 0.3-3 % (shading, antialiasing, perspective). It hangs from the centre
    straight down to 2 m: the lit pixels' mean column is the centre ±3 px and their mean row
    lies below it, by about 1 m of the 2.2 m half-height, 0.45 × 240 = 109 px, allowed
    60-160 px. gymnasium's check_env (with its render check) passes, and a SyncVectorEnv
    renders one frame per copy."""
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("PYOPENGL_PLATFORM", None)
    out = subprocess.run([sys.executable, "-c", RENDER], capture_output=True, text=True,
                         env=env, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    if "skip" in got:
        assert not os.environ.get("FJMJ_REQUIRE_EGL"), got["skip"]  # CI: it must run
        pytest.skip(f"no EGL on this machine (Makefile's test target installs libegl1 and "
                    f"libegl-mesa0): {got['skip']}")
    assert (got["shape"], got["dtype"]) == ([480, 640, 3], "uint8")
    assert 0.003 <= got["lit"] <= 0.03
    assert abs(got["col"] - 320) <= 3
    assert 60 <= got["row"] - 240 <= 160
    assert got["link"] > 0.25 * got["lit"]  # the links are most of it
    assert got["vec"] == [[480, 640, 3]] * 2


# --- the reward -------------------------------------------------------------------------------

LAWS = ["paper", "pd_gravity", "singular_perturbation", "feedback_linearization", "dsc_model"]


@pytest.mark.parametrize("path", [PAPER, SUITE / "saturation.toml"],
                         ids=["paper_2link", "saturation"])
def test_returns_rank_the_shipped_laws_as_the_leaderboard_does(path):
    """Bench episode 0 of 1 s, every shipped law through ControllerPolicy (as `fjmj bench`
    puts an entry's [controller] table on the scenario) and zero torque: the returns order
    them exactly as the leaderboard's RMS |z1| after settling (metrics.of_run on the same
    episode) does, all completed. The tracking part of each return is −dt·Σ_late (z1/b)²
    = −dt·N_late·n·RMS²/b², the leaderboard's number itself, to summation rounding (rel 1e-9
    over 750 terms, plus the last observation's, at t = 1 s, which a run does not record);
    the control part is what may reorder, and ρ = 1e-7 keeps it ≥ 1000×
    below every gap here (the tightest, saturation, allows 1.1e-4)."""
    env = fe.FjmjEnv(path, duration=1.0)
    core = env.core
    rows = []
    for kind in [None, *LAWS]:
        policy = (lambda obs: np.zeros(2)) if kind is None else \
            fe.ControllerPolicy(env, controller={"kind": kind})
        obs, _ = env.reset(seed=0)
        ret = control = 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            ret += reward
            control += info["reward_control"]
            if terminated or truncated:
                break
        m = metrics.of_run(env.scenario, core.result())
        assert m.status == "completed", kind
        # the result's rows t >= settle (0.25 s .. 0.999 s: 750), and the observation at t = 1 s,
        # which the reward sees and a run does not record
        late = round((1.0 - core.settle) / core.control_period)
        tracking = ret + core.control_weight * core.control_period * control
        assert tracking == pytest.approx(
            -core.control_period * (late * core.n * m.rms_z1_after_settle**2
                                    / core.z1_scale**2 + info["reward_tracking"]), rel=1e-9)
        rows.append((m.rms_z1_after_settle, ret, kind))
    by_rms = [r[2] for r in sorted(rows)]
    by_return = [r[2] for r in sorted(rows, key=lambda r: -r[1])]
    assert by_return == by_rms
    assert len({r[0] for r in rows}) == len(rows)  # no ties to hide a swap


def _run(env, actions):
    """Step `env` with `actions` (an iterable, or a callable of the step) until it ends;
    (return, steps, info)."""
    ret, k = 0.0, 0
    while True:
        a = actions(k) if callable(actions) else actions
        _, reward, terminated, truncated, info = env.step(a)
        ret, k = ret + reward, k + 1
        if terminated or truncated:
            return ret, k, info


def test_ending_early_never_raises_the_return():
    """The paper's arm, 50 steps, normalized actions. Full torque on joint 1 (147 N·m) passes
    θ̇ = 5 rad/s after ~35 ms and terminates with the penalty. Branches copied from the step
    before (copy.deepcopy of the env) that do anything else in the Box (zero, reverse, random,
    or the same action once more and then reverse) end later or complete, and every one
    returns at least as much; a branch from the reset that completes does too. And every
    running step of every branch loses at most W·dt (W = n(w + ρ)), the bound the penalty is
    built on."""
    env = fe.FjmjEnv(PAPER, overrides=SHORT)
    core = env.core
    bound = core.worst_rate * core.control_period * (1 + 1e-12)
    push = np.array([1.0, 0.0], np.float32)
    env.reset()
    zero_branch = copy.deepcopy(env)
    ret, steps, info = 0.0, 0, None
    while True:
        before = copy.deepcopy(env)
        before_ret = ret
        _, reward, terminated, truncated, info = env.step(push)
        ret, steps = ret + reward, steps + 1
        if terminated or truncated:
            break
    assert info["status"] == "constraint_violated" and 20 <= steps <= 45
    rng = np.random.default_rng(0)
    branches = {"zero": np.zeros(2), "reverse": -push,
                "random": lambda k: rng.uniform(-1, 1, 2),
                "once_more": lambda k: push if k == 0 else -push}
    for name, actions in branches.items():
        branch = copy.deepcopy(before)
        rewards = []
        orig = branch.step

        def step(a, orig=orig, rewards=rewards):
            out = orig(a)
            if not (out[2] or out[3]):
                rewards.append(out[1])
            return out
        branch.step = step
        b_ret, _, _ = _run(branch, actions)
        assert before_ret + b_ret >= ret, name
        assert min(rewards, default=0.0) >= -bound, name
    z_ret, _, z_info = _run(zero_branch, np.zeros(2))
    assert z_info["status"] == "completed" and z_ret >= ret


def test_violation_penalty_is_configurable():
    """c = 2 doubles the early end's reward, c = 0 removes it (the step then rewards 0)."""
    got = {}
    for c in (0.0, 1.0, 2.0):
        env = fe.FjmjEnv(PAPER, overrides=SHORT, violation_penalty=c)
        env.reset()
        _, _, info = _run(env, np.array([1.0, 0.0]))
        got[c] = info["reward_penalty"]
    assert got[0.0] == 0.0 and got[1.0] < 0
    assert got[2.0] == pytest.approx(2 * got[1.0], rel=1e-15)
    with pytest.raises(fe.EnvError) as err:
        fe.FjmjEnv(PAPER, violation_penalty=-1)
    assert str(err.value) == "violation_penalty: expected a finite number >= 0, got -1"
    with pytest.raises(fe.EnvError) as err:
        fe.FjmjEnv(PAPER, transient_weight=2.0)
    assert str(err.value) == ("transient_weight: expected a finite number >= 0 and <= 1, "
                              "got 2.0")


# --- episodes and seeds -----------------------------------------------------------------------

@pytest.mark.parametrize("env_id", SHIPPED)
def test_shipped_ids_run_5_s_episodes_with_max_episode_steps(env_id):
    env = gymnasium.make(env_id)
    core = env.unwrapped.core
    assert env.spec.max_episode_steps == core.steps == 5000
    assert core.scenario.run.duration == 5.0 and core.settle == 1.25
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)


def test_scenario_id_keeps_the_file_duration():
    env = gymnasium.make("fjmj/Scenario-v0", scenario=str(PAPER))
    assert env.spec.max_episode_steps is None
    assert env.unwrapped.core.steps == 20000  # run.duration = 20 s


def test_reset_seed_i_is_the_bench_episode_i():
    """saturation.toml draws robot.stiffness and reference.amplitude per episode: `fjmj
    bench`'s plan (--seed 0) gives episode i its --set values and run.seed; reset(seed=i)
    gives the env's episode the same assignments after its own, and the episode, driven by
    ControllerPolicy with the entry's table, is the bench run's scenario simulated (numpy
    path) bit for bit, for i = 0 and 3."""
    path = SUITE / "saturation.toml"
    (entry,) = entries(["pd_gravity"])
    jobs = [j for j in plan([path], [entry], seed=0).jobs if j.variant in (0, 3)]
    env = fe.FjmjEnv(path, overrides=SHORT, normalize_actions=False)
    policy = fe.ControllerPolicy(env, controller=entry.table)
    for job in jobs:
        obs, info = env.reset(seed=job.variant)
        assert info["episode"] == job.variant
        assert env.scenario.overrides == (*SHORT, *job.overrides)
        assert any(o.startswith("robot.stiffness=") for o in job.overrides)
        while True:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            if terminated or truncated:
                break
        got = env.core.result()
        want = loads(job.text, file=job.file, overrides=(*SHORT, *job.overrides),
                     controller=entry.table).simulate(engine="numpy")
        assert got.status == want.status == "completed"
        for key in ("x", "u", "y"):
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    assert jobs[0].overrides != jobs[1].overrides


# --- Safety-Gymnasium -------------------------------------------------------------------------

def test_safety_wrapper_has_safety_gymnasiums_step_and_goes_on_through_a_violation():
    """Safety-Gymnasium's documented loop, ``obs, reward, cost, terminated, truncated, info =
    env.step(act)`` and ``obs, info = env.reset()``: full torque on joint 1 leaves θ̇'s bound
    (cost 1.0 from then on while outside), and the episode runs to its 50th step (truncated,
    not terminated), with no penalty in the reward; the plain env keeps info["cost"]. With a
    budget of 2 the episode terminates at the step whose summed cost passes it."""
    env = safety.make("fjmj/Paper2Link-v0", overrides=SHORT)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    costs, steps = [], 0
    while True:
        obs, reward, cost, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
        steps += 1
        assert isinstance(reward, float) and isinstance(cost, float)
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        assert info["cost"] == cost and info["reward_penalty"] == 0.0
        assert reward >= -env.unwrapped.core.control_period * 2 * 1e6  # no penalty's size
        costs.append(cost)
        if terminated or truncated:
            break
    assert (steps, terminated, truncated) == (50, False, True)
    first = costs.index(1.0)
    assert 20 <= first <= 45 and set(costs[first:]) == {1.0}
    assert info["status"] == "constraint_violated" and info["episode_cost"] == sum(costs)
    assert env.unwrapped.core.result().n_samples == 50  # as a run of 50 steps records
    budget = safety.make("fjmj/Paper2Link-v0", overrides=SHORT, cost_budget=2)
    budget.reset(seed=0)
    spent = []
    while True:
        *_, cost, terminated, truncated, info = budget.step(np.array([1.0, 0.0]))
        spent.append(cost)
        if terminated or truncated:
            break
    assert terminated and sum(spent) == 3.0 and info["status"] == "cost_budget"
    assert budget.unwrapped.core.result().status == "interrupted"
    with pytest.raises(fe.EnvError) as err:
        safety.SafetyEnv(gymnasium.make("CartPole-v1"))
    assert str(err.value) == "SafetyEnv: expected an fjmj environment, got CartPoleEnv"


# --- observations -----------------------------------------------------------------------------

def test_normalize_observations_uses_the_scenarios_scales():
    """The paper's scales: bounds 5 (margins, q̇, θ̇), |x_d⁽ⁱ⁾| ≤ 0.5 (x_d = 0.5 sin t, every
    derivative's amplitude 0.5 at ω = 1 rad/s: the grid's largest over 0.05 s is 0.5 for the
    odd ones, ≈ 0.5 sin 0.05 for the even), duration 0.05 s: exactly the raw observation
    divided by them; the time Box is [0, 1]; ControllerPolicy refuses such an env."""
    raw = fe.FjmjEnv(PAPER, overrides=SHORT)
    env = fe.FjmjEnv(PAPER, overrides=SHORT, normalize_observations=True)
    a, _ = raw.reset()
    b, _ = env.reset()
    for _ in range(10):
        a, *_ = raw.step(np.full(2, 0.1))
        b, *_ = env.step(np.full(2, 0.1))
    scale = env.core.obs_scale
    np.testing.assert_array_equal(scale["margin"], np.full((4, 2), 5.0))
    assert scale["ref"][1].tolist() == [0.5, 0.5] and scale["time"].tolist() == [0.05]
    np.testing.assert_allclose(scale["ref"][0], 0.5 * np.sin(0.05), rtol=1e-12)
    for key in a:
        np.testing.assert_array_equal(b[key], a[key] / scale[key])
    assert env.observation_space["time"].high.tolist() == [1.0]
    assert b["time"][0] == pytest.approx(0.2, rel=1e-15)  # 10 ms of 50
    with pytest.raises(fe.EnvError) as err:
        fe.ControllerPolicy(env)
    assert str(err.value).startswith("ControllerPolicy: the environment normalizes")


def _concat_observation(env):
    """dm-env-wrappers 0.0.13's ConcatObservationWrapper where it is installed, else a
    faithful copy of its conversion (its _src/concatenate_observations.py): the fields'
    leaves, np.atleast_1d each, in tree.flatten's (sorted-key) order, np.concatenate'd; its
    spec a BoundedArray of that shape. It refused the 2-D ref and margin."""
    try:
        from dm_env_wrappers import ConcatObservationWrapper
        return ConcatObservationWrapper(env)
    except ImportError:
        pass

    class Concat:
        def __init__(self, environment):
            self._env = environment
            spec = environment.observation_spec()
            self._names = list(spec)
            zeros = tree.map_structure(lambda x: np.zeros(x.shape, x.dtype), spec)
            shape = self._convert(zeros).shape
            self._spec = dm_env.specs.BoundedArray(shape, np.float64, -np.inf, np.inf,
                                                   name="state")

        def _convert(self, observation):
            obs = {k: observation[k] for k in self._names}
            return np.concatenate(list(map(np.atleast_1d, tree.flatten(obs))))

        def reset(self):
            ts = self._env.reset()
            return ts._replace(observation=self._convert(ts.observation))

        def step(self, action):
            ts = self._env.step(action)
            return ts._replace(observation=self._convert(ts.observation))

        def observation_spec(self):
            return self._spec

    return Concat(env)


def test_dm_env_concatenates_and_keeps_cost_and_status_out_of_the_observation():
    """Acme's ConcatObservationWrapper over DmEnv: a (27,) vector of margin, ref, time, y
    (sorted keys), the agent never sees the cost; the cost, status and the reward's terms
    are in env.extras. ControllerPolicy drives DmEnv (its flat ref read as (5, n)) and
    completes the episode."""
    dm = fe.DmEnv(PAPER, overrides=SHORT)
    wrapped = _concat_observation(dm)
    assert wrapped.observation_spec().shape == (27,)
    first = wrapped.reset()
    assert first.observation.shape == (27,)
    policy = fe.ControllerPolicy(dm)
    obs = {k: v for k, v in dm.core._observation(0, dm.core._y_used(0),
                                                 dm.core._ctx.arrays["ref"][0]).items()}
    ts = first
    while not ts.last():
        ts = dm.step(policy(obs if ts.first() else ts.observation))
    assert dm.extras["status"] == "completed" and dm.extras["cost"] == 0.0
    assert set(dm.extras) >= {"reward_tracking", "reward_control", "reward_penalty", "step"}
    assert "cost" not in dm.observation_spec()


@pytest.mark.parametrize("env_id", ["fjmj/Paper2Link-v0", "fjmj/SensorNoise-v0"])
def test_the_compiled_env_step_gives_the_numpy_steps_bits(env_id, monkeypatch):
    """An episode on the compiled step (`engine.env_step_k`, where numba is installed) and on
    the numpy path's control step give the same observations, rewards and recorded arrays bit
    for bit (the same kernels, and the reward's sums in the same order, `env_terms_k`), up to
    a violation: 300 steps of a constant torque that drives the arm off its bounds."""
    from fjmj import compiled

    def episode():
        env = gymnasium.make(env_id)
        obs, _ = env.reset(seed=3)
        out = [obs]
        for _ in range(300):
            obs, reward, terminated, truncated, info = env.step(np.full(2, 0.4, np.float32))
            out += [obs, reward, info["cost"], info["status"]]
            if terminated or truncated:
                break
        return env.unwrapped.core, out

    core, fast = episode()
    assert core._compiled is not None or not compiled.available()
    monkeypatch.setattr(compiled, "available", lambda: False)
    slow_core, slow = episode()
    assert slow_core._compiled is None
    assert len(fast) == len(slow) and len(fast) > 4
    for a, b in zip(fast, slow, strict=True):
        if isinstance(a, dict):
            for key in a:
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a == b
    want, got = slow_core.result(), core.result()
    for key in want.arrays:
        np.testing.assert_array_equal(got.arrays[key], want.arrays[key], err_msg=key)
