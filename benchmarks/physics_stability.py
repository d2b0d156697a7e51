"""How often the physics misbehaves under random actions: objects launched into fast spins, non-finite states.

    python benchmarks/physics_stability.py --batch 64 --steps 600 --iterations 4 6 8

Random actions in [-1, 1] drive every env of the default data set for --steps control steps (done envs
auto-reset as in training). Per solver-iteration setting it counts env steps with the object spinning faster
than --spin rad/s (no pre-grasp motion comes near it; a launched object does) and the non-finite states the
env reset, and appends one row per setting to results/physics_stability.jsonl with the card and date. Steps are
dispatched from Python (one compiled step), so the CPU needs no long scan compile.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Literal

import jax
import numpy as np
import tyro
from record import append_rows, set_matmul_precision, stamp  # benchmarks/record.py, beside this script

import common
import env as E
from assets import build
from assets.tasks import tasks_from_dataset


@dataclasses.dataclass
class Args:
    batch: int = 64
    """Parallel envs."""
    steps: int = 600
    """Control steps."""
    iterations: tuple[int, ...] = (E.scene.SOLVER_ITERATIONS,)
    """Constraint-solver iterations to compare (the scene's setting by default)."""
    spin: float = 100.0
    """Angular speed (rad/s) above which an object counts as launched."""
    data: str = "default"
    """Data set: a preset name (built if missing) or a directory."""
    seed: int = 0
    out: str = "results/physics_stability.jsonl"
    """Where rows are appended ('' to skip)."""
    matmul_precision: Literal["default", "highest"] = "default"
    """jax's float32 matmul precision: default (TF32 on recent NVIDIA GPUs, full float32 on a CPU) or highest."""


def main(args: Args) -> None:
    set_matmul_precision(args.matmul_precision)
    tasks = tasks_from_dataset(build.load(args.data)[0])
    rows = []
    for iterations in args.iterations:
        env = E.PregraspEnv(tasks)
        env.mjx_model = env.mjx_model.tree_replace({"opt.iterations": iterations})
        ang = slice(env._obj_dof + 3, env._obj_dof + 6)
        reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
        key, k_reset = jax.random.split(jax.random.PRNGKey(args.seed))
        state = reset(jax.random.split(k_reset, args.batch))
        spins = nonfinite = falls = 0
        t0 = time.time()
        for _ in range(args.steps):
            key, k = jax.random.split(key)
            state = step(state, jax.random.uniform(k, (args.batch, E.ACTION_DIM), minval=-1.0, maxval=1.0))
            spins += int(np.sum(np.linalg.norm(np.asarray(state.data.qvel[:, ang]), axis=1) > args.spin))
            nonfinite += int(np.sum(np.asarray(state.metrics["nan_reset"])))
            falls += int(np.sum(np.asarray(state.metrics["fell"])))
        row = dict(benchmark="physics_stability", iterations=iterations, env_steps=args.batch * args.steps,
                   spinning_steps=spins, nonfinite_resets=nonfinite, falls=falls, spin_threshold=args.spin,
                   data=args.data, matmul_precision=args.matmul_precision, wall_s=round(time.time() - t0, 1),
                   **stamp())
        print(json.dumps(row), flush=True)
        rows.append(row)
    append_rows(args.out, rows)


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    main(cli_args)
