"""Readers for the authors' goal data (DexFunPreGrasp, OakInk-based), converted to our goal fields.

Who needs this: a user who has the authors' retargeted OakInk grasps (their `data/` folder) and wants to
train our pipeline on them. Their format, as read by their code (GitHub `tianhaowuhz/DexFunPreGrasp`):

* a metainfo CSV (`data/oakink_filtered_metainfo.csv`) with columns
  `code, pose, category, intent, filepath, max_length, min_length, cluster, split`, one row per goal;
  `filepath` is relative to their repository root (`data/oakink_shadow_dataset_.../<code>/<pose>.json`);
  intents are `use`, `hold`, `liftup`, `handover` (`src/tasks/dataset.py`, `OakInkDataset.__init__`);
* an optional skip list (`data/oakink_skipcode.csv`, columns `code, ret_code`): codes with a non-zero
  `ret_code` are dropped, as their loader does;
* one JSON per goal: `"joints"` (24 values keyed `rh_WRJ2 ... rh_THJ1`, Shadow Robot's names, radians) and
  `"object_pose_wrt_palm"` `{"position": {x, y, z}, "quaternion": {x, y, z, w}}` (Isaac Gym's x, y, z, w
  order; `OakInkDataset.parse_pose`).

What the pose means (`src/tasks/functional_manipulation_underarm.py`): the palm is the `rh_palm` link
(`_shadow_hand_center_prim`), the object frame is the object actor's root link, and the pose is the object
frame expressed in the palm frame (`reset_idx` composes world_T_object = world_T_palm * pose). The goal's
wrist joints are never used there ("do not set wrist angle for target!!!": only `joints[:, 2:]` is applied).

Conversions done here, each with its evidence:

1. Joint names. OpenAI's ShadowHand (gymnasium-robotics, our model) numbers each finger's joints from 0,
   Shadow from 1: Shadow JN is our J(N-1), e.g. rh_FFJ4 -> FFJ3, rh_LFJ5 -> LFJ4, rh_THJ1 -> THJ0.
2. Joint signs (`JOINT_MAP`). Both models share the palm frame (below), so a joint keeps its sign exactly
   when its axis points the same way in that frame. Comparing the authors' URDF
   (`assets/shadow_robot/shadow_hand_right.urdf`; MuJoCo Menagerie's `shadow_hand/right_hand.xml` has the
   same axes) with ours (`shadow_hand/robot.xml`), at zero joints:

       Shadow (authors)  axis in palm     range            ours  axis in palm     range          sign
       rh_FFJ4, rh_MFJ4  (0, -1, 0)       [-0.349, 0.349]  J3    (0, 1, 0)        [-0.349, 0.349]  -1
       rh_RFJ4, rh_LFJ4  (0,  1, 0)       [-0.349, 0.349]  J3    (0, 1, 0)        [-0.349, 0.349]  +1
       rh_xFJ3           (1, 0, 0)        [-0.262, 1.571]  J2    (1, 0, 0)        [0, 1.571]       +1
       rh_xFJ2, rh_xFJ1  (1, 0, 0)        [0, 1.571]       J1,J0 (1, 0, 0)        [0, 1.571]       +1
       rh_LFJ5           (0.574, 0, 0.819) [0, 0.785]      LFJ4  (0.571, 0, 0.821) [0, 0.785]      +1
       rh_THJ5           (-.707, 0, -.707) [-1.047, 1.047] THJ4  (-.707, 0, -.707) [-1.047, 1.047] +1
       rh_THJ4, rh_THJ3  (.707, 0, -.707) [0,1.222],[+-.209] THJ3,THJ2 same axis  same ranges     +1
       rh_THJ2           (0, -1, 0)       [-0.698, 0.698]  THJ1  (0, 1, 0)        [-0.524, 0.524]  -1
       rh_THJ1           (0, -1, 0)       [-0.262, 1.571]  THJ0  (0, 1, 0)        [-1.571, 0]      -1
       rh_WRJ2, rh_WRJ1  (0,1,0), (1,0,0) [-.524,.175],[-.698,.489]  WRJ1, WRJ0 same  [-.489,.14],same +1

   (Shadow's thumb frames are turned 90 degrees about the thumb's long axis against OpenAI's, hence the two
   thumb flips; OpenAI's THJ0 range [-1.571, 0] is the mirror of Shadow's [0, 1.571].) No joint has an
   offset. `fingertip_positions` / `shadow_fingertip_positions` check the table end to end: with the map
   applied, the five fingertips of the two models agree to a few millimetres for any joint values
   (tests/test_authors_format.py); with one sign wrong they miss by centimetres.
3. Ranges. Values outside our model's joint ranges (Shadow's wider J3 and THJ2 ranges, THJ1 < 0, the
   wrist) are clipped to them and counted (`AuthorsGoals.num_clipped`, per joint in `clipped_per_joint`).
4. Palm frame: identity (`AUTHORS_PALM_POS`, `AUTHORS_PALM_QUAT`). Both palms sit 0.034 m above the wrist
   joint with the wrist's axes, and every joint origin on the palm matches: knuckles (0.033, 0, 0.095),
   (0.011, 0, 0.099), (-0.011, 0, 0.095) in both, the thumb base (0.034, -0.00858, 0.029) against our
   (0.034, -0.009, 0.029); fingertips at zero joints agree within 1.7 mm (little finger) and 0.4 mm
   (thumb). We are confident of this one; the constants are applied anyway, so that a different palm
   convention is a one-line change.
5. Object frame: NOT certain to be ours. Ours is the centre of mass (assets/dataset.py); theirs is the
   object's URDF link frame (Isaac Gym's root state is the link origin; their object assets set
   `override_com`, which moves only the inertial frame), i.e. the OakInk mesh frame. The axes agree (our
   objects are translated to their centre of mass, never rotated: assets/objects.py `make_object`), but
   the origin differs by the centre of mass c in the mesh frame, which needs the mesh. Pass `com_offsets`
   {code: c}; the position becomes p + R(q) c. Without it the positions are the mesh origins and
   `AuthorsGoals.com_corrected` is False (a warning says so).
6. Quaternion order: (x, y, z, w) -> (w, x, y, z). Both are Hamilton quaternions.

What our goal fields get (assets/dataset.py `GOAL_FIELDS`): `part` is "" (the authors' data names no part);
the wrist joints are set to 0 in `hand_joints` and `hold_ctrl` unless `keep_wrist` (the authors ignore them,
and our grasp model puts the palm at the world origin only with the wrist at zero); `hold_ctrl` is the
goal's own 20 actuated joints, with no squeeze added (the grasps were validated in the authors' Isaac Gym,
not in our MuJoCo); `hand_points` are sampled on our hand's meshes posed at the goal joints
(`HandSurfaceSampler`), or zeros with `hand_points_computed=False`.

One mismatch is reported, not repaired: our model couples each finger's distal joint to its middle joint
by a tendon (shared.xml `T_FFJ1c`: 0.00705 J0 - 0.00805 J1 within +-0.001), theirs has the two free.
`AuthorsGoals.coupling_mismatches` counts goal fingers that break the coupling; the distal joints are not
among the 18 joints a goal is judged on.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import pathlib
import warnings
from collections.abc import Mapping

import mujoco
import numpy as np
import trimesh

from assets import dataset, scene
from assets import objects as objects_lib

# ------------------------------------------------------------------------------------------------------
# The authors' format

REQUIRED_COLUMNS = ("code", "pose", "category", "intent", "filepath", "cluster", "split")
# The authors' intent names (metainfo CSV) -> ours (dataset.INTENTS), compared after lower-casing and
# dropping "_", "-" and spaces, so that our own spellings are accepted too.
INTENT_NAMES = {"use": "use", "hold": "hold", "liftup": "lift_up", "handover": "hand_over"}
SPLITS = ("train", "test")
QUAT_NORM_TOL = 1e-3  # a stored unit quaternion printed to a few digits is this close to norm 1

# (the authors' Shadow name, our name, sign): q_ours = sign * q_shadow. Module docstring, item 2, for why.
# The Shadow order is the authors' own (OakInkDataset.dof_names); ours is scene.HAND_JOINTS.
JOINT_MAP = (
    ("rh_WRJ2", "WRJ1", 1), ("rh_WRJ1", "WRJ0", 1),
    ("rh_FFJ4", "FFJ3", -1), ("rh_FFJ3", "FFJ2", 1), ("rh_FFJ2", "FFJ1", 1), ("rh_FFJ1", "FFJ0", 1),
    ("rh_MFJ4", "MFJ3", -1), ("rh_MFJ3", "MFJ2", 1), ("rh_MFJ2", "MFJ1", 1), ("rh_MFJ1", "MFJ0", 1),
    ("rh_RFJ4", "RFJ3", 1), ("rh_RFJ3", "RFJ2", 1), ("rh_RFJ2", "RFJ1", 1), ("rh_RFJ1", "RFJ0", 1),
    ("rh_LFJ5", "LFJ4", 1), ("rh_LFJ4", "LFJ3", 1), ("rh_LFJ3", "LFJ2", 1), ("rh_LFJ2", "LFJ1", 1),
    ("rh_LFJ1", "LFJ0", 1),
    ("rh_THJ5", "THJ4", 1), ("rh_THJ4", "THJ3", 1), ("rh_THJ3", "THJ2", 1), ("rh_THJ2", "THJ1", -1),
    ("rh_THJ1", "THJ0", -1),
)
SHADOW_JOINTS = tuple(s for s, _, _ in JOINT_MAP)
JOINT_SIGNS = np.array([sign for _, _, sign in JOINT_MAP], np.float64)
assert tuple(o for _, o, _ in JOINT_MAP) == scene.HAND_JOINTS, "JOINT_MAP must follow scene.HAND_JOINTS"

# The authors' palm frame (rh_palm) expressed in ours (robot0:palm): identity (module docstring, item 4).
AUTHORS_PALM_POS = np.zeros(3)
AUTHORS_PALM_QUAT = np.array([1.0, 0.0, 0.0, 0.0])  # w, x, y, z

# Our distal coupling (assets/shadow_hand/shared.xml, tendons T_{FF,MF,RF,LF}J1c): c0 J0 - c1 J1 in +-tol.
_COUPLING = (0.00705, 0.00805, 0.001)
_COUPLED_FINGERS = ("FF", "MF", "RF", "LF")


class AuthorsFormatError(dataset.DatasetError):
    """A file in the authors' format is missing or malformed."""


