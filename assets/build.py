"""Builds a data set: the procedural objects (assets/object_set.py) and validated grasp goals on them
(assets/grasps.py), written in the layout of assets/dataset.py.

    python -m assets --preset tiny|default|paper --out DIR

Presets are the scales every later stage and the tables harness use: `tiny` (a handful of objects, for
tests), `default` (the built-in data set the main job uses), `paper` (about the paper's 1469 objects and
10k goals, the paper's Sec. V-A). The same preset and seed give the same data set: each
object's objects and grasps come from generators seeded with (seed, object index), whatever the number of
worker processes.

Objects are processed in parallel; each finished object's goals go to DIR/.partial/ (atomically), so a
killed build resumes where it stopped. DIR/.partial/build.json names the preset, seed, code (source_digest)
and MuJoCo version that made them; a build that differs in any of them starts afresh rather than mix goals.
Objects on which no valid goal was found are left out, and the train/test split is drawn over the objects that
remain (dataset.split_objects).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
import pathlib
import shutil
import sys
import time

import mujoco
import numpy as np
from tqdm import tqdm

from assets import dataset, grasps, object_set
from assets import objects as objects_lib

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA_ROOT = pathlib.Path(os.environ.get("DEXFUN_DATA", REPO_ROOT / "data"))
SOURCES = ("build.py", "dataset.py", "grasps.py", "object_set.py", "objects.py", "scene.py")  # under assets/


def source_digest() -> str:
    """16 hex digits of SHA-256 over the code a data set's objects and goals come from (SOURCES)."""
    here = pathlib.Path(__file__).resolve().parent
    return dataset.files_digest(here / f for f in SOURCES)


@dataclasses.dataclass(frozen=True)
class Preset:
    per_category: int
    """Object instances per category."""
    goals_per_intent: int
    """Goals sought per (object, intent)."""
    max_attempts: int
    """Grasp candidates tried per (object, intent) before giving up."""
    categories: tuple[str, ...] | None = None
    """Categories (None: all of object_set.CATEGORIES)."""


PRESETS = {
    "tiny": Preset(per_category=1, goals_per_intent=1, max_attempts=60,
                   categories=("knife", "marker", "screwdriver", "flashlight")),
    "default": Preset(per_category=6, goals_per_intent=2, max_attempts=200),
    "paper": Preset(per_category=40, goals_per_intent=3, max_attempts=300),
}


def default_root(preset: str) -> pathlib.Path:
    """Where a preset's data set lives unless the user names a directory ($DEXFUN_DATA/<preset>)."""
    return DATA_ROOT / preset


def _object_goals(index: int, obj, category: str, seed: int, preset: Preset, partial_dir: pathlib.Path):
    """Goals on one object, for each intent its category supports; cached in partial_dir."""
    path = partial_dir / f"{index:05d}_{obj.name}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    rng = np.random.default_rng([seed, 1, index])
    # synthesise on the object as the data set will store it (float32 arrays), so a re-check sees the same model
    obj = objects_lib.from_parts(obj.name, obj.category, obj.parts, points=obj.points,
                                 **{k: np.float32(getattr(obj, k)) for k in ("mass", "inertia", "iquat", "bbox")})
    synth = grasps.GraspSynthesizer(obj)
    rows, attempts = [], 0
    for intent, labels in object_set.CATEGORIES[category].intents.items():
        labels = [lab for lab in labels if any(p.label == lab for p in obj.parts)]
        found, tried = 0, 0
        while found < preset.goals_per_intent and tried < preset.max_attempts and labels:
            tried += 1
            goal = synth.attempt(rng, labels[int(rng.integers(len(labels)))])
            if goal is not None:
                found += 1
                rows.append((intent, goal))
        attempts += tried
    out = {"attempts": np.int64(attempts)}
    out |= {
        "intent": np.array([dataset.INTENTS.index(i) for i, _ in rows], np.int32),
        "part": np.array([g.part for _, g in rows], dtype=np.str_).reshape(-1),
        "obj_pos": np.array([g.obj_pos for _, g in rows], np.float32).reshape(-1, 3),
        "obj_quat": np.array([g.obj_quat for _, g in rows], np.float32).reshape(-1, 4),
        "finger_joints": np.array([g.finger_joints for _, g in rows], np.float32).reshape(-1, 18),
        "hand_joints": np.array([g.hand_joints for _, g in rows], np.float32).reshape(-1, 24),
        "hold_ctrl": np.array([g.hold_ctrl for _, g in rows], np.float32).reshape(-1, 20),
        "hand_points": np.array([g.hand_points for _, g in rows], np.float32).reshape(-1, dataset.NUM_HAND_POINTS, 3),
    }
    dataset.write_npz(path, out)
    return out


