"""Learning curves of PPO expert runs: one panel per metric of their metrics.jsonl against env steps, the runs
overlaid (each labelled by its run directory), with the success thresholds (env.EnvConfig) drawn on the distance
panels.

    python benchmarks/plot_run.py results/ppo_gpu_obj95/metrics.jsonl.gz --out obj95_curves.png
    python benchmarks/plot_run.py runs/mutual-s0/metrics.jsonl runs/sum-s0/metrics.jsonl --out mutual_vs_sum.png

A gzipped metrics.jsonl.gz (as some runs under results/ are kept) is read the same way.

For a single run trained on at most experts.GOAL_SLOTS goals, the success panel also draws each goal's
success rate over a window of WINDOW updates (its goal/<id>/ columns).

The reward panel is each run's own reward (the mutual and the sum reward differ in scale); the distances,
success rate and episode length compare across rewards.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated

import matplotlib
import tyro

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import env as E  # noqa: E402
from baselines.tables import read_metrics, save_figure  # noqa: E402

PANELS = {  # metric -> (label, the EnvConfig field of its success threshold or None, log scale)
    "env/reward/total": ("reward per step (each run's own)", None, False),
    "env/dist/pos": ("object position distance (m)", "pos_threshold", True),
    "env/dist/ori": ("object orientation distance (rad)", "ori_threshold", True),
    "env/dist/joint": ("finger joint distance (rad)", "joint_threshold", True),
    "success_rate": ("success rate of ended episodes", None, False),
    "episode_length": ("episode length (steps)", None, False),
    "policy_std": ("policy std (mean over the actions)", None, False),
    "grad_clip_scale": ("gradient clip scale (actor and critic, one global norm)", None, True),
}
WINDOW = 20  # updates per point of a goal's success rate


def goal_success_curves(rows: list[dict], window: int = WINDOW) -> dict[int, tuple[list, list]]:
    """goal id -> (env steps, success rate over the last `window` updates' ended episodes of that goal), from
    the goal/<id>/episodes and goal/<id>/success_rate columns of a run's rows (empty if it has none)."""
    goals = sorted({int(k.split("/")[1]) for r in rows for k in r if k.startswith("goal/") and k.endswith("/episodes")})
    curves = {}
    for g in goals:
        n = [r.get(f"goal/{g}/episodes") or 0.0 for r in rows]
        won = [n_i * (r.get(f"goal/{g}/success_rate") or 0.0) for n_i, r in zip(n, rows, strict=True)]
        steps, rates = [], []
        for i in range(window - 1, len(rows)):
            total = sum(n[i - window + 1:i + 1])
            if total:
                steps.append(rows[i]["global_step"])
                rates.append(sum(won[i - window + 1:i + 1]) / total)
        curves[g] = (steps, rates)
    return curves


@dataclasses.dataclass
class Args:
    metrics: Annotated[tuple[str, ...], tyro.conf.Positional]
    """One or more runs' metrics.jsonl (ppo_expert.py writes it in its out-dir), or metrics.jsonl.gz."""
    out: str = "curves.png"
    """PNG to write."""
    labels: tuple[str, ...] = ()
    """A legend label per run (default: the name of the folder holding its metrics.jsonl)."""
    title: str = ""


def main(args: Args) -> None:
    paths = [pathlib.Path(m) for m in args.metrics]
    for path in paths:
        if not path.is_file():
            raise SystemExit(f"plot_run.py: {path} does not exist; give a run's metrics.jsonl")
    if args.labels and len(args.labels) != len(paths):
        raise SystemExit(f"plot_run.py: {len(args.labels)} --labels for {len(paths)} runs; give one per run")
    labels = args.labels or [p.resolve().parent.name for p in paths]
    runs = [read_metrics(p) for p in paths]
    config = E.EnvConfig()
    cols = -(-len(PANELS) // 2)
    fig, axes = plt.subplots(2, cols, figsize=(3.7 * cols, 5.5))
    for ax in axes.ravel()[len(PANELS):]:
        ax.set_axis_off()
    for ax, (key, (label, thr, log)) in zip(axes.ravel()[:len(PANELS)], PANELS.items(), strict=True):
        for rows, name in zip(runs, labels, strict=True):
            pts = [(r["global_step"], r[key]) for r in rows if r.get(key) is not None]
            if pts:
                ax.plot(*zip(*pts, strict=True), lw=0.8, label=name if len(runs) > 1 else None)
        if key == "success_rate" and len(runs) == 1:
            for g, (steps, rates) in goal_success_curves(runs[0]).items():
                ax.plot(steps, rates, lw=0.8, ls="--", label=f"goal {g} ({WINDOW}-update window)")
        if thr is not None:
            ax.axhline(getattr(config, thr), color="tab:red", ls="--", lw=0.8, label="success threshold")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        if log:
            ax.set_yscale("log")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("env steps", fontsize=8)
    fig.suptitle(args.title or ", ".join(str(p) for p in paths), fontsize=9)
    fig.tight_layout()
    save_figure(fig, pathlib.Path(args.out))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main(tyro.cli(Args))
