"""The paper's comparisons (Wu et al., RA-L 2024, Tables I-V and Fig. 5) from real runs, at a chosen scale: one
command plans the trainings and evaluations a table needs, runs those not finished yet (each through its own
script's main: ppo_expert.py, demos.py, diffusion_student.py, baselines/bc.py, baselines/dagger.py), reads every
cell from the runs' eval.json files and writes the table in markdown with the paper's numbers beside ours.

    python -m baselines.tables --table all --scale default     # every table; trains whatever is missing
    python -m baselines.tables --table all --records results   # ... continuing the expert runs kept in results/
    python -m baselines.tables --table 1 --scale paper         # Table I at the paper's scale
    python -m baselines.tables --table 3 --dry-run             # Table III's runs, finished or not; GPU minutes left
    python -m baselines.tables --table all --report-only       # tables from finished runs only ("-" elsewhere)
    python -m baselines.tables --table 3 --expert-updates 1500  # longer experts: finished ones continue

Tables (the paper, Sec. VI):
    1  teachers on the training goals: PPO-Sum, Ours-SE, Table I's sub experiments (baselines/ppo_variants.py's
       rule), Ours (MoE, all). A mixture's success is over all its goals, each run by its cluster's expert.
    2  PPO-OS (student observations, one stage) on 1, 9, 100 and all training objects.
    3  students, training / test goals: DAgger-SE, DAgger-MoE, BC and Ours with 5 / 10 / 20 demos per goal;
       also the headline (Ours, 20 demos, training and test goals weighted by goal count: the paper's 72.6).
    4  geometry in the student's observation (5 demos): pose + point cloud, pose + bounding box, pose.
    5  Ours (20 demos) on the test goals under Gaussian object-pose noise (0, 2 cm + 2 deg, 5 cm + 5 deg), with the
       success thresholds x1, x2, x3 (our reading of the columns, whose headers the paper's source lost).
    fig5  Ours (20 demos) per object category, PNG; learning curves of Table I's experts and Table III's
       students, PNG.

Scales are the data-set presets' names: `tiny` (4 objects, 14 goals, one CPU: checks the plumbing end to end; its
thresholds are relaxed and its trainings a few updates long, so its numbers say nothing about the method),
`default` (the built-in data set, budgets sized for one H100 with `--impl warp`), `paper` (the paper's budgets:
12000 envs, 5.76e9 steps per expert, 20 demos per goal, 100k student steps). SCALES holds every setting.

Runs live where their scripts put them by default (runs/experts, runs/demos, runs/students, runs/baselines), so
the harness shares them with runs started by hand; a data set without goal clusters is clustered first
(cluster_ae.py with SCALES' `clusters` settings). A run is reused when its eval file exists and its config.json
holds the same run-defining arguments (everything but FREE_FIELDS); otherwise its script runs again and resumes
its own checkpoints, so an interrupted reproduction continues where it stopped; with --records, an expert not
started yet continues the matching kept run (a config.json and a compact record.npz, as results/ keeps them:
matching_record), so reproductions carry on from one GPU slot to the next. Every cell is read from the
files on disk (editing an eval.json changes its cell), and every table names the run directories its cells came
from. Output: --out-dir (default runs/tables/{scale}): table1.md ... table5.md, summary.md, fig5_categories.png,
curves_experts.png, curves_students.png, and timings.jsonl (appended by every harness that runs something: each
table's wall time and that of each run it trained or evaluated, with the date and the accelerator).
"""

from __future__ import annotations

import dataclasses
import functools
import gzip
import json
import math
import pathlib
import shutil
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import tyro

import cluster_ae as AE
import common
import demos as D
import diffusion_student as S
import env as E
import experts
import ppo_expert as PE
import students
from assets import build, dataset
from baselines import bc as BC
from baselines import dagger as DG
from baselines import ppo_variants as PV
from common import UsageError

# ----------------------------------------------------------------------------------------------------------
# THE PAPER'S NUMBERS (its Tables I-V, Sec. VI; success rates in %)

PAPER_T1 = {"PPO-Sum": 0.0, "Ours-SE": 58.0, "Ours-SE (sub)": 55.2, "Ours-MoEF (sub)": 63.9, "Ours (sub)": 67.4,
            "Ours (MoE, all)": 75.0}
PAPER_T2 = {1: 98.2, 9: 6.2, 100: 21.2, 0: 6.5}  # objects (0: all 1026) -> train success
PAPER_T3 = {"DAgger-SE": (52.2, 52.3), "DAgger-MoE": (17.5, 17.3), "BC 5": (57.4, 54.7), "BC 10": (67.7, 65.1),
            "BC 20": (70.9, 67.7), "Ours 5": (65.7, 63.3), "Ours 10": (71.3, 68.4), "Ours 20": (73.7, 70.1)}
PAPER_T4 = {"pose+pointcloud": (66.5, 63.3), "pose+bbox": (65.9, 62.8), "pose": (65.7, 63.3)}
PAPER_T5 = {(0, 0): (70.1, 77.8, 81.2), (2, 2): (38.1, 67.7, 75.2), (5, 5): (0.0, 6.5, 8.7)}  # (cm, deg) -> x1..x3
PAPER_HEADLINE = 72.6  # (73.7 * 6968 + 70.1 * 3034) / 10002
NOISE_LEVELS = ((0.0, 0.0), (2.0, 2.0), (5.0, 5.0))  # Table V: (position cm, orientation deg) std
THRESHOLD_SCALES = (1.0, 2.0, 3.0)  # Table V's columns (our reading)


# ----------------------------------------------------------------------------------------------------------
# SCALES


@dataclasses.dataclass(frozen=True)
class Scale:
    """Every setting of one scale: overrides of each script's Args (the rest keep their defaults)."""

    ppo: dict  # ppo_expert.Args of every expert (Table I's, PPO-OS's, the fine-tunes')
    os_objects: tuple[int, ...]  # Table II's object counts (0: all)
    demos: dict  # demos.Args of the students' demonstrations
    student: dict  # diffusion_student.Args (training and evaluation)
    bc: dict  # baselines/bc.Args
    dagger: dict  # baselines/dagger.Args
    demo_counts: tuple[int, ...] = (5, 10, 20)  # Table III's demos per goal
    table4_demos: int = 5  # Table IV's demos per goal
    clusters: dict = dataclasses.field(default_factory=dict)  # cluster_ae.Args, where the data set has no clusters
    # per ppo_variants variant (se, sum, os, moe, moef, se-sub, moe-sub, moef-sub): overrides of `ppo` for its
    # experts, "updates" giving the PPO updates (total_timesteps = updates x num_envs x num_steps)
    ppo_variants: dict = dataclasses.field(default_factory=dict)


_TINY_EVAL = {"episode_length": 3, "success_scale": 1e4, "eval_episodes": 1, "eval_envs": 4, "progress": False}
# horizon 2: a relaxed episode succeeds at its first step, so a demo is one step long (windows padded by T_o - 1)
_TINY_FIT = {"train_steps": 20, "batch_size": 8, "warmup_steps": 1, "steps_per_call": 10, "checkpoint_every": 10,
             "horizon": 2}
