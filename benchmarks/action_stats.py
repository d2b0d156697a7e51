"""How smooth a demonstration set's actions are: the statistics behind results/RESULTS.md section 4's reading that
the PPO experts' actions chatter (bang-bang at the clip, alternating from step to step), which a diffusion student
sampling one action sequence per control step plays back with a random phase while BC's regression smooths it.

    python benchmarks/action_stats.py runs/demos/union1222
    python benchmarks/action_stats.py runs/f4/demos --demos 20 --out results/action_stats.jsonl

Per action dimension, over every trajectory (pairs of steps never straddle two trajectories):
    at_clip        share of values with |a| >= 0.999 (the policy's actions are clipped to [-1, 1])
    autocorr_1/2   correlation of a_t with a_{t+1} / a_{t+2}; a period-2 oscillation gives lag 1 well below lag 2
    sign_flips     share of consecutive steps whose signs differ
    step_ms/var    mean squared change a_{t+1} - a_t over the values' variance: 2 for independent draws, near 0
                   for a smooth signal
Printed as the median over dimensions with the range; one JSON row with every dimension's values.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
from typing import Annotated

import numpy as np
import tyro

import demos as D


@dataclasses.dataclass
class Args:
    demos_dir: Annotated[str, tyro.conf.Positional]
    """A demonstration set (demos.py --out-dir)."""
    demos: int = 0
    """Use the first N trajectories of each goal (0: all), as the students' --demos does."""
    out: str | None = None
    """Append the row to this JSON-lines file."""


def action_stats(actions: np.ndarray, traj_start: np.ndarray, traj_len: np.ndarray) -> dict[str, np.ndarray]:
    """Per-dimension statistics of (S, A) actions split into trajectories (see the module docstring)."""
    a = np.asarray(actions, np.float64)
    steps = np.concatenate([np.arange(s, s + n) for s, n in zip(traj_start, traj_len, strict=True)])

    def pairs(lag: int):  # (first, second) step indices `lag` apart inside one trajectory
        first = np.concatenate([np.arange(s, s + n - lag)
                                for s, n in zip(traj_start, traj_len, strict=True) if n > lag])
        return first, first + lag

    def corr(i, j):
        x, y = a[i] - a[i].mean(0), a[j] - a[j].mean(0)
        return (x * y).mean(0) / np.maximum(x.std(0) * y.std(0), 1e-12)

    i1, j1 = pairs(1)
    i2, j2 = pairs(2)
    values = a[steps]
    return {"at_clip": (np.abs(values) >= 0.999).mean(0), "autocorr_1": corr(i1, j1), "autocorr_2": corr(i2, j2),
            "sign_flips": (np.sign(a[i1]) != np.sign(a[j1])).mean(0),
            "step_ms/var": ((a[j1] - a[i1]) ** 2).mean(0) / np.maximum(values.var(0), 1e-12)}


def main(args: Args) -> dict:
    demo_set = D.load(args.demos_dir)
    if args.demos:
        demo_set = D.select(demo_set, args.demos)
    stats = action_stats(demo_set.actions, demo_set.traj_start, demo_set.traj_len)
    print(f"{args.demos_dir}: {demo_set.num_trajectories} trajectories, {int(demo_set.traj_len.sum())} steps, "
          f"{demo_set.actions.shape[1]} action dimensions; median over dimensions (range)")
    for name, v in stats.items():
        print(f"  {name:12s} {np.median(v):6.2f}  ({v.min():.2f} to {v.max():.2f})")
    row = {"benchmark": "action_stats", "demos_dir": args.demos_dir, "demos": args.demos,
           "trajectories": demo_set.num_trajectories, "steps": int(demo_set.traj_len.sum()),
           "expert": demo_set.meta.get("expert_dirs"), "date": datetime.date.today().isoformat(),
           **{f"median_{k}": round(float(np.median(v)), 4) for k, v in stats.items()},
           "per_dimension": {k: [round(float(x), 4) for x in v] for k, v in stats.items()}}
    if args.out:
        with open(args.out, "a") as f:
            f.write(json.dumps(row) + "\n")
    return row


if __name__ == "__main__":
    main(tyro.cli(Args))
