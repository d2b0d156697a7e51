"""What every script of this project shares to run, and nothing of any one algorithm: the one-sentence error,
flag checks, the data set a --data names, its goal clusters and the goals a --cluster selects, orbax checkpoints
(latest, save, restore with a fallback to an older readable one), the evaluation report of eval.json, programs
shared within a process, and JAX's persistent compilation cache. The algorithm files (ppo_expert.py,
cluster_ae.py, diffusion_student.py, baselines/) import this module, env.py, mutual_reward.py, assets/,
experts.py (a trained expert: its networks, run directory and records), demos.py (the demonstration format),
students.py and cluster_reports.py (what the students share, the clusters' reports), never each other, so that
each reads as one algorithm.
"""
from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp
from jax.sharding import Mesh

from assets import backend, build, dataset

try:  # jax.shard_map (jax 0.6.2, the CPU pin, and later)
    from jax import shard_map as _shard_map

    _UNCHECKED = {"check_vma": False}
except ImportError:  # older jax
    from jax.experimental.shard_map import shard_map as _shard_map

    _UNCHECKED = {"check_rep": False}

# ----------------------------------------------------------------------------------------------------------
# ERRORS AND FLAGS


class UsageError(ValueError):
    """A flag or input file the user can fix; main reports it as one sentence."""


def check_numbers(args, counts=(), nonnegative=(), positive=(), finite=(), fractions=()) -> None:
    """Refuses, in one sentence, a numeric flag outside its range: `counts` >= 1 (integers), `nonnegative` >= 0,
    `positive` finite and > 0, `finite` finite and >= 0, `fractions` in [0, 1]. Fields holding tuples are checked
    element by element."""
    rules = [(counts, lambda v: v >= 1, "at least 1"), (nonnegative, lambda v: v >= 0, "0 or more"),
             (positive, lambda v: math.isfinite(v) and v > 0, "a finite number above 0"),
             (finite, lambda v: math.isfinite(v) and v >= 0, "a finite number, 0 or more"),
             (fractions, lambda v: 0.0 <= v <= 1.0, "a number in [0, 1]")]
    for fields, ok, what in rules:
        for name in fields:
            value = getattr(args, name)
            values = value if isinstance(value, (tuple, list)) else (value,)
            if not all(ok(v) for v in values):
                shown = " ".join(map(str, values))
                raise UsageError(f"--{name.replace('_', '-')} {shown}: pass {what}")


def as_flag(name: str, value) -> str:
    """An argument as the command line gives it: --reward 'sum', --no-normalize-value."""
    flag = name.replace("_", "-")
    return (f"--{flag}" if value else f"--no-{flag}") if isinstance(value, bool) else f"--{flag} {value!r}"


def check_impl(impl: str) -> None:
    """--impl warp without warp-lang, as one sentence (assets.backend.check_impl's; every script's)."""
    try:
        backend.check_impl(impl)
    except ValueError as e:
        raise UsageError(str(e)) from None


def check_nominal_prob(p: float) -> float:
    """--nominal-orientation-prob, refused outside [0, 1] (ppo_expert.py's and the students')."""
    if not 0.0 <= p <= 1.0:
        raise UsageError(f"--nominal-orientation-prob {p} is a probability; pass one in [0, 1]")
    return p


# ----------------------------------------------------------------------------------------------------------
# DATA SETS AND CLUSTERS

CLUSTERS_FILE = "clusters.npz"
load_data = build.load  # --data -> (data set, the name runs are filed under); a preset is built if missing


def read_clusters(data: dataset.Dataset) -> np.ndarray | None:
    """The per-goal cluster ids (G,) of the data set's clusters.npz (dataset.load_clusters), or None."""
    labels = dataset.load_clusters(data.root)
    if labels is not None and (labels.shape != (data.num_goals,) or labels.min() < 0):
        raise UsageError(f"{data.root / CLUSTERS_FILE} does not hold one cluster id >= 0 per goal "
                         f"({data.num_goals}); rerun python cluster_ae.py")
    return labels


def clusters_source(data: dataset.Dataset) -> str | None:
    """Who made the data set's clusters.npz (its "source": "cluster_ae", "authors", ...), or None without one (or
    with a file that cannot be read, which is replaced like any other)."""
    path = data.root / CLUSTERS_FILE
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            return str(f["source"]) if "source" in f.files else None
    except Exception:  # noqa: BLE001 (a corrupt file: numpy and zipfile raise many kinds)
        return None


@dataclasses.dataclass(frozen=True)
class GoalSelection:
    train: np.ndarray  # goal ids the expert trains on
    test: np.ndarray  # the same clusters' test goals (whatever --objects), for evaluation
    objects: np.ndarray  # ids of the objects trained on


