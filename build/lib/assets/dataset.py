"""The data set on disk: objects and validated functional grasp goals.

Layout of a data set directory (schema version `SCHEMA_VERSION`):

    DIR/meta.json      counts, categories, preset, seed, generator and schema versions
    DIR/objects.json   one record per object: name, category, instance, split, parts (kind, size, pos,
                       quat, label) in the object frame, whose origin is the centre of mass
    DIR/objects.npz    per-object arrays, in objects.json's order: points (O, 512, 3) in the object frame,
                       mass (O,) at 1000 kg/m^3, inertia (O, 3), iquat (O, 4), bbox (O, 2, 3)
    DIR/goals.npz      per-goal arrays, GOAL_FIELDS below
    DIR/fit_report.*   (a data set built from meshes: python -m assets --meshes) how each object's primitives fit
                       its mesh and where its part labels came from, in JSON and Markdown
    DIR/clusters.npz   (added by cluster_ae.py, or imported with the authors' data) `cluster` (G,) int32 per
                       goal and `source`; see save_clusters / load_clusters

Conventions: quaternions are (w, x, y, z); the goal's object pose is the object frame (centre of mass)
expressed in the palm frame (assets/scene.py: the ShadowHand palm body; z along the fingers, -y the palm
normal).

Every file is written to a temporary name in the same directory and renamed into place, meta.json
last: a directory without meta.json is not a data set, and a killed build leaves nothing that looks
complete. `load` checks the schema version, the fields and their shapes, and names the file and the
problem when something is wrong.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import pathlib
import tempfile

import numpy as np

from assets import objects as objects_lib
from assets import scene

SCHEMA_VERSION = 1
INTENTS = ("use", "hold", "lift_up", "hand_over")  # OakInk's intents (the paper, Sec. V-A; the authors' goal files)
NUM_HAND_POINTS = 512

# name -> (dtype, trailing shape); the leading axis is the goal index.
GOAL_FIELDS = {
    "object_id": (np.int32, ()),  # index into objects.json
    "intent": (np.int32, ()),  # index into INTENTS
    "part": (np.str_, ()),  # label of the part the grasp is on
    "obj_pos": (np.float32, (3,)),  # object centre of mass in the palm frame (m)
    "obj_quat": (np.float32, (4,)),  # object orientation in the palm frame (w, x, y, z)
    "finger_joints": (np.float32, (len(scene.FINGER_JOINTS),)),  # the 18 actuated finger joints
    "hand_joints": (np.float32, (len(scene.HAND_JOINTS),)),  # all 24 hand joints, scene.HAND_JOINTS order
    "hold_ctrl": (np.float32, (len(scene.HAND_ACTUATED),)),  # hand servo targets that hold the grasp
    "hand_points": (np.float32, (NUM_HAND_POINTS, 3)),  # hand surface samples at the grasp, palm frame
}
OBJECT_ARRAYS = {
    "points": (np.float32, (objects_lib.NUM_POINTS, 3)),
    "mass": (np.float32, ()),
    "inertia": (np.float32, (3,)),
    "iquat": (np.float32, (4,)),
    "bbox": (np.float32, (2, 3)),
}


class DatasetError(ValueError):
    """A data set file is missing, malformed, truncated or of another schema version."""


@dataclasses.dataclass
class Dataset:
    """A loaded data set: objects (with their split) and goals as numpy arrays."""

    root: pathlib.Path
    meta: dict
    objects: list[objects_lib.ObjectGeometry]
    object_split: np.ndarray  # (O,) "train" | "test"
    object_instance: np.ndarray  # (O,) int, the instance number within its category
    goals: dict[str, np.ndarray]

    @property
    def num_goals(self) -> int:
        return len(self.goals["object_id"])

    def goal_split(self) -> np.ndarray:
        """(G,) "train" | "test": a goal belongs to its object's split."""
        return self.object_split[self.goals["object_id"]]

    def select(self, mask) -> dict[str, np.ndarray]:
        """The goals where `mask` (G,) holds."""
        return {k: v[mask] for k, v in self.goals.items()}


# ------------------------------------------------------------------------------------------------------
# Writing


