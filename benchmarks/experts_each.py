"""The experts of `ppo_expert.py --cluster each` runs, summed up: per-cluster success on training and test goals
(from each run's eval.json), the mixture's (goal-weighted) success, the mixture's training success rate against
env steps (from metrics.jsonl, goal-weighted over the experts), and `results/experts_default.json`.

    python benchmarks/experts_each.py runs/each_rest runs/each_paper --label "start curriculum" "paper's resets" \
        --png results/experts_each_default/curves.png --json results/experts_default.json \
        --device "NVIDIA H100 80GB HBM3" \
        --command "python ppo_expert.py --cluster each ..."

Each argument is a --cluster each output directory (its --out-dir: one run directory per expert). The JSON is
written for the first one; with --single-expert RUN (a `--cluster all` run with an eval.json) its
"single_expert" entry too. A run directory's metrics.jsonl may be gzipped (metrics.jsonl.gz).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import pathlib

import matplotlib
import numpy as np
import tyro

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from assets import dataset  # noqa: E402
from baselines.tables import read_metrics  # noqa: E402


@dataclasses.dataclass
class Args:
    runs: tyro.conf.Positional[tuple[str, ...]]
    """--cluster each output directories."""
    label: tuple[str, ...] = ()
    """A legend label per output directory (default: its name)."""
    png: str = ""
    """Where to draw the mixtures' training success against env steps per expert ('' : no figure)."""
    json: str = ""
    """Where to write the first run's experts_default.json ('' : not written)."""
    device: str = ""
    """The accelerator the runs trained on, for the JSON."""
    command: tuple[str, ...] = ()
    """The commands that made the runs, for the JSON."""
    single_expert: str = ""
    """A --cluster all run directory (Ours-SE) for the JSON's single_expert entry."""


def experts_of(out: pathlib.Path) -> list[dict]:
    """One entry per expert run directory under `out`, ordered by cluster then seed."""
    experts = []
    for run in sorted(p for p in out.iterdir() if (p / "config.json").exists()):
        config = json.loads((run / "config.json").read_text())
        ev = json.loads((run / "eval.json").read_text()) if (run / "eval.json").exists() else None
        experts.append({"run": run, "cluster": int(config["args"]["cluster"]), "seed": config["args"]["seed"],
                        "train_goals": len(config["train_goals"]), "test_goals": len(config["test_goals"]),
                        "eval": ev})
    return sorted(experts, key=lambda e: (e["cluster"], e["seed"]))


def mixture(experts: list[dict], split: str) -> float:
    """Goal-weighted success of the experts' evaluations on `split` (each goal run by its cluster's expert)."""
    num = sum(e["eval"][split]["success"] * e["eval"][split]["num_goals"] for e in experts if e["eval"][split])
    den = sum(e["eval"][split]["num_goals"] for e in experts if e["eval"][split])
    return num / den if den else float("nan")


def training_curve(experts: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(env steps per expert, GPU minutes of training, goal-weighted training success rate of the episodes that
    ended) per update; the minutes add up each update's env steps of all experts over the logged total
    throughput (sps), so compiling, checkpoints and evaluation are not in them."""
    rows = [read_metrics(e["run"] / "metrics.jsonl") if (e["run"] / "metrics.jsonl").exists()
            else read_metrics(e["run"] / "metrics.jsonl.gz") for e in experts]
    n = min(len(r) for r in rows)
    steps = np.array([r["global_step"] for r in rows[0][:n]], float)
    sps = np.array([r["sps"] for r in rows[0][:n]], float)
    minutes = np.cumsum(np.diff(steps, prepend=0.0) * len(experts) / sps) / 60
    rate = np.array([[np.nan if r[i]["success_rate"] is None else r[i]["success_rate"] for i in range(n)]
                     for r in rows])
    weight = np.array([e["train_goals"] for e in experts], float)[:, None]
    return steps, minutes, np.nansum(rate * weight, 0) / np.sum(np.isfinite(rate) * weight, 0)


def main(args: Args) -> None:
    outs = [pathlib.Path(r) for r in args.runs]
    labels = list(args.label) + [o.name for o in outs[len(args.label):]]
    table = []
    for out, label in zip(outs, labels, strict=True):
        experts = experts_of(out)
        evaluated = [e for e in experts if e["eval"]]
        print(f"## {label} ({out}): {len(experts)} experts")
        print("| cluster | seed | training goals | train success | test goals | test success | env steps |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for e in evaluated:
            ev = e["eval"]
            test = f"{100 * ev['test']['success']:.1f}%" if ev["test"] else "-"
            print(f"| {e['cluster']} | {e['seed']} | {e['train_goals']} | {100 * ev['train']['success']:.1f}% | "
                  f"{e['test_goals']} | {test} | {ev['env_steps']} |")
        if evaluated:
            learning = sum(e["eval"]["train"]["success"] > 0 for e in evaluated)
            print(f"mixture: {100 * mixture(evaluated, 'train'):.1f}% of training goals, "
                  f"{100 * mixture(evaluated, 'test'):.1f}% of test goals; {learning} of {len(evaluated)} experts "
                  "succeed on some training goal")
        table.append((label, experts))
    if args.png:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for label, experts in table:
            steps, minutes, rate = training_curve(experts)
            axes[0].plot(steps / 1e6, rate, label=label)
            axes[1].plot(minutes, rate, label=label)
        axes[0].set_xlabel("env steps per expert (millions)")
        axes[1].set_xlabel(f"GPU minutes of training, all experts together ({args.device or 'device not given'})"[:70])
        axes[0].set_ylabel("mixture's training success rate (goal-weighted)")
        for ax in axes:
            ax.grid(alpha=0.3)
        axes[0].legend()
        fig.tight_layout()
        fig.savefig(args.png, dpi=120)
        print(f"wrote {args.png}")
    if args.json:
        experts = [e for e in table[0][1] if e["eval"]]
        out = {"device": args.device, "date": datetime.date.today().isoformat(), "commands": list(args.command),
               "experts": [{"cluster": e["cluster"], "train_goals": e["train_goals"], "test_goals": e["test_goals"],
                            "env_steps": e["eval"]["env_steps"], "train_success": e["eval"]["train"]["success"],
                            "test_success": e["eval"]["test"]["success"] if e["eval"]["test"] else None}
                           for e in experts],
               "single_expert": None}
        if args.single_expert:
            ev = json.loads((pathlib.Path(args.single_expert) / "eval.json").read_text())
            out["single_expert"] = {"env_steps": ev["env_steps"], "train_success": ev["train"]["success"],
                                    "test_success": ev["test"]["success"] if ev["test"] else None}
        dataset.write_json(pathlib.Path(args.json), out)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main(tyro.cli(Args))
