"""Which goals can be met with the object resting on the table: a geometric check of a data set.

A goal fixes the object's pose in the palm frame and the finger joints (assets/grasps.py); in the env the
object starts on the table, and success asks only for that relative pose and those joints (env.py). If, in
every pose in which the object rests stably on the table, the hand at the goal would reach below the table
top (the fingers wrapped under a pen lying flat), the goal can be met only with the object lifted off the
table, which a policy must discover on its own: such goals are far harder. The paper's goals are
validated by the same hold-under-gravity test as ours and carry no such check; this module measures how
many of ours need the lift, so that a single-goal experiment can start from one that does not.

    python -m assets.reachability --data default --out results/reachability_default.json

For each goal, over the object's stable resting poses (trimesh.poses.compute_stable_poses on the convex hull
of its point cloud, the centre of mass at the object frame's origin, each pose with the probability that a
random drop ends in it), the clearance of a pose is the height of the hand's lowest point (the goal's
hand_points) above the object's lowest point, the table top. A goal is reachable at rest if some pose has a
clearance of at least -3 mm (the data set's penetration tolerance, grasps.MAX_PENETRATION). Reported per
goal: the best clearance, the clearance at the object's nominal orientation (where env.py starts 20% of
resets), the drop probability of the reachable poses, and the share of env resets that start in a reachable
pose; per category, the share of reachable goals.
The arm's reach and the wrist's limits are not checked: a goal reachable here may still be out of the
arm's workspace in a given resting pose.

`--edge` also checks each goal with the object resting at the table's edge (its centre of mass EDGE_MARGIN
inside it, at any yaw): hand points beyond the edge may then reach below the top, as they can in the authors'
scene, where the hand collides with the table's box; in ours the hand collides with the table-top plane
(assets/scene.py), so this is what a box for the hand would add.
"""

from __future__ import annotations

import collections
import dataclasses
import pathlib

import numpy as np
import trimesh
import tyro
from scipy.spatial.transform import Rotation

from assets import build, dataset, grasps

TOLERANCE = grasps.MAX_PENETRATION  # m: a clearance above -TOLERANCE counts as clear of the table
NOMINAL_SHARE = 0.2  # share of env resets at the nominal orientation (env.EnvConfig.nominal_orientation_prob)


@dataclasses.dataclass(frozen=True)
class RestingPoses:
    """An object's stable resting orientations on a horizontal plane."""

    rotations: np.ndarray  # (P, 3, 3) object frame -> world (any yaw; heights do not depend on it)
    probability: np.ndarray  # (P,) chance that a random drop comes to rest in each


def resting_poses(points: np.ndarray) -> RestingPoses:
    """The stable resting poses of an object given by its surface points (its frame at the centre of mass)."""
    hull = trimesh.convex.convex_hull(np.asarray(points, np.float64))
    transforms, probability = trimesh.poses.compute_stable_poses(hull, center_mass=np.zeros(3), threshold=0.0)
    return RestingPoses(rotations=np.asarray(transforms)[:, :3, :3], probability=np.asarray(probability))


def hand_in_object_frame(hand_points: np.ndarray, obj_pos: np.ndarray, obj_quat: np.ndarray) -> np.ndarray:
    """The goal's hand points (palm frame) in the object frame: R^T (h - t), (R, t) the object in the palm."""
    w, x, y, z = np.asarray(obj_quat, np.float64)
    rot = Rotation.from_quat([x, y, z, w]).as_matrix()
    return (np.asarray(hand_points, np.float64) - np.asarray(obj_pos, np.float64)) @ rot


