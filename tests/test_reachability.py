"""assets/reachability.py: clearances of known shapes, the palm -> object transform, the data set report."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import env as E
from assets import reachability as R

HALF = np.array([0.05, 0.03, 0.01])  # a flat box: resting on its large face is the likeliest pose


@pytest.fixture(scope="module")
def box_points():
    points, _ = trimesh.sample.sample_surface(trimesh.creation.box(extents=2 * HALF), 2000, seed=0)
    return np.asarray(points)


def to_palm(hand_obj, rot, pos):
    """Hand points given in the object frame -> the palm frame, the object at (rot, pos) in the palm; and the
    goal's quaternion (w, x, y, z)."""
    x, y, z, w = rot.as_quat()
    return hand_obj @ rot.as_matrix().T + pos, np.array([w, x, y, z])


def test_hand_above_the_box_is_reachable(box_points):
    hand = np.array([[0.0, 0.0, 0.05], [0.02, 0.0, 0.06]])  # over the box's +z face, object frame
    rot, pos = Rotation.from_rotvec([0.3, -1.2, 2.0]), np.array([0.01, -0.08, 0.1])
    hand_palm, quat = to_palm(hand, rot, pos)
    np.testing.assert_allclose(R.hand_in_object_frame(hand_palm, pos, quat), hand, atol=1e-9)
    reach = R.goal_reach(box_points, hand_palm, pos, quat)
    # at the nominal orientation the box lies on its -z face (table at z = -0.01) and the hand's lowest point
    # is at z = 0.05: 6 cm clear; no resting pose does better
    assert reach.nominal == pytest.approx(0.06, abs=1e-3)
    assert reach.best == pytest.approx(0.06, abs=1e-3)
    assert reach.reachable
    # the poses that keep the hand up: lying on -z, or on one of the four side faces (the hand 5 cm up)
    poses = R.resting_poses(box_points)
    assert 0.5 < reach.reachable_probability < 1.0
    assert reach.reachable_probability == pytest.approx(
        poses.probability[R.clearances(box_points, hand, poses.rotations) >= -R.TOLERANCE].sum())
    assert reach.reset_share == pytest.approx(R.NOMINAL_SHARE + (1 - R.NOMINAL_SHARE) * reach.reachable_probability)


def test_hand_all_round_the_box_is_unreachable(box_points):
    # fingers all round the object (a shell of points 2 cm outside it): in every resting pose some are under it
    rng = np.random.default_rng(0)
    shell = rng.normal(size=(400, 3))
    shell = 0.07 * shell / np.linalg.norm(shell, axis=1, keepdims=True)
    reach = R.goal_reach(box_points, shell, np.zeros(3), np.array([1.0, 0, 0, 0]))
    assert not reach.reachable and reach.best < -0.01 and reach.nominal < -0.01
    assert reach.reachable_probability == 0.0 and reach.reset_share == 0.0


def test_nominal_share_is_the_envs():
    assert R.NOMINAL_SHARE == E.EnvConfig().nominal_orientation_prob


def test_report_on_the_tiny_data_set(tiny_data, tmp_path):
    out = tmp_path / "reach.json"
    rep = R.main(R.Args(data=str(tiny_data.root), out=str(out), top=3, edge=True))
    assert out.exists() and rep["num_goals"] == tiny_data.num_goals == len(rep["goals"])
    assert 0.0 <= rep["reachable"] <= 1.0
    assert sum(v["goals"] for v in rep["reachable_by_category"].values()) == tiny_data.num_goals
    assert all(g["reachable"] == (g["best_clearance_m"] >= -R.TOLERANCE - 1e-4) for g in rep["goals"])
    # at the edge the hand is only freer: no goal's clearance is lower there
    assert all(g["edge_clearance_m"] >= g["best_clearance_m"] - 1e-4 for g in rep["goals"])
    assert rep["reachable_at_edge"] >= rep["reachable"]


def test_a_grasp_round_one_end_is_reachable_lying_flat_only_at_the_edge(box_points):
    """Fingers round the box's +x end (below its bottom face too): lying flat, the likeliest pose, the hand
    is under the table top, unless the box rests at the table's edge with that end beyond it (a box table)."""
    ring = np.array([[x, y, z] for x in (0.03, 0.045, 0.06) for y in (-0.04, 0.0, 0.04) for z in (-0.02, 0.0, 0.02)
                     if abs(y) > 0.035 or abs(z) > 0.015])
    flat = np.eye(3)[None]
    assert R.clearances(box_points, ring, flat)[0] == pytest.approx(-0.01, abs=1e-3)
    assert R.edge_clearances(box_points, ring, flat)[0] == 1.0  # every hand point beyond the edge
    reach = R.goal_reach(box_points, ring, np.zeros(3), np.array([1.0, 0, 0, 0]), edge=True)
    assert reach.edge == 1.0 and reach.nominal < -R.TOLERANCE
    shell = np.random.default_rng(0).normal(size=(400, 3))  # fingers all round it: under it at the edge too
    reach = R.goal_reach(box_points, 0.07 * shell / np.linalg.norm(shell, axis=1, keepdims=True), np.zeros(3),
                         np.array([1.0, 0, 0, 0]), edge=True)
    assert reach.edge < -0.01