@dataclasses.dataclass
class AuthorsGoals:
    """The authors' goals in our fields. `goals` has exactly dataset.GOAL_FIELDS, G goals."""

    goals: dict[str, np.ndarray]
    object_codes: list[str]  # goals["object_id"] indexes this list (order of first appearance in the CSV)
    object_categories: list[str]  # the CSV's category per object
    object_split: list[str]  # per object: "train" | "test", or "mixed" if its goals disagree
    cluster: np.ndarray  # (G,) int32, the CSV's cluster column
    split: np.ndarray  # (G,) str, the CSV's split column
    pose: np.ndarray  # (G,) str, the CSV's pose (grasp) name
    num_clipped: int  # joint values clipped to our ranges, over all goals and joints (wrist included)
    clipped_per_joint: dict[str, int]  # our joint name -> count
    coupling_mismatches: int  # goal fingers whose distal joint breaks our tendon coupling
    com_corrected: bool  # obj_pos is the centre of mass (com_offsets given) or the mesh origin (not)
    hand_points_computed: bool  # goals["hand_points"] sampled (True) or zeros (False)

    @property
    def num_goals(self) -> int:
        return len(self.goals["object_id"])


# ------------------------------------------------------------------------------------------------------
# Joint and pose conversion (pure numpy)


def shadow_to_ours(shadow_joints) -> np.ndarray:
    """Shadow joint values -> ours, unclipped: (..., 24) in SHADOW_JOINTS order, or a mapping keyed by
    the rh_* names, to (..., 24) in scene.HAND_JOINTS order."""
    if isinstance(shadow_joints, Mapping):
        shadow_joints = np.array([shadow_joints[name] for name in SHADOW_JOINTS], np.float64)
    return np.asarray(shadow_joints, np.float64) * JOINT_SIGNS