@contextlib.contextmanager
def _atomic_path(path: pathlib.Path):
    """Yields a temporary path beside `path`; renames it onto `path` only if the block succeeds."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a data set file is an ordinary file
    try:
        yield pathlib.Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path: pathlib.Path, text: str) -> None:
    """Writes `text` to `path` atomically: a crash leaves the old file or the new one, never half of it."""
    with _atomic_path(pathlib.Path(path)) as tmp:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())


def trim_jsonl(path: pathlib.Path, field: str, last: int) -> None:
    """Drops the lines of a metrics.jsonl whose `field` (update, epoch, step) is past `last`, the checkpoint a
    run resumes from: lines written after it, before a crash, would otherwise appear twice. Atomic."""
    path = pathlib.Path(path)
    if path.exists():
        lines = [ln for ln in path.read_text().splitlines() if ln and json.loads(ln)[field] <= last]
        write_text(path, "".join(ln + "\n" for ln in lines))


def files_digest(paths) -> str:
    """16 hex digits of SHA-256 over the files' bytes, in order: what a resumed run checks it was made from."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(pathlib.Path(path).read_bytes())
    return digest.hexdigest()[:16]


def content_digest(data: Dataset) -> str:
    """16 hex digits of SHA-256 over the goals (every field, floats to 6 decimals) and the objects' names and
    splits: the data set's identity wherever a copy of it lies. Runs record it beside data_root (an expert's
    config.json, a demo set's meta.json), so that a run moved to another machine is recognised there."""
    digest = hashlib.sha256()
    for key in sorted(data.goals):
        v = np.asarray(data.goals[key])
        digest.update(key.encode() + np.ascontiguousarray(np.round(v, 6) if v.dtype.kind == "f" else v).tobytes())
    digest.update(json.dumps([[o.name for o in data.objects], data.object_split.tolist()]).encode())
    return digest.hexdigest()[:16]


def made_from(data: Dataset, record: dict) -> bool:
    """Whether a run's record (config.json, meta.json) is of this data set: the same directory, or another copy
    with the same content (its data_digest). A record written before runs kept a digest is accepted at another
    path only if it is an expert's whose training goals' objects (its train_goals and objects) are this data
    set's."""
    root = record.get("data_root")
    if root is None or root == str(data.root.resolve()):
        return True
    if "data_digest" in record:
        return record["data_digest"] == content_digest(data)
    if "train_goals" not in record or "objects" not in record:
        return False
    ids, names = np.asarray(record["train_goals"], np.int64), sorted(record["objects"])
    return bool(len(ids)) and ids.min() >= 0 and ids.max() < data.num_goals and names == sorted(
        {data.objects[o].name for o in data.goals["object_id"][ids]})


def write_json(path: pathlib.Path, obj) -> None:
    write_text(path, json.dumps(obj, indent=1))


def write_npy(path: pathlib.Path, array: np.ndarray) -> None:
    with _atomic_path(pathlib.Path(path)) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, array)
            f.flush()
            os.fsync(f.fileno())


def write_npz(path: pathlib.Path, arrays: dict[str, np.ndarray]) -> None:
    with _atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())


def check_goals(goals: dict[str, np.ndarray], where: str = "goals") -> None:
    """Raises DatasetError unless `goals` has exactly GOAL_FIELDS with matching lengths and shapes."""
    missing = set(GOAL_FIELDS) - set(goals)
    if missing:
        raise DatasetError(f"{where}: missing fields {sorted(missing)}; rebuild the data set")
    n = len(goals["object_id"])
    for name, (dtype, shape) in GOAL_FIELDS.items():
        arr = goals[name]
        if arr.shape != (n, *shape):
            raise DatasetError(f"{where}: field {name!r} has shape {arr.shape}, expected {(n, *shape)}; "
                               "the file is truncated or from another generator; rebuild the data set")
        if dtype is not np.str_ and not np.all(np.isfinite(arr)):
            raise DatasetError(f"{where}: field {name!r} holds non-finite values; rebuild the data set")


def _object_record(obj: objects_lib.ObjectGeometry, instance: int, split: str) -> dict:
    return {"name": obj.name, "category": obj.category, "instance": int(instance), "split": split,
            "parts": [{"kind": p.kind, "size": [float(x) for x in p.size], "pos": [float(x) for x in p.pos],
                       "quat": [float(x) for x in p.quat], "label": p.label} for p in obj.parts]}


