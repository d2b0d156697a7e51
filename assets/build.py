"""Builds a data set: the procedural objects (assets/object_set.py), or the user's meshes (assets/mesh_import.py),
and validated grasp goals on them (assets/grasps.py), written in the layout of assets/dataset.py.

    python -m assets --preset tiny|default|paper --out DIR
    python -m assets --meshes DIR --out data/mine [--units m|cm|mm] [--labels labels.json]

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

From meshes (`build_meshes`): every mesh file under DIR is one object, its category the name of its subfolder
(or given by a categories file); each is fitted into the scene's primitive slots with its part labels
(mesh_import.import_mesh: the labels file, the file's named sub-meshes, else a geometric guess), then gets goals
exactly as a preset's objects do, for the intents of the object_set category its folder names (e.g. `mug`,
`mugs`: use on the handle, hold on the body; another name: use on its named parts, the other intents on the
body). Every file is read and checked (size, labels) before anything is written. The imported objects are
kept in DIR/.imports/ (with their own stamp: meshes, units, decomposition and code), so that a rebuild with other
goal settings does not decompose the meshes again; the goals resume from DIR/.partial/ as a preset's do. The fit
report (fit_report.json, fit_report.md) is written into the data set before its meta.json.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import importlib.metadata
import json
import multiprocessing
import os
import pathlib
import shutil
import sys
import time
import warnings
from collections.abc import Mapping
from typing import Literal

import mujoco
import numpy as np
from tqdm import tqdm

from assets import dataset, grasps, mesh_import, object_set
from assets import objects as objects_lib
from assets.mesh_import import MeshImportError

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA_ROOT = pathlib.Path(os.environ.get("DEXFUN_DATA", REPO_ROOT / "data"))
SOURCES = ("build.py", "dataset.py", "grasps.py", "object_set.py", "objects.py", "scene.py")  # under assets/
MESH_SOURCES = SOURCES + ("mesh_import.py",)  # what a data set from meshes comes from
FIT_REPORT = "fit_report"  # .json and .md beside a data set built from meshes
IMPORTS = ".imports"  # a data set from meshes keeps its imported objects here, for a rebuild with other goal settings


def source_digest(sources: tuple[str, ...] = SOURCES) -> str:
    """16 hex digits of SHA-256 over the code a data set's objects and goals come from (SOURCES)."""
    here = pathlib.Path(__file__).resolve().parent
    return dataset.files_digest(here / f for f in sources)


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
    contact_fallback: int = 0
    """Ours, off in every preset: where closing the fingers in place found no goal for an (object, intent) in
    max_attempts candidates, this many candidates of the contact search (grasps.SynthConfig(search="contact"),
    about 50x a candidate's cost; results/RESULTS.md section 8) are tried next. 0: none."""


PRESETS = {
    "tiny": Preset(per_category=1, goals_per_intent=1, max_attempts=60,
                   categories=("knife", "marker", "screwdriver", "flashlight")),
    "default": Preset(per_category=6, goals_per_intent=2, max_attempts=200),
    "paper": Preset(per_category=40, goals_per_intent=3, max_attempts=300),
}


def default_root(preset: str) -> pathlib.Path:
    """Where a preset's data set lives unless the user names a directory ($DEXFUN_DATA/<preset>)."""
    return DATA_ROOT / preset