def ours_to_shadow(hand_joints) -> np.ndarray:
    """The inverse of `shadow_to_ours` (the signs are their own inverse): (..., 24) ours -> Shadow order."""
    return np.asarray(hand_joints, np.float64) * JOINT_SIGNS


def xyzw_to_wxyz(quat) -> np.ndarray:
    """(..., 4) Isaac Gym order (x, y, z, w) -> MuJoCo's (w, x, y, z)."""
    quat = np.asarray(quat, np.float64)
    return np.concatenate([quat[..., 3:], quat[..., :3]], axis=-1)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, float))
    return mat.reshape(3, 3)


def authors_pose_to_ours(pos, quat_wxyz, com_offset=None) -> tuple[np.ndarray, np.ndarray]:
    """The object pose in the authors' palm frame -> ours (module docstring, items 4 and 5).

    Args:
        pos: (3,) object frame origin in the authors' palm frame.
        quat_wxyz: (4,) its orientation, (w, x, y, z).
        com_offset: (3,) the object's centre of mass in its own (mesh) frame, or None to keep the origin.

    Returns:
        (pos (3,), quat (4,)): the object (centre of mass, if com_offset is given) in our palm frame.
    """
    pos = np.asarray(pos, np.float64)
    if com_offset is not None:
        pos = pos + _quat_to_mat(quat_wxyz) @ np.asarray(com_offset, np.float64)
    return (_quat_to_mat(AUTHORS_PALM_QUAT) @ pos + AUTHORS_PALM_POS,
            _quat_mul(AUTHORS_PALM_QUAT, quat_wxyz))


