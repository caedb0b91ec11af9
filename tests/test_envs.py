"""fjmj.envs: Gymnasium's and dm_env's own checkers, the vector API, bit-exact equivalence of
the shipped controller as a policy with `fjmj run`, seeding, recording, and every bad input."""

import unittest
import warnings
from pathlib import Path

import dm_env
import gymnasium
import numpy as np
import pytest
from dm_env import test_utils
from gymnasium.utils.env_checker import check_env

import fjmj.envs as fe
from fjmj.cli import main
from fjmj.envs.core import SEED_RANGE
from fjmj.plots import plot_recording
from fjmj.recording import load
from fjmj.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_2link.toml"
SUITE = ROOT / "scenarios" / "suite"
SHORT = ["run.duration=0.05"]  # 50 control steps


def _kwargs(env_id: str, overrides=SHORT) -> dict:
    kw = {"overrides": list(overrides)}
    if fe.IDS[env_id] is None:
        kw["scenario"] = str(PAPER)
    return kw


def _messages(record) -> list[str]:
    return [str(w.message) for w in record]


# gymnasium's logger colours its warnings; these are the ones its checker must give here:
# the observation's unbounded Boxes (margin, ref, y: one "minimum" and one "maximum" each) and,
# for an action Box in N·m, the advice to normalise it.
INF_LOW = "\x1b[33mWARN: A Box observation space minimum value is -infinity. This is probably " \
          "too low.\x1b[0m"
INF_HIGH = "\x1b[33mWARN: A Box observation space maximum value is infinity. This is probably " \
           "too high.\x1b[0m"
NOT_NORMALISED = ("\x1b[33mWARN: For Box action spaces, we recommend using a symmetric and "
                  "normalized space (range=[-1, 1] or [0, 1]). See https://stable-baselines3."
                  "readthedocs.io/en/master/guide/rl_tips.html for more information.\x1b[0m")


@pytest.mark.parametrize("env_id", sorted(fe.IDS))
def test_check_env_passes_on_every_registered_id(env_id):
    """Gymnasium's checker runs reset/step/seeding/data-reuse checks; it raises on a failure.
    The warnings it gives are exactly the documented design: three unbounded observation
    Boxes (the action is normalized by default). Its render check needs a GL backend, which
    MUJOCO_GL=disable (this suite's) has not: tests/test_envs_rl.py runs it under EGL."""
    env = gymnasium.make(env_id, **_kwargs(env_id))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert sorted(_messages(record)) == sorted([INF_LOW, INF_HIGH] * 3)


def test_check_env_with_raw_actions_warns_of_the_unnormalized_box():
    env = gymnasium.make("fjmj/Saturation-v0", overrides=SHORT, normalize_actions=False)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert sorted(_messages(record)) == sorted([NOT_NORMALISED] + [INF_LOW, INF_HIGH] * 3)
    assert env.action_space == gymnasium.spaces.Box(-10.0, 10.0, (2,), np.float32)


def test_spaces_units_and_bounds():
    """n = 2: y (8,), ref (5, 2), margin (4, 2), time in [0, 0.05 s]; the action float32 in
    [-1, 1] by default, and raw u within ±1000 N·m without plant.ctrl_limit and ±10 N·m with
    saturation.toml's."""
    env = gymnasium.make("fjmj/Paper2Link-v0", overrides=SHORT)
    space = env.observation_space
    assert list(space) == ["margin", "ref", "time", "y"]
    assert {k: s.shape for k, s in space.items()} == {"margin": (4, 2), "ref": (5, 2),
                                                     "time": (1,), "y": (8,)}
    assert space["time"].high.tolist() == [0.05] and space["time"].low.tolist() == [0.0]
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    raw = gymnasium.make("fjmj/Paper2Link-v0", overrides=SHORT, normalize_actions=False)
    assert raw.action_space == gymnasium.spaces.Box(-1000.0, 1000.0, (2,), np.float32)
    sat = gymnasium.make("fjmj/Saturation-v0", overrides=SHORT, normalize_actions=False)
    assert sat.action_space == gymnasium.spaces.Box(-10.0, 10.0, (2,), np.float32)


def _rollout(env, policy, seed=None):
    obs, info = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            return info


