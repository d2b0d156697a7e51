"""A data set from a folder of meshes (python -m assets --meshes, assets/build.py's build_meshes), on meshes written
here with trimesh, in millimetres: a box, a can (a flat-ended cylinder), a hammer (.obj whose groups a labels file
names), a mug (.glb with named parts `body` and `handle`), the same mug as one unnamed .stl (labelled by the
geometric guess) and an unreadable file. The build uses CoACD's coarse search and 60 candidates per intent; it
takes about a minute on 2 cores. No new PPO program is compiled: the env is built and reset once."""

from __future__ import annotations

import json
import shutil
import sys

import jax
import mujoco
import numpy as np
import pytest
import trimesh
from conftest import BATCH, ROOT

import common
import env as E
import experts
import ppo_expert as PE
from assets import build, dataset, grasps, mesh_import, scene
from assets.tasks import tasks_from_dataset

MM = 1e-3
MUG_RADIUS, MUG_HEIGHT, HANDLE_RING, HANDLE_THICKNESS = 40.0, 100.0, 25.0, 7.0  # mm
CAN_RADIUS, CAN_HEIGHT = 33.0, 115.0  # mm, a drinks can
CAN_P95_MM = 4.0  # measured 3.4: a star of two boxes and a capsule (mesh_import.KINDS; one capsule: 11.8)
SETTINGS = dict(units="mm", seed=0, goals_per_intent=1, max_attempts=60, fast=True, progress=False)