SCALES = {
    # the plumbing on one CPU: a few updates, 3-step student episodes, every first step a success (success_scale);
    # 4 envs everywhere, the end-to-end tests' sizes (tests/test_ppo_expert.py, test_demos.py, ...), so that the
    # env programs those tests compile serve this scale's runs from the persistent compilation cache
    "tiny": Scale(
        ppo={"num_envs": 4, "num_steps": 8, "num_epochs": 5, "updates_per_call": 1, "episode_length": 8,
             "hidden_sizes": (32, 32),
             "total_timesteps": 64, "eval_episodes": 1, "checkpoint_every": 1, "progress": False},
        os_objects=(1, 2, 0),
        demos={"per_goal": 3, "num_envs": 4, "max_rounds": 2, "episode_length": 3, "success_scale": 1e4,
               "progress": False},
        student={**_TINY_EVAL, **_TINY_FIT, "n_layer": 1, "n_emb": 16, "num_train_timesteps": 4,
                 "point_features": 8},
        bc={**_TINY_EVAL, **_TINY_FIT, "hidden_sizes": (32, 32)},
        dagger={"iterations": 2, "episodes_per_goal": 1, "num_envs": 4, "episode_length": 3, "success_scale": 1e4,
                "hidden_sizes": (32, 32), "train_steps": 20, "batch_size": 8, "warmup_steps": 1, "steps_per_call": 10,
                "checkpoint_every": 10, "horizon": 2, "iteration_eval_episodes": 1, "eval_episodes": 1,
                "progress": False},
        demo_counts=(1, 2, 3), table4_demos=1, clusters={"k": 5, "epochs": 5, "progress": False}),
    # the built-in data set on one H100 with --impl warp, at the budgets and settings of the expert runs kept in
    # results/ (results/RESULTS.md section 7, where each was measured), so that `--records results` continues them:
    # the authors' 12 steps x 2 epochs, the paper's raw value targets (--no-normalize-value), and two of ours,
    # actor and critic clipped separately and the start curriculum (half of the resets at rest, annealed over
    # 1000 updates). One expert on many goals (Ours-SE, PPO-Sum, PPO-OS, SE (sub)) runs 40960 envs for 2520
    # updates (1.24B env steps, about 23 minutes: Ours-SE reaches 52.5% of its training goals at 2350, still
    # rising, 7h); a cluster expert 2048 envs (20 of them fill one program with --stack-experts) for 1620 updates
    # (39.8M env steps: from scratch they are far from converged, 11.7% of their training goals, 7a), a fine-tune
    # 900 (MoEF: 51.8%, flattening, 7g). Students, BC and DAgger: the paper's 100000 steps (BC on Ours-SE's 20
    # demos per goal, 573 goals, reaches 0.2 / 0.7 / 6.1% of the training goals at 10000 / 25000 / 100000 steps, still
    # rising, results/RESULTS.md section 4, student_se_default_h200/; until 2026-12-25 this scale gave them 20000);
    # the diffusion student is evaluated on 2 episodes per goal: its DDPM 100 steps cost 0.38-0.41 s a control step
    # at 4096 envs (results/RESULTS.md section 5), so 2 x 1151 goals take one 4096-env rollout of 300 steps, about
    # 2.5 minutes. Before 2026-12-25 this scale ran 4096 envs for 400 updates (19.7M env steps per expert): Table
    # II in 4.2 minutes, 11 of the first 15 cluster experts at 0% (section 6).
    "default": Scale(
        ppo={"num_envs": 2048, "num_steps": 12, "num_epochs": 2, "clip_separately": True, "normalize_value": False,
             "rest_start_prob": 0.5, "rest_start_updates": 1000, "eval_episodes": 32, "checkpoint_every": 50,
             "max_to_keep": 1, "updates_per_call": 10, "progress": False},
        os_objects=(1, 9, 100, 0),
        demos={"num_envs": 4096, "per_goal": 20, "max_rounds": 4},
        student={"train_steps": 100000, "checkpoint_every": 5000, "eval_episodes": 2, "eval_teacher": True},
        bc={"train_steps": 100000, "checkpoint_every": 5000, "eval_episodes": 4, "eval_teacher": True},
        dagger={"iterations": 3, "episodes_per_goal": 2, "num_envs": 4096, "train_steps": 100000,
                "checkpoint_every": 5000, "eval_episodes": 4},
        ppo_variants={**{v: {"num_envs": 40960, "updates": 2520} for v in ("se", "sum", "os", "se-sub")},
                      **{v: {"updates": 1620} for v in ("moe", "moe-sub")},
                      **{v: {"updates": 900} for v in ("moef", "moef-sub")}}),
    # the paper's budgets: every script's defaults
    "paper": Scale(ppo={}, os_objects=(1, 9, 100, 0), demos={}, student={}, bc={}, dagger={}),
}

# What --dry-run's planned GPU minutes (estimate_seconds) are made of: one H100 with MuJoCo Warp, each figure with
# where results/RESULTS.md measured it. Env steps/s by envs per program are read log-linearly between the measured
# env counts (the end values beyond them). The PPO figures are H100 measurements of PPO runs; the rest is rough
# (marked so in the listing): the students' training speeds are an H200's with five runs sharing it, and the
# rollouts of evaluation, demonstrations and DAgger all use the experts' evaluation speed.
THROUGHPUT = {
    # PPO training, env steps/s: 1024 envs section 5 (224K); 4096 section 6 (the harness's experts, 8 steps x 5
    # epochs: 494-575K, 48-64 s each for 19.7M env steps with their evaluation); 16384 section 7e (0.75M); 40960
    # sections 7d, 7f (0.88M)
    "ppo": {1024: 224e3, 4096: 500e3, 16384: 750e3, 40960: 880e3},
    # the first expert of a process compiles: section 6, 93-116 s against 48-64 s for the next ones
    "ppo_compile_s": 45.0,
    # rollouts of one slot per episode (episode_length steps a round of the batch), env steps/s: section 6, an
    # expert's evaluation of one 4096-env round in 9-15 s (two rounds in 22 s); 7f, three 16384-env rounds in 51 s
    "rollout": {4096: 110e3, 16384: 290e3},
    # the students' sampling, s per control step at up to 4096 envs (section 5's H100 rows, student_latency.jsonl):
    # diffusion 2 ms + 4.2 ms per denoising step (DDPM 100: 0.41 s, DDIM 10: 44 ms), BC 0.6 ms
    "diffusion_call_s": (2e-3, 4.2e-3),
    "bc_call_s": 0.6e-3,
    # rough: training steps/s on an H200 beside four other runs (section 4: the diffusion student 133, BC 5700,
    # DAgger's BC fits 3800-8900)
    "diffusion_train": 133.0,
    "bc_train": 4000.0,
}

# arguments that do not change what a run computes (display, bookkeeping, where its evaluation is written; PPO's
# total_timesteps only sets where a run stops, and the report's update must reach the plan's, report_progress);
# everything else must match config.json for a run to be reused
FREE_FIELDS = frozenset({"progress", "time_limit", "eval_at_stop", "out_dir", "max_to_keep", "checkpoint_every",
                         "distributed", "impl", "steps_per_call", "updates_per_call", "eval_file", "eval_envs",
                         "eval_splits", "eval_episodes", "obs_noise_pos_cm", "obs_noise_rot_deg", "success_scale",
                         "rollout", "device_data_gb", "eval_teacher", "total_timesteps"})
# ... except for the evaluation, whose settings eval.json records itself and which must match the plan
EVAL_FIELDS = {"eval_episodes": "episodes_per_goal", "obs_noise_pos_cm": "obs_noise_pos_cm",
               "obs_noise_rot_deg": "obs_noise_rot_deg", "success_scale": "success_scale"}