@pytest.mark.parametrize(("path", "overrides", "seed", "plant"), [
    (PAPER, ["run.duration=2.0"], None, None),
    (PAPER, ["run.duration=0.2"], None, "analytic"),
    (SUITE / "sensor_noise.toml", ["run.duration=0.5"], 5, None),
    (SUITE / "delayed_measurement.toml", ["run.duration=0.5"], None, None),
    (SUITE / "model_error.toml", ["run.duration=0.5"], 3, None),
    (SUITE / "tip_push.toml", ["run.duration=0.5", "disturbance.1.start=0.1",
                               "disturbance.1.stop=0.3"], None, None),
    (SUITE / "funnel.toml", ["run.duration=0.5"], None, None),
], ids=["paper", "paper_analytic", "sensor_noise", "delay", "model_error", "tip_push",
        "funnel"])
def test_controller_policy_reproduces_fjmj_run_bit_for_bit(path, overrides, seed, plant):
    """The scenario's controller through the env gives `fjmj run`'s numpy-path arrays exactly:
    both run `runner.control_step`, and the policy calls the controller as the runner does.
    `seed` goes through reset(seed=...), the bench's episode SEED (its draws and run.seed,
    tests/test_envs_rl.py checks them against `fjmj bench`'s plan); sensor noise,
    a measurement delay, model error (the controller's robot drawn from the seed), tip forces
    and time-varying bounds each take their own route into the step."""
    env = gymnasium.make("fjmj/Scenario-v0", scenario=str(path), overrides=overrides,
                         plant=plant, normalize_actions=False)
    info = _rollout(env, fe.ControllerPolicy(env), seed=seed)
    got = env.unwrapped.core.result()
    episode = list(env.unwrapped.scenario.overrides)
    assert episode[:len(overrides)] == overrides
    want = load_scenario(path, overrides=episode).simulate(plant=plant, engine="numpy")
    assert want.status == "completed"
    assert (info["cost"], info["status"]) == (0.0, "completed")
    assert (got.status, got.message, got.n_samples, got.plant) == (
        want.status, want.message, want.n_samples, want.plant)
    keys = [k for k in want.arrays if not k.startswith("diag/")]
    assert sorted(got.arrays) == sorted(keys)
    for key in keys:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def test_controller_policy_from_a_scenario_file_and_its_first_observation():
    policy = fe.ControllerPolicy(PAPER, overrides=SHORT)
    env = fe.FjmjEnv(PAPER, overrides=SHORT, normalize_actions=False)
    obs, _ = env.reset()
    obs, *_ = env.step(policy(obs))
    fresh = fe.ControllerPolicy(PAPER, overrides=SHORT)
    with pytest.raises(fe.EnvError) as err:
        fresh(obs)
    assert str(err.value) == ("ControllerPolicy: the first observation must be an episode's "
                              "first (time 0 s), got time 0.001 s")
    with pytest.raises(fe.EnvError) as err:
        fe.ControllerPolicy(42)
    assert str(err.value) == ("ControllerPolicy: expected an fjmj environment, a Scenario or "
                              "a scenario file, got int")


def _episode(env, actions, seed=None):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return info, np.concatenate([np.concatenate([o[k].ravel() for k in o]) for o in out])


