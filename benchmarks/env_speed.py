"""Control steps per second of the full arm + hand + object scene (env.step under vmap, in a lax.scan).

    python benchmarks/env_speed.py --batch 1024 4096 16384 --impl jax

Timing starts after two warm-up calls (the first call's output can differ in weak types from its input
and compile again). Each row is appended to results/env_speed.jsonl with the card, date and command.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Literal

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import tyro
from record import append_rows, set_matmul_precision, stamp  # benchmarks/record.py, beside this script

import common
import env as E
from assets import build, objects
from assets.tasks import make_task_set, tasks_from_dataset


@dataclasses.dataclass
class Args:
    batch: tuple[int, ...] = (1024, 4096, 16384)
    """Numbers of parallel envs."""
    steps: int = 50
    """Control steps per timed call (one lax.scan)."""
    repeats: int = 3
    """Timed calls per batch size."""
    impl: str = "jax"
    """MJX backend: jax or warp (MuJoCo Warp: pip install -e ".[warp]")."""
    substeps: int = E.scene.N_SUBSTEPS
    """Physics steps per control step."""
    out: str = "results/env_speed.jsonl"
    """Where rows are appended ('' to skip)."""
    matmul_precision: Literal["default", "highest"] = "default"
    """jax's float32 matmul precision: default (TF32 on recent NVIDIA GPUs, full float32 on a CPU) or highest."""
    max_contact_points: int = E.scene.MAX_CONTACT_POINTS
    """Contacts handed to the solver per physics step (the scene's cap; 0: all 222)."""
    cone: str = "pyramidal"
    """Friction cone: pyramidal (the scene's) or elliptic (grasps hold better; 24x slower in MJX-JAX)."""
    robot_table: Literal["plane", "box"] = "plane"
    """What the robot collides with: the table-top plane (the scene's) or the table's box (the authors')."""
    data: str = "primitives"
    """Objects and goals: 'primitives' (six plain shapes, nothing to build), a preset (tiny, default, paper:
    built if missing) or a data set directory."""


def main(args: Args) -> None:
    set_matmul_precision(args.matmul_precision)
    if args.data == "primitives":
        objs = objects.primitive_objects()
        g = len(objs)
        tasks = make_task_set(objs, np.arange(g), np.tile([0.0, -0.05, 0.07], (g, 1)),
                                np.tile([1.0, 0, 0, 0], (g, 1)), np.zeros((g, 18)))
    else:
        tasks = tasks_from_dataset(build.load(args.data)[0])
    model = E.scene.build_model(tasks.box_size.shape[1], tasks.capsule_size.shape[1], args.max_contact_points,
                                args.robot_table)
    cones = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}
    model.opt.cone = cones[args.cone]
    config = E.EnvConfig(impl=args.impl, num_substeps=args.substeps, warp_envs=max(args.batch))
    env = E.PregraspEnv(tasks, config, mj_model=model)
    rows = []
    for batch in args.batch:
        @jax.jit
        def rollout(state, key, batch=batch):
            def body(s, k):
                a = jax.random.uniform(k, (batch, E.ACTION_DIM), minval=-1, maxval=1)
                return jax.vmap(env.step)(s, a), ()
            return jax.lax.scan(body, state, jax.random.split(key, args.steps))[0]

        state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
        t = time.time()
        state = rollout(state, jax.random.PRNGKey(1))
        state = rollout(state, jax.random.PRNGKey(2))
        jax.block_until_ready(state)
        compile_s = time.time() - t
        t = time.time()
        for r in range(args.repeats):
            state = rollout(state, jax.random.PRNGKey(3 + r))
        jax.block_until_ready(state)
        elapsed = time.time() - t
        row = dict(benchmark="env_speed", batch=batch, impl=args.impl, substeps=args.substeps, cone=args.cone,
                   max_contact_points=args.max_contact_points, robot_table=args.robot_table,
                   data=args.data, matmul_precision=args.matmul_precision,
                   control_steps_per_s=round(batch * args.steps * args.repeats / elapsed),
                   warmup_s=round(compile_s, 1), finite=bool(jnp.all(jnp.isfinite(state.obs["teacher"]))),
                   nan_resets=int(state.info["nan_resets"].sum()), **stamp())
        print(json.dumps(row), flush=True)
        rows.append(row)
    append_rows(args.out, rows)


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    main(cli_args)