def _object_goals(index: int, obj, category: str, seed: int, preset: Preset, partial_dir: pathlib.Path,
                  intents: Mapping[str, tuple[str, ...]] | None = None):
    """Goals on one object, for each intent its category supports (or `intents`: intent -> part labels); cached
    in partial_dir."""
    path = partial_dir / f"{index:05d}_{obj.name}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    rng = np.random.default_rng([seed, 1, index])
    # the contact fallback draws from a stream of its own, so that it leaves every `close` candidate as a build
    # without it makes them (the same goals wherever `close` finds some)
    fallback_rng = np.random.default_rng([seed, 2, index])
    # synthesise on the object as the data set will store it (float32 arrays), so a re-check sees the same model
    obj = objects_lib.from_parts(obj.name, obj.category, obj.parts, points=obj.points,
                                 **{k: np.float32(getattr(obj, k)) for k in ("mass", "inertia", "iquat", "bbox")})
    synth, contact = grasps.GraspSynthesizer(obj), None
    rows, attempts, by_contact = [], 0, 0

    def search(s: grasps.GraspSynthesizer, labels: list[str], limit: int, rng: np.random.Generator) -> tuple[list, int]:
        """The goals of up to `limit` candidates of `s` on `labels`, stopping at preset.goals_per_intent; and
        the candidates tried."""
        goals, tried = [], 0
        while len(goals) < preset.goals_per_intent and tried < limit:
            tried += 1
            goal = s.attempt(rng, labels[int(rng.integers(len(labels)))])
            if goal is not None:
                goals.append(goal)
        return goals, tried

    for intent, labels in (object_set.CATEGORIES[category].intents if intents is None else intents).items():
        labels = [lab for lab in labels if any(p.label == lab for p in obj.parts)]
        if not labels:
            continue
        goals, tried = search(synth, labels, preset.max_attempts, rng)
        if not goals and preset.contact_fallback:  # Preset.contact_fallback
            contact = contact or grasps.GraspSynthesizer(obj, grasps.SynthConfig(search="contact"))
            goals, more = search(contact, labels, preset.contact_fallback, fallback_rng)
            tried, by_contact = tried + more, by_contact + len(goals)
        rows += [(intent, g) for g in goals]
        attempts += tried
    out = {"attempts": np.int64(attempts), "contact_goals": np.int64(by_contact)}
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
          workers: int | None = None, progress: bool = True, overwrite: bool = False,
          contact_fallback: int = 0) -> pathlib.Path:
    """Builds (or resumes building) a preset's data set in `out`; returns its directory. A directory that already
    holds this build (same preset, seed, code and MuJoCo) is kept as it is, its clusters too; one holding another
    data set with clusters is refused unless `overwrite`. `contact_fallback`: Preset.contact_fallback."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    if contact_fallback < 0:
        raise dataset.DatasetError(f"--contact-fallback {contact_fallback}: pass 0 (none) or more candidates")
    cfg = dataclasses.replace(PRESETS[preset], contact_fallback=contact_fallback)
    root = pathlib.Path(out) if out is not None else default_root(
        preset + (f"-contact{contact_fallback}" if contact_fallback else ""))
    stamp = {"preset": preset, "seed": seed, "sources": source_digest(), "mujoco": mujoco.__version__}
    if contact_fallback:  # the presets' own stamps stay as they were
        stamp["contact_fallback"] = contact_fallback
    if _already_built(root, stamp, overwrite, f"preset {preset}, seed {seed}"):
        return root
    partial = _partial(root, stamp)
    t0 = time.time()
    made = object_set.generate(cfg.per_category, seed, categories=cfg.categories)
    objs = [o for o, _, _ in made]
    results = _synthesise(objs, seed, cfg, partial, workers, progress, f"grasps ({preset})")
    kept, instances, splits, goals, info = _assemble(objs, [m[1] for m in made], results, seed)
    meta = {"preset": preset, "seed": seed, "generator_version": object_set.GENERATOR_VERSION,
            **({"contact_fallback": contact_fallback} if contact_fallback else {}), **info,
            "build_seconds": round(time.time() - t0, 1), "build_stamp": stamp}
    dataset.save(root, kept, instances, splits, goals, meta)
    shutil.rmtree(partial, ignore_errors=True)
    return root


def _already_built(root: pathlib.Path, stamp: dict, overwrite: bool, what: str) -> bool:
    """Whether `root` holds this very build (kept as it is, its clusters too); refuses to replace another data set
    that has goal clusters unless `overwrite`."""
    if not (root / "meta.json").exists():
        return False
    try:
        before = json.loads((root / "meta.json").read_text())
    except (OSError, json.JSONDecodeError):
        before = {}
    if before.get("build_stamp") == stamp:
        print(f"{root} already holds this build ({what}, this code); kept as it is")
        return True
    if (root / "clusters.npz").exists() and not overwrite:
        made_of = (f"from the meshes in {before['meshes']}" if before.get("meshes") else
                   f"preset {before.get('preset')!r}, seed {before.get('seed')!r}")
        raise dataset.DatasetError(
            f"{root} holds a data set ({made_of}) with goal clusters; rebuilding replaces its goals and drops "
            "clusters.npz: pass --overwrite to rebuild it, or --out another directory")
    return False


def _partial(root: pathlib.Path, stamp: dict) -> pathlib.Path:
    """root/.partial, emptied first if it holds the goals of another build (its build.json differs from `stamp`)."""
    root.mkdir(parents=True, exist_ok=True)
    partial = root / ".partial"
    if any(partial.glob("*.npz")) and _read_stamp(partial) != stamp:
        print(f"{partial} holds goals of another build (preset, seed, settings, code or MuJoCo version); "
              "starting afresh")
        shutil.rmtree(partial)
    partial.mkdir(exist_ok=True)
    dataset.write_json(partial / "build.json", stamp)
    return partial


def _synthesise(objs: list, seed: int, cfg: Preset, partial: pathlib.Path, workers: int | None, progress: bool,
                desc: str, intents: list | None = None) -> list[dict]:
    """Goals on every object (_object_goals, each cached in `partial`), over `workers` processes; `intents[i]`:
    object i's intents, if not its category's."""
    extra = [{} if intents is None else {"intents": intents[i]} for i in range(len(objs))]
    workers = workers or os.cpu_count() or 1
    results = [None] * len(objs)
    bar = tqdm(total=len(objs), desc=desc, unit="obj", disable=not progress)
    if workers == 1:
        for i, o in enumerate(objs):
            results[i] = _object_goals(i, o, o.category, seed, cfg, partial, **extra[i])
            bar.update()
    else:
        with concurrent.futures.ProcessPoolExecutor(workers, initializer=_end_with_parent) as pool:
            futures = {pool.submit(_object_goals, i, o, o.category, seed, cfg, partial, **extra[i]): i
                       for i, o in enumerate(objs)}
            for fut in concurrent.futures.as_completed(futures):
                results[futures[fut]] = fut.result()
                bar.update()
    bar.close()
    return results


def _assemble(objs: list, instances: list, results: list[dict], seed: int):
    """The objects with goals, their instances, the train/test split over them, their goals (GOAL_FIELDS) and the
    meta.json entries every build shares: categories, objects without goals, yields per category, split counts and
    the validity thresholds."""
    keep = [i for i, r in enumerate(results) if len(r["intent"])]
    if not keep:
        raise dataset.DatasetError(f"no valid goal was found on any of the {len(objs)} objects; nothing written "
                                   "(the finished work is kept in .partial/): pass more --max-attempts")
    kept_objs = [objs[i] for i in keep]
    splits = dataset.split_objects([o.category for o in kept_objs], seed)
    goals = {k: np.concatenate([results[i][k] for i in keep]) for k in dataset.GOAL_FIELDS if k != "object_id"}
    goals["object_id"] = np.concatenate([np.full(len(results[i]["intent"]), j, np.int32) for j, i in enumerate(keep)])
    yields = {}
    for obj, r in zip(objs, results, strict=True):
        y = yields.setdefault(obj.category, {"attempts": 0, "goals": 0, "objects": 0, "objects_with_goals": 0,
                                             "goals_per_intent": {}})
        y["attempts"] += int(r["attempts"])
        y["goals"] += len(r["intent"])
        y["objects"] += 1
        y["objects_with_goals"] += int(len(r["intent"]) > 0)
        if int(r.get("contact_goals", 0)):  # Preset.contact_fallback's
            y["contact_goals"] = y.get("contact_goals", 0) + int(r["contact_goals"])
        for k in r["intent"]:
            y["goals_per_intent"][dataset.INTENTS[k]] = y["goals_per_intent"].get(dataset.INTENTS[k], 0) + 1
    info = {
        "categories": sorted({o.category for o in kept_objs}),
        "objects_without_goals": [objs[i].name for i in range(len(objs)) if i not in set(keep)],
        "goal_yield": dict(sorted(yields.items())),
        "num_train_goals": int(np.sum(splits[goals["object_id"]] == "train")),
        "num_test_goals": int(np.sum(splits[goals["object_id"]] == "test")),
        "validity": {"min_fingertips": grasps.MIN_FINGERTIPS, "max_penetration_m": grasps.MAX_PENETRATION,
                     "max_drift_m": grasps.MAX_DRIFT_POS, "max_drift_rad": grasps.MAX_DRIFT_ROT,
                     "hold_seconds": grasps.HOLD_SECONDS, "gravity_directions": 6},
    }
    return kept_objs, np.asarray([instances[i] for i in keep]), splits, goals, info


# ---------------------------------------------------------------------------------------------------------
# A DATA SET FROM MESHES


def build_meshes(meshes: str | os.PathLike, out: str | os.PathLike | None = None, *,
                 units: Literal["m", "cm", "mm"] = "m", labels: str | os.PathLike | None = None,
                 categories: str | os.PathLike | None = None, seed: int = 0, goals_per_intent: int = 2,
                 max_attempts: int = 200, fast: bool = False, skip_bad_meshes: bool = False,
                 workers: int | None = None, progress: bool = True, overwrite: bool = False,
                 contact_fallback: int = 0) -> pathlib.Path:
    """Builds (or resumes building) a data set from the mesh files under `meshes` in `out` (default:
    $DEXFUN_DATA/<folder name>); returns its directory.

    Args:
        units: the files' unit (mesh_import.UNITS); a mesh whose longest side is then outside 2-50 cm is refused
            with the unit that would fit.
        labels: a JSON file, mesh name (file stem or path in the folder) -> one part label for the whole mesh, or
            {sub-mesh name: label} (mesh_import.label_groups).
        categories: a JSON file, mesh name -> category, for meshes not filed in a subfolder named after theirs.
        goals_per_intent, max_attempts: goals sought, and candidates tried, per (object, intent), as a Preset's.
        fast: CoACD's coarser search (mesh_import.FAST_DECOMPOSITION).
        skip_bad_meshes: leave out (with a warning, listed in meta.json) meshes that cannot be read or are out of
            range, instead of stopping.
        workers, progress, overwrite: as `build`'s.

    Raises:
        mesh_import.MeshImportError: bad input (no meshes, an unreadable mesh, sizes out of range, a labels or
            categories file naming meshes or sub-meshes that do not exist), before anything is written.
        dataset.DatasetError: `out` holds another data set with clusters, or no goal was found.
    """
    if units not in mesh_import.UNITS:
        raise MeshImportError(f"--units {units}: pass one of {', '.join(mesh_import.UNITS)}")
    for flag, value in (("--goals-per-intent", goals_per_intent), ("--max-attempts", max_attempts)):
        if value < 1:
            raise MeshImportError(f"{flag} {value}: pass at least 1")
    if contact_fallback < 0:
        raise MeshImportError(f"--contact-fallback {contact_fallback}: pass 0 (none) or more candidates")
    folder = pathlib.Path(meshes)
    label_map = _read_mapping(labels, "--labels")
    category_map = _read_mapping(categories, "--categories")
    where = f"--labels {labels}"
    jobs = mesh_import.plan_folder(folder, lambda f: _category_of(f, folder, category_map), label_map, where=where)
    mesh_names = set().union(*(mesh_import.mesh_keys(j.path, folder) for j in jobs))
    if category_map and (unknown := sorted(set(category_map) - mesh_names)):
        raise MeshImportError(f"--categories {categories} names meshes that are not under {folder}: "
                              f"{', '.join(map(repr, unknown))}; name each by its file stem or its path in it")
    jobs, skipped = _check_meshes(jobs, mesh_import.UNITS[units], where, skip_bad_meshes)
    root = pathlib.Path(out) if out is not None else DATA_ROOT / folder.resolve().name
    if root.resolve() == folder.resolve():
        raise MeshImportError(f"--out {root} is the meshes folder; pass another directory for the data set")
    config = mesh_import.FAST_DECOMPOSITION if fast else mesh_import.DecompositionConfig()
    # the inputs by content: a moved folder is the same build, an edited mesh or labels file another one
    inputs = dataset.files_digest([j.path for j in jobs]) + json.dumps(
        [[j.path.relative_to(folder).as_posix() if j.path != folder else j.path.name, j.name, j.category, j.labels]
         for j in jobs])
    imports = {"inputs": inputs, "units": units, "seed": seed, "decomposition": dataclasses.asdict(config),
               "coacd": None if mesh_import.coacd is None else importlib.metadata.version("coacd"),
               "sources": source_digest(MESH_SOURCES), "mujoco": mujoco.__version__}
    stamp = dict(imports, goals_per_intent=goals_per_intent, max_attempts=max_attempts,
                 **({"contact_fallback": contact_fallback} if contact_fallback else {}))
    if _already_built(root, stamp, overwrite, f"the meshes in {folder}"):
        return root
    partial = _partial(root, stamp)
    t0 = time.time()
    cache = root / IMPORTS
    if any(cache.glob("*.npz")) and _read_stamp(cache) != imports:
        print(f"{cache} holds imports of other meshes, units, settings or code; importing afresh")
        shutil.rmtree(cache)
    cache.mkdir(exist_ok=True)
    dataset.write_json(cache / "build.json", imports)
    imported = _import_all(jobs, units, config, seed, cache, workers, progress)
    objs = [o for o, _ in imported]
    instances = [sum(o.category == p.category for p in objs[:i]) for i, o in enumerate(objs)]
    intents = {c: mesh_intents(c, {p.label for o in objs if o.category == c for p in o.parts})
               for c in dict.fromkeys(o.category for o in objs)}
    cfg = Preset(per_category=1, goals_per_intent=goals_per_intent, max_attempts=max_attempts,
                 contact_fallback=contact_fallback)
    results = _synthesise(objs, seed, cfg, partial, workers, progress, "grasps (meshes)",
                          intents=[intents[o.category] for o in objs])
    reports = [dict(r, goals=len(res["intent"]), attempts=int(res["attempts"]))
               for (_, r), res in zip(imported, results, strict=True)]
    kept, kept_instances, splits, goals, info = _assemble(objs, instances, results, seed)
    meta = {"preset": "meshes", "seed": seed, "meshes": str(folder.resolve()), "units": units,
            "labels_file": None if labels is None else str(pathlib.Path(labels).resolve()),
            "categories_file": None if categories is None else str(pathlib.Path(categories).resolve()),
            "meshes_skipped": skipped, "intents": {c: {k: list(v) for k, v in i.items()} for c, i in intents.items()},
            "object_set_category": {c: known_category(c) for c in intents},
            "labels_from": {r["name"]: r["labels_from"] for r in reports}, **info,
            "build_seconds": round(time.time() - t0, 1), "build_stamp": stamp}
    files = {f"{FIT_REPORT}.json": json.dumps({"units": units, "skipped": skipped, "objects": reports}, indent=1),
             f"{FIT_REPORT}.md": _fit_markdown(reports, skipped, units)}
    dataset.save(root, kept, kept_instances, splits, goals, meta, files=files)
    shutil.rmtree(partial, ignore_errors=True)
    return root


def known_category(category: str) -> str | None:
    """The object_set category a folder name means, case, '-' or ' ' for '_' and a plural aside ("Mugs" -> mug,
    "boxes" -> box), or None."""
    name = category.strip().lower().replace("-", "_").replace(" ", "_")
    for candidate in (name, name[:-1] if name.endswith("s") else "", name[:-2] if name.endswith("es") else ""):
        if candidate in object_set.CATEGORIES:
            return candidate
    return None


def mesh_intents(category: str, labels: set[str]) -> dict[str, tuple[str, ...]]:
    """The intents (intent -> part labels) of imported objects of `category` whose parts carry `labels`: the
    object_set category's (known_category), else use on the parts other than the body and the other three
    intents on the body (where there is no other part, or no body, every intent goes on all of them)."""
    known = known_category(category)
    if known is not None:
        return dict(object_set.CATEGORIES[known].intents)
    others = tuple(sorted(labels - {"body"}))
    body = ("body",) if "body" in labels else others
    return {"use": others or body, "hold": body, "lift_up": body, "hand_over": body}


def _category_of(file: pathlib.Path, folder: pathlib.Path, category_map: dict | None) -> str:
    """A mesh's category: its entry in the categories file, else its subfolder's name (the folder's own for a file
    directly in it)."""
    keys = mesh_import.mesh_keys(file, folder) if category_map else set()
    return next((category_map[k] for k in sorted(keys) if k in category_map), None) or file.parent.name


def _read_mapping(path, flag: str) -> dict | None:
    """A labels or categories JSON file (mesh name -> entry), its entries checked; None for no file."""
    if path is None:
        return None
    path = pathlib.Path(path)
    shape = ('{"mug": "body"} or {"mug": {"Handle": "handle", "Cup": "body"}}' if flag == "--labels" else
             '{"mug": "mug", "tin": "cylinder_bottle"}')
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise MeshImportError(f"{flag} {path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MeshImportError(f"{flag} {path}: not a JSON file ({e}); write it as {shape}") from None

    def label_ok(v):
        return isinstance(v, str) and v.strip() != ""

    def entry_ok(v):
        if flag == "--categories":
            return label_ok(v)
        return label_ok(v) or (isinstance(v, dict) and v and all(label_ok(x) for x in v.values()))

    if not isinstance(data, dict) or not data or not all(entry_ok(v) for v in data.values()):
        raise MeshImportError(f"{flag} {path}: each entry must map a mesh's name to "
                              f"{'a category' if flag == '--categories' else 'a label or sub-mesh -> label'}, "
                              f"as in {shape}")
    return data


def _check_meshes(jobs: list, scale: float, where: str, skip_bad: bool) -> tuple[list, list[str]]:
    """The meshes that can be read and are in range, each file's labels checked against its sub-meshes (nothing
    is written before this passes); with `skip_bad`, the others are left out with a warning."""
    good, skipped = [], []
    for job in jobs:
        try:
            mesh, named = mesh_import.load_parts(job.path, scale, hint_flag="units")
        except MeshImportError as e:
            if not skip_bad:
                raise MeshImportError(f"{e}; or pass --skip-bad-meshes to leave it out") from None
            warnings.warn(f"skipped: {e}", stacklevel=2)
            skipped.append(str(job.path))
            continue
        mesh_import.label_groups(mesh, named, job.labels, job.name, where)
        good.append(job)
    if not good:
        raise MeshImportError(f"none of the {len(jobs)} mesh files could be imported (each reason above)")
    return good, skipped


def _import_one(index: int, job, units: str, config, seed: int, cache: pathlib.Path):
    """One mesh as an object and its fit report (a dict), cached in `cache`."""
    path = cache / f"{index:05d}_{job.name}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as f:
            record = json.loads(str(f["record"]))
            parts = [objects_lib.Part(p["kind"], tuple(p["size"]), tuple(p["pos"]), tuple(p["quat"]), p["label"])
                     for p in record["parts"]]
            obj = objects_lib.from_parts(record["name"], record["category"], parts, points=f["points"],
                                         mass=float(f["mass"]), inertia=f["inertia"], iquat=f["iquat"], bbox=f["bbox"])
        return obj, record["report"]
    known = known_category(job.category)
    wanted = {lab for labels in object_set.CATEGORIES[known].intents.values() for lab in labels} if known else ()
    obj, report = mesh_import.import_mesh(job.path, job.category, name=job.name, scale=mesh_import.UNITS[units],
                                          config=config, seed=seed, labels=job.labels, wanted=wanted)
    report = json.loads(json.dumps(dataclasses.asdict(report)))  # tuples as lists, as they are read back
    record = {"name": obj.name, "category": obj.category, "report": report,
              "parts": [{"kind": p.kind, "size": list(p.size), "pos": list(p.pos), "quat": list(p.quat),
                         "label": p.label} for p in obj.parts]}
    dataset.write_npz(path, {"record": np.array(json.dumps(record)), "points": obj.points,
                             "mass": np.float64(obj.mass), "inertia": obj.inertia, "iquat": obj.iquat,
                             "bbox": obj.bbox})
    return obj, report


def _import_all(jobs: list, units: str, config, seed: int, cache: pathlib.Path, workers: int | None,
                progress: bool) -> list[tuple]:
    """Every mesh imported (_import_one), over `workers` processes. They are spawned, not forked: CoACD runs on
    OpenMP (libgomp), whose threads a forked child inherits as locks nobody releases, so a fork after the parent
    has decomposed a mesh hangs in the child's first decomposition."""
    workers = min(workers or os.cpu_count() or 1, len(jobs))
    out = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc="meshes", unit="mesh", disable=not progress)
    if workers == 1:
        for i, job in enumerate(jobs):
            out[i] = _import_one(i, job, units, config, seed, cache)
            bar.update()
    else:
        spawn = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(workers, mp_context=spawn, initializer=_end_with_parent) as pool:
            futures = {pool.submit(_import_one, i, job, units, config, seed, cache): i for i, job in enumerate(jobs)}
            for fut in concurrent.futures.as_completed(futures):
                out[futures[fut]] = fut.result()
                bar.update()
    bar.close()
    return out


def _fit_markdown(reports: list[dict], skipped: list[str], units: str) -> str:
    """fit_report.md: the fit table (mesh_import.format_table), where each object's labels came from, its goals."""
    fits = [{k: v for k, v in r.items() if k not in ("goals", "attempts")} for r in reports]
    table = mesh_import.format_table([mesh_import.FitReport(**fit) for fit in fits])
    lines = ["# Fit report", "", f"Meshes read in {units}; lengths in mm, in each object's centre-of-mass frame. "
             "Surface distances between the primitives and the mesh, both ways pooled; vol: the primitives' union "
             "over the mesh's volume; mass vol: the sum of their volumes (what MuJoCo's mass is made of) over it.",
             "", "```", table, "```", "", "| object | category | labels from | labels | goals / candidates |",
             "| --- | --- | --- | --- | --- |"]
    for r in reports:
        labels = ", ".join(sorted({p["label"] for p in r["parts"]}))
        lines.append(f"| {r['name']} | {r['category']} | {r['labels_from']} | {labels} | {r['goals']} / "
                     f"{r['attempts']} |")
    if skipped:
        lines += ["", "Skipped (unreadable or out of range): " + ", ".join(skipped)]
    return "\n".join(lines) + "\n"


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