def test_seeding_same_seed_same_episode_and_unseeded_resets_continue_deterministically():
    """reset(seed=i) is the bench's episode i (its draws and run.seed; sensor noise of std
    1e-4 rad on q is drawn from run.seed): the same seed gives the same bits, another seed
    other bits; reset() after reset(seed=7) runs the episode of the next draw of np_random
    (seeded 7), as gymnasium expects, and a fresh env's first reset() is the scenario as
    written (the file's seed 0, no draws)."""
    actions = [np.array([0.5, -0.5])] * 20
    a = fe.FjmjEnv(SUITE / "sensor_noise.toml", overrides=SHORT)
    b = fe.FjmjEnv(SUITE / "sensor_noise.toml", overrides=SHORT)
    info_a, ep_a = _episode(a, actions, seed=7)
    info_b, ep_b = _episode(b, actions, seed=7)
    np.testing.assert_array_equal(ep_a, ep_b)
    assert info_a == info_b and info_a["episode"] == 7
    assert (info_a["cost"], info_a["status"], info_a["step"]) == (0.0, "running", 0)
    _, ep_other = _episode(b, actions, seed=8)
    assert not np.array_equal(ep_a, ep_other)
    next_seed = int(np.random.default_rng(7).integers(0, SEED_RANGE))
    a.reset(seed=7)
    b.reset(seed=7)
    info_a, ep_a = _episode(a, actions)
    info_b, ep_b = _episode(b, actions)
    assert info_a["episode"] == info_b["episode"] == next_seed
    np.testing.assert_array_equal(ep_a, ep_b)
    c = fe.FjmjEnv(SUITE / "sensor_noise.toml", overrides=SHORT)
    info_c, ep_c = _episode(c, actions)
    _, ep_d = _episode(fe.FjmjEnv(SUITE / "sensor_noise.toml", overrides=SHORT), actions)
    assert (info_c["seed"], info_c["episode"]) == (0, None)
    assert c.scenario.overrides == tuple(SHORT)  # as written: no draws
    np.testing.assert_array_equal(ep_c, ep_d)
    assert not np.array_equal(ep_c, ep_a)


def test_vector_env_async_runs_four_copies_with_equal_results_for_equal_seeds():
    """Four processes (gymnasium's AsyncVectorEnv, shared memory); seeds 7, 7, 8, 8 with
    sensor noise on q: copies 0 and 1 agree bit for bit, and with a single env of seed 7;
    copies 0 and 2 differ."""
    overrides = [*SHORT, "sensors.q_noise=0.001"]
    envs = gymnasium.make_vec("fjmj/Paper2Link-v0", num_envs=4, vectorization_mode="async",
                              overrides=overrides)
    single = gymnasium.make("fjmj/Paper2Link-v0", overrides=overrides)
    try:
        obs, infos = envs.reset(seed=[7, 7, 8, 8])
        one, _ = single.reset(seed=7)
        assert infos["episode"].tolist() == [7, 7, 8, 8]
        action = np.array([1.0, -1.0])
        for _ in range(5):
            obs, rewards, terminated, truncated, infos = envs.step(np.tile(action, (4, 1)))
            one, reward, *_ = single.step(action)
        assert terminated.tolist() == truncated.tolist() == [False] * 4
        for key in obs:
            np.testing.assert_array_equal(obs[key][0], obs[key][1])
            np.testing.assert_array_equal(obs[key][2], obs[key][3])
            np.testing.assert_array_equal(obs[key][0], one[key])
        assert not np.array_equal(obs["y"][0], obs["y"][2])
        assert rewards[0] == rewards[1] == reward
    finally:
        envs.close()