def select_goals(data: dataset.Dataset, cluster: str, num_objects: int = 0, objects_seed: int = 0,
                 goals: str = "") -> GoalSelection:
    """The training and test goals of --cluster, restricted to --objects random training objects; or the
    goals listed in --goals."""
    split = data.goal_split()
    if goals:
        if cluster != "all" or num_objects:
            raise UsageError("--goals names the goals itself: leave out --cluster and --objects")
        try:
            ids = np.unique([int(g) for g in goals.split(",")])
        except ValueError:
            raise UsageError(f"--goals {goals!r} is not a comma-separated list of goal ids") from None
        if ids.min() < 0 or ids.max() >= data.num_goals:
            raise UsageError(f"--goals {goals}: the data set has goals 0 to {data.num_goals - 1}")
        return GoalSelection(train=ids, test=np.zeros(0, np.int64), objects=np.unique(data.goals["object_id"][ids]))
    if cluster == "all":
        in_clusters = np.ones(data.num_goals, bool)
    else:
        try:
            ids = [int(c) for c in cluster.split(",")]
        except ValueError:
            raise UsageError(f"--cluster {cluster!r} is not a cluster id, a comma-separated list of ids "
                             "or 'all'") from None
        labels = read_clusters(data)
        if labels is None:
            raise UsageError(f"{data.root} has no {CLUSTERS_FILE}: run `python cluster_ae.py` first "
                             "(or use --cluster all)")
        num_clusters = int(labels.max()) + 1
        for c in ids:
            if not 0 <= c < num_clusters:
                raise UsageError(f"cluster {c} does not exist: {data.root / CLUSTERS_FILE} has clusters "
                                 f"0 to {num_clusters - 1}")
            if not np.any((labels == c) & (split == "train")):
                raise UsageError(f"cluster {c} has no training goals ({np.sum(labels == c)} test goals); "
                                 "choose another cluster")
        in_clusters = np.isin(labels, ids)
    train = in_clusters & (split == "train")
    if not train.any():
        raise UsageError(f"{data.root} has no training goals; rebuild the data set")
    candidates = np.unique(data.goals["object_id"][train])
    if num_objects:
        if not 0 < num_objects <= len(candidates):
            raise UsageError(f"--objects {num_objects}: the cluster(s) have {len(candidates)} training objects; "
                             f"choose 1 to {len(candidates)} (or 0 for all)")
        candidates = np.sort(np.random.default_rng(objects_seed).choice(candidates, num_objects, replace=False))
        train &= np.isin(data.goals["object_id"], candidates)
    return GoalSelection(train=np.flatnonzero(train), test=np.flatnonzero(in_clusters & (split == "test")),
                         objects=candidates)


# ----------------------------------------------------------------------------------------------------------
# CHECKPOINTS (orbax: the state and a JSON part per step)


def latest_checkpoint(path: pathlib.Path) -> tuple[int, dict] | None:
    """The last step of an orbax checkpoint directory and its JSON part, or None if it holds none."""
    if not path.is_dir():
        return None
    with ocp.CheckpointManager(path.resolve()) as mgr:
        step = mgr.latest_step()
        if step is None:
            return None
        return step, dict(mgr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta)


def save_checkpoint(mgr: ocp.CheckpointManager, train, meta: dict) -> None:
    """A train state (any pytree), and a JSON part with the counts and what a restore checks, as step meta["update"]."""
    items = ocp.args.Composite(state=ocp.args.StandardSave(train), meta=ocp.args.JsonSave(meta))
    mgr.save(meta["update"], args=items)


def restore_checkpoint(path: pathlib.Path, step: int, like, with_meta: bool = False):
    """The train state of checkpoint `step`, with `like`'s structure, shapes and shardings (with `with_meta`,
    also the JSON part of the checkpoint it came from). A checkpoint that cannot be read (a truncated or
    missing file) is reported in one line and the newest older one is used instead; none readable is a
    UsageError."""
    target = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), like)
    with ocp.CheckpointManager(path.resolve()) as mgr:
        for s in sorted((s for s in mgr.all_steps() if s <= step), reverse=True):
            try:
                got = mgr.restore(s, args=ocp.args.Composite(state=ocp.args.StandardRestore(target),
                                                             meta=ocp.args.JsonRestore()))
            except Exception as e:  # noqa: BLE001 (orbax and tensorstore raise many kinds)
                print(f"checkpoint {s} in {path} cannot be read ({type(e).__name__}); trying the one before it",
                      flush=True)
                continue
            return (got.state, dict(got.meta)) if with_meta else got.state
    raise UsageError(f"no checkpoint in {path} can be read; delete that directory to start the run afresh")


# ----------------------------------------------------------------------------------------------------------
# EVALUATION REPORTS (eval.json)


