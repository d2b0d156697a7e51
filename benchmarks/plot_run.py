"""Learning curves of a PPO expert run: one panel per metric of its metrics.jsonl against env steps, with the
success thresholds (env.EnvConfig) drawn on the distance panels.

    python benchmarks/plot_run.py results/ppo_single_goal/metrics.jsonl --out results/ppo_single_goal/curves.png
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Annotated

import matplotlib
import tyro

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import env as E  # noqa: E402
from baselines.tables import save_figure  # noqa: E402

PANELS = {  # metric -> (label, the EnvConfig field of its success threshold or None, log scale)
    "env/reward/total": ("mutual reward per step", None, False),
    "env/dist/pos": ("object position distance (m)", "pos_threshold", True),
    "env/dist/ori": ("object orientation distance (rad)", "ori_threshold", True),
    "env/dist/joint": ("finger joint distance (rad)", "joint_threshold", True),
    "success_rate": ("success rate of ended episodes", None, False),
    "episode_length": ("episode length (steps)", None, False),
}


@dataclasses.dataclass
class Args:
    metrics: Annotated[str, tyro.conf.Positional]
    """A run's metrics.jsonl (ppo_expert.py writes it in its out-dir)."""
    out: str = "curves.png"
    """PNG to write."""
    title: str = ""


def main(args: Args) -> None:
    path = pathlib.Path(args.metrics)
    if not path.is_file():
        raise SystemExit(f"plot_run.py: {path} does not exist; give a run's metrics.jsonl")
    rows = [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]
    config = E.EnvConfig()
    fig, axes = plt.subplots(2, 3, figsize=(11, 5.5))
    for ax, (key, (label, thr, log)) in zip(axes.ravel(), PANELS.items(), strict=True):
        pts = [(r["global_step"], r[key]) for r in rows if r.get(key) is not None]
        if pts:
            ax.plot(*zip(*pts, strict=True), lw=0.8)
        if thr is not None:
            ax.axhline(getattr(config, thr), color="tab:red", ls="--", lw=0.8, label="success threshold")
            ax.legend(fontsize=7)
        if log:
            ax.set_yscale("log")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("env steps", fontsize=8)
    fig.suptitle(args.title or str(path), fontsize=9)
    fig.tight_layout()
    save_figure(fig, pathlib.Path(args.out))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main(tyro.cli(Args))
