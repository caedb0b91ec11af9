"""Safety-Gymnasium's API over an fjmj environment: `SafetyEnv` and `make`.

Safety-Gymnasium's environments return ``obs, reward, cost, terminated, truncated, info`` from
``step`` (https://github.com/PKU-Alignment/safety-gymnasium: ``obs, reward, cost, terminated,
truncated, info = env.step(act)``), and a cost does not end the episode: a constrained-RL
algorithm (Lagrangian PPO, CPO, …) trades the episode's summed cost against a budget itself.
`SafetyEnv` gives an `FjmjEnv` that API: the cost is its own value, a step outside the
constraints costs 1.0 and the episode goes on (no terminal penalty), and only a divergence
(a non-finite state, a MuJoCo warning) or the end of the episode stops it.
"""

from __future__ import annotations

import gymnasium

from fjmj.envs.core import EnvError
from fjmj.envs.gym_env import FjmjEnv


class SafetyEnv(gymnasium.Wrapper):
    """An `FjmjEnv` (or a Gymnasium wrapper of one) with Safety-Gymnasium's ``step``.

    ``step(action) -> (obs, reward, cost, terminated, truncated, info)``: cost (float) is 1.0
    where the returned observation is outside the constraints, else 0.0 (also in
    ``info["cost"]``); the reward is the environment's running reward (its tracking and control
    terms), with no penalty for a violation; a violation does not terminate the episode. With
    `cost_budget`, the episode terminates at the step whose summed cost exceeds it
    (``info["status"]`` then "cost_budget"; the episode's `RunResult` is
    "interrupted", with that message). ``reset`` is Gymnasium's (obs, info). An
    episode that left its bounds and ran to its end has status "constraint_violated".

    Args:
        env: the environment; it is switched to go on through violations (so wrap it before
            its first reset, and do not share it with a plain user).
        cost_budget: the most summed cost an episode may have (>= 0), or None for no limit.

    Raises:
        EnvError: an environment that is not an fjmj one, or a bad budget.
    """

    def __init__(self, env: gymnasium.Env, *, cost_budget: float | None = None) -> None:
        super().__init__(env)
        core = getattr(env.unwrapped, "core", None)
        if not isinstance(env.unwrapped, FjmjEnv) or core is None:
            raise EnvError(f"SafetyEnv: expected an fjmj environment, got "
                           f"{type(env.unwrapped).__name__}")
        if cost_budget is not None and (isinstance(cost_budget, bool)
                                        or not isinstance(cost_budget, int | float)
                                        or not cost_budget >= 0):
            raise EnvError(f"cost_budget: expected a number >= 0 or None, got {cost_budget!r}")
        core.terminate_on_violation = False
        self.cost_budget = None if cost_budget is None else float(cost_budget)
        self.episode_cost = 0.0

    def reset(self, **kwargs):
        """Start an episode; (observation, info)."""
        self.episode_cost = 0.0
        return self.env.reset(**kwargs)

    def step(self, action):
        """One control period; (obs, reward, cost, terminated, truncated, info)."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        cost = float(info["cost"])
        self.episode_cost += cost
        if self.cost_budget is not None and self.episode_cost > self.cost_budget \
                and not (terminated or truncated):
            self.env.unwrapped.core.end(f"summed cost {self.episode_cost:g} over the budget "
                                        f"{self.cost_budget:g}")
            terminated = True
            info = {**info, "status": "cost_budget"}
        info = {**info, "episode_cost": self.episode_cost}
        return obs, reward, cost, terminated, truncated, info


def make(env_id: str, *, cost_budget: float | None = None, **kwargs) -> SafetyEnv:
    """``SafetyEnv(gymnasium.make(env_id, **kwargs), cost_budget=cost_budget)``, as
    ``safety_gymnasium.make`` makes its environments."""
    return SafetyEnv(gymnasium.make(env_id, **kwargs), cost_budget=cost_budget)
