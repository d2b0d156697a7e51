"""assets/authors_format.py: the authors' goal files read back into our fields.

The fixture is written in the authors' format (a metainfo CSV and one JSON per goal, as their
src/tasks/dataset.py reads them) from known Shadow joint values, so every mapping is checked against
numbers chosen here; the joint signs are also checked against the authors' URDF kinematics.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from assets import authors_format as af
from assets import dataset, scene

COLUMNS = ["code", "pose", "category", "intent", "filepath", "max_length", "min_length", "cluster", "split"]
QUAT_XYZW = (0.1, 0.2, 0.3, math.sqrt(1 - 0.14))  # unit, w last as the authors store it


def _joints(**values) -> dict:
    return {name: float(values.get(name, 0.0)) for name in af.SHADOW_JOINTS}


# Known values: rh_FFJ4 and rh_THJ2/THJ1 flip sign, rh_FFJ3 = -0.1 and rh_THJ1 = -0.1 leave our ranges.
GOAL_A = _joints(rh_WRJ2=0.1, rh_FFJ4=0.2, rh_FFJ3=-0.1, rh_FFJ2=0.8, rh_FFJ1=0.7, rh_MFJ4=-0.15, rh_RFJ4=0.15,
                 rh_LFJ5=0.4, rh_LFJ4=0.1, rh_THJ5=0.6, rh_THJ4=1.0, rh_THJ3=0.1, rh_THJ2=0.3, rh_THJ1=0.5)
GOAL_B = _joints(rh_FFJ3=1.2, rh_THJ1=-0.1)
GOAL_C = _joints(rh_MFJ3=0.9, rh_MFJ2=0.6, rh_MFJ1=0.6)


def _write_goal(path, joints, pos=(0.01, -0.06, 0.08), quat=QUAT_XYZW):
    path.parent.mkdir(parents=True, exist_ok=True)
    pose = {"position": dict(zip("xyz", pos, strict=True)), "quaternion": dict(zip("xyzw", quat, strict=True))}
    path.write_text(json.dumps({"joints": joints, "object_pose_wrt_palm": pose}))


def _write_csv(path, rows, columns=COLUMNS):
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


@pytest.fixture
def authors_dir(tmp_path):
    """The authors' layout: data/<metainfo>.csv, its filepaths relative to the repository root."""
    goals = [("mug_s101", "000123_use_s10101", "mug", "use", GOAL_A, 3, "train"),
             ("mug_s101", "000456_liftup_s10101", "mug", "liftup", GOAL_B, 7, "train"),
             ("knife_s325", "001583_handover_another_s20325", "knife", "handover", GOAL_C, 19, "test")]
    rows = []
    for code, pose, category, intent, joints, cluster, split in goals:
        rel = f"data/oakink_shadow_dataset_valid_force_noise_accept_1/{code}/{pose}.json"
        _write_goal(tmp_path / rel, joints)
        rows.append(dict(code=code, pose=pose, category=category, intent=intent, filepath=rel, max_length=0.2,
                         min_length=0.05, cluster=cluster, split=split))
    _write_csv(tmp_path / "data" / "oakink_filtered_metainfo.csv", rows)
    return tmp_path


def _load(root, **kw):
    with pytest.warns(UserWarning, match="centre of mass"):
        return af.load_authors_goals(root / "data" / "oakink_filtered_metainfo.csv", **kw)


def _ours(goals, name, i=0):
    return float(goals["hand_joints"][i, scene.HAND_JOINTS.index(name)])