def save(root, objs: list[objects_lib.ObjectGeometry], instances, splits, goals: dict[str, np.ndarray],
         meta: dict, files: dict[str, str] | None = None) -> pathlib.Path:
    """Writes a data set to `root` (created if needed); `files` (name -> text: a mesh build's fit report) go
    beside it; meta.json goes last."""
    root = pathlib.Path(root)
    root.mkdir(parents=True, exist_ok=True)
    check_goals(goals)
    for stale in ("meta.json", "clusters.npz"):  # an overwrite in progress is not a data set; old clusters
        with contextlib.suppress(FileNotFoundError):  # belong to old goals
            (root / stale).unlink()
    write_json(root / "objects.json", [_object_record(o, i, s) for o, i, s in zip(objs, instances, splits,
                                                                                   strict=True)])
    write_npz(root / "objects.npz", {
        "points": np.stack([o.points for o in objs]).astype(np.float32),
        "mass": np.array([o.mass for o in objs], np.float32),
        "inertia": np.stack([o.inertia for o in objs]).astype(np.float32),
        "iquat": np.stack([o.iquat for o in objs]).astype(np.float32),
        "bbox": np.stack([o.bbox for o in objs]).astype(np.float32)})
    write_npz(root / "goals.npz", {k: np.asarray(goals[k], GOAL_FIELDS[k][0]) for k in GOAL_FIELDS})
    for name, text in (files or {}).items():
        write_text(root / name, text)
    meta = dict(meta, schema_version=SCHEMA_VERSION, num_objects=len(objs), num_goals=len(goals["object_id"]))
    write_json(root / "meta.json", meta)
    return root


def subset(data: Dataset, names, root, **meta) -> pathlib.Path:
    """Writes the objects called `names` (in the data set's order) with all their goals to `root` as a data set
    of its own; its meta.json records the source (preset, seed, digest) and `meta`. The goals keep their
    fields and their order; their ids are renumbered from 0 (meta["source_goal_ids"] has the old ones)."""
    names = set(names)
    keep = np.array([o.name in names for o in data.objects])
    if missing := names - {o.name for o in data.objects}:
        raise DatasetError(f"{data.root} has no object called {', '.join(sorted(missing))}; name objects of "
                           "its objects.json")
    new_id = np.cumsum(keep) - 1
    mask = keep[data.goals["object_id"]]
    goals = data.select(mask)
    goals["object_id"] = new_id[goals["object_id"]].astype(np.int32)
    source = {k: data.meta.get(k) for k in ("preset", "seed", "generator_version")}
    kept, split = np.where(keep)[0], data.goal_split()[mask]
    info = dict(data.meta, **meta, source=dict(source, digest=content_digest(data)),
                categories=sorted({data.objects[i].category for i in kept}), source_goal_ids=np.where(mask)[0].tolist(),
                num_train_goals=int(np.sum(split == "train")), num_test_goals=int(np.sum(split == "test")))
    return save(root, [data.objects[i] for i in kept], data.object_instance[kept], data.object_split[kept],
                goals, info)


# ------------------------------------------------------------------------------------------------------
# Reading


def _read_npz(path: pathlib.Path, fields: dict, count: int | None) -> dict[str, np.ndarray]:
    if not path.exists():
        raise DatasetError(f"{path} is missing; rebuild the data set (python -m assets --out {path.parent})")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except Exception as e:  # zipfile.BadZipFile, EOFError, ValueError, OSError ...
        raise DatasetError(f"{path} cannot be read ({type(e).__name__}: {e}); it is truncated or corrupt; "
                           f"rebuild the data set (python -m assets --out {path.parent})") from e
    for name, (_, shape) in fields.items():
        if name not in arrays:
            raise DatasetError(f"{path}: missing array {name!r}; rebuild the data set")
        n = count if count is not None else len(arrays[name])
        if arrays[name].shape != (n, *shape):
            raise DatasetError(f"{path}: array {name!r} has shape {arrays[name].shape}, expected {(n, *shape)}; "
                               "rebuild the data set")
        if np.issubdtype(arrays[name].dtype, np.floating) and not np.all(np.isfinite(arrays[name])):
            bad = int(np.sum(~np.all(np.isfinite(arrays[name].reshape(len(arrays[name]), -1)), axis=1)))
            raise DatasetError(f"{path}: array {name!r} holds non-finite values ({bad} of its {n} rows); the file "
                               f"is corrupt: rebuild the data set (python -m assets --out {path.parent})")
    return arrays


