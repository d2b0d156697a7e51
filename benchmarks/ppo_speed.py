"""PPO's end-to-end throughput (env steps per second of training: rollout, GAE, epochs, normaliser) for a few
batch sizes and a backend: ppo_expert.py's own training loop, a few chunks per batch size, the median over the
chunks after the first.

    python benchmarks/ppo_speed.py --batch 1024 4096 16384 --impl jax
    python benchmarks/ppo_speed.py --batch 1024 4096 16384 --impl warp      # pip install -e ".[warp]"

Each run trains goals 640 and 641 (power_drill_004, RESULTS.md section 1) from scratch in a temporary directory,
without evaluation. Each row is appended to results/ppo_speed.jsonl with the card, date and command.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import tempfile

import tyro
from record import append_rows, stamp  # benchmarks/record.py, beside this script

import common
import ppo_expert as PE


@dataclasses.dataclass
class Args:
    batch: tuple[int, ...] = (1024, 4096, 16384)
    """Numbers of parallel envs."""
    impl: str = "jax"
    """MJX backend: jax or warp (MuJoCo Warp)."""
    chunks: int = 4
    """Chunks of --updates-per-call updates per batch size; the first is not timed (its transfers and caches
    warm up), the rest give the median."""
    updates_per_call: int = PE.Args.updates_per_call
    """PPO updates per jitted call (ppo_expert.py's; a CPU runs 1)."""
    data: str = "default"
    """Data set: a preset name or a data set directory."""
    goals: str = "640,641"
    """Goal ids to train on (ppo_expert.py --goals)."""
    obs: str = "teacher"
    """teacher or student observations (ppo_expert.py --obs)."""
    out: str = "results/ppo_speed.jsonl"
    """Where rows are appended ('' to skip)."""


def run(args: Args, batch: int) -> dict:
    """Trains `args.chunks` chunks at `batch` envs; prints and returns the row of figures."""
    with tempfile.TemporaryDirectory() as tmp:
        num_steps = PE.Args.num_steps
        PE.main(PE.Args(data=args.data, goals=args.goals, obs=args.obs, num_envs=batch, impl=args.impl,
                        updates_per_call=args.updates_per_call, eval_episodes=0, progress=False, out_dir=tmp,
                        checkpoint_every=10**9, max_to_keep=1,
                        total_timesteps=batch * num_steps * args.updates_per_call * args.chunks))
        rows = [json.loads(line) for line in open(f"{tmp}/metrics.jsonl")]
    # one row per update, each with its chunk's speed; the first chunk's rows (a CPU runs chunks of one update:
    # then its first updates_per_call updates) are left out
    timed = [r["sps"] for r in rows[len(rows) // args.chunks:]] or [r["sps"] for r in rows]
    row = dict(benchmark="ppo_speed", batch=batch, impl=args.impl, obs=args.obs, goals=args.goals, data=args.data,
               updates=len(rows), updates_timed=len(timed),
               env_steps_per_s=round(statistics.median(timed)), min=round(min(timed)), max=round(max(timed)),
               **stamp())
    print(json.dumps(row), flush=True)
    return row


def main(args: Args) -> None:
    append_rows(args.out, [run(args, batch) for batch in args.batch])


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    main(cli_args)