# ------------------------------------------------------------------------------------------------------
# Our hand model, its joint ranges and fingertips


@functools.lru_cache(maxsize=1)
def _hand_model() -> mujoco.MjModel:
    """Our ShadowHand alone, palm frame at the world origin with the wrist at zero (scene.build_grasp_model
    needs an object; a 1 cm cube far from nothing stands in)."""
    probe = objects_lib.make_object("probe", "box", [objects_lib.Part("box", (0.005, 0.005, 0.005))])
    return scene.build_grasp_model(probe)


def _hand_qpos_adr(model: mujoco.MjModel) -> np.ndarray:
    return np.array([model.jnt_qposadr[model.joint(scene.HAND_PREFIX + j).id] for j in scene.HAND_JOINTS])


def joint_ranges() -> np.ndarray:
    """(24, 2) our hand's joint ranges in scene.HAND_JOINTS order (radians)."""
    model = _hand_model()
    return np.stack([model.jnt_range[model.joint(scene.HAND_PREFIX + j).id] for j in scene.HAND_JOINTS])


def _pose_hand(model: mujoco.MjModel, data: mujoco.MjData, hand_joints) -> tuple[np.ndarray, np.ndarray]:
    """Sets our hand to `hand_joints` (24,) and runs kinematics; returns the palm site's (pos, rot)."""
    data.qpos[:] = model.qpos0
    data.qpos[_hand_qpos_adr(model)] = hand_joints
    mujoco.mj_kinematics(model, data)
    palm = model.site("palm").id
    return data.site_xpos[palm].copy(), data.site_xmat[palm].reshape(3, 3).copy()


def fingertip_positions(hand_joints) -> np.ndarray:
    """(5, 3) our fingertip sites (scene.FINGERTIPS order) in our palm frame, hand at `hand_joints` (24,)."""
    model = _hand_model()
    data = mujoco.MjData(model)
    palm_pos, palm_rot = _pose_hand(model, data, hand_joints)
    tips = np.stack([data.site_xpos[model.site(f"{scene.HAND_PREFIX}S_{t}").id] for t in scene.FINGERTIPS])
    return (tips - palm_pos) @ palm_rot