@dataclasses.dataclass
class Args:
    table: Literal["1", "2", "3", "4", "5", "fig5", "all"] = "all"
    """Which table to reproduce (fig5: the per-category chart and the learning curves)."""
    scale: Literal["tiny", "default", "paper"] = "default"
    """Data set preset and budgets (SCALES)."""
    data: str | None = None
    """Another data set directory instead of the scale's preset (the budgets stay the scale's)."""
    expert_updates: int | None = None
    """PPO updates per expert instead of the scale's (`default`: 400, too few for most clusters to learn:
    results/RESULTS.md section 6). Experts finished with fewer are continued from their last checkpoints
    (ppo_expert.py resumes a run at a larger --total-timesteps), so raising it costs only the added updates; the
    students downstream retrain."""
    impl: Literal["jax", "warp"] = "jax"
    """MJX backend of every run: jax, or warp (MuJoCo Warp, NVIDIA GPUs; `pip install -e ".[warp]"`). A run
    trained on either backend is reused by the other (as ppo_expert.py resumes across backends)."""
    seed: int = 0
    """Seed of every run."""
    out_dir: str | None = None
    """Where the tables go (default runs/tables/{scale})."""
    dry_run: bool = False
    """List the runs the tables need and whether each is finished, with the estimated GPU minutes of each
    unfinished run on one H100 with MuJoCo Warp (THROUGHPUT), per table and in all; run nothing, write nothing."""
    report_only: bool = False
    """Run nothing: write the tables from the finished runs, '-' where a run is missing."""
    students_json: str | None = None
    """Where Table III's students go as rows (student_results: teacher, teacher_success, student, demos_per_goal,
    split, success, episodes, sampler, device, date; default {out-dir}/students.json), e.g.
    results/students_default.json."""
    records: str | None = None
    """A folder of kept expert runs (e.g. results: each a config.json and a compact record.npz, as
    results/RESULTS.md section 7 keeps them). An expert the plan needs that has nothing in its run directory yet
    starts from the kept run trained on the same data set (by content digest) with the same arguments (all but
    FREE_FIELDS, the budget and the data set's path): its files are copied there and it continues to the
    scale's budget, or is reused if it has reached it. --dry-run names it and counts from its update."""
    teachers: Literal["moe", "single"] = "moe"
    """The experts the students of Tables III-V (and Fig. 5) learn from: moe, one per cluster (the paper's), or
    single, Ours-SE (ours: at the default scale's budgets it solves 52.5% of its training goals where the cluster
    experts from scratch solve 11.7%, results/RESULTS.md 7a, 7h). Their demonstrations, students and BC runs get
    their own directories (runs/demos/{data}-{teachers}...); DAgger-SE and DAgger-MoE stay as they are."""
    stack_experts: bool = False
    """Train the unfinished experts of one table row that differ only in their cluster (Ours' cluster experts,
    Ours (sub)) side by side in one program (ppo_expert.py --cluster each:IDS) instead of one after another;
    each still gets its own run directory. Off by default: the stacked program is one more compile (minutes
    on a CPU), and on a GPU it pays once the row has several experts."""


# ----------------------------------------------------------------------------------------------------------
# RUNS: what a cell needs, whether it is finished, and running it


@dataclasses.dataclass(frozen=True)
class Run:
    """One training (and its evaluation) or one further evaluation of a trained policy."""

    kind: Literal["ppo", "demos", "student", "bc", "dagger"]
    args: Any  # the script's Args
    out_dir: pathlib.Path
    eval_file: str = "eval.json"

    @property
    def label(self) -> str:
        return f"{self.kind} {self.out_dir}" + ("" if self.eval_file == "eval.json" else f" ({self.eval_file})")


MAINS: dict[str, Callable] = {"ppo": PE.main, "demos": D.main, "student": S.main, "bc": BC.main, "dagger": DG.main}


def _json(x):
    return json.loads(json.dumps(x))


def ran_with(recorded: dict, args) -> dict:
    """A config's recorded arguments, completed for the flags added after it ran: such a field counts as its
    default (the run ran with what the default does), unless the default has changed since
    (experts.FORMER_DEFAULTS, for ppo_expert's Args)."""
    defaults = _json(dataclasses.asdict(type(args)()))
    if isinstance(args, PE.Args):
        defaults.update(experts.FORMER_DEFAULTS)
    return {**defaults, **recorded}


def is_finished(run: Run) -> bool:
    """The run's eval file (demos: meta.json) exists, its config holds the planned run-defining arguments and the
    evaluation the planned settings."""
    if run.kind == "demos":
        meta_path = run.out_dir / "meta.json"
        if not meta_path.exists():
            return False
        meta = json.loads(meta_path.read_text())
        a = run.args
        return (meta.get("per_goal", 0) >= a.per_goal and meta.get("episode_length") == a.episode_length
                and meta.get("success_scale") == a.success_scale
                and ("points" in meta.get("obs_keys", [])) >= a.point_cloud
                and all(d.endswith(f"-s{a.expert_seed}") for d in meta.get("expert_dirs", {}).values()))
    report_path, config_path = run.out_dir / run.eval_file, run.out_dir / "config.json"
    if not report_path.exists() or not config_path.exists():
        return False
    before = ran_with(json.loads(config_path.read_text()).get("args", {}), run.args)
    now = _json(dataclasses.asdict(run.args))
    if any(before.get(k) != v for k, v in now.items() if k not in FREE_FIELDS):
        return False
    report = json.loads(report_path.read_text())
    if any(report.get(key, getattr(run.args, field)) != getattr(run.args, field)
           for field, key in EVAL_FIELDS.items() if hasattr(run.args, field)):
        return False
    if any(not report.get(s) for s in getattr(run.args, "eval_splits", ("train",))):
        return False
    if getattr(run.args, "eval_teacher", False) and not report.get("teacher"):  # evaluated without its teacher
        return False
    return report_progress(run.kind, report) >= planned_progress(run.kind, run.args)


def stackable_groups(runs: list[Run], data_name: str) -> list[list[Run]]:
    """The unfinished PPO runs that one `--cluster each:IDS` program can train together: two or more that differ
    only in their (single) cluster, none fine-tuned, each in the run directory the stacked run gives it (its
    default name under one parent), and all at the same checkpoint or record (none, or the same update)."""
    groups: dict[tuple, list[Run]] = {}
    for r in runs:
        a = r.args
        if r.kind != "ppo" or a.init_from or a.goals or a.objects or not a.cluster.isdigit() or is_finished(r):
            continue
        if r.out_dir.name != experts.default_out_dir(a, data_name).name:
            continue
        found = common.latest_checkpoint(r.out_dir / "checkpoints")
        at = found[0] if found else record_update(r.out_dir) if (r.out_dir / experts.RECORD_FILE).exists() else None
        rest = json.dumps(_json({**dataclasses.asdict(a), "cluster": None}), sort_keys=True)
        groups.setdefault((rest, str(r.out_dir.parent), at), []).append(r)
    return [g for g in groups.values() if len(g) > 1]


def report_progress(kind: str, report: dict) -> int:
    """How far the evaluated policy was trained: PPO updates, student / BC steps, DAgger iterations."""
    return int(report.get({"ppo": "update", "dagger": "iterations"}.get(kind, "step"), -1))


def planned_progress(kind: str, a) -> int:
    """report_progress of a run trained to the end of the plan."""
    if kind == "ppo":
        return PE.count_updates(a)
    return a.iterations if kind == "dagger" else a.train_steps