def build(preset: str = "default", out: str | os.PathLike | None = None, seed: int = 0,
          workers: int | None = None, progress: bool = True, overwrite: bool = False) -> pathlib.Path:
    """Builds (or resumes building) a preset's data set in `out`; returns its directory. A directory that already
    holds this build (same preset, seed, code and MuJoCo) is kept as it is, its clusters too; one holding another
    data set with clusters is refused unless `overwrite`."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    cfg = PRESETS[preset]
    root = pathlib.Path(out) if out is not None else default_root(preset)
    stamp = {"preset": preset, "seed": seed, "sources": source_digest(), "mujoco": mujoco.__version__}
    if (root / "meta.json").exists():
        try:
            before = json.loads((root / "meta.json").read_text())
        except (OSError, json.JSONDecodeError):
            before = {}
        if before.get("build_stamp") == stamp:
            print(f"{root} already holds this build (preset {preset}, seed {seed}, this code); kept as it is")
            return root
        if (root / "clusters.npz").exists() and not overwrite:
            raise dataset.DatasetError(
                f"{root} holds a data set (preset {before.get('preset')!r}, seed {before.get('seed')!r}) with goal "
                "clusters; rebuilding replaces its goals and drops clusters.npz: pass --overwrite to rebuild it, "
                "or --out another directory")
    root.mkdir(parents=True, exist_ok=True)
    partial = root / ".partial"
    if any(partial.glob("*.npz")) and _read_stamp(partial) != stamp:
        print(f"{partial} holds goals of another build (preset, seed, code or MuJoCo version); starting afresh")
        shutil.rmtree(partial)
    partial.mkdir(exist_ok=True)
    dataset.write_json(partial / "build.json", stamp)
    t0 = time.time()
    made = object_set.generate(cfg.per_category, seed, categories=cfg.categories)
    objs = [o for o, _, _ in made]
    workers = workers or os.cpu_count() or 1
    results = [None] * len(objs)
    bar = tqdm(total=len(objs), desc=f"grasps ({preset})", unit="obj", disable=not progress)
    if workers == 1:
        for i, o in enumerate(objs):
            results[i] = _object_goals(i, o, o.category, seed, cfg, partial)
            bar.update()
    else:
        with concurrent.futures.ProcessPoolExecutor(workers, initializer=_end_with_parent) as pool:
            futures = {pool.submit(_object_goals, i, o, o.category, seed, cfg, partial): i for i, o in enumerate(objs)}
            for fut in concurrent.futures.as_completed(futures):
                results[futures[fut]] = fut.result()
                bar.update()
    bar.close()

    keep = [i for i, r in enumerate(results) if len(r["intent"])]
    kept_objs = [objs[i] for i in keep]
    instances = [made[i][1] for i in keep]
    splits = dataset.split_objects([o.category for o in kept_objs], seed)
    goals = {k: np.concatenate([results[i][k] for i in keep]) for k in dataset.GOAL_FIELDS if k != "object_id"}
    goals["object_id"] = np.concatenate([np.full(len(results[i]["intent"]), j, np.int32) for j, i in enumerate(keep)])
    attempts = {}
    for i, r in enumerate(results):
        c = objs[i].category
        a, g = attempts.get(c, (0, 0))
        attempts[c] = (a + int(r["attempts"]), g + len(r["intent"]))
    meta = {
        "preset": preset, "seed": seed, "generator_version": object_set.GENERATOR_VERSION,
        "categories": sorted({o.category for o in kept_objs}),
        "objects_without_goals": [objs[i].name for i in range(len(objs)) if i not in set(keep)],
        "goal_yield": {c: {"attempts": a, "goals": g} for c, (a, g) in sorted(attempts.items())},
        "num_train_goals": int(np.sum(splits[goals["object_id"]] == "train")),
        "num_test_goals": int(np.sum(splits[goals["object_id"]] == "test")),
        "build_seconds": round(time.time() - t0, 1), "build_stamp": stamp,
        "validity": {"min_fingertips": grasps.MIN_FINGERTIPS, "max_penetration_m": grasps.MAX_PENETRATION,
                     "max_drift_m": grasps.MAX_DRIFT_POS, "max_drift_rad": grasps.MAX_DRIFT_ROT,
                     "hold_seconds": grasps.HOLD_SECONDS, "gravity_directions": 6},
    }
    dataset.save(root, kept_objs, instances, splits, goals, meta)
    shutil.rmtree(partial, ignore_errors=True)
    return root


def _end_with_parent() -> None:
    """A build worker ends when the build process does, even one killed with SIGKILL (Linux: PR_SET_PDEATHSIG),
    instead of writing on into .partial/."""
    if sys.platform.startswith("linux"):
        import ctypes  # noqa: PLC0415
        import signal  # noqa: PLC0415

        ctypes.CDLL(None).prctl(1, int(signal.SIGTERM))  # 1: PR_SET_PDEATHSIG


def _read_stamp(partial: pathlib.Path) -> dict | None:
    try:
        return json.loads((partial / "build.json").read_text())
    except (OSError, ValueError):
        return None


def load(spec: str) -> tuple[dataset.Dataset, str]:
    """The data set a --data argument names, a preset (built if missing) or a directory; and the name runs on it
    are filed under (the preset's, or the directory's)."""
    if spec in PRESETS:
        return ensure(spec), spec
    path = pathlib.Path(spec)
    if not path.is_dir():
        raise dataset.DatasetError(f"--data {spec!r} is neither a preset ({', '.join(PRESETS)}) nor a directory")
    return dataset.load(path), path.resolve().name


def ensure(preset: str = "default", root: str | os.PathLike | None = None) -> dataset.Dataset:
    """Loads a preset's data set, building it first if it is missing (the main job's default data)."""
    path = pathlib.Path(root) if root is not None else default_root(preset)
    if not (path / "meta.json").exists():
        print(f"data set {path} not found; building preset {preset!r} "
              f"(python -m assets --preset {preset} --out {path})")
        build(preset, path)
    return dataset.load(path)