def test_reward_cost_termination_and_truncation():
    """reward = -dt (w_t Σ (z1/b)² + ρ Σ (u/τ)²) at the returned observation's true state,
    b = 5 rad (the z1 bound), w_t = 0 before the settle time (25 % of 0.05 s) and 1 from it;
    the paper's arm at rest with u = 0 truncates at step 50 (0.05 s) with cost 0; u = 1000
    N·m on a rotor of J = 1 kg·m² passes θ̇ = 5 rad/s (its bound) after about 5 ms: cost 1,
    terminated, rewarded the penalty -W·dt·(2·50 - k) with W = n(w + ρ), and stepping again is
    refused. Both are compared to 1 ulp-level rounding (rel 1e-12: a few operations)."""
    env = fe.FjmjEnv(PAPER, overrides=SHORT, normalize_actions=False)
    core = env.core
    assert (core.z1_scale, core.settle) == (5.0, 0.0125)
    env.reset()
    for k in range(50):
        obs, reward, terminated, truncated, info = env.step(np.zeros(2))
        z1 = (env.core.state()[:2] - obs["ref"][0]) / 5.0
        w = 1.0 if (k + 1) * 0.001 >= 0.0125 - 1e-11 else 0.0
        assert reward == pytest.approx(-0.001 * w * float(z1 @ z1), rel=1e-12, abs=0.0)
        assert info["reward_tracking"] == pytest.approx(float(z1 @ z1), rel=1e-12)
        assert (info["reward_control"], info["reward_penalty"], info["step"]) == (0.0, 0.0,
                                                                                   k + 1)
        if k < 49:
            assert (terminated, truncated, info["cost"], info["status"]) == (
                False, False, 0.0, "running")
    assert (terminated, truncated, info["cost"], info["status"]) == (False, True, 0.0,
                                                                    "completed")
    assert "violation" not in info
    assert obs["time"].tolist() == [0.05]
    with pytest.raises(fe.ResetNeeded) as err:
        env.step(np.zeros(2))
    assert str(err.value) == ("step(): no running episode, it ended (completed: ran 0.05 s); "
                              "call reset() first")
    assert isinstance(err.value, gymnasium.error.ResetNeeded)
    env.reset()
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.array([1000.0, 0.0]))
        steps += 1
        if terminated or truncated:
            break
    assert (terminated, truncated, info["cost"], info["status"]) == (
        True, False, 1.0, "constraint_violated")
    assert 4 <= steps <= 7
    assert obs["margin"].min() <= 0.0
    v = info["violation"]
    assert (v["state"], v["joint"]) == ("x4", 1) and v["margin"] == obs["margin"].min()
    worst = 2 * (1.0 + fe.CONTROL_WEIGHT)
    assert reward == info["reward_penalty"] == pytest.approx(
        -worst * 0.001 * (2 * 50 - (steps - 1)), rel=1e-12)
    with pytest.raises(fe.ResetNeeded) as err:
        env.step(np.zeros(2))
    assert str(err.value).startswith("step(): no running episode, it ended "
                                     "(constraint_violated: x4 of joint 1 left its bounds at t")


def test_divergence_terminates_with_the_previous_observation():
    """With bounds of 1e20 nothing is violated, but MuJoCo refuses |ctrl| > 1e10 (mjMAXVAL):
    u = 1e12 N·m raises mjWARN_BADCTRL once per RK4 stage (4), status diverged, cost 0, the
    reset observation repeated, the early end's penalty."""
    env = fe.FjmjEnv(PAPER, overrides=[*SHORT, "constraints.lower=1e20",
                                       "constraints.upper=1e20"], normalize_actions=False)
    first, _ = env.reset()
    obs, reward, terminated, truncated, info = env.step(np.array([1e12, 1e12]))
    assert (terminated, truncated, info["cost"], info["status"]) == (True, False, 0.0,
                                                                    "diverged")
    assert reward == env.core.penalty(0) < 0
    for key in first:
        np.testing.assert_array_equal(obs[key], first[key])
    res = env.core.result()
    assert (res.status, res.message, res.n_samples) == (
        "diverged", "MuJoCo warning {'mjWARN_BADCTRL': 4} after t = 0 s", 1)


def test_normalized_actions_scale_by_the_ctrl_limit():
    env = fe.FjmjEnv(SUITE / "saturation.toml", overrides=SHORT, normalize_actions=True)
    env.reset()
    env.step(np.array([0.5, -1.0]))
    assert env.core.result()["u"][0].tolist() == [5.0, -10.0]
    # without plant.ctrl_limit: τ = 5 × the level arm's gravity torques, 5·(m1 + 2 m2)·g·l
    # and 5·m2·g·l = 147 and 49 N·m for the paper's arm (m = l = 1, g = 9.8), not clipped
    paper = fe.FjmjEnv(PAPER, overrides=SHORT)
    np.testing.assert_allclose(paper.core.torque_scale, [147.0, 49.0], rtol=1e-15)
    paper.reset()
    paper.step(np.array([1.0, -2.0], dtype=np.float32))
    np.testing.assert_allclose(paper.core.result()["u"][0], [147.0, -98.0], rtol=1e-15)