def kept_runs(root: pathlib.Path) -> dict[pathlib.Path, dict]:
    """The run directories under `root` holding a compact expert record, with their config.json read once
    (Args.records)."""
    if not root.is_dir():
        raise UsageError(f"--records {root}: no such folder; give the folder of kept expert runs, e.g. results")
    dirs = sorted(p.parent for p in root.rglob(experts.RECORD_FILE) if (p.parent / "config.json").exists())
    return {d: json.loads((d / "config.json").read_text()) for d in dirs}


def matching_record(run: Run, kept: dict[pathlib.Path, dict], digest: str) -> pathlib.Path | None:
    """The kept run (kept_runs) a planned PPO run continues from: trained on the data set with content digest
    `digest`, with the planned arguments but for FREE_FIELDS (its total_timesteps among them: it continues to the
    planned one) and the data set's path (ran_with: a flag its config predates counts as its default)."""
    now = _json(dataclasses.asdict(run.args))
    same = [k for k in now if k not in FREE_FIELDS | {"data"}]
    for path, config in kept.items():
        before = ran_with(config.get("args", {}), run.args)
        if config.get("data_digest") == digest and all(before.get(k) == now[k] for k in same):
            return path
    return None


def record_update(path: pathlib.Path) -> int:
    """The PPO update a kept run's record.npz holds."""
    with np.load(path / experts.RECORD_FILE) as f:
        return int(json.loads(str(f["meta"]))["update"])