def _mug_parts() -> dict[str, trimesh.Trimesh]:
    """A solid mug standing on z = 0 and a ring handle on +x whose inner edge enters the wall by 4 mm (mm)."""
    body = trimesh.creation.cylinder(radius=MUG_RADIUS, height=MUG_HEIGHT, sections=48)
    body.apply_translation([0, 0, MUG_HEIGHT / 2])
    handle = trimesh.creation.torus(major_radius=HANDLE_RING, minor_radius=HANDLE_THICKNESS, major_sections=32,
                                    minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # ring in the xz plane
    handle.apply_translation([MUG_RADIUS + HANDLE_RING - 4.0, 0, MUG_HEIGHT / 2])
    return {"body": body, "handle": handle}


def _hammer_parts() -> dict[str, trimesh.Trimesh]:
    """A hammer lying on its side (as object_set's): a 24 mm handle along x, a 28 x 100 x 28 mm head at its end."""
    handle = trimesh.creation.cylinder(radius=12.0, height=250.0, sections=32)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    handle.apply_translation([125.0, 0, 14.0])
    head = trimesh.creation.box(extents=[28.0, 100.0, 28.0])
    head.apply_translation([250.0, 0, 14.0])
    return {"grp_a": handle, "grp_b": head}


def _scene(parts: dict[str, trimesh.Trimesh]) -> trimesh.Scene:
    scene_ = trimesh.Scene()
    for name, mesh in parts.items():
        scene_.add_geometry(mesh, node_name=name, geom_name=name)
    return scene_


@pytest.fixture(scope="module")
def mesh_folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("meshes")
    for sub in ("box", "can", "hammer", "mug"):
        (root / sub).mkdir()
    trimesh.creation.box(extents=[80.0, 50.0, 30.0]).export(root / "box" / "block.stl")
    (root / "box" / "broken.obj").write_text("this is not a mesh\n")
    trimesh.creation.cylinder(radius=CAN_RADIUS, height=CAN_HEIGHT, sections=64).export(root / "can" / "can.stl")
    _scene(_hammer_parts()).export(root / "hammer" / "hammer.obj")  # groups grp_a, grp_b: the labels file names them
    _scene(_mug_parts()).export(root / "mug" / "mug.glb")
    trimesh.util.concatenate(list(_mug_parts().values())).export(root / "mug" / "mug_plain.stl")
    labels = root.parent / f"{root.name}-labels.json"
    labels.write_text(json.dumps({"hammer": {"grp_a": "handle", "grp_b": "head"}}))
    return root, labels


@pytest.fixture(scope="module")
def built(mesh_folder, tmp_path_factory):
    folder, labels = mesh_folder
    out = tmp_path_factory.mktemp("data") / "mine"
    with pytest.warns(UserWarning, match=r"skipped: .*broken\.obj"):
        root = build.build_meshes(folder, out, labels=labels, skip_bad_meshes=True, workers=2, **SETTINGS)
    return root


def _report(root) -> dict:
    return {r["name"]: r for r in json.loads((root / "fit_report.json").read_text())["objects"]}


def test_a_folder_of_meshes_becomes_a_data_set(built, mesh_folder):
    data = dataset.load(built)
    meta = data.meta
    assert meta["preset"] == "meshes" and meta["units"] == "mm"
    assert meta["meshes_skipped"] == [str(mesh_folder[0] / "box" / "broken.obj")]
    # the subfolders are the categories; the mugs get object_set's mug intents, the can the generic ones
    assert set(meta["goal_yield"]) == {"box", "can", "hammer", "mug"}
    assert meta["object_set_category"] == {"box": "box", "can": None, "hammer": "hammer", "mug": "mug"}
    assert meta["intents"]["mug"]["use"] == ["handle"] and meta["intents"]["can"]["hold"] == ["body"]
    assert meta["goal_yield"]["mug"]["objects"] == 2
    for y in meta["goal_yield"].values():
        assert y["goals"] == sum(y["goals_per_intent"].values()) and y["attempts"] > 0
    # objects without goals (the mugs: README's known problem) are listed and left out; the others carry goals
    names = {o.name for o in data.objects}
    assert names | set(meta["objects_without_goals"]) == {"block", "can", "hammer", "mug", "mug_plain"}
    assert "hammer" in names and data.num_goals == meta["num_goals"] > 0
    for obj in data.objects:  # in metres (the files are in mm), within the scene's slots
        assert 0.02 < np.max(obj.bbox[1] - obj.bbox[0]) < 0.5
        assert len(obj.boxes) <= scene.NUM_BOX_SLOTS and len(obj.capsules) <= scene.NUM_CAPSULE_SLOTS
    # the fit report beside it, every imported mesh in both forms
    report = _report(built)
    assert set(report) == {"block", "can", "hammer", "mug", "mug_plain"}
    text = (built / "fit_report.md").read_text()
    assert all(name in text for name in report) and "p95 mm" in text and "broken.obj" in text
    assert report["block"]["p95_mm"] < 1.0
    assert report["can"]["p95_mm"] < CAN_P95_MM
    assert {r["name"]: r["labels_from"] for r in report.values()} == meta["labels_from"] == {
        "block": "geometry", "can": "geometry", "hammer": "sidecar", "mug": "file", "mug_plain": "geometry"}
    assert not (built / ".partial").exists()


def test_part_labels_are_honoured(built):
    report = _report(built)
    # the mug's handle, named in the .glb or found as the thin part of the plain .stl: the primitives out on +x
    for name in ("mug", "mug_plain"):
        parts = report[name]["parts"]
        body = [p for p in parts if p["label"] == "body"]
        handle = [p for p in parts if p["label"] == "handle"]
        assert handle and body, (name, parts)
        axis = max(body, key=lambda p: np.prod(p["size_mm"]))["pos_mm"][0]
        assert all(p["pos_mm"][0] > axis + 0.6 * MUG_RADIUS for p in handle), (name, parts)
        assert all(p["pos_mm"][0] < axis + 0.6 * MUG_RADIUS for p in body), (name, parts)
    # the hammer's labels file: a goal of an intent on its handle holds the handle
    data = dataset.load(built)
    hammer = next(i for i, o in enumerate(data.objects) if o.name == "hammer")
    obj = data.objects[hammer]
    assert {p.label for p in obj.parts} == {"handle", "head"}
    on_handle = np.flatnonzero((data.goals["object_id"] == hammer) & (data.goals["part"] == "handle"))
    assert len(on_handle), data.meta["goal_yield"]["hammer"]
    for k in on_handle:
        assert dataset.INTENTS[data.goals["intent"][k]] in ("use", "hold", "lift_up")
        touched = _fingertips_on(obj, {f: data.goals[f][k] for f in ("obj_pos", "obj_quat", "hand_joints")})
        assert len(touched["handle"]) >= grasps.MIN_FINGERTIPS and "C_thdistal" in touched["handle"], touched


def _fingertips_on(obj, goal) -> dict[str, set[str]]:
    """The distal geoms that touch each labelled part of `obj` with the hand and the object at `goal`."""
    model = scene.build_grasp_model(obj)
    data = mujoco.MjData(model)
    for j, q in zip(scene.HAND_JOINTS, goal["hand_joints"], strict=True):
        data.qpos[model.jnt_qposadr[model.joint(scene.HAND_PREFIX + j).id]] = q
    adr = model.jnt_qposadr[model.joint("object_joint").id]
    data.qpos[adr:adr + 7] = np.concatenate([goal["obj_pos"], goal["obj_quat"]])
    mujoco.mj_forward(model, data)
    parts = {model.geom(f"object_part{i}").id: p.label for i, p in enumerate(obj.parts)}
    tips = {model.geom(scene.HAND_PREFIX + g).id: g for g in grasps.DISTAL_GEOMS}
    touched = {label: set() for label in parts.values()}
    for c in data.contact[:data.ncon]:
        for part, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if part in parts and other in tips and c.dist < 0.001:
                touched[parts[part]].add(tips[other])
    return touched


def test_the_env_and_the_scripts_take_it(built):
    """What `ppo_expert.py --data DIR` does before it compiles (load, goals, task set, env), and
    `benchmarks/env_speed.py --data DIR`'s loading; the env resets on it once (a small program)."""
    args = PE.Args(data=str(built), num_envs=BATCH)
    data, name = PE.load_data(args.data)
    assert name == "mine"
    goals = common.select_goals(data, args.cluster, args.objects, args.objects_seed, args.goals)
    assert len(goals.train) == data.meta["num_train_goals"] > 0
    tasks, config = experts.training_tasks(args, data)
    env = E.PregraspEnv(tasks, config, goal_ids=goals.train)
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), BATCH))
    assert state.obs["teacher"].shape == (BATCH, E.TEACHER_OBS_DIM)
    assert bool(np.isfinite(np.asarray(state.obs["teacher"])).all())
    assert set(np.asarray(state.info["object"]).tolist()) <= set(range(len(data.objects)))

    sys.path.insert(0, str(ROOT / "benchmarks"))  # env_speed's `record` import
    import env_speed  # noqa: PLC0415

    speed = env_speed.tyro.cli(env_speed.Args, args=["--data", str(built), "--batch", "4"])
    assert tasks_from_dataset(build.load(speed.data)[0]).num_goals == data.num_goals