def test_flat_observation_concatenates_the_dict_in_key_order():
    env = fe.flat(fe.FjmjEnv(PAPER, overrides=SHORT))
    assert env.observation_space.shape == (4 * 2 + 5 * 2 + 1 + 4 * 2,)
    assert env.observation_space.dtype == np.float32
    obs, _ = env.reset()
    raw = fe.FjmjEnv(PAPER, overrides=SHORT).reset()[0]
    assert obs.dtype == np.float32
    np.testing.assert_array_equal(obs, np.concatenate([raw[k].ravel() for k in raw])
                                  .astype(np.float32))
    names = env.unwrapped.observation_names
    assert len(names) == obs.size and len(set(names)) == obs.size
    assert names[:3] == ["margin.z1[0]", "margin.z1[1]", "margin.dq[0]"]
    assert names[8:10] == ["ref.x_d[0]", "ref.x_d[1]"] and names[18] == "time"
    assert names[-1] == "y.dtheta[1]"
    assert obs[names.index("margin.z1[0]")] == np.float32(raw["margin"][0, 0])
    assert obs[names.index("y.theta[1]")] == np.float32(raw["y"][5])


def test_bad_input_errors():
    with pytest.raises(gymnasium.error.NameNotFound) as err:
        gymnasium.make("fjmj/Nope-v0")
    assert str(err.value) == "Environment `Nope` doesn't exist in namespace fjmj."
    with pytest.raises(ScenarioError) as err:
        gymnasium.make("fjmj/Scenario-v0", scenario="/nonexistent/x.toml")
    assert str(err.value) == "/nonexistent/x.toml: cannot read: No such file or directory"
    with pytest.raises(ScenarioError) as err:
        gymnasium.make("fjmj/Paper2Link-v0", overrides=["run.duration=-1"])
    assert str(err.value) == (f"{fe.IDS['fjmj/Paper2Link-v0']}: run.duration: expected a "
                              "number > 0, got -1")
    with pytest.raises(fe.EnvError) as err:
        fe.FjmjEnv(PAPER, overrides="run.duration=1")
    assert str(err.value) == ("overrides: expected a list of 'key=value' strings, got "
                              "'run.duration=1'")
    with pytest.raises(fe.EnvError) as err:
        fe.FjmjEnv(PAPER, plant="bullet")
    assert str(err.value) == "plant: expected one of 'mujoco', 'analytic', got 'bullet'"
    with pytest.raises(fe.EnvError) as err:
        fe.FjmjEnv(PAPER, control_weight=-1.0)
    assert str(err.value) == "control_weight: expected a finite number >= 0, got -1.0"
    with pytest.raises(fe.EnvError) as err:
        fe.FjmjEnv(PAPER, render_mode="human")
    assert str(err.value) == "render_mode: expected None or 'rgb_array', got 'human'"
    outside = fe.FjmjEnv(PAPER, overrides=["run.x0=[6.0, 0, 0, 0, 0, 0, 0, 0]"])
    with pytest.raises(fe.EnvError) as err:
        outside.reset()
    assert str(err.value) == (f"{PAPER}: the initial state is outside the constraints: z1 of "
                              "joint 1 left its bounds at t = 0 s by 1")
    with pytest.raises(fe.ResetNeeded) as err:
        outside.step(np.zeros(2))
    assert str(err.value) == ("step(): no running episode, none was started; call reset() "
                              "first")
    env = fe.FjmjEnv(PAPER, overrides=SHORT, normalize_actions=False)
    with pytest.raises(fe.ResetNeeded) as err:
        env.step(np.zeros(2))
    assert str(err.value) == ("step(): no running episode, none was started; call reset() "
                              "first")
    env.reset()
    with pytest.raises(fe.EnvError) as err:
        env.reset(options={"x0": 1})
    assert str(err.value) == "options: FjmjEnv.reset takes none, got ['x0']"
    cases = [([0.0, 0.0, 0.0], "action must have shape (2,), got (3,)"),
             ([[0.0, 0.0]], "action must have shape (2,), got (1, 2)"),
             ("ab", "action must be 2 numbers (u in N·m), got str"),
             ({"u": 1}, "action must be 2 numbers (u in N·m), got dict"),
             ([np.nan, 0.0], "action must be finite numbers (u in N·m), got [nan, 0.0]"),
             ([np.inf, 0.0], "action must be finite numbers (u in N·m), got [inf, 0.0]")]
    made = gymnasium.make("fjmj/Paper2Link-v0", overrides=SHORT,  # through make's wrappers too
                          normalize_actions=False)
    made.reset()
    for action, message in cases:
        for target in (env, made):
            with pytest.raises(ValueError) as err:
                target.step(action)
            assert isinstance(err.value, fe.EnvError) and str(err.value) == message
    obs, *_ = env.step(np.zeros(2))  # a refused action left the episode where it was
    assert obs["time"].tolist() == [0.001]