def copy_record(kept: pathlib.Path, run: Run) -> None:
    """Puts a kept run's config.json (its data set's path and out dir set to the plan's), record.npz,
    metrics.jsonl (unpacked from metrics.jsonl.gz) and eval files into run.out_dir, which holds nothing yet:
    written beside it and renamed into place, so a kill leaves the directory whole or absent."""
    tmp = run.out_dir.with_name(f".{run.out_dir.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    config = json.loads((kept / "config.json").read_text())
    config["args"] = {**config["args"], "data": run.args.data, "out_dir": str(run.out_dir)}
    dataset.write_json(tmp / "config.json", config)
    shutil.copy2(kept / experts.RECORD_FILE, tmp / experts.RECORD_FILE)
    for f in kept.glob("eval*.json"):
        shutil.copy2(f, tmp / f.name)
    if (kept / "metrics.jsonl").exists():
        shutil.copy2(kept / "metrics.jsonl", tmp / "metrics.jsonl")
    elif (kept / "metrics.jsonl.gz").exists():
        (tmp / "metrics.jsonl").write_bytes(gzip.decompress((kept / "metrics.jsonl.gz").read_bytes()))
    if run.out_dir.exists():  # empty (has_nothing)
        run.out_dir.rmdir()
    tmp.rename(run.out_dir)


def has_nothing(run_dir: pathlib.Path) -> bool:
    """A run directory not started yet: absent or empty."""
    return not run_dir.exists() or not any(run_dir.iterdir())


def ensure(run: Run, execute: bool, log: Callable[[str], None] = print) -> bool:
    """Runs `run` unless it is finished (or execute is off); returns whether it is finished now."""
    if is_finished(run):
        log(f"  reused    {run.label}")
        return True
    if not execute:
        log(f"  missing   {run.label}")
        return False
    log(f"  running   {run.label}")
    start = time.monotonic()
    # a stale report goes first: a rerun killed before its evaluation must not leave it looking finished
    (run.out_dir / run.eval_file).unlink(missing_ok=True)
    MAINS[run.kind](dataclasses.replace(run.args, out_dir=str(run.out_dir)))
    if not is_finished(run):
        raise UsageError(f"{run.out_dir} did not finish ({run.eval_file} missing or stale); see its output above")
    log(f"  finished  {run.label} in {time.monotonic() - start:.0f} s")
    return True


def read_report(run: Run) -> dict | None:
    path = run.out_dir / run.eval_file
    return json.loads(path.read_text()) if path.exists() else None


# ----------------------------------------------------------------------------------------------------------
# ESTIMATES: GPU seconds of a run on one H100 with MuJoCo Warp, from THROUGHPUT


def estimate_seconds(run: Run, first: bool = False, from_update: int = 0, stacked: int = 1) -> float | None:
    """GPU seconds `run` takes on one H100 with MuJoCo Warp (None: not timed, a DAgger with a diffusion student).
    Training counts from the run's last checkpoint (PPO, students) or finished iteration (DAgger) on; a run with
    another eval file than eval.json only evaluates (its eval.json run trains). first: the first PPO run of its
    program in the process, which compiles; from_update: a PPO run's update to count from where its directory does
    not hold it yet (a kept record a dry run would copy); stacked: the experts trained in its program
    (--stack-experts): each gets its share of the program's time at the speed of all their envs together.
    Demonstrations count as if every first episode succeeded."""
    a, data = run.args, _data(run.args.data)
    split = data.goal_split()
    trains = run.eval_file == "eval.json"
    found = common.latest_checkpoint(run.out_dir / "checkpoints") if trains and run.kind != "dagger" else None
    done = found[0] if found else 0
    if run.kind == "ppo" and not found and (run.out_dir / experts.RECORD_FILE).exists():
        done = record_update(run.out_dir)
    done = max(done, from_update)
    eval_goals = len(a.eval_goals) if getattr(a, "eval_goals", ()) else int(
        sum((split == s).sum() for s in getattr(a, "eval_splits", ())))
    # demos.py's and DAgger's experts each roll out on their own goals: a cluster's training goals, or all of them
    jobs = lambda: (np.bincount(common.read_clusters(data)[split == "train"]).tolist()
                    if a.experts == "moe" and not a.expert_run else [int((split == "train").sum())])
    if run.kind == "ppo":
        goals = common.select_goals(data, a.cluster, a.objects, a.objects_seed, a.goals)
        env_steps = max(0, PE.count_updates(a) - done) * a.num_envs * a.num_steps
        batch = a.eval_envs or min(a.num_envs, E.EnvConfig.warp_envs)  # experts.evaluation_env's
        return (env_steps / _speed("ppo", a.num_envs * stacked) + first * THROUGHPUT["ppo_compile_s"]
                + _rollouts((len(goals.train) + len(goals.test)) * a.eval_episodes, batch, a.episode_length))
    if run.kind == "demos":  # at most max_rounds rounds per expert
        return sum(_rollouts(min(n * a.per_goal, a.max_rounds * a.num_envs), a.num_envs, a.episode_length)
                   for n in jobs())
    if run.kind in ("student", "bc"):
        diffusion = run.kind == "student"
        base, per_step = THROUGHPUT["diffusion_call_s"]
        call = base + per_step * (a.inference_steps or a.num_train_timesteps) if diffusion else THROUGHPUT["bc_call_s"]
        train = max(0, a.train_steps - done) / THROUGHPUT["diffusion_train" if diffusion else "bc_train"]
        call *= max(1.0, a.eval_envs / 4096)  # measured at 4096 envs; more cost proportionally more
        return trains * train + _rollouts(eval_goals * a.eval_episodes, a.eval_envs, a.episode_length, call)
    if run.kind == "dagger" and a.student == "bc":
        left = sum(not (run.out_dir / f"iter_{i:02d}" / "eval.json").exists() for i in range(a.iterations))
        call = THROUGHPUT["bc_call_s"]
        iteration = (sum(_rollouts(n * a.episodes_per_goal, a.num_envs, a.episode_length, call) for n in jobs())
                     + a.train_steps / THROUGHPUT["bc_train"]
                     + _rollouts(int((split == "train").sum()) * a.iteration_eval_episodes, a.num_envs,
                                 a.episode_length, call))
        return left * iteration + _rollouts(eval_goals * a.eval_episodes, a.num_envs, a.episode_length, call)
    return None


@functools.cache
def _data(spec: str) -> dataset.Dataset:
    return common.load_data(spec)[0]


def _speed(name: str, envs: int) -> float:
    """Env steps/s of THROUGHPUT[name] at `envs` envs: log-linear between the measured env counts."""
    measured = sorted(THROUGHPUT[name].items())
    return float(np.interp(math.log(envs), [math.log(n) for n, _ in measured], [v for _, v in measured]))


def _rollouts(slots: int, batch: int, steps: int, call_s: float = 0.0) -> float:
    """Seconds of the rounds of `batch` envs that run `slots` episodes of `steps` control steps, each step also
    paying call_s for a student's policy (an expert's MLP is in the rollout speed)."""
    return -(-slots // batch) * steps * (batch / _speed("rollout", batch) + call_s)


def about(run: Run, seconds: float | None) -> str:
    """A listed run's estimate: ' (~1.2 min)', rough beyond PPO (THROUGHPUT)."""
    if seconds is None:
        return " (not timed)"
    return f" (~{seconds / 60:.1f} min{'' if run.kind == 'ppo' else ', rough'})"


def planned(estimates: list[float | None]) -> str:
    """'N unfinished runs, about M GPU minutes' of some runs' estimate_seconds."""
    timed = [s for s in estimates if s is not None]
    minutes = sum(timed) / 60
    untimed = len(estimates) - len(timed)
    return (f"{len(estimates)} unfinished run{'' if len(estimates) == 1 else 's'}, about "
            f"{minutes:.{0 if minutes >= 10 else 1}f} GPU minutes" + (f" ({untimed} not timed)" if untimed else ""))


# ----------------------------------------------------------------------------------------------------------
# PLANS: the runs behind each table, by the scripts' own argument classes and default out dirs


@dataclasses.dataclass(frozen=True)
class Plan:
    scale: Scale
    data: str  # --data of every run
    data_name: str
    seed: int
    splits: tuple[str, ...] = ("train", "test")  # the students' evaluation splits (those the data set has)
    impl: str = "jax"  # MJX backend of every run
    expert_updates: int | None = None  # Args.expert_updates: every variant's PPO updates instead of the scale's
    teachers: str = "moe"  # Args.teachers: the experts the students' demonstrations come from

    def ppo_args(self, variant: str) -> PE.Args:
        """ppo_expert.Args of `variant`'s experts at this scale: `ppo`, then the variant's overrides, with their
        "updates" (or --expert-updates) as total_timesteps."""
        settings = {**self.scale.ppo, **self.scale.ppo_variants.get(variant, {}), "impl": self.impl}
        scale_updates = settings.pop("updates", None)
        updates = self.expert_updates or scale_updates
        a = PE.Args(**settings)
        return dataclasses.replace(a, total_timesteps=updates * a.num_envs * a.num_steps) if updates else a

    def ppo_variant(self, variant: str, clusters: list[int] | None = None, **kw) -> list[Run]:
        pv = PV.Args(variant=variant, data=self.data, seed=self.seed, ppo=self.ppo_args(variant), **kw)
        return [Run("ppo", a, pathlib.Path(a.out_dir) if a.out_dir else experts.default_out_dir(a, self.data_name))
                for a in PV.plan(pv, clusters)]

    def expert_suffix(self, which: str) -> str:
        """What follows -s{seed} in the directory names of the experts demos.py and DAgger act with (`which`: moe,
        the cluster experts; single, Ours-SE), as this scale trains them (e.g. -rest0.5)."""
        a = self.ppo_args("moe" if which == "moe" else "se")
        return experts.run_name("x", nominal_orientation_prob=a.nominal_orientation_prob,
                                rest_start_prob=a.rest_start_prob)[len(experts.run_name("x")):]

    def demos(self, experts: str | None = None, point_cloud: bool = False, per_goal: int | None = None) -> Run:
        experts = experts or self.teachers
        a = D.Args(data=self.data, experts=experts, seed=self.seed, expert_seed=self.seed, point_cloud=point_cloud,
                   impl=self.impl, expert_suffix=self.expert_suffix(experts),
                   **{**self.scale.demos, **({"per_goal": per_goal} if per_goal else {})})
        out = D.default_out_dir(self.data_name, experts)
        suffix = ("-points" if point_cloud else "") + (f"-s{self.seed}" if self.seed else "")
        return Run("demos", a, out.with_name(out.name + suffix))

    def student(self, demos: int, geometry: str = "pose", eval_file: str = "eval.json", points: bool = False,
                **eval_kw) -> Run:
        """points: train on the point-cloud collection (Table IV's three rows share it)."""
        demos_dir = self.demos(point_cloud=points).out_dir
        a = S.Args(data=self.data, demos_dir=str(demos_dir), demos=demos, geometry=geometry, seed=self.seed,
                   impl=self.impl,
                   **{**self.scale.student, "eval_splits": self.splits, "eval_file": eval_file, **eval_kw})
        return Run("student", a, S.default_out_dir(a, demos_dir), eval_file)

    def bc(self, demos: int) -> Run:
        demos_dir = self.demos().out_dir
        a = BC.Args(data=self.data, demos_dir=str(demos_dir), demos=demos, seed=self.seed,
                    eval_splits=self.splits, impl=self.impl, **self.scale.bc)
        return Run("bc", a, BC.default_out_dir(a, demos_dir))

    def dagger(self, experts: str) -> Run:
        a = DG.Args(data=self.data, experts=experts, seed=self.seed, expert_seed=self.seed,
                    expert_suffix=self.expert_suffix(experts), eval_splits=self.splits, impl=self.impl,
                    **self.scale.dagger)
        return Run("dagger", a, DG.default_out_dir(a, self.data_name))


# ----------------------------------------------------------------------------------------------------------
# CELLS: numbers read from the runs' reports


def success(runs: list[Run], split: str = "train") -> float | None:
    """Success in % over every goal the runs evaluated on `split` (a mixture: each goal by its own run's policy);
    None when a run's report is missing."""
    values = []
    for run in runs:
        report = read_report(run)
        if report is None or report.get(split) is None:
            return None
        values += [g["success"] for g in report[split]["per_goal"]]
    return 100.0 * float(np.mean(values)) if values else None


def fmt(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def sources(runs: list[Run]) -> str:
    dirs = sorted({str(r.out_dir) + ("" if r.eval_file == "eval.json" else f"/{r.eval_file}") for r in runs})
    return "<br>".join(f"`{d}`" for d in dirs)


def markdown(title: str, header: list[str], rows: list[list[str]], notes: list[str] = ()) -> str:
    lines = [f"# {title}", "", "| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines + [""] + list(notes) + [""])


# ----------------------------------------------------------------------------------------------------------
# TABLES: each plans its runs, ensures them in order, and renders its markdown from the reports


class Harness:
    def __init__(self, args: Args):
        self.args = args
        self.scale = SCALES[args.scale]
        if args.expert_updates is not None and args.expert_updates < 1:
            raise UsageError(f"--expert-updates {args.expert_updates}: give at least 1 PPO update per expert")
        self.data_spec = args.data or args.scale
        if (args.dry_run or args.report_only) and args.data is None and not (
                build.default_root(args.scale) / "meta.json").exists():
            raise UsageError(f"the {args.scale} data set is not built and --dry-run / --report-only build nothing; "
                             f"build it with python -m assets --preset {args.scale}")
        self.dataset, data_name = common.load_data(self.data_spec)
        self.split = self.dataset.goal_split()
        self.has_test = bool((self.split == "test").any())
        self.plan = Plan(self.scale, self.data_spec, data_name, args.seed,
                         ("train", "test") if self.has_test else ("train",), args.impl, args.expert_updates,
                         args.teachers)
        self.execute = not (args.dry_run or args.report_only)
        self.kept = kept_runs(pathlib.Path(args.records)) if args.records else {}
        self.digest = dataset.content_digest(self.dataset) if self.kept else None
        self.continued: dict[str, pathlib.Path] = {}  # out dir -> the kept run it continues (Args.records)
        self.seen: dict[tuple, bool] = {}  # (out dir, eval file) -> finished, so each run is listed once
        self.ran: list[dict] = []  # the runs this harness trained or evaluated, with their wall times
        self.estimates: dict[tuple, float | None] = {}  # dry run: each unfinished run's estimate_seconds
        self.listed: list[tuple] = []  # dry run: the unfinished runs as listed, a table's a slice (repeats too)
        self.compiled: set[str] = set()  # dry run: the observations of the PPO programs estimated as compiled
        self.header = (f"scale `{args.scale}`, data set `{self.dataset.root}`, seed {args.seed}"
                       + (f", {args.expert_updates} PPO updates per expert" if args.expert_updates else "")
                       + (", the students' teacher Ours-SE" if args.teachers == "single" else ""))

    def ensure_after(self, ready: bool, runs: list[Run]) -> bool:
        """Ensures runs that need others first: only once those are `ready` (a dry run lists them anyway)."""
        return self.ensure(runs) if ready or not self.execute else False

    def ensure(self, runs: list[Run]) -> bool:
        """Ensures every run (listing each once per harness, even after a missing one); True if all finished."""
        for r in runs:
            self.continue_kept(r)
        stacked: dict[str, int] = {}  # out dir -> experts in its stacked program (a dry run's estimates)
        if self.args.stack_experts:
            fresh = [r for r in runs if not self.seen.get((str(r.out_dir), r.eval_file))]
            for group in stackable_groups(fresh, self.plan.data_name):
                if self.execute:
                    self.ensure_stacked(group)
                stacked.update({str(r.out_dir): len(group) for r in group})
        for r in runs:
            key = (str(r.out_dir), r.eval_file)
            if not self.seen.get(key):
                finished = is_finished(r)
                runs_now = self.execute and not finished
                note = (self.estimate(r, stacked.get(str(r.out_dir), 1)) if self.args.dry_run and not finished
                        else "")  # for its "missing" line
                start = time.monotonic()
                self.seen[key] = ensure(r, self.execute, lambda line, note=note: print(line + note))
                if runs_now:
                    self.ran.append({"run": str(r.out_dir), "eval_file": r.eval_file, "kind": r.kind,
                                     "seconds": round(time.monotonic() - start, 1)})
        return all(self.seen[(str(r.out_dir), r.eval_file)] for r in runs)

    def continue_kept(self, run: Run) -> None:
        """Args.records: a PPO run whose directory holds nothing yet starts from the kept run that matches it
        (matching_record): copied there. A dry run only names it, and counts it as finished where the kept run
        has reached the plan (its eval file as is_finished wants it)."""
        key = str(run.out_dir)
        if run.kind != "ppo" or not self.kept or key in self.continued or not has_nothing(run.out_dir):
            return
        kept = matching_record(run, self.kept, self.digest)
        if kept is None:
            return
        self.continued[key] = kept
        update = record_update(kept)
        as_kept = dataclasses.replace(run, args=dataclasses.replace(run.args, data=self.kept[kept]["args"]["data"]),
                                      out_dir=kept)
        if not self.execute and is_finished(as_kept):
            self.seen[(key, run.eval_file)] = True
            print(f"  reused    {run.label} (kept: {kept}, update {update})", flush=True)
            return
        print(f"  continues {kept} (update {update}) in {run.out_dir}", flush=True)
        if self.execute:
            copy_record(kept, run)

    def estimate(self, run: Run, stacked: int = 1) -> str:
        """Lists an unfinished run for the dry run's planned minutes; its estimate, for its line (stacked: the
        experts of its program with --stack-experts)."""
        key = (str(run.out_dir), run.eval_file)
        if key not in self.estimates:
            first = run.kind == "ppo" and run.args.obs not in self.compiled  # a program per PPO observation
            kept = self.continued.get(str(run.out_dir)) if run.eval_file == "eval.json" else None
            self.estimates[key] = estimate_seconds(run, first, record_update(kept) if kept else 0, stacked)
            if run.kind == "ppo":
                self.compiled.add(run.args.obs)
        self.listed.append(key)
        return about(run, self.estimates[key])

    def ensure_stacked(self, group: list[Run]) -> None:
        """Trains a stackable_groups group in one program (ppo_expert.py --cluster each:IDS); the loop in ensure
        then finds its runs finished."""
        ids = ",".join(r.args.cluster for r in group)
        print(f"  running   {len(group)} experts in one program (clusters {ids})", flush=True)
        start = time.monotonic()
        for r in group:  # stale reports first, as ensure does
            (r.out_dir / r.eval_file).unlink(missing_ok=True)
        MAINS["ppo"](dataclasses.replace(group[0].args, cluster=f"each:{ids}", out_dir=str(group[0].out_dir.parent)))
        self.ran.append({"run": [str(r.out_dir) for r in group], "eval_file": "eval.json", "kind": "ppo-stacked",
                         "seconds": round(time.monotonic() - start, 1)})

    def labels(self) -> np.ndarray:
        labels = common.read_clusters(self.dataset)
        if labels is None:
            options = {"data": str(self.dataset.root), **self.scale.clusters}
            if not self.execute:
                flags = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in options.items() if k != "progress")
                raise UsageError(f"{self.dataset.root} has no {common.CLUSTERS_FILE} and --dry-run / --report-only run "
                                 f"nothing; cluster its goals with python cluster_ae.py {flags}")
            print(f"{self.dataset.root} has no {common.CLUSTERS_FILE}: clustering its goals (cluster_ae.py)",
                  flush=True)
            AE.main(AE.Args(**options))
            labels = common.read_clusters(self.dataset)
        return labels

    def experts(self) -> dict[str, list[Run]]:
        """Table I's expert runs by row (the sub rows need Ours-SE's evaluation for their clusters)."""
        labels = self.labels()
        se = self.plan.ppo_variant("se")
        rows = {"PPO-Sum": self.plan.ppo_variant("sum"), "Ours-SE": se, "Ours (MoE, all)": self.moe_runs()}
        if self.ensure(se):
            sub, _ = PV.read_sub_clusters(se[0].out_dir, labels)
            rows["Ours-SE (sub)"] = self.plan.ppo_variant("se-sub", sub)
            rows["Ours (sub)"] = self.plan.ppo_variant("moe-sub", sub)
            if self.ensure(rows["Ours-SE (sub)"]) or not self.execute:  # MoEF (sub) starts from SE (sub)
                rows["Ours-MoEF (sub)"] = self.plan.ppo_variant("moef-sub", sub)
        elif self.args.dry_run:
            print("  (the sub rows wait on Ours-SE's evaluation for their clusters: not listed or counted yet)")
        return rows

    def table1(self) -> str:
        rows = self.experts()
        for name in ("PPO-Sum", "Ours (MoE, all)", "Ours (sub)", "Ours-MoEF (sub)"):
            self.ensure(rows.get(name, []))
        body = [[name, fmt(success(rows[name])) if name in rows else "-", fmt(PAPER_T1[name]),
                 sources(rows[name]) if name in rows else "(needs Ours-SE's evaluation)"] for name in PAPER_T1]
        return markdown(f"Table I: teachers, success on the training goals (%) ({self.header})",
                        ["Method", "Ours", "Paper", "Runs"], body,
                        ["Sub clusters: baselines/ppo_variants.py's rule (10/30/50/70/90th percentile of Ours-SE's "
                         "per-cluster success). A mixture's success is over all its goals, each goal run by the "
                         "expert of its cluster."])

    def table2(self) -> str:
        body = []
        num_train = len(np.unique(self.dataset.goals["object_id"][self.split == "train"]))
        for n in self.scale.os_objects:
            if n >= num_train:
                body.append([f"{n} objects", "-", fmt(PAPER_T2.get(n)), f"(the data set has {num_train} training "
                                                                         "objects: see all objects)"])
                continue
            runs = self.plan.ppo_variant("os", objects=n)
            self.ensure(runs)
            body.append([f"{n} object{'s' if n != 1 else ''}" if n else "all objects", fmt(success(runs)),
                         fmt(PAPER_T2.get(n)), sources(runs)])
        return markdown(f"Table II: PPO-OS (one stage, student observations), success on the training goals (%) "
                        f"({self.header})", ["Objects", "Ours", "Paper", "Runs"], body,
                        ["Paper: 1, 9, 100 and all 1026 training objects; ours: the scale's os_objects."])

    def moe_runs(self) -> list[Run]:
        labels = self.labels()
        return self.plan.ppo_variant("moe", np.unique(labels[self.split == "train"]).tolist(), cluster="each")

    def moe_experts(self) -> bool:
        """Ensures the cluster experts (the paper's teachers of the students)."""
        return self.ensure(self.moe_runs())

    def teacher_experts(self) -> bool:
        """Ensures the students' teachers (Args.teachers): the cluster experts, or Ours-SE."""
        return self.moe_experts() if self.args.teachers == "moe" else self.ensure(self.plan.ppo_variant("se"))

    def student_rows(self) -> dict[str, list[Run]]:
        rows = {"DAgger-SE": [self.plan.dagger("single")], "DAgger-MoE": [self.plan.dagger("moe")]}
        for n, paper_n in zip(self.scale.demo_counts, (5, 10, 20), strict=True):
            rows[f"BC {paper_n}"] = [self.plan.bc(n)]
        for n, paper_n in zip(self.scale.demo_counts, (5, 10, 20), strict=True):
            rows[f"Ours {paper_n}"] = [self.plan.student(n)]
        return rows

    def table3(self) -> str:
        moe, se = self.moe_experts(), self.ensure(self.plan.ppo_variant("se"))  # a dry run lists both
        experts_ready = (moe and se) if self.args.teachers == "moe" else se
        rows = self.student_rows()
        demos = self.plan.demos(per_goal=max(self.scale.demo_counts))
        if self.ensure_after(experts_ready, [demos]) or not self.execute:  # a dry run lists the students too
            for runs in rows.values():
                self.ensure(runs)
        body = [[name, fmt(success(rows[name], "train")), fmt(PAPER_T3[name][0]), fmt(success(rows[name], "test")),
                 fmt(PAPER_T3[name][1]), sources(rows[name])] for name in PAPER_T3]
        ours = rows["Ours 20"]
        head = headline(ours)
        notes = [f"Headline (Ours, {self.scale.demo_counts[-1]} demos, training and test goals weighted by goal "
                 f"count): {fmt(head)} % (paper: {PAPER_HEADLINE})."]
        if self.scale.demo_counts != (5, 10, 20):
            notes.append(f"Demos per goal at this scale: {', '.join(map(str, self.scale.demo_counts))} in the rows "
                         "named 5, 10, 20.")
        return markdown(f"Table III: students, success (%) on training / test goals ({self.header})",
                        ["Method", "Train", "Paper train", "Test", "Paper test", "Runs"], body, notes)

    def student_results(self) -> list[dict]:
        """Table III's students as rows, one per finished run and split: the teacher (the demonstrations' directory;
        DAgger's experts), its success on the same goals and resets (the student's eval.json "teacher", written with
        --eval-teacher; None without it, and for DAgger, whose experts label rather than act), the student's
        success, its episodes, sampler, device and the date of its eval file."""
        rows = []
        for runs in self.student_rows().values():
            run, a = runs[0], runs[0].args
            if read_report(run) is None:
                continue
            if run.kind == "dagger":
                who = {"student": "dagger", "teacher": f"{a.experts} experts", "demos_per_goal": None}
            else:
                who = {"student": "bc" if run.kind == "bc" else "diffusion", "teacher": pathlib.Path(a.demos_dir).name,
                       "demos_per_goal": a.demos}
            rows += students.result_rows(run.out_dir, run.eval_file, **who)
        return rows

    def table4(self) -> str:
        n = self.scale.table4_demos
        rows = {g: [self.plan.student(n, g, points=True)] for g in PAPER_T4}
        demos = self.plan.demos(point_cloud=True, per_goal=n)
        if self.ensure_after(self.teacher_experts(), [demos]) or not self.execute:
            for runs in rows.values():
                self.ensure(runs)
        names = {"pose+pointcloud": "pose + point cloud", "pose+bbox": "pose + bounding box", "pose": "pose"}
        body = [[names[g], fmt(success(rows[g], "train")), fmt(PAPER_T4[g][0]), fmt(success(rows[g], "test")),
                 fmt(PAPER_T4[g][1]), sources(rows[g])] for g in PAPER_T4]
        return markdown(f"Table IV: geometry in the student's observation, {n} demos per goal, success (%) on "
                        f"training / test goals ({self.header})",
                        ["Observation", "Train", "Paper train", "Test", "Paper test", "Runs"], body)

    def table5(self) -> str:
        n = self.scale.demo_counts[-1]
        split = "test" if self.has_test else "train"
        base = self.scale.student.get("success_scale", 1.0)
        cells = {}
        trained = self.ensure_after(self.teacher_experts(), [self.plan.student(n)])
        for pos, rot in NOISE_LEVELS:
            for k in THRESHOLD_SCALES:
                run = self.plan.student(n, eval_file=f"eval_noise{pos:g}cm{rot:g}deg_x{k:g}.json",
                                        obs_noise_pos_cm=pos, obs_noise_rot_deg=rot, success_scale=base * k,
                                        eval_splits=(split,))
                self.ensure_after(trained, [run])
                cells[pos, rot, k] = run
        body = [[f"{pos:g} cm + {rot:g} deg" if pos or rot else "no noise"]
                + [f"{fmt(success([cells[pos, rot, k]], split))} ({fmt(PAPER_T5[pos, rot][i])})"
                   for i, k in enumerate(THRESHOLD_SCALES)] + [sources([cells[pos, rot, 1.0]])]
                for pos, rot in NOISE_LEVELS]
        notes = ["Cells: ours (paper). Thresholds x1 = 1 cm, 0.1 rad, 0.2 rad (Sec. V-B); x2 and x3 are our reading "
                 "of the columns whose headers the source lost. Each column's report is the run's "
                 "eval_noise{cm}cm{deg}deg_x{k}.json."]
        if not self.has_test:
            notes.append("This data set has no test goals: the cells are on the training goals.")
        return markdown(f"Table V: Ours ({n} demos) on the {split} goals under object-pose noise, success (%) at "
                        f"three success thresholds ({self.header})",
                        ["Noise (std)", "x1", "x2", "x3", "Runs"], body, notes)

    def fig5(self, out_dir: pathlib.Path) -> str:
        """Fig. 5 and the learning curves; returns a markdown paragraph pointing at them."""
        ours = self.plan.student(self.scale.demo_counts[-1])
        curves = {"PPO-Sum": self.plan.ppo_variant("sum"), "Ours-SE": self.plan.ppo_variant("se")}
        curves.update({f"Ours c{r.args.cluster}": [r] for r in self.moe_runs()[:4]})
        if self.execute and self.teacher_experts():
            self.ensure([ours])
        written = []
        per_cat = category_success([ours])
        if per_cat:
            plot_categories(per_cat, out_dir / "fig5_categories.png",
                            f"Ours ({self.scale.demo_counts[-1]} demos) per category, scale {self.args.scale}")
            written.append("fig5_categories.png")
        if plot_curves({k: v[0].out_dir for k, v in curves.items()}, "global_step", "success_rate",
                       out_dir / "curves_experts.png", "env steps", "training success rate"):
            written.append("curves_experts.png")
        students = {k: v[0].out_dir for k, v in self.student_rows().items() if k.startswith(("Ours", "BC"))}
        if plot_curves(students, "step", "loss", out_dir / "curves_students.png", "training step", "loss", log=True):
            written.append("curves_students.png")
        return (f"Figures ({self.header}): " + ", ".join(written) + f"; per-category success from `{ours.out_dir}`."
                if written else "Figures: no finished runs to draw yet.")


def record_timings(path: pathlib.Path, table: str, seconds: float, ran: list[dict]) -> None:
    """Appends a table's wall time and the wall time of each run it trained (none: every run was reused) to
    `path`, one JSON object per line, with the date and the accelerator, so that a scale's cost per table is
    measured where it ran."""
    import jax  # noqa: PLC0415 (ppo_expert has imported it already)

    stamp = {"date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "device": jax.devices()[0].device_kind}
    rows = [{"table": table, **r, **stamp} for r in ran]
    rows.append({"table": table, "seconds": round(seconds, 1), "ran": len(ran), **stamp})
    with path.open("a") as f:  # one write per table: a kill leaves whole lines
        f.write("".join(json.dumps(r) + "\n" for r in rows))
    print(f"Table {table}: {seconds:.0f} s, {len(ran)} run(s) trained or evaluated here"
          + (f" ({sum(r['seconds'] for r in ran):.0f} s)" if ran else ", every run reused"))


def headline(runs: list[Run]) -> float | None:
    """Training and test success weighted by goal count (the paper's 72.6 %)."""
    report = read_report(runs[0])
    if report is None:
        return None
    parts = [report[s] for s in ("train", "test") if report.get(s)]
    return 100.0 * sum(p["success"] * p["num_goals"] for p in parts) / sum(p["num_goals"] for p in parts)


def category_success(runs: list[Run]) -> dict[str, float]:
    """Per-category success in % over the training and test goals of the runs' reports (goal-weighted)."""
    by_cat: dict[str, list[float]] = {}
    for run in runs:
        report = read_report(run) or {}
        for split in ("train", "test"):
            for g in (report.get(split) or {}).get("per_goal", []):
                by_cat.setdefault(g["category"], []).append(g["success"])
    return {c: 100.0 * float(np.mean(v)) for c, v in sorted(by_cat.items())}


def _pyplot():
    import matplotlib  # noqa: PLC0415 (only the figures need it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def plot_categories(per_cat: dict[str, float], path: pathlib.Path, title: str) -> None:
    """Fig. 5: success per object category, ascending (the hardest left)."""
    plt = _pyplot()
    names = sorted(per_cat, key=lambda c: (per_cat[c], c))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.35 * len(names)), 3.5))
    ax.bar(range(len(names)), [per_cat[c] for c in names], color="tab:blue")
    ax.set_xticks(range(len(names)), names, rotation=70, ha="right", fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def plot_curves(runs: dict[str, pathlib.Path], x: str, y: str, path: pathlib.Path, xlabel: str, ylabel: str,
                log: bool = False) -> bool:
    """One line per run from its metrics.jsonl; False (nothing written) when no run has any."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    drawn = 0
    for name, run_dir in runs.items():
        path_m = run_dir / "metrics.jsonl"
        if not path_m.exists():
            continue
        rows = read_metrics(path_m)
        pts = [(r[x], r[y]) for r in rows if r.get(x) is not None and r.get(y) is not None]
        if pts:
            ax.plot(*zip(*pts, strict=True), label=name)
            drawn += 1
    if drawn:
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if log:
            ax.set_yscale("log")
        elif y == "success_rate":
            ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=7)
        fig.tight_layout()
        save_figure(fig, path)
    plt.close(fig)
    return bool(drawn)


def read_metrics(path: pathlib.Path) -> list[dict]:
    """The rows of a run's metrics.jsonl, or of a gzipped metrics.jsonl.gz."""
    text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    return [json.loads(ln) for ln in text.splitlines() if ln.strip()]


def save_figure(fig, path: pathlib.Path) -> None:
    """Atomically: a killed run leaves the old PNG or the new one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=130, format="png")
    tmp.replace(path)


# ----------------------------------------------------------------------------------------------------------
# MAIN


TABLES = ("1", "2", "3", "4", "5", "fig5")


def main(args: Args) -> dict[str, str]:
    """Reproduces the chosen tables; returns {name: markdown} (also written to --out-dir unless --dry-run)."""
    if args.dry_run and args.report_only:
        raise UsageError("--dry-run and --report-only both run nothing; pass one")
    harness = Harness(args)
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else pathlib.Path("runs") / "tables" / args.scale
    written = {}
    for name in TABLES if args.table == "all" else (args.table,):
        print(f"Table {name}:" if name != "fig5" else "Fig. 5 and learning curves:")
        start, ran_before, listed_before = time.monotonic(), len(harness.ran), len(harness.listed)
        if name == "fig5" and args.dry_run:
            harness.ensure([harness.plan.student(harness.scale.demo_counts[-1])])
        else:
            text = harness.fig5(out_dir) if name == "fig5" else getattr(harness, f"table{name}")()
        if args.dry_run:
            print(f"  {planned([harness.estimates[k] for k in dict.fromkeys(harness.listed[listed_before:])])}")
            continue
        written[name] = text
        out_dir.mkdir(parents=True, exist_ok=True)
        if name != "fig5":
            dataset.write_text(out_dir / f"table{name}.md", text)
        if name == "3":
            path = pathlib.Path(args.students_json) if args.students_json else out_dir / "students.json"
            dataset.write_json(path, {"rows": harness.student_results()})
        if not args.report_only:
            record_timings(out_dir / "timings.jsonl", name, time.monotonic() - start, harness.ran[ran_before:])
    if args.dry_run:
        print(f"planned: {planned(list(harness.estimates.values()))} on one H100 (Warp)"
              + ("" if args.impl == "warp" else f"; with --impl {args.impl} PPO trains 4.2-5.7x slower there "
                 "(results/RESULTS.md section 5)"))
    if written and not args.dry_run:
        summary = "\n".join(written[k] for k in TABLES if k in written)
        dataset.write_text(out_dir / ("summary.md" if args.table == "all" else f"summary_{args.table}.md"), summary)
        print(summary)
        print(f"wrote {out_dir}")
    return written


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"baselines/tables.py: {e}") from None
