"""Inference latency of the diffusion student (one action from an observation history: the whole reverse
diffusion) and of the BC baseline, at several batch sizes, with freshly initialised weights of the default sizes
or (--runs) trained students as their evaluation runs them.

    python benchmarks/student_latency.py --batch 1 256 4096 --sampler ddpm ddim
    python benchmarks/student_latency.py --batch 4096 --sampler ddim --ddim-steps 1 2 4 --n-layer 8 4 2 --no-bc
    python benchmarks/student_latency.py --batch 4096 --no-bc --runs runs/f4/dp-d20 runs/f4/dp-d20-distill1-L4-s0
                                                # trained students (a distilled one too), as evaluated

Each row (appended to results/student_latency.jsonl with the card, date and command) gives the median
milliseconds per call after warm-up, and actions per second (batch / latency). The student acts at the env's
control rate, 30 Hz (the authors' code): one call per control step must take well under 33 ms at batch 1.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
import tyro
from record import append_rows, stamp  # benchmarks/record.py, beside this script

import common
import diffusion_student as S
import env as E
import students
from baselines import bc as BC


@dataclasses.dataclass
class Args:
    batch: tuple[int, ...] = (1, 256, 4096)
    """Observation histories per call."""
    sampler: tuple[str, ...] = ("ddpm", "ddim")
    """Diffusion samplers to time: ddpm (100 steps, the paper's) and ddim (--ddim-steps)."""
    ddim_steps: tuple[int, ...] = (10,)
    """Denoising steps of DDIM (one row per count: the fast-sampler frontier)."""
    n_layer: tuple[int, ...] = (8,)
    """Transformer layers of the student (8: the paper's; the authors' code uses 4); rows of another count are
    named diffusion-L{n}-..."""
    runs: tuple[str, ...] = ()
    """Trained student run directories (diffusion_student.py, with --distill-from too) to time instead of fresh
    weights, each with its own sampler and size as its evaluation runs it; rows named by the directory."""
    repeats: int = 20
    """Timed calls per setting (the median is reported)."""
    bc: bool = True
    """Also time the BC MLP."""
    out: str = "results/student_latency.jsonl"
    """Where rows are appended ('' to skip)."""


def time_calls(fn, *inputs, repeats: int) -> float:
    """Median wall milliseconds of fn(*inputs, key) over `repeats` calls, after two warm-up calls."""
    for i in range(2):
        jax.block_until_ready(fn(*inputs, jax.random.PRNGKey(i)))
    times = []
    for i in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*inputs, jax.random.PRNGKey(10 + i)))
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main(args: Args) -> list[dict]:
    obs_dim, action_dim = E.STUDENT_OBS_DIM, E.ACTION_DIM
    identity = students.identity_norms(obs_dim, action_dim)
    models = []  # (name, policy, params, norm, obs_steps, {input: (..) per step})
    for layers in () if args.runs else args.n_layer:
        for sampler, steps in [(s, k) for s in args.sampler for k in (args.ddim_steps if s == "ddim" else (0,))]:
            sa = S.Args(sampler=sampler, inference_steps=steps, n_layer=layers)
            state = S.make_train(sa, obs_dim, action_dim).init(jax.random.PRNGKey(0), identity)
            prefix = "diffusion" if layers == S.Args.n_layer else f"diffusion-L{layers}"
            models.append((f"{prefix}-{sampler}-{sa.inference_steps or sa.num_train_timesteps}",
                           jax.jit(S.make_policy(sa, action_dim)), state.ema_params, state.norm, sa.obs_steps,
                           {"obs": (obs_dim,)}))
    for run in args.runs:
        student = S.load_student(run)
        inputs = {"obs": (json.loads((pathlib.Path(run) / "config.json").read_text())["obs_dim"],)}
        if student.args.geometry == "pose+pointcloud":
            inputs["points"] = (512, 3)  # the env's point cloud
        models.append((pathlib.Path(run).name, jax.jit(student.policy), student.params, student.norm,
                       student.args.obs_steps, inputs))
    if args.bc:
        ba = BC.Args()
        state = BC.make_train(ba, obs_dim, action_dim).init(jax.random.PRNGKey(0), identity)
        models.append(("bc-mlp", jax.jit(BC.make_policy(ba, action_dim)), state.ema_params, state.norm, ba.obs_steps,
                       {"obs": (obs_dim,)}))
    rows = []
    for name, policy, params, norm, obs_steps, inputs in models:
        for batch in args.batch:
            history = {k: jnp.zeros((batch, obs_steps, *shape)) for k, shape in inputs.items()}
            ms = time_calls(policy, params, norm, history, repeats=args.repeats)
            row = dict(benchmark="student_latency", model=name, batch=batch, ms_per_call=round(ms, 3),
                       actions_per_s=round(batch / ms * 1e3), **stamp())
            print(json.dumps(row), flush=True)
            rows.append(row)
    append_rows(args.out, rows)
    return rows


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except common.UsageError as e:
        raise SystemExit(f"student_latency.py: {e}") from None