def test_record_episode_writes_what_fjmj_view_and_plot_open(tmp_path):
    """The paper law for 0.5 s through RecordEpisode: run.mcap loads back to the episode's
    arrays bit for bit, `fjmj plot`'s plot_recording draws its figures, `fjmj view --save`
    finds its .rrd (exit 0); a
    second episode cut short by close() is written as interrupted."""
    env = fe.RecordEpisode(gymnasium.make("fjmj/Paper2Link-v0", overrides=["run.duration=0.5"]),
                           tmp_path / "rec", policy="paper")
    policy = fe.ControllerPolicy(env)
    _rollout(env, policy)
    want = env.unwrapped.core.result()
    obs, _ = env.reset()
    for _ in range(3):
        obs, *_ = env.step(policy(obs))
    env.close()
    assert env.written == [tmp_path / "rec" / "episode-000000", tmp_path / "rec" / "episode-000001"]
    first = tmp_path / "rec" / "episode-000000"
    assert sorted(p.name for p in first.iterdir()) == ["run.mcap", "run.rrd", "summary.json"]
    rec = load(first / "run.mcap")
    assert rec.complete and rec.result.status == "completed" and rec.result.n_samples == 500
    assert sorted(rec.result.arrays) == sorted(want.arrays)
    for key in want.arrays:
        np.testing.assert_array_equal(rec.result[key], want[key], err_msg=key)
    assert rec.metadata["fjmj.run"]["controller"] == "paper"
    assert rec.metadata["fjmj.env"]["seed"] == "0"
    figures = plot_recording(first)  # what `fjmj plot` draws; without diag/*, no Figs. 4-5
    assert [p.name for p in figures] == ["fig2_states_x1_x2.png", "fig3_states_x3_x4.png",
                                         "fig6_disturbance.png", "fig7_inputs.png",
                                         "tracking_margins.png"]
    assert all(p.parent == first / "figures" and p.stat().st_size > 0 for p in figures)
    assert main(["view", str(first), "--save", str(tmp_path / "copy.rrd")]) == 0
    assert (tmp_path / "copy.rrd").read_bytes() == (first / "run.rrd").read_bytes()
    second = load(tmp_path / "rec" / "episode-000001" / "run.mcap").result
    assert (second.status, second.n_samples) == ("interrupted", 4)
    assert second.message == "episode ended at t = 0.003 s before its end"
    with pytest.raises(fe.EnvError) as err:
        fe.RecordEpisode(fe.FjmjEnv(PAPER), tmp_path / "rec")
    assert str(err.value) == (f"{tmp_path / 'rec'}: already holds episode-000000 of another "
                              "recording; give an empty or new folder")


class DmEnvContract(test_utils.EnvironmentTestMixin, unittest.TestCase):
    """dm_env's own contract tests (reset/step types, specs, FIRST only after LAST): 10-step
    episodes of the arm at rest and 25 zero-torque actions, so the sequence crosses two
    truncations (a LAST, then a FIRST from step())."""

    def make_object_under_test(self):
        return fe.DmEnv(PAPER, overrides=["run.duration=0.01"])

    def make_action_sequence(self):
        yield from [np.zeros(2)] * 25


