"""The paper's PPO baselines and Table I's "sub" experiments as thin entries to ppo_expert.py (Wu et al., RA-L 2024,
Tables I and II): each variant is a ppo_expert.Args, printed as the ppo_expert.py command it equals and run through
ppo_expert.main with ppo_expert's default out dirs (runs/experts/...), so finished runs are shared with everything
else that looks experts up by that name (demos.py, baselines/dagger.py). There is no second PPO here.

    python -m baselines.ppo_variants --variant sum                  # PPO-Sum (Table I): the sum reward, one expert
    python -m baselines.ppo_variants --variant sum --cluster 3      #  ... on cluster 3 only
    python -m baselines.ppo_variants --variant os --objects 9       # PPO-OS (Table II): student obs; 1, 9, 100, 0 (all)
    python -m baselines.ppo_variants --variant se                   # Ours-SE: one expert on every training goal
    python -m baselines.ppo_variants --variant moe --cluster each   # Ours (MoE): one expert per cluster, from scratch
    python -m baselines.ppo_variants --variant moef --cluster 3     # Ours-MoEF: cluster 3 fine-tuned from Ours-SE
    python -m baselines.ppo_variants --variant sub                  # Table I's five sub clusters (needs Ours-SE's eval)
    python -m baselines.ppo_variants --variant se-sub               # Ours-SE (sub): one expert on the five's union
    python -m baselines.ppo_variants --variant moe-sub              # Ours (sub): one expert per sub cluster
    python -m baselines.ppo_variants --variant moef-sub             # Ours-MoEF (sub): each fine-tuned from SE (sub)
    python -m baselines.ppo_variants --variant os --objects 1 --dry-run --ppo.num-envs 4096   # print, don't run

Every other ppo_expert.py flag passes through as --ppo.FLAG (e.g. --ppo.total-timesteps, --ppo.time-limit); the
flags a variant sets (data, cluster, reward, obs, objects, seed, init-from) are this script's own.

Table I's sub rule (the paper says only "five clusters with varying learning difficulty"; the rule is ours, as
the issue suggests): each cluster's difficulty is Ours-SE's success on its training goals (the mean of the
per-goal successes in the SE run's eval.json "train" entries, grouped by the data set's clusters.npz); the K
clusters with at least one evaluated goal are ranked by it, ascending, ties by cluster id; the five picked are those
at ranks round_half_up(q (K - 1)) for q = 0.1, 0.3, 0.5, 0.7, 0.9 (the 10th ... 90th percentiles: the index
of linear interpolation, rounded half up; for K = 20, ranks 2, 6, 10, 13, 17), hardest first.

Out dirs: ppo_expert's defaults, except Ours-MoEF (sub), whose experts would share theirs with Ours-MoEF's
(`...-c3-mutual-teacher-s0-ft`, whatever they were fine-tuned from, and a rerun resumes the other's checkpoint):
they get `-sub` appended.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import shlex
from typing import Literal

import numpy as np
import tyro

import common
import experts
import ppo_expert as PE
from assets import build, dataset
from common import UsageError


@dataclasses.dataclass
class Args:
    variant: Literal["sum", "os", "se", "moe", "moef", "sub", "se-sub", "moe-sub", "moef-sub"]
    """sum: PPO-Sum (Table I); os: PPO-OS (Table II); se: Ours-SE; moe: Ours, one expert per cluster; moef:
    Ours-MoEF, fine-tuned from Ours-SE; sub: print Table I's five sub clusters; se-sub, moe-sub, moef-sub: Table I's
    SE (sub), Ours (sub) and MoEF (sub)."""
    data: str = "default"
    """Data set (ppo_expert.py --data)."""
    cluster: str = "all"
    """sum, os: the cluster(s) to train on (ppo_expert.py --cluster: an id, a list or all); moe, moef: a cluster id,
    a comma-separated list (one expert each) or 'each' (every cluster of clusters.npz)."""
    objects: int = 0
    """os: train on this many random training objects, each with all its goals (Table II: 1, 9, 100; 0: all)."""
    seed: int = 0
    """Seed of every run (ppo_expert.py --seed), and the seed of the Ours-SE run the others refer to."""
    init_from: str | None = None
    """moef, moef-sub: the expert to fine-tune from (default: Ours-SE's run, for moef-sub SE (sub)'s)."""
    se_run: str | None = None
    """sub, se-sub, moe-sub, moef-sub: the Ours-SE run whose eval.json ranks the clusters (default: its default out
    dir, runs/experts/{dataset}-call-mutual-teacher-s{seed})."""
    dry_run: bool = False
    """Print the ppo_expert.py commands only."""
    ppo: PE.Args = dataclasses.field(default_factory=PE.Args)
    """Every other ppo_expert.py flag (--ppo.num-envs, --ppo.total-timesteps, ...)."""


# the ppo_expert.Args fields this script sets; left at their defaults in --ppo
VARIANT_FIELDS = ("data", "cluster", "goals", "reward", "obs", "objects", "seed", "init_from")
SUB_QUANTILES = (0.1, 0.3, 0.5, 0.7, 0.9)  # Table I's five clusters "with varying learning difficulty" (ours)


# ----------------------------------------------------------------------------------------------------------
# PURE FUNCTIONS


def sub_clusters(per_goal: list[dict], labels: np.ndarray, quantiles=SUB_QUANTILES) -> tuple[list[int], dict]:
    """Table I's sub clusters (module docstring): the clusters at the given quantiles of SE's per-cluster success.

    Args:
      per_goal: the SE run's eval.json ["train"]["per_goal"] entries ({"goal": id, "success": rate, ...}).
      labels: (G,) cluster id per goal of the data set (clusters.npz).
    Returns:
      the picked cluster ids in quantile order (hardest first), and {cluster: success} of every ranked cluster.
    """
    labels = np.asarray(labels)
    groups: dict[int, list[float]] = {}
    for entry in per_goal:
        g = int(entry["goal"])
        if not 0 <= g < len(labels):
            raise UsageError(f"the SE evaluation names goal {g}, the data set's clusters.npz has goals 0 to "
                             f"{len(labels) - 1}; pass the SE run of this data set with --se-run")
        groups.setdefault(int(labels[g]), []).append(float(entry["success"]))
    success = {c: float(np.mean(v)) for c, v in sorted(groups.items())}
    if len(success) < len(quantiles):
        raise UsageError(f"the SE evaluation covers {len(success)} clusters, the sub rule picks {len(quantiles)}; "
                         "cluster the data set into more clusters (python cluster_ae.py)")
    ranked = sorted(success, key=lambda c: (success[c], c))
    return [ranked[math.floor(q * (len(ranked) - 1) + 0.5)] for q in quantiles], success


def command_line(a: PE.Args) -> str:
    """The ppo_expert.py command that parses to `a` (the flags that differ from ppo_expert's defaults)."""
    default = PE.Args()
    parts = ["python", "ppo_expert.py"]
    for f in dataclasses.fields(PE.Args):
        value = getattr(a, f.name)
        if value == getattr(default, f.name):
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            parts.append(flag if value else "--no-" + f.name.replace("_", "-"))
        elif isinstance(value, tuple | list):
            parts += [flag, *map(str, value)]
        else:
            parts += [flag, str(value)]
    return shlex.join(parts)


def data_name(spec: str) -> str:
    """The name runs are filed under (ppo_expert.load_data's), without loading the data set."""
    return spec if spec in build.PRESETS else pathlib.Path(spec).resolve().name


def se_run_dir(args: Args) -> pathlib.Path:
    """Ours-SE's run: --se-run, or ppo_expert's default out dir of `--cluster all` with this data set and seed."""
    if args.se_run:
        return pathlib.Path(args.se_run)
    return experts.default_out_dir(ppo_args(args, cluster="all"), data_name(args.data))


def ppo_args(args: Args, cluster: str, **variant) -> PE.Args:
    """--ppo with the variant's fields."""
    return dataclasses.replace(args.ppo, data=args.data, seed=args.seed, cluster=cluster, **variant)


def plan(args: Args, clusters: list[int] | None = None) -> list[PE.Args]:
    """The ppo_expert runs of a variant, in order.

    Args:
      clusters: moe and moef with --cluster each: every cluster id; the sub variants: the five sub clusters.
    """
    default = PE.Args()
    for name in VARIANT_FIELDS:
        if getattr(args.ppo, name) != getattr(default, name):
            flag = name.replace("_", "-")
            raise UsageError(f"--ppo.{flag} is set by the variant; pass --{flag} instead" if hasattr(args, name)
                             else f"--ppo.{flag} is set by the variant; leave it out")
    if args.cluster != "all" and args.variant not in ("sum", "os", "moe", "moef"):
        raise UsageError(f"--variant {args.variant} chooses its clusters itself; leave out --cluster")
    if args.cluster == "each" and args.variant not in ("moe", "moef"):
        raise UsageError("--cluster each trains one expert per cluster: use it with --variant moe or moef")
    if args.objects and args.variant != "os":
        raise UsageError("--objects is PPO-OS's (Table II): use it with --variant os")
    if args.init_from and args.variant not in ("moef", "moef-sub"):
        raise UsageError("--init-from is for the fine-tuned variants: use it with --variant moef or moef-sub")
    name = data_name(args.data)
    if args.variant == "sum":
        runs = [ppo_args(args, args.cluster, reward="sum")]
    elif args.variant == "os":
        # until ppo_expert's default --total-timesteps, 5.76e9: Table II's cap
        runs = [ppo_args(args, args.cluster, obs="student", objects=args.objects)]
    elif args.variant == "se":
        runs = [ppo_args(args, "all")]
    elif args.variant in ("moe", "moef"):
        ids = clusters if args.cluster == "each" else args.cluster.split(",")
        if args.cluster == "all" or ids is None:
            raise UsageError(f"--variant {args.variant} trains one expert per cluster: pass --cluster with an id, a "
                             "list or 'each'")
        init = (args.init_from or str(se_run_dir(args))) if args.variant == "moef" else None
        runs = [ppo_args(args, str(c).strip(), init_from=init) for c in ids]
    elif args.variant == "sub":
        runs = []
    else:  # the sub variants
        if clusters is None:
            raise UsageError(f"--variant {args.variant} needs the sub clusters (from Ours-SE's eval.json)")
        union = ",".join(str(c) for c in sorted(clusters))
        if args.variant == "se-sub":
            runs = [ppo_args(args, union)]
        elif args.variant == "moe-sub":
            runs = [ppo_args(args, str(c)) for c in clusters]
        else:  # moef-sub: from SE (sub); out dirs apart from moef's (module docstring)
            init = args.init_from or str(experts.default_out_dir(ppo_args(args, union), name))
            runs = []
            for c in clusters:
                a = ppo_args(args, str(c), init_from=init)
                runs.append(dataclasses.replace(a, out_dir=str(experts.default_out_dir(a, name)) + "-sub"))
    if args.ppo.out_dir and len(runs) > 1:
        raise UsageError(f"--ppo.out-dir names one run, --variant {args.variant} has {len(runs)}; leave it out")
    return runs


def read_sub_clusters(se_run: pathlib.Path, labels: np.ndarray) -> tuple[list[int], dict]:
    """sub_clusters from the SE run's eval.json."""
    path = pathlib.Path(se_run) / "eval.json"
    if not path.exists():
        raise UsageError(f"no {path}: train and evaluate Ours-SE first (python -m baselines.ppo_variants --variant se)"
                         " or pass its run with --se-run")
    report = json.loads(path.read_text())
    if not report.get("train") or not report["train"].get("per_goal"):
        raise UsageError(f"{path} holds no per-goal training success; rerun the SE evaluation with ppo_expert.py")
    return sub_clusters(report["train"]["per_goal"], labels)


# ----------------------------------------------------------------------------------------------------------
# MAIN


def main(args: Args) -> dict:
    """Plans a variant's ppo_expert runs, prints their commands and (unless --dry-run) runs them one after another;
    returns {"clusters": sub clusters or None, "commands": [...], "reports": [eval reports]}."""
    clusters, success = None, None
    sub = args.variant in ("sub", "se-sub", "moe-sub", "moef-sub")
    if sub or (args.cluster == "each" and args.variant in ("moe", "moef")):
        data, _ = common.load_data(args.data)
        labels = common.read_clusters(data)
        if labels is None:
            raise UsageError(f"{data.root} has no {common.CLUSTERS_FILE}: run `python cluster_ae.py` first")
        if not sub:
            clusters = np.unique(labels[data.goal_split() == "train"]).tolist()
        else:
            clusters, success = read_sub_clusters(se_run_dir(args), labels)
            ranked = sorted(success, key=lambda c: (success[c], c))
            print(f"Ours-SE's success per cluster ({se_run_dir(args)}), ascending: "
                  + ", ".join(f"c{c} {success[c]:.3f}" for c in ranked))
            print("Table I's sub clusters (10/30/50/70/90th percentile): " + ", ".join(
                f"c{c} ({success[c]:.3f})" for c in clusters))
    runs = plan(args, clusters)
    if args.variant in ("moef", "moef-sub") and not args.init_from and not args.dry_run:
        source = pathlib.Path(runs[0].init_from)  # SE, or SE (sub): fine-tuning starts from its final weights
        if not (source / "eval.json").exists():
            se = args.variant.replace("moef", "se")
            raise UsageError(f"{source} has not finished (no eval.json): train and evaluate it first (--variant {se}), "
                             "or pass --init-from to fine-tune from it as it stands")
    commands = [command_line(a) for a in runs]
    for c in commands:
        print(c)
    reports = [] if args.dry_run else [PE.main(a) for a in runs]
    return {"clusters": clusters, "cluster_success": success, "commands": commands, "runs": runs, "reports": reports}


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"baselines/ppo_variants.py: {e}") from None
