"""A toy env with env.PregraspEnv's interface (reset / step / observations / State, EnvParams), on which PPO,
demonstration collection, the students and DAgger learn in seconds on a CPU: the tests' stand-in for the scene."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import env as E
from assets.backend import select
from assets.tasks import draw_goal, make_goal_pool


class ToyEnv:
    """Reach a target point in the plane: the PregraspEnv interface on a task PPO solves in seconds.

    A point starts uniformly in [-1, 1]^2; goal k is the target 0.6 (cos 2 pi k / K, sin 2 pi k / K); an
    action in [-1, 1]^2 moves the point by 0.2 a. Reward: progress towards the target in units of one full
    step, plus 5 on success (within 0.1). Done on success or after config.episode_length steps (a
    truncation); done envs reset, the goal resampled if config.resample_goal. Observations: "teacher"
    (position, target, offset; 6-D) and "student" (position, target; 4-D).
    """

    action_dim = 2
    step_size = 0.2
    radius = 0.1
    default_config = E.EnvConfig(episode_length=25)

    def __init__(self, num_goals: int = 4, config: E.EnvConfig = default_config):
        self.config = config
        angle = 2 * np.pi * np.arange(num_goals) / num_goals
        self.targets = jnp.asarray(0.6 * np.stack([np.cos(angle), np.sin(angle)], -1), jnp.float32)
        self.num_goals = num_goals
        self.goal_pool = make_goal_pool(np.arange(num_goals), num_goals)
        self.params = E.EnvParams(self.goal_pool, settings=None)  # no Settings: nothing of the scene's applies

    def _obs(self, pos, goal):
        target = self.targets[goal]
        return {"teacher": jnp.concatenate([pos, target, target - pos]), "student": jnp.concatenate([pos, target])}

    def reset(self, key, params: E.EnvParams | None = None, *, goal=None) -> E.State:
        params = self.params if params is None else params
        k_goal, k_pos, k_next = jax.random.split(key, 3)
        goal = draw_goal(k_goal, params.pool) if goal is None else goal
        pos = jax.random.uniform(k_pos, (2,), minval=-1.0, maxval=1.0)
        obs = self._obs(pos, goal)
        info = {"goal": goal, "step": jnp.zeros((), jnp.int32), "rng": k_next, "truncation": jnp.zeros(()),
                "final_obs": obs, "params": params}
        return E.State(data=pos, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                       metrics={"success": jnp.zeros(()), "reward/total": jnp.zeros(())}, info=info)

    def step(self, state: E.State, action) -> E.State:
        info, goal = state.info, state.info["goal"]
        target = self.targets[goal]
        pos = jnp.clip(state.data + self.step_size * jnp.clip(action, -1.0, 1.0), -1.5, 1.5)
        dist_before, dist = jnp.linalg.norm(state.data - target), jnp.linalg.norm(pos - target)
        success = dist < self.radius
        reward = (dist_before - dist) / self.step_size + 5.0 * success
        step = info["step"] + 1
        timeout = step >= self.config.episode_length
        done = success | timeout
        obs = self._obs(pos, goal)
        k_reset, k_next = jax.random.split(info["rng"])
        fresh = self.reset(k_reset, info["params"], goal=None if self.config.resample_goal else goal)
        stepped = E.State(data=pos, obs=obs, reward=reward, done=done.astype(jnp.float32),
                          metrics={"success": success.astype(jnp.float32), "reward/total": reward},
                          info=dict(info, step=step, rng=k_next))
        out = select(done, fresh, stepped)
        info = dict(out.info, truncation=(timeout & ~success).astype(jnp.float32), final_obs=obs)
        return out.replace(reward=stepped.reward, done=stepped.done, metrics=stepped.metrics, info=info)

    def observations(self, state: E.State) -> dict:
        return state.obs