def test_dm_env_timesteps_discounts_cost_and_seeds():
    """LAST with discount 1.0 on truncation, 0.0 on a violation (cost 1 in the observation);
    step() after LAST starts an episode; episode seeds follow FjmjEnv's sequence."""
    env = fe.DmEnv(SUITE / "sensor_noise.toml", overrides=["run.duration=0.003"], seed=7)
    first = env.reset()
    assert first.step_type == dm_env.StepType.FIRST and env.extras["cost"] == 0.0
    assert "cost" not in first.observation
    types = [env.step(np.zeros(2)) for _ in range(3)]
    assert [t.step_type for t in types] == [dm_env.StepType.MID] * 2 + [dm_env.StepType.LAST]
    assert [t.discount for t in types] == [1.0, 1.0, 1.0]
    again = env.step(np.zeros(2))
    assert again.step_type == dm_env.StepType.FIRST
    gym = fe.FjmjEnv(SUITE / "sensor_noise.toml", overrides=["run.duration=0.003"])
    gym.reset(seed=7)
    obs, info = gym.reset()
    assert env.scenario.run.seed == info["seed"]
    for key in obs:
        np.testing.assert_array_equal(again.observation[key], obs[key].ravel())
    hard = fe.DmEnv(PAPER, overrides=SHORT, normalize_actions=False, cost_in_observation=True)
    hard.reset()
    while True:
        step = hard.step(np.array([1000.0, 0.0]))
        if step.last():
            break
    assert (step.discount, float(step.observation["cost"]), hard.extras["cost"]) == (0.0, 1.0,
                                                                                     1.0)
    assert hard.extras["status"] == "constraint_violated"
    spec = hard.action_spec()
    assert (spec.shape, spec.dtype, spec.minimum.tolist(), spec.maximum.tolist()) == (
        (2,), np.float32, [-1000.0, -1000.0], [1000.0, 1000.0])
    with pytest.raises(fe.EnvError) as err:
        fe.DmEnv(PAPER, seed=-1)
    assert str(err.value) == "seed: expected an int >= 0 or None, got -1"


@pytest.mark.parametrize("plant", ["mujoco", "analytic"])
@pytest.mark.parametrize("make", ["gym", "gym.make", "dm_env"])
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_env_is_independent(plant, make, how):
    """copy.deepcopy and a pickle round trip mid-episode give an env of its own (issue 22,
    item 5: the copy's step used to move the original's plant): 10 steps of the copy leave the
    original's state as it was, and the original then takes the same 10 steps to the same
    bits."""
    import copy
    import pickle

    overrides = ["run.duration=0.1"]
    raw = {"normalize_actions": False}
    if make == "gym":
        env = fe.FjmjEnv(PAPER, overrides=overrides, plant=plant, **raw)
    elif make == "gym.make":
        env = gymnasium.make("fjmj/Paper2Link-v0", overrides=overrides, plant=plant, **raw)
    else:
        env = fe.DmEnv(PAPER, overrides=overrides, plant=plant, **raw)
    core = env.unwrapped.core if make != "dm_env" else env.core

    def step(e, action):
        out = e.step(action)
        return out[0]["y"] if make != "dm_env" else out.observation["y"]

    env.reset(seed=3) if make != "dm_env" else env.reset()
    for _ in range(5):
        step(env, np.ones(2))
    twin = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    before = core.state()
    theirs = [step(twin, np.full(2, 3.0)) for _ in range(10)]
    assert np.array_equal(core.state(), before)
    ours = [step(env, np.full(2, 3.0)) for _ in range(10)]
    assert all(np.array_equal(a, b) for a, b in zip(theirs, ours, strict=True))
    assert not np.array_equal(ours[0], ours[-1])  # it moved


@pytest.mark.parametrize("normalize", [True, False])
def test_an_action_outside_its_box_is_clipped_to_it(normalize):
    """plant.ctrl_limit = 10 N·m: a normalized 5.0 was applied as 50 N·m (issue 22, item 14),
    recorded and rewarded as such. Now it is the limit, exactly as an action of 1.0 (10 N·m
    unnormalized) is: the same observations, rewards and recorded u, bit for bit."""
    over = ["run.duration=0.05", "plant.ctrl_limit=[10.0, 10.0]"]
    big, edge = (np.array([5.0, -5.0]), np.array([1.0, -1.0])) if normalize else \
        (np.array([50.0, -50.0]), np.array([10.0, -10.0]))
    runs = []
    for action in (big, edge):
        env = fe.FjmjEnv(PAPER, overrides=over, normalize_actions=normalize)
        env.reset(seed=1)
        steps = [env.step(action) for _ in range(10)]
        runs.append((steps, env.core.result()))
    (a, ra), (b, rb) = runs
    for sa, sb in zip(a, b, strict=True):
        assert np.array_equal(sa[0]["y"], sb[0]["y"]) and sa[1] == sb[1]
    assert np.array_equal(ra["u"][:10], rb["u"][:10])
    assert np.array_equal(ra["u"][:10], np.tile([10.0, -10.0], (10, 1)))
