"""Stable-Baselines3 on fjmj.envs (``make test-rl``; skipped where SB3 is not installed: its
torch is a 7 GB CUDA download from PyPI, so ``make test`` does not install it, and
tests/test_envs_rl.py checks SB3's call pattern without it)."""

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv  # noqa: E402

import fjmj.envs as fe  # noqa: E402

IDS = ["fjmj/Paper2Link-v0", "fjmj/Saturation-v0"]


@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv],
                         ids=["dummy", "subproc"])
@pytest.mark.parametrize("env_id", IDS)
def test_make_vec_env_and_ppo_train(env_id, vec_env_cls):
    """make_vec_env (which passes render_mode="rgb_array") with n = 2 copies of 0.2 s
    episodes (200 steps), flat float32 observations; PPO trains 2048 steps (two rollouts of
    512 per copy): 2048 / 200 = 10 episodes end, counting those cut by the rollouts' end at
    most 2 fewer, and every episode's return (make_vec_env's Monitor) is finite and ≤ 0 (the
    reward is a cost; the rollout buffer's rewards are not checked: PPO adds the critic's
    value of a truncated episode's last state to them)."""
    envs = make_vec_env(env_id, n_envs=2, seed=0, vec_env_cls=vec_env_cls,
                        wrapper_class=fe.flat, env_kwargs={"duration": 0.2})
    try:
        obs = envs.reset()
        assert obs.shape == (2, 27) and obs.dtype == np.float32
        model = PPO("MlpPolicy", envs, n_steps=512, batch_size=128, n_epochs=2, seed=0,
                    device="cpu", verbose=0)
        model.learn(total_timesteps=2048)
        assert model.num_timesteps >= 2048
        returns = np.array([info["r"] for info in model.ep_info_buffer])
        assert len(returns) >= 8, len(returns)
        assert np.all(np.isfinite(returns)) and np.all(returns <= 0.0), returns
    finally:
        envs.close()