def eval_report(data: dataset.Dataset, goal_ids, success, distance=None) -> dict:
    """Overall, per-category (goal-weighted) and per-goal success for eval.json; with `distance` (goals,
    episodes, 3) also the median position (m), orientation (rad) and finger-joint (rad) distance at the end of
    the episodes, overall and per goal, over the episodes whose end distances are finite (their number is
    "final_distance_episodes"): an episode whose physics went non-finite ends unsuccessful and with NaN
    distances, and is left out of the median, not allowed to turn it into NaN."""
    goal_ids = np.asarray(goal_ids)
    objs = data.goals["object_id"][goal_ids]
    categories = np.array([data.objects[o].category for o in objs])

    def final_distances(d):  # the medians over the episodes with finite end distances, and their number
        d = d.reshape(-1, 3)
        d = d[np.all(np.isfinite(d), axis=1)]
        values = np.median(d, axis=0).round(4) if len(d) else np.full(3, np.nan)
        return {"final_distance_median": dict(zip(("pos", "ori", "joint"), values.tolist(), strict=True)),
                "final_distance_episodes": len(d)}

    per_goal = [{"goal": int(g), "object": data.objects[o].name, "category": str(c),
                 "intent": dataset.INTENTS[int(data.goals["intent"][g])], "success": float(s)}
                for g, o, c, s in zip(goal_ids, objs, categories, success, strict=True)]
    report = {"success": float(np.mean(success)), "num_goals": len(goal_ids),
              "per_category": {str(c): float(np.mean(success[categories == c])) for c in np.unique(categories)},
              "per_goal": per_goal}
    if distance is not None:
        report.update(final_distances(distance))
        for row, d in zip(per_goal, distance, strict=True):
            row.update(final_distances(d))
    return report


# ----------------------------------------------------------------------------------------------------------
# PROGRAMS SHARED WITHIN A PROCESS, AND ON DISK
#
# Tracing the scene's programs takes 10-20 s on a CPU for every run, even when the persistent compilation cache
# then holds the executable. Runs in one process (the tables harness, the tests) share them by key (shared).

_PROGRAMS: dict[tuple, Any] = {}


def shared(key: tuple, build: Callable[[], Any]) -> tuple[Any, bool]:
    """(build(), False) the first time `key` is asked for in this process, (that same result, True) after."""
    if key in _PROGRAMS:
        return _PROGRAMS[key], True
    _PROGRAMS[key] = build()
    return _PROGRAMS[key], False


# XLA's while-loop simplifier takes a third to a half of an MJX program's compile time on a CPU (2 cores: this
# scene's batched step 57 -> 37 s, a tiny PPO update chunk 126 -> 63 s, the tiny expert run 218 -> 137 s) and
# changes neither the run time nor the results beyond float rounding. Its effect on GPU programs is unmeasured, so
# it is skipped only where jax has no accelerator plugin to use.
CPU_XLA_FLAGS = "--xla_disable_hlo_passes=simplify-while-loops"


def _cpu_only() -> bool:
    """Whether jax can run on the CPU alone: JAX_PLATFORMS says so, or no accelerator plugin is installed."""
    platforms = jax.config.jax_platforms or os.environ.get("JAX_PLATFORMS", "")
    if platforms:
        return platforms == "cpu"
    import importlib.metadata
    import pkgutil
    try:
        import jax_plugins
        if any(True for _ in pkgutil.iter_modules(jax_plugins.__path__)):
            return False
    except ImportError:
        pass
    return not importlib.metadata.entry_points(group="jax_plugins")


def enable_compilation_cache(path: str | None = None) -> str:
    """Keep compiled programs on disk (JAX's persistent compilation cache), so a rerun, a resumed run or another
    cluster's expert skips compiling: in `path`, else $JAX_COMPILATION_CACHE_DIR, else ~/.cache/dexfunpregrasp/jax.
    Where jax runs on the CPU alone, also adds CPU_XLA_FLAGS to $XLA_FLAGS (read when jax starts its backend, so
    call this before the first computation). The scripts call it when run from the command line; returns the
    directory."""
    path = path or os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.path.expanduser("~/.cache/dexfunpregrasp/jax")
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    flags = os.environ.get("XLA_FLAGS", "")
    if CPU_XLA_FLAGS not in flags and _cpu_only():
        os.environ["XLA_FLAGS"] = f"{flags} {CPU_XLA_FLAGS}".strip()
    return path


# ----------------------------------------------------------------------------------------------------------
# DATA PARALLEL: the envs are split over a 1-D mesh of every device

AXIS = "data"  # the mesh axis the envs are split along


def shard_map(f, mesh: Mesh, in_specs, out_specs):
    """jax's shard_map without its replication check. The train state stays identical on every device
    because the update averages every gradient and statistic with pmean; the check would in addition have
    every zero-initialised scan carry (episode counters, GAE's start) marked device-varying by hand."""
    return _shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=out_specs, **_UNCHECKED)


def data_mesh(devices=None) -> Mesh:
    """A 1-D mesh over all devices (of all hosts, after jax.distributed.initialize())."""
    return Mesh(np.array(jax.devices() if devices is None else devices), (AXIS,))