def test_reads_the_authors_format(authors_dir):
    out = _load(authors_dir)
    g = out.goals
    assert set(g) == set(dataset.GOAL_FIELDS) and out.num_goals == 3
    # names, order, signs (rh_XJn -> XJ(n-1); FF/MF abduction and the thumb's last two joints flip)
    assert _ours(g, "FFJ3") == pytest.approx(-0.2) and _ours(g, "MFJ3") == pytest.approx(0.15)
    assert _ours(g, "RFJ3") == pytest.approx(0.15) and _ours(g, "LFJ4") == pytest.approx(0.4)
    assert _ours(g, "LFJ3") == pytest.approx(0.1) and _ours(g, "FFJ1") == pytest.approx(0.8)
    assert _ours(g, "FFJ0") == pytest.approx(0.7) and _ours(g, "THJ4") == pytest.approx(0.6)
    assert _ours(g, "THJ3") == pytest.approx(1.0) and _ours(g, "THJ2") == pytest.approx(0.1)
    assert _ours(g, "THJ1") == pytest.approx(-0.3) and _ours(g, "THJ0") == pytest.approx(-0.5)
    assert _ours(g, "MFJ2", 2) == pytest.approx(0.9) and _ours(g, "MFJ0", 2) == pytest.approx(0.6)
    # out of range: rh_FFJ3 = -0.1 -> FFJ2 0; rh_THJ1 = -0.1 -> THJ0 = +0.1 -> 0; wrist zeroed, not clipped
    assert _ours(g, "FFJ2") == 0.0 and _ours(g, "THJ0", 1) == 0.0 and _ours(g, "FFJ2", 1) == pytest.approx(1.2)
    assert _ours(g, "WRJ1") == 0.0
    assert out.num_clipped == 2 and out.clipped_per_joint == {"FFJ2": 1, "THJ0": 1}
    # the 18 and 20 joint fields are slices of the 24
    idx = {j: i for i, j in enumerate(scene.HAND_JOINTS)}
    np.testing.assert_array_equal(g["finger_joints"], g["hand_joints"][:, [idx[j] for j in scene.FINGER_JOINTS]])
    np.testing.assert_array_equal(g["hold_ctrl"], g["hand_joints"][:, [idx[j] for j in scene.HAND_ACTUATED]])
    # quaternion (x, y, z, w) -> (w, x, y, z); position unchanged (identity palm transform, no COM offsets)
    np.testing.assert_allclose(g["obj_quat"], np.tile([QUAT_XYZW[3], *QUAT_XYZW[:3]], (3, 1)), atol=1e-6)
    np.testing.assert_allclose(g["obj_pos"], np.tile([0.01, -0.06, 0.08], (3, 1)), atol=1e-7)
    assert not out.com_corrected
    # intents, objects, CSV columns
    assert [dataset.INTENTS[i] for i in g["intent"]] == ["use", "lift_up", "hand_over"]
    assert out.object_codes == ["mug_s101", "knife_s325"] and out.object_categories == ["mug", "knife"]
    assert g["object_id"].tolist() == [0, 0, 1] and out.object_split == ["train", "test"]
    assert out.cluster.tolist() == [3, 7, 19] and out.split.tolist() == ["train", "train", "test"]
    assert out.pose[2] == "001583_handover_another_s20325" and g["part"].tolist() == ["", "", ""]
    # GOAL_A's first finger (middle 0.8, distal 0.7) breaks our distal coupling; nothing else does
    assert out.coupling_mismatches == 1
    assert out.hand_points_computed and g["hand_points"].shape == (3, dataset.NUM_HAND_POINTS, 3)


def test_wrist_kept_on_request_and_com_offsets(authors_dir):
    offsets = {"mug_s101": (0.0, 0.0, 0.02), "knife_s325": (0.01, 0.0, 0.0)}
    out = af.load_authors_goals(authors_dir / "data" / "oakink_filtered_metainfo.csv", keep_wrist=True,
                                com_offsets=offsets, compute_hand_points=False)
    assert _ours(out.goals, "WRJ1") == pytest.approx(0.1) and out.com_corrected
    q = np.array([QUAT_XYZW[3], *QUAT_XYZW[:3]])
    rot = af._quat_to_mat(q)
    expect = np.array([0.01, -0.06, 0.08]) + rot @ np.array(offsets["knife_s325"])
    np.testing.assert_allclose(out.goals["obj_pos"][2], expect, atol=1e-7)
    assert not out.goals["hand_points"].any() and not out.hand_points_computed
    with pytest.raises(af.AuthorsFormatError, match="com_offsets lacks"):
        af.load_authors_goals(authors_dir / "data" / "oakink_filtered_metainfo.csv",
                              com_offsets={"mug_s101": (0, 0, 0)}, compute_hand_points=False)


def test_skipcode_and_root(authors_dir):
    skip = authors_dir / "skip.csv"
    _write_csv(skip, [{"code": "mug_s101", "ret_code": 1}, {"code": "knife_s325", "ret_code": 0}], ["code", "ret_code"])
    out = _load(authors_dir, skipcode_csv=skip, compute_hand_points=False)
    assert out.object_codes == ["knife_s325"] and out.num_goals == 1
    # a CSV away from the repository layout finds its goal files only through root=
    moved = authors_dir / "a" / "b" / "elsewhere.csv"
    moved.parent.mkdir(parents=True)
    moved.write_text((authors_dir / "data" / "oakink_filtered_metainfo.csv").read_text())
    with pytest.raises(af.AuthorsFormatError, match="pass root="):
        af.load_authors_goals(moved, compute_hand_points=False)
    with pytest.warns(UserWarning, match="centre of mass"):
        assert af.load_authors_goals(moved, root=authors_dir, compute_hand_points=False).num_goals == 3