# The authors' hand kinematics below the palm, copied from their assets/shadow_robot/shadow_hand_right.urdf
# (joint: parent link, child link, origin xyz, origin rpy, axis), in an order where parents come first.
# Used only to check JOINT_MAP against our model (`shadow_fingertip_positions`).
_SHADOW_CHAIN = (
    ("rh_FFJ4", "palm", "ffknuckle", (0.033, 0, 0.095), (0, 0, 0), (0, -1, 0)),
    ("rh_FFJ3", "ffknuckle", "ffproximal", (0, 0, 0), (0, 0, 0), (1, 0, 0)),
    ("rh_FFJ2", "ffproximal", "ffmiddle", (0, 0, 0.045), (0, 0, 0), (1, 0, 0)),
    ("rh_FFJ1", "ffmiddle", "ffdistal", (0, 0, 0.025), (0, 0, 0), (1, 0, 0)),
    ("rh_MFJ4", "palm", "mfknuckle", (0.011, 0, 0.099), (0, 0, 0), (0, -1, 0)),
    ("rh_MFJ3", "mfknuckle", "mfproximal", (0, 0, 0), (0, 0, 0), (1, 0, 0)),
    ("rh_MFJ2", "mfproximal", "mfmiddle", (0, 0, 0.045), (0, 0, 0), (1, 0, 0)),
    ("rh_MFJ1", "mfmiddle", "mfdistal", (0, 0, 0.025), (0, 0, 0), (1, 0, 0)),
    ("rh_RFJ4", "palm", "rfknuckle", (-0.011, 0, 0.095), (0, 0, 0), (0, 1, 0)),
    ("rh_RFJ3", "rfknuckle", "rfproximal", (0, 0, 0), (0, 0, 0), (1, 0, 0)),
    ("rh_RFJ2", "rfproximal", "rfmiddle", (0, 0, 0.045), (0, 0, 0), (1, 0, 0)),
    ("rh_RFJ1", "rfmiddle", "rfdistal", (0, 0, 0.025), (0, 0, 0), (1, 0, 0)),
    ("rh_LFJ5", "palm", "lfmetacarpal", (-0.033, 0, 0.02071), (0, -0.9599, 0), (1, 0, 0)),
    ("rh_LFJ4", "lfmetacarpal", "lfknuckle", (0.05397275, 0, 0.03779463), (0, 0.9599, 0), (0, 1, 0)),
    ("rh_LFJ3", "lfknuckle", "lfproximal", (0, 0, 0), (0, 0, 0), (1, 0, 0)),
    ("rh_LFJ2", "lfproximal", "lfmiddle", (0, 0, 0.045), (0, 0, 0), (1, 0, 0)),
    ("rh_LFJ1", "lfmiddle", "lfdistal", (0, 0, 0.025), (0, 0, 0), (1, 0, 0)),
    ("rh_THJ5", "palm", "thbase", (0.034, -0.00858, 0.029), (-math.pi / 4, 0, -math.pi / 2), (0, 0, -1)),
    ("rh_THJ4", "thbase", "thproximal", (0, 0, 0), (0, 0, 0), (0, 1, 0)),
    ("rh_THJ3", "thproximal", "thhub", (0, 0, 0.038), (0, 0, 0), (0, 1, 0)),
    ("rh_THJ2", "thhub", "thmiddle", (0, 0, 0), (0, 0, 0), (1, 0, 0)),
    ("rh_THJ1", "thmiddle", "thdistal", (0, 0, 0.032), (0, 0, 0), (1, 0, 0)),
)
# Fixed tip frames (the URDF's rh_FFtip ... rh_thtip joints), in scene.FINGERTIPS order.
_SHADOW_TIPS = (("ffdistal", 0.026), ("mfdistal", 0.026), ("rfdistal", 0.026), ("lfdistal", 0.026),
                ("thdistal", 0.0275))