def test_a_rerun_keeps_it_and_a_killed_build_resumes(built, mesh_folder, tmp_path, monkeypatch, capsys):
    folder, labels = mesh_folder
    # the same command again: kept as it is
    with pytest.warns(UserWarning, match="skipped"):
        assert build.build_meshes(folder, built, labels=labels, skip_bad_meshes=True, workers=1, **SETTINGS) == built
    assert "kept as it is" in capsys.readouterr().out
    # a build killed in the goal stage leaves no data set; the rerun reuses its imports
    small = tmp_path / "meshes"
    (small / "can").mkdir(parents=True)
    shutil.copy(folder / "can" / "can.stl", small / "can")
    out = tmp_path / "out"

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(build, "_object_goals", killed)
        with pytest.raises(KeyboardInterrupt):
            build.build_meshes(small, out, workers=1, **SETTINGS)
    assert not (out / "meta.json").exists() and len(list((out / build.IMPORTS).glob("*.npz"))) == 1
    with pytest.raises(dataset.DatasetError, match="not a data set"):
        dataset.load(out)

    def refuse(*args, **kwargs):
        raise AssertionError("an imported mesh was imported again")

    monkeypatch.setattr(mesh_import, "import_mesh", refuse)
    data = dataset.load(build.build_meshes(small, out, workers=1, **SETTINGS))
    assert [o.name for o in data.objects] == ["can"] and (out / "fit_report.md").exists()
    # other goal settings keep the imports (.imports stays beside the data set) and find the goals afresh
    again = dataset.load(build.build_meshes(small, out, workers=1, **dict(SETTINGS, max_attempts=61)))
    assert again.meta["build_stamp"]["max_attempts"] == 61
