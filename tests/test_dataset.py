"""The data set: validated grasp goals (assets/grasps.py), its layout and loading (assets/dataset.py) and the
builder (assets/build.py). CPU MuJoCo only; the `tiny` preset is built once per session (conftest)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import mujoco
import numpy as np
import pytest

from assets import build, dataset, grasps, object_set, scene


def test_tiny_goals_are_well_formed(tiny_data):
    g = tiny_data.goals
    assert tiny_data.num_goals >= 2 and len(tiny_data.objects) >= 2, tiny_data.meta["goal_yield"]
    np.testing.assert_allclose(np.linalg.norm(g["obj_quat"], axis=1), 1.0, atol=1e-5)
    model = scene.build_grasp_model(tiny_data.objects[0])
    lo = np.array([model.joint(scene.HAND_PREFIX + j).range[0] for j in scene.HAND_JOINTS])
    hi = np.array([model.joint(scene.HAND_PREFIX + j).range[1] for j in scene.HAND_JOINTS])
    assert np.all(g["hand_joints"] >= lo - 1e-3) and np.all(g["hand_joints"] <= hi + 1e-3)
    assert np.all(g["hold_ctrl"] >= model.actuator_ctrlrange[:, 0] - 1e-6)
    assert np.all(g["hold_ctrl"] <= model.actuator_ctrlrange[:, 1] + 1e-6)
    finger = [scene.HAND_JOINTS.index(j) for j in scene.FINGER_JOINTS]
    np.testing.assert_array_equal(g["finger_joints"], g["hand_joints"][:, finger])
    assert g["hand_points"].shape == (tiny_data.num_goals, dataset.NUM_HAND_POINTS, 3)
    # the hand's points lie around the palm; the object's, placed by the goal pose, lie near them
    for k in range(tiny_data.num_goals):
        obj = tiny_data.objects[g["object_id"][k]]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, g["obj_quat"][k].astype(float))
        placed = obj.points @ rot.reshape(3, 3).T + g["obj_pos"][k]
        gap = np.min(np.linalg.norm(placed[:, None] - g["hand_points"][k][None], axis=-1))
        assert gap < 0.01, (obj.name, gap)
    labels = {o.name: {p.label for p in o.parts} for o in tiny_data.objects}
    for k in range(tiny_data.num_goals):
        assert g["part"][k] in labels[tiny_data.objects[g["object_id"][k]].name]
    assert tiny_data.meta["num_goals"] == tiny_data.num_goals


def test_every_stored_goal_is_valid_when_rechecked(tiny_data):
    g = tiny_data.goals
    for k in range(tiny_data.num_goals):
        synth = grasps.GraspSynthesizer(tiny_data.objects[g["object_id"][k]])
        report = synth.recheck(g["obj_pos"][k], g["obj_quat"][k], g["hand_joints"][k], g["hold_ctrl"][k])
        assert report["valid"], report
        assert report["penetration"] <= grasps.MAX_PENETRATION
        assert len(report["tips"]) >= grasps.MIN_FINGERTIPS and "C_thdistal" in report["tips"]


def test_split_is_stratified_and_disjoint(tiny_data):
    cats = ["mug"] * 20 + ["pen"] * 4 + ["ball"]
    split = dataset.split_objects(cats, seed=3)
    assert (split[:20] == "train").sum() == 14  # 70/30 with at least 10 instances
    assert (split[20:24] == "train").sum() == 2  # 50/50 below that
    assert set(split) <= {"train", "test"}
    np.testing.assert_array_equal(split, dataset.split_objects(cats, seed=3))
    # goals follow their object: no object has goals in both splits
    gs = tiny_data.goal_split()
    for o in np.unique(tiny_data.goals["object_id"]):
        assert len(set(gs[tiny_data.goals["object_id"] == o])) == 1


def test_synthesis_is_deterministic_by_seed(tmp_path):
    obj, _ = object_set.sample_object("knife", 0, seed=0)
    preset = build.Preset(per_category=1, goals_per_intent=1, max_attempts=40)
    runs = []
    for i, seed in enumerate([5, 5, 6]):
        (tmp_path / f"p{i}").mkdir()
        runs.append(build._object_goals(0, obj, "knife", seed, preset, tmp_path / f"p{i}"))
    for k in dataset.GOAL_FIELDS:
        if k != "object_id":
            np.testing.assert_array_equal(runs[0][k], runs[1][k])
    assert int(runs[0]["attempts"]) != int(runs[2]["attempts"]) or not np.array_equal(runs[0]["obj_pos"],
                                                                                        runs[2]["obj_pos"])


def test_build_resumes_from_partial_results(tmp_path, monkeypatch):
    obj, _ = object_set.sample_object("knife", 0, seed=0)
    preset = build.Preset(per_category=1, goals_per_intent=1, max_attempts=20)
    first = build._object_goals(0, obj, "knife", 0, preset, tmp_path)

    def refuse(*args, **kwargs):
        raise AssertionError("a finished object was synthesised again")

    monkeypatch.setattr(grasps, "GraspSynthesizer", refuse)
    again = build._object_goals(0, obj, "knife", 0, preset, tmp_path)
    np.testing.assert_array_equal(first["obj_pos"], again["obj_pos"])


def test_partial_results_of_another_build_are_not_reused(tmp_path, monkeypatch, capsys):
    """build() resumes from .partial only where its build.json names the same preset, seed, code and MuJoCo
    version; other goals there (an older synthesis, another seed) are dropped, not mixed in."""
    made = []

    def record(index, obj, category, seed, preset, partial_dir):
        made.append(index)
        path = partial_dir / f"{index:05d}_{obj.name}.npz"
        assert not path.exists(), "a goal file of another build was reused"
        dataset.write_npz(path, {"attempts": np.int64(1)})
        raise KeyboardInterrupt  # stop after the first object: what is left is a partial build

    monkeypatch.setattr(build, "_object_goals", record)
    root = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        build.build("tiny", root, workers=1, progress=False)
    stamp = json.loads((root / ".partial" / "build.json").read_text())
    assert stamp["preset"] == "tiny" and stamp["sources"] == build.source_digest() and made == [0]
    # the same build again: the stamp matches and the finished object's file stays
    def stop(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(build, "_object_goals", stop)
    with pytest.raises(KeyboardInterrupt):
        build.build("tiny", root, workers=1, progress=False)
    assert len(list((root / ".partial").glob("*.npz"))) == 1
    # another code version: the partial is dropped before anything is made
    dataset.write_json(root / ".partial" / "build.json", dict(stamp, sources="0" * 16))
    capsys.readouterr()
    monkeypatch.setattr(build, "_object_goals", record)
    made.clear()
    with pytest.raises(KeyboardInterrupt):
        build.build("tiny", root, workers=1, progress=False)
    assert "starting afresh" in capsys.readouterr().out and made == [0]


def test_broken_files_give_clear_errors(tmp_path, tiny_data):
    root = tmp_path / "ds"
    shutil.copytree(tiny_data.root, root)
    data = (root / "goals.npz").read_bytes()
    (root / "goals.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(dataset.DatasetError, match="goals.npz.*(truncated|corrupt)"):
        dataset.load(root)
    (root / "goals.npz").write_bytes(data)
    dataset.load(root)
    meta = json.loads((root / "meta.json").read_text())
    (root / "meta.json").write_text(json.dumps(dict(meta, schema_version=99)))
    with pytest.raises(dataset.DatasetError, match="schema version 99"):
        dataset.load(root)
    (root / "meta.json").unlink()
    with pytest.raises(dataset.DatasetError, match="not a data set"):
        dataset.load(root)
    goals = dict(tiny_data.goals)
    goals["obj_quat"] = goals["obj_quat"][:, :3]
    with pytest.raises(dataset.DatasetError, match="obj_quat"):
        dataset.check_goals(goals)


def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
    target = tmp_path / "goals.npz"

    def crash(f, **arrays):
        f.write(b"half a file")
        raise OSError("No space left on device")

    monkeypatch.setattr(np, "savez", crash)
    with pytest.raises(OSError, match="No space"):
        dataset.write_npz(target, {"a": np.zeros(3)})
    assert list(tmp_path.iterdir()) == []


def test_data_argument_names_a_preset_or_a_directory(tiny_data, tmp_path):
    data, name = build.load(str(tiny_data.root))
    assert data.num_goals == tiny_data.num_goals and name == tiny_data.root.resolve().name
    with pytest.raises(dataset.DatasetError, match="neither a preset .* nor a directory"):
        build.load(str(tmp_path / "nowhere"))


def test_content_digest_names_the_content_not_the_path(tiny_data, tmp_path):
    copy = dataset.load(shutil.copytree(tiny_data.root, tmp_path / "copy"))
    digest = dataset.content_digest(tiny_data)
    assert dataset.content_digest(copy) == digest
    moved = dataclasses.replace(copy, goals=dict(copy.goals, obj_pos=copy.goals["obj_pos"] + 1e-3))
    assert dataset.content_digest(moved) != digest
    # a record names its data set by directory, or elsewhere by digest; one without either is refused elsewhere
    assert dataset.made_from(copy, {"data_root": str(copy.root.resolve())}) and dataset.made_from(copy, {})
    assert dataset.made_from(copy, {"data_root": "/elsewhere", "data_digest": digest})
    assert not dataset.made_from(moved, {"data_root": "/elsewhere", "data_digest": digest})
    assert not dataset.made_from(copy, {"data_root": "/elsewhere"})


def test_subset_keeps_the_chosen_objects_and_all_their_goals(tiny_data, tmp_path):
    """dataset.subset (how assets/first/data was made from the default data set): the chosen objects with
    their splits and every goal of theirs, field for field, goal ids renumbered and the old ones recorded."""
    names = [tiny_data.objects[i].name for i in (0, len(tiny_data.objects) - 1)]
    sub = dataset.load(dataset.subset(tiny_data, names, tmp_path / "sub", preset="mine"))
    assert [o.name for o in sub.objects] == names
    old = np.array(sub.meta["source_goal_ids"])
    assert np.isin(tiny_data.goals["object_id"][old], [0, len(tiny_data.objects) - 1]).all()
    assert sub.num_goals == len(old) == np.isin(tiny_data.goals["object_id"], [0, len(tiny_data.objects) - 1]).sum()
    for k in dataset.GOAL_FIELDS.keys() - {"object_id"}:
        np.testing.assert_array_equal(sub.goals[k], tiny_data.goals[k][old])
    assert (sub.goal_split() == tiny_data.goal_split()[old]).all()
    assert sub.meta["preset"] == "mine" and sub.meta["source"]["digest"] == dataset.content_digest(tiny_data)
    assert sub.meta["num_train_goals"] + sub.meta["num_test_goals"] == sub.num_goals
    with pytest.raises(dataset.DatasetError, match="has no object called nothing"):
        dataset.subset(tiny_data, ["nothing"], tmp_path / "none")
