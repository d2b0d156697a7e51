"""Checks the XLA miscompilation behind ppo_expert.py's one-update-per-call rule on a CPU (docs/known_problems.md).

The env is stepped with random actions as PPO's update chunk steps it: an outer lax.scan (the updates) around a
scan of env steps (the rollout), the goal pool carried as data (in the env state), goals resampled at auto-reset.
With an outer scan of one iteration no object leaves the table in these few steps; on jax 0.6.2's XLA:CPU an outer
scan of three launches objects from the first step (about 40% of envs "fall" per step). Run it after changing jax:

    python benchmarks/scan_miscompile.py --data data/default

Prints the fall rate per step for both and whether they agree.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import tyro

import common
import env as E
import ppo_expert as PE
from assets.tasks import tasks_from_dataset


@dataclasses.dataclass
class Args:
    data: str = "default"
    """Data set: a preset name or a directory."""
    goal: int = 0
    """The one goal in the pool."""
    envs: int = 16
    steps: int = 4
    """Env steps per inner scan (the rollout)."""
    outer: int = 3
    """Iterations of the outer scan compared with one."""


def fall_rates(env: E.PregraspEnv, args: Args, outer: int) -> np.ndarray:
    """(outer, steps) share of envs that fell at each step, the env params (goal pool, settings) carried as data."""
    s0 = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), args.envs))

    def env_step(carry, key):
        action = 0.8 * jax.random.normal(key, (args.envs, E.ACTION_DIM))
        state = jax.vmap(env.step)(carry, action)
        return state, state.metrics["fell"].mean()

    def rollout(carry, _):
        return jax.lax.scan(env_step, carry, jax.random.split(jax.random.PRNGKey(5), args.steps))

    run = jax.jit(lambda s: jax.lax.scan(rollout, s, None, length=outer)[1])
    return np.asarray(run(s0))


def main(args: Args) -> None:
    data, _ = common.load_data(args.data)
    env = E.PregraspEnv(tasks_from_dataset(data), E.EnvConfig(), goal_ids=[args.goal])
    one, many = fall_rates(env, args, 1), fall_rates(env, args, args.outer)
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}")
    print(f"outer scan of 1: fall rate per step {[round(float(x), 3) for x in one[0]]}")
    print(f"outer scan of {args.outer}, first iteration: {[round(float(x), 3) for x in many[0]]}")
    same = np.allclose(one[0], many[0])
    print("they agree: chunks of several PPO updates compute the right physics" if same else
          "they differ: this jax miscompiles chunks of several PPO updates (keep one update per call)")


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (common.UsageError, PE.dataset.DatasetError) as e:
        raise SystemExit(f"scan_miscompile.py: {e}") from None