def load(root) -> Dataset:
    """Loads and validates a data set directory written by `save`."""
    root = pathlib.Path(root)
    meta_path = root / "meta.json"
    if not meta_path.exists():
        raise DatasetError(f"{root} is not a data set (no meta.json; a build may have been interrupted); "
                           f"build it with: python -m assets --out {root}")
    try:
        meta = json.loads(meta_path.read_text())
        records = json.loads((root / "objects.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(f"{root}: meta.json or objects.json cannot be read ({e}); rebuild the data set") from e
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(f"{meta_path}: schema version {meta.get('schema_version')!r}, this code reads "
                           f"{SCHEMA_VERSION}; rebuild the data set with this version")
    arrays = _read_npz(root / "objects.npz", OBJECT_ARRAYS, len(records))
    goals = _read_npz(root / "goals.npz", {k: (None, v[1]) for k, v in GOAL_FIELDS.items()}, None)
    check_goals(goals, str(root / "goals.npz"))
    if len(goals["object_id"]) and (goals["object_id"].min() < 0 or goals["object_id"].max() >= len(records)):
        raise DatasetError(f"{root / 'goals.npz'}: a goal names an object outside objects.json; rebuild")
    objs = []
    for i, rec in enumerate(records):
        parts = [objects_lib.Part(p["kind"], tuple(p["size"]), tuple(p["pos"]), tuple(p["quat"]), p["label"])
                 for p in rec["parts"]]
        objs.append(objects_lib.from_parts(rec["name"], rec["category"], parts, points=arrays["points"][i],
                                           mass=float(arrays["mass"][i]), inertia=arrays["inertia"][i],
                                           iquat=arrays["iquat"][i], bbox=arrays["bbox"][i]))
    return Dataset(root=root, meta=meta, objects=objs, object_split=np.array([r["split"] for r in records]),
                   object_instance=np.array([r["instance"] for r in records]), goals=goals)


def save_clusters(root, cluster: np.ndarray, source: str, **extra) -> pathlib.Path:
    """Writes DIR/clusters.npz atomically: `cluster` (G,) int32, one id per goal (train and test), and
    `source` (who made them: "cluster_ae" or "authors"); `extra` arrays (centroids, ...) go alongside."""
    root = pathlib.Path(root)
    data = load(root)
    cluster = np.asarray(cluster)
    if cluster.shape != (data.num_goals,):
        raise DatasetError(f"{root}: {cluster.shape[0] if cluster.ndim else 0} cluster ids for {data.num_goals} "
                           "goals; give one id per goal")
    path = root / "clusters.npz"
    write_npz(path, {"cluster": cluster.astype(np.int32), "source": np.array(source), **extra})
    return path


def load_clusters(root) -> np.ndarray | None:
    """The per-goal cluster ids of DIR/clusters.npz, or None if the data set has none yet."""
    path = pathlib.Path(root) / "clusters.npz"
    if not path.exists():
        return None
    arrays = _read_npz(path, {"cluster": (None, ())}, None)
    return arrays["cluster"].astype(np.int32)


def split_objects(categories: list[str], seed: int, min_instances: int = 10) -> np.ndarray:
    """Stratified train/test split by object instance: 70/30 within each category that has at least
    `min_instances` objects, 50/50 within the others (the paper gives no cut-off; this is ours).
    Every category with two or more objects gets at least one of each; a lone object goes to train."""
    rng = np.random.default_rng(seed)
    categories = np.asarray(categories)
    split = np.empty(len(categories), dtype="<U5")
    for cat in np.unique(categories):
        idx = np.flatnonzero(categories == cat)
        rng.shuffle(idx)
        frac = 0.7 if len(idx) >= min_instances else 0.5
        n_train = int(round(frac * len(idx)))
        if len(idx) >= 2:
            n_train = min(max(n_train, 1), len(idx) - 1)
        else:
            n_train = 1  # a category's only object trains
        split[idx[:n_train]] = "train"
        split[idx[n_train:]] = "test"
    return split