def _axis_angle(axis, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    x, y, z = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return _axis_angle((0, 0, 1), yaw) @ _axis_angle((0, 1, 0), pitch) @ _axis_angle((1, 0, 0), roll)


def shadow_fingertip_positions(shadow_joints: Mapping[str, float]) -> np.ndarray:
    """(5, 3) the authors' fingertips (rh_fftip ... rh_thtip, scene.FINGERTIPS order) in their rh_palm
    frame, by forward kinematics of their URDF; joints missing from `shadow_joints` are 0."""
    frames = {"palm": (np.eye(3), np.zeros(3))}
    for joint, parent, child, xyz, rpy, axis in _SHADOW_CHAIN:
        rot, pos = frames[parent]
        child_rot = rot @ _rpy(*rpy) @ _axis_angle(axis, float(shadow_joints.get(joint, 0.0)))
        frames[child] = (child_rot, pos + rot @ np.asarray(xyz, float))
    return np.stack([frames[link][1] + frames[link][0] @ np.array([0.0, 0.0, length])
                     for link, length in _SHADOW_TIPS])


# ------------------------------------------------------------------------------------------------------
# Hand surface points


class HandSurfaceSampler:
    """Points on our hand's surface (the visual meshes of the palm and fingers) at given joints, palm frame.

    The points are drawn once, attached to the links: area-weighted samples on each mesh (8 per output point,
    as assets/objects.py samples objects), thinned by farthest-point sampling with the hand open. Each call
    only moves them with their links, so it is cheap (a kinematics pass) and point i is on the same link in
    every goal. The forearm and wrist are left out: they lie above the palm, and their pose depends on the
    wrist joints, which a goal does not fix.
    """

    def __init__(self, num_points: int = dataset.NUM_HAND_POINTS, seed: int = 0):
        model = self.model = _hand_model()
        self.data = mujoco.MjData(model)
        palm = model.body(scene.HAND_PREFIX + "palm").id
        geoms = [g for g in range(model.ngeom)
                 if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and self._below(model, model.geom_bodyid[g], palm)]
        meshes = []
        for g in geoms:
            mesh_id = model.geom_dataid[g]
            vert = model.mesh_vert[model.mesh_vertadr[mesh_id]:][: model.mesh_vertnum[mesh_id]]
            face = model.mesh_face[model.mesh_faceadr[mesh_id]:][: model.mesh_facenum[mesh_id]]
            meshes.append(trimesh.Trimesh(vert, face, process=False))  # in the geom's frame
        # split the dense sample over the meshes by area (largest remainder, so the counts sum exactly)
        areas = np.array([m.area for m in meshes])
        share = 8 * num_points * areas / areas.sum()
        counts = np.floor(share).astype(int)
        counts[np.argsort(counts - share)[: 8 * num_points - counts.sum()]] += 1
        local, owner = [], []
        for i, (mesh, count) in enumerate(zip(meshes, counts, strict=True)):
            pts, _ = trimesh.sample.sample_surface(mesh, int(count), seed=seed + i)
            local.append(np.asarray(pts))
            owner.append(np.full(len(pts), geoms[i]))
        self._local, self._geom = np.concatenate(local), np.concatenate(owner)
        open_hand = self._posed(np.zeros(len(scene.HAND_JOINTS)))
        keep = _farthest_point_indices(open_hand, num_points, seed)
        self._local, self._geom = self._local[keep], self._geom[keep]

    @staticmethod
    def _below(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
        while body > 0:
            if body == ancestor:
                return True
            body = model.body_parentid[body]
        return False

    def _posed(self, hand_joints) -> np.ndarray:
        palm_pos, palm_rot = _pose_hand(self.model, self.data, hand_joints)
        xpos, xmat = self.data.geom_xpos[self._geom], self.data.geom_xmat[self._geom].reshape(-1, 3, 3)
        world = xpos + np.einsum("nij,nj->ni", xmat, self._local)
        return (world - palm_pos) @ palm_rot  # rows: palm_rot^T (p - palm_pos)

    def __call__(self, hand_joints) -> np.ndarray:
        """(num_points, 3) float32 surface points in the palm frame, hand at `hand_joints` (24, ours)."""
        return self._posed(hand_joints).astype(np.float32)


def _farthest_point_indices(points: np.ndarray, k: int, seed: int) -> np.ndarray:
    """Indices of k of `points` (N, 3), each the farthest from those chosen before (greedy FPS), the first
    at random (as objects.farthest_point_sample, returning indices)."""
    rng = np.random.default_rng(seed)
    chosen = np.empty(k, int)
    chosen[0] = rng.integers(len(points))
    dist = np.sum((points - points[chosen[0]]) ** 2, axis=1)
    for i in range(1, k):
        chosen[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.sum((points - points[chosen[i]]) ** 2, axis=1))
    return chosen


# ------------------------------------------------------------------------------------------------------
# Reading files


def _intent_index(name: str, where: str) -> int:
    key = name.strip().lower().replace("_", "").replace("-", "").replace(" ", "")
    if key not in INTENT_NAMES:
        raise AuthorsFormatError(f"{where}: intent {name!r} is none of {sorted(INTENT_NAMES)}; fix the intent "
                                 "column (the authors' intents are use, hold, liftup, handover)")
    return dataset.INTENTS.index(INTENT_NAMES[key])


def _read_csv(path: pathlib.Path, required: tuple[str, ...], what: str) -> list[dict]:
    if not path.is_file():
        raise AuthorsFormatError(f"{path} is missing; pass the path of the authors' {what}")
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            columns = [c.strip() for c in (reader.fieldnames or [])]
            rows = [{k.strip(): (v or "").strip() for k, v in row.items() if k is not None} for row in reader]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise AuthorsFormatError(f"{path} cannot be read as CSV ({e}); pass the authors' {what}") from e
    missing = [c for c in required if c not in columns]
    if missing:
        raise AuthorsFormatError(f"{path}: missing column(s) {missing}; the authors' {what} has columns "
                                 f"{', '.join(required)}: add them or pass that file")
    return rows


def _number(value, where: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if not math.isfinite(x):
        raise AuthorsFormatError(f"{where} is {value!r}, not a finite number; regenerate the goal file")
    return x


def read_goal_json(path) -> tuple[dict[str, float], np.ndarray, np.ndarray]:
    """One goal file in the authors' format.

    Returns:
        (joints, pos, quat): the 24 Shadow joints keyed rh_*, unconverted; the object position (3,) and
        orientation (4,) (w, x, y, z, unit norm) in the authors' palm frame.
    """
    path = pathlib.Path(path)
    fix = "regenerate it or drop its row from the metainfo CSV"
    if not path.is_file():
        raise AuthorsFormatError(f"goal file {path} is missing; check the CSV's filepath column or pass root=")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise AuthorsFormatError(f"goal file {path} is not valid JSON ({e}); {fix}") from e
    try:
        raw_joints, pose = data["joints"], data["object_pose_wrt_palm"]
        position, quaternion = pose["position"], pose["quaternion"]
        joints = {name: _number(raw_joints[name], f"{path}: joints.{name}") for name in SHADOW_JOINTS}
        pos = np.array([_number(position[k], f"{path}: position.{k}") for k in "xyz"])
        quat_xyzw = np.array([_number(quaternion[k], f"{path}: quaternion.{k}") for k in "xyzw"])
    except (KeyError, TypeError) as e:
        raise AuthorsFormatError(
            f"goal file {path} lacks key {e} (expected 'joints' with {SHADOW_JOINTS[0]} ... {SHADOW_JOINTS[-1]} "
            "and 'object_pose_wrt_palm' with position {x, y, z} and quaternion {x, y, z, w}); " + fix) from e
    norm = float(np.linalg.norm(quat_xyzw))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        raise AuthorsFormatError(f"goal file {path}: the quaternion has norm {norm:.4g}, not 1 (within "
                                 f"{QUAT_NORM_TOL}); it is corrupt or not a rotation: {fix}")
    return joints, pos, xyzw_to_wxyz(quat_xyzw / norm)


def _resolve(filepath: str, csv_path: pathlib.Path, root) -> pathlib.Path:
    """The goal file a CSV row names. Its paths are relative to the authors' repository root
    ("data/oakink_shadow_dataset_.../x.json" beside "data/oakink_filtered_metainfo.csv"), so without `root`
    the CSV's folder and its parent are tried."""
    path = pathlib.Path(filepath)
    if path.is_absolute():
        return path
    bases = [pathlib.Path(root)] if root is not None else [csv_path.parent, csv_path.parent.parent]
    for base in bases:
        if (base / path).is_file():
            return base / path
    raise AuthorsFormatError(f"{csv_path}: goal file {filepath!r} is found under none of "
                             f"{[str(b) for b in bases]}; pass root= (the folder its paths are relative to)")


def load_authors_goals(metainfo_csv, *, root=None, skipcode_csv=None, com_offsets=None,
                       compute_hand_points: bool = True, keep_wrist: bool = False, seed: int = 0) -> AuthorsGoals:
    """Reads the authors' metainfo CSV and its goal JSONs into our goal fields.

    Args:
        metainfo_csv: their `data/oakink_filtered_metainfo.csv` (or one with the same columns).
        root: the folder the CSV's `filepath`s are relative to; None tries the CSV's folder and its parent.
        skipcode_csv: optional `data/oakink_skipcode.csv`; codes with ret_code != 0 are dropped.
        com_offsets: optional {code: (3,)} centre of mass in each object's mesh frame (module docstring,
            item 5); without it obj_pos is the mesh origin and the result says com_corrected=False.
        compute_hand_points: sample hand_points on our hand at each goal (HandSurfaceSampler), else zeros.
        keep_wrist: keep the goal files' wrist joints (mapped and clipped) instead of zeros.
        seed: seed of the hand point sampling.

    Returns:
        AuthorsGoals; goals in CSV order.
    """
    csv_path = pathlib.Path(metainfo_csv)
    rows = _read_csv(csv_path, REQUIRED_COLUMNS, "metainfo CSV (data/oakink_filtered_metainfo.csv)")
    if skipcode_csv is not None:
        skip_path = pathlib.Path(skipcode_csv)
        skip = _read_csv(skip_path, ("code", "ret_code"), "skip-code CSV (data/oakink_skipcode.csv)")
        invalid = {r["code"] for r in skip if _number(r["ret_code"], f"{skip_path}: ret_code of {r['code']}") != 0}
        rows = [r for r in rows if r["code"] not in invalid]
    if not rows:
        raise AuthorsFormatError(f"{csv_path} holds no goals (after the skip list); pass a non-empty metainfo CSV")

    codes, categories, object_id, intent, cluster, split, pose_names = [], [], [], [], [], [], []
    shadow, positions, quats = [], [], []
    used_offsets = 0
    for line, row in enumerate(rows, start=2):  # line 1 is the header
        where = f"{csv_path}, line {line}"
        code = row["code"]
        if not code:
            raise AuthorsFormatError(f"{where}: empty code; fill in the object code")
        if code not in codes:
            codes.append(code)
            categories.append(row["category"])
        object_id.append(codes.index(code))
        intent.append(_intent_index(row["intent"], where))
        try:
            cluster.append(int(row["cluster"]))
        except ValueError:
            raise AuthorsFormatError(f"{where}: cluster {row['cluster']!r} is not an integer; fix the "
                                     "cluster column") from None
        if row["split"].lower() not in SPLITS:
            raise AuthorsFormatError(f"{where}: split {row['split']!r} is not train or test; fix the split column")
        split.append(row["split"].lower())
        pose_names.append(row["pose"])
        joints, pos, quat = read_goal_json(_resolve(row["filepath"], csv_path, root))
        offset = None if com_offsets is None else com_offsets.get(code)
        used_offsets += offset is not None
        pos, quat = authors_pose_to_ours(pos, quat, offset)
        shadow.append([joints[name] for name in SHADOW_JOINTS])
        positions.append(pos)
        quats.append(quat)
    if com_offsets is not None and used_offsets < len(rows):
        missing = sorted({c for c in codes if c not in com_offsets})
        raise AuthorsFormatError(f"com_offsets lacks object(s) {missing[:5]}{' ...' if len(missing) > 5 else ''}; "
                                 "give a centre of mass for every code in the CSV, or pass com_offsets=None")
    if com_offsets is None:
        warnings.warn("load_authors_goals: no com_offsets, so obj_pos is each object's mesh origin, not its centre "
                      "of mass (our convention); pass com_offsets for goals our env can be judged on", stacklevel=2)

    # joints: rename and flip (JOINT_MAP), then clip to our ranges and count what was clipped
    hand = shadow_to_ours(np.array(shadow))  # (G, 24)
    if not keep_wrist:
        hand[:, [scene.HAND_JOINTS.index(j) for j in ("WRJ1", "WRJ0")]] = 0.0
    ranges = joint_ranges()
    clipped = (hand < ranges[:, 0]) | (hand > ranges[:, 1])
    hand = np.clip(hand, ranges[:, 0], ranges[:, 1])
    c0, c1, tol = _COUPLING
    coupling = sum(int(np.sum(np.abs(c0 * hand[:, scene.HAND_JOINTS.index(f + "J0")]
                                     - c1 * hand[:, scene.HAND_JOINTS.index(f + "J1")]) > tol))
                   for f in _COUPLED_FINGERS)

    if compute_hand_points:
        sampler = HandSurfaceSampler(seed=seed)
        hand_points = np.stack([sampler(q) for q in hand])
    else:
        hand_points = np.zeros((len(hand), dataset.NUM_HAND_POINTS, 3), np.float32)

    index = {name: i for i, name in enumerate(scene.HAND_JOINTS)}
    goals = {
        "object_id": np.array(object_id, np.int32),
        "intent": np.array(intent, np.int32),
        "part": np.full(len(hand), "", dtype=np.str_),
        "obj_pos": np.array(positions, np.float32),
        "obj_quat": np.array(quats, np.float32),
        "finger_joints": hand[:, [index[j] for j in scene.FINGER_JOINTS]].astype(np.float32),
        "hand_joints": hand.astype(np.float32),
        "hold_ctrl": hand[:, [index[j] for j in scene.HAND_ACTUATED]].astype(np.float32),
        "hand_points": hand_points.astype(np.float32),
    }
    dataset.check_goals(goals, str(csv_path))
    split_arr = np.array(split)
    object_split = []
    for i in range(len(codes)):
        values = set(split_arr[goals["object_id"] == i])
        object_split.append(values.pop() if len(values) == 1 else "mixed")
    return AuthorsGoals(
        goals=goals, object_codes=codes, object_categories=categories, object_split=object_split,
        cluster=np.array(cluster, np.int32), split=split_arr, pose=np.array(pose_names),
        num_clipped=int(clipped.sum()),
        clipped_per_joint={j: int(n) for j, n in zip(scene.HAND_JOINTS, clipped.sum(0), strict=True) if n},
        coupling_mismatches=coupling, com_corrected=com_offsets is not None,
        hand_points_computed=compute_hand_points)