def clearances(points: np.ndarray, hand: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """(P,) height of the hand's lowest point above the object's lowest point, the object at each rotation.

    Args:
        points: (N, 3) object surface points, object frame.
        hand: (M, 3) hand points at the goal, object frame (hand_in_object_frame).
        rotations: (P, 3, 3) object frame -> world.
    """
    height = lambda p: np.einsum("pj,nj->pn", rotations[:, 2], p)  # world z of each point, per rotation
    return height(hand).min(axis=1) - height(points).min(axis=1)


EDGE_MARGIN = 0.01  # m: the centre of mass this far inside the table's edge (the object still rests on the table)
EDGE_YAWS = 72  # yaws tried at the edge (every 5 degrees)


def edge_clearances(points: np.ndarray, hand: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """(P,) the best clearance over yaws of each resting pose with the object at the table's edge: the lowest
    of the hand points above the table (not beyond the edge) over the object's lowest point. The edge is the
    line x = 0, the table at x < 0, the centre of mass at x = -EDGE_MARGIN; 1 m where every hand point is
    beyond the edge. Arguments as clearances'."""
    yaw = np.linspace(0.0, 2 * np.pi, EDGE_YAWS, endpoint=False)
    world = lambda p: np.einsum("pij,nj->pni", rotations, p)  # (P, N, 3) each point at each rotation, no yaw
    h, low = world(hand), world(points)[..., 2].min(axis=1)  # (P, M, 3), (P,)
    x = np.cos(yaw)[None, :, None] * h[:, None, :, 0] - np.sin(yaw)[None, :, None] * h[:, None, :, 1]
    over = x - EDGE_MARGIN < 0  # (P, Y, M): above the table top's footprint
    z = np.where(over, h[:, None, :, 2], np.inf).min(axis=2)  # lowest point over the table
    return np.where(np.isfinite(z), z - low[:, None], 1.0).max(axis=1)


@dataclasses.dataclass(frozen=True)
class GoalReach:
    best: float  # m, largest clearance over the resting poses
    nominal: float  # m, clearance at the nominal orientation (identity)
    reachable_probability: float  # drop probability of the resting poses with clearance >= -TOLERANCE
    edge: float | None = None  # m, largest clearance at the table's edge (edge_clearances; None: not checked)

    @property
    def reachable(self) -> bool:
        return self.best >= -TOLERANCE

    @property
    def reset_share(self) -> float:
        """Share of env resets that start in a reachable resting pose (NOMINAL_SHARE at the nominal
        orientation, the rest dropped at a uniformly random one)."""
        return NOMINAL_SHARE * (self.nominal >= -TOLERANCE) + (1 - NOMINAL_SHARE) * self.reachable_probability


def goal_reach(points, hand_points, obj_pos, obj_quat, poses: RestingPoses | None = None,
               edge: bool = False) -> GoalReach:
    """Whether one goal can be met with its object resting on the table (module docstring); `edge`: also at
    the table's edge."""
    points = np.asarray(points, np.float64)
    poses = resting_poses(points) if poses is None else poses
    hand = hand_in_object_frame(hand_points, obj_pos, obj_quat)
    c = clearances(points, hand, poses.rotations)
    nominal = float(clearances(points, hand, np.eye(3)[None])[0])
    return GoalReach(best=float(c.max()), nominal=nominal,
                     reachable_probability=float(poses.probability[c >= -TOLERANCE].sum()),
                     edge=float(edge_clearances(points, hand, poses.rotations).max()) if edge else None)


def dataset_reach(data: dataset.Dataset, edge: bool = False) -> list[GoalReach]:
    """goal_reach for every goal of a data set (resting poses computed once per object)."""
    poses = {}
    out = []
    for i in range(data.num_goals):
        o = int(data.goals["object_id"][i])
        if o not in poses:
            poses[o] = resting_poses(data.objects[o].points)
        out.append(goal_reach(data.objects[o].points, data.goals["hand_points"][i], data.goals["obj_pos"][i],
                              data.goals["obj_quat"][i], poses[o], edge))
    return out


MAX_REST_POSES = 8  # the most reachable resting poses per goal that tasks.TaskSet keeps (the likeliest)


def reachable_rest_poses(data: dataset.Dataset, max_poses: int = MAX_REST_POSES) -> tuple[np.ndarray, np.ndarray]:
    """Each goal's resting poses from which it is reachable at rest (clearance >= -TOLERANCE), for the env's
    start curriculum (env.EnvConfig.rest_start_prob): (G, R, 4) orientations as w, x, y, z quaternions (object
    frame -> world, before any yaw) and (G, R) their drop probabilities, the likeliest `max_poses` per goal; a
    goal with fewer poses has zero-probability rows (identity), one with none only those."""
    poses: dict[int, RestingPoses] = {}
    quat = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (data.num_goals, max_poses, 1))
    prob = np.zeros((data.num_goals, max_poses))
    for i in range(data.num_goals):
        o = int(data.goals["object_id"][i])
        if o not in poses:
            poses[o] = resting_poses(data.objects[o].points)
        hand = hand_in_object_frame(data.goals["hand_points"][i], data.goals["obj_pos"][i], data.goals["obj_quat"][i])
        ok = np.flatnonzero(clearances(np.asarray(data.objects[o].points, np.float64), hand, poses[o].rotations)
                            >= -TOLERANCE)
        ok = ok[np.argsort(-poses[o].probability[ok], kind="stable")][:max_poses]
        if len(ok):
            x, y, z, w = Rotation.from_matrix(poses[o].rotations[ok]).as_quat().T
            quat[i, :len(ok)] = np.stack([w, x, y, z], -1)
            prob[i, :len(ok)] = poses[o].probability[ok]
    return quat, prob


def report(data: dataset.Dataset, reach: list[GoalReach]) -> dict:
    """Summary (overall, per split and per category) and per-goal rows, JSON-ready."""
    split = data.goal_split()
    category = np.array([data.objects[o].category for o in data.goals["object_id"]])
    ok = np.array([r.reachable for r in reach])
    by_category = collections.defaultdict(list)
    for c, r in zip(category, ok, strict=True):
        by_category[str(c)].append(bool(r))
    rep = {
        "data_root": str(data.root.resolve()), "tolerance_m": TOLERANCE, "num_goals": len(reach),
        "reachable": float(ok.mean()) if len(ok) else 0.0,
        "reachable_by_split": {s: float(ok[split == s].mean()) for s in ("train", "test") if np.any(split == s)},
        "reachable_by_category": {c: {"share": float(np.mean(v)), "goals": len(v)}
                                  for c, v in sorted(by_category.items())},
        "goals": [{"goal": i, "object": data.objects[int(data.goals["object_id"][i])].name,
                   "part": str(data.goals["part"][i]), "split": str(split[i]), "reachable": r.reachable,
                   "best_clearance_m": round(r.best, 4), "nominal_clearance_m": round(r.nominal, 4),
                   "reachable_probability": round(r.reachable_probability, 4),
                   "reset_share": round(r.reset_share, 4)}
                  | ({} if r.edge is None else {"edge_clearance_m": round(r.edge, 4)}) for i, r in enumerate(reach)],
    }
    if reach and reach[0].edge is not None:
        at_edge = np.array([r.edge >= -TOLERANCE for r in reach])
        rep["edge_margin_m"] = EDGE_MARGIN
        rep["reachable_at_edge"] = float(at_edge.mean())
        rep["reachable_at_edge_by_split"] = {s: float(at_edge[split == s].mean()) for s in ("train", "test")
                                             if np.any(split == s)}
    return rep


@dataclasses.dataclass
class Args:
    data: str = "default"
    """A preset name (built if missing) or a data set directory."""
    out: str = ""
    """Where to write the JSON report ('' to only print the summary)."""
    top: int = 10
    """Also print this many training goals whose env resets most often start in a reachable resting pose."""
    edge: bool = False
    """Also check every goal with the object at the table's edge (module docstring; minutes, not seconds)."""


def main(args: Args) -> dict:
    data, _ = build.load(args.data)
    rep = report(data, dataset_reach(data, args.edge))
    print(f"{rep['num_goals']} goals; reachable with the object at rest on the table: {100 * rep['reachable']:.1f}% "
          + ", ".join(f"({s} {100 * v:.1f}%)" for s, v in rep["reachable_by_split"].items()))
    if args.edge:
        print(f"at the table's edge, the hand free below the top beyond it: {100 * rep['reachable_at_edge']:.1f}% "
              + ", ".join(f"({s} {100 * v:.1f}%)" for s, v in rep["reachable_at_edge_by_split"].items()))
    print("| category | goals | reachable at rest |\n| --- | --- | --- |")
    for c, v in rep["reachable_by_category"].items():
        print(f"| {c} | {v['goals']} | {100 * v['share']:.0f}% |")
    train = sorted((g for g in rep["goals"] if g["split"] == "train"),
                   key=lambda g: (-g["reset_share"], -g["best_clearance_m"]))
    for g in train[:args.top]:
        print(f"goal {g['goal']} ({g['object']}, {g['part']}): {100 * g['reset_share']:.0f}% of resets start "
              f"reachable; clearance {100 * g['nominal_clearance_m']:.1f} cm nominal, "
              f"{100 * g['best_clearance_m']:.1f} cm best")
    if args.out:
        pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        dataset.write_json(pathlib.Path(args.out), rep)
        print(f"wrote {args.out}")
    return rep


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except dataset.DatasetError as e:
        raise SystemExit(str(e)) from None