def test_joint_signs_match_the_authors_kinematics():
    """With JOINT_MAP applied, our fingertips (MuJoCo) land where the authors' URDF puts theirs; flipping the
    sign of any one finger joint moves a fingertip by more than 1 cm (15 to 58 mm), so every sign is tested."""
    rng = np.random.default_rng(0)
    ranges = af.joint_ranges()
    for _ in range(20):
        ours = rng.uniform(ranges[:, 0], ranges[:, 1])
        shadow = dict(zip(af.SHADOW_JOINTS, af.ours_to_shadow(ours), strict=True))
        err = np.linalg.norm(af.shadow_fingertip_positions(shadow) - af.fingertip_positions(ours), axis=1)
        assert err.max() < 3e-3, err  # the models' palms differ by <= 1.7 mm at the little finger
    for i, name in enumerate(af.SHADOW_JOINTS):
        if name.startswith("rh_WR"):
            continue  # the wrist is above the palm frame: it moves no fingertip in it
        # thumb bent at THJ4: straight, it lies along the THJ5 axis, which then moves nothing
        shadow = _joints(**{"rh_THJ4": 0.6, name: 0.3})
        ours = af.shadow_to_ours(shadow)
        good = np.linalg.norm(af.shadow_fingertip_positions(shadow) - af.fingertip_positions(ours), axis=1)
        ours[i] = -ours[i]
        bad = np.linalg.norm(af.shadow_fingertip_positions(shadow) - af.fingertip_positions(ours), axis=1)
        assert good.max() < 3e-3 and bad.max() > 1e-2, name


def test_hand_points_follow_the_fingers():
    sampler = af.HandSurfaceSampler()
    open_hand = sampler(np.zeros(24))
    closed = np.zeros(24)
    for f in ("FF", "MF", "RF", "LF"):
        for j in ("J2", "J1", "J0"):
            closed[scene.HAND_JOINTS.index(f + j)] = 1.2
    fist = sampler(closed)
    assert open_hand.shape == (dataset.NUM_HAND_POINTS, 3) and np.isfinite(fist).all()
    assert open_hand[:, 2].max() > 0.18 > fist[:, 2].max()  # fingertips at z 0.19 open, curled in a fist
    assert fist[:, 1].min() < open_hand[:, 1].min() - 0.03  # curled towards the palm side (-y)
    np.testing.assert_array_equal(sampler(np.zeros(24)), open_hand)  # deterministic


@pytest.mark.parametrize("case, match", [
    ("missing_column", r"missing column\(s\) \['cluster'\]"),
    ("missing_json", r"goal file .* is found under none of"),
    ("wrong_key", r"lacks key 'object_pose_wrt_palm'"),
    ("missing_joint", r"lacks key 'rh_THJ1'"),
    ("non_unit_quat", r"quaternion has norm 1\.5"),
    ("bad_intent", r"intent 'grab' is none of"),
    ("bad_split", r"split 'val' is not train or test"),
])
def test_malformed_files_give_one_clear_error(authors_dir, case, match):
    csv_path = authors_dir / "data" / "oakink_filtered_metainfo.csv"
    rows = list(csv.DictReader(open(csv_path)))
    goal = authors_dir / rows[0]["filepath"]
    columns = COLUMNS
    if case == "missing_column":
        columns = [c for c in COLUMNS if c != "cluster"]
    elif case == "missing_json":
        rows[1]["filepath"] = "data/nowhere/x.json"
    elif case == "wrong_key":
        goal.write_text(json.dumps({"joints": GOAL_A, "object_pose": {}}))
    elif case == "missing_joint":
        _write_goal(goal, {k: v for k, v in GOAL_A.items() if k != "rh_THJ1"})
    elif case == "non_unit_quat":
        _write_goal(goal, GOAL_A, quat=(0.0, 0.0, 0.0, 1.5))
    elif case == "bad_intent":
        rows[0]["intent"] = "grab"
    elif case == "bad_split":
        rows[2]["split"] = "val"
    _write_csv(csv_path, rows, columns)
    with pytest.raises(af.AuthorsFormatError, match=match) as info:
        af.load_authors_goals(csv_path, compute_hand_points=False)
    message = str(info.value)
    assert ("oakink_filtered_metainfo.csv" in message or goal.name in message) and "\n" not in message
