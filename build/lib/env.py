"""The tabletop functional pre-grasp environment on MuJoCo MJX, in the MuJoCo Playground style.

A UR10e arm with a right ShadowHand must push, roll and reorient one object on a table until the object's
pose w.r.t. the palm and the 18 actuated finger joints match a functional grasp goal (Wu et al., RA-L 2024,
Sec. III and V-A; the action scales and the observation layout are the authors' code's).

    env = PregraspEnv(tasks)                       # tasks: objects + goals (assets/tasks.py)
    state = jax.vmap(env.reset)(keys)               # (B,) batch of envs, each its own object and goal
    state = jax.vmap(env.step)(state, actions)      # actions: (B, 26) in [-1, 1]; done envs auto-reset

`reset(key, params)` takes an EnvParams (gymnax's pattern; default `env.params`): the GoalPool resets draw goals
from and the Settings (success thresholds, observation noise, reward kind, start curriculum, action-rate weight),
data carried in info["params"] through steps and auto-resets, so one compiled program serves every cluster's
expert and every Table V cell; `reset(key, goal=g)` starts on goal g. metrics["reward/<term>"]: the reward's terms.

One compiled program serves envs holding different objects: the object body is a fixed template of geom slots
(assets/scene.py), and each env's `mjx.Model` is the shared model with that env's slot sizes, poses, mass and
inertia gathered from the task set by index. Inside `vmap` those fields become batched, which MJX honours for
boxes, capsules and spheres (mujoco-mjx 3.17; cylinders and ellipsoids against boxes or capsules are not).

Timing: observations, distances and success read the kinematics of the last physics substep (positions at its
start, 1/60 s old), so palm and object poses agree in time; the joint positions are current. Resets compute no
physics: the robot always starts at the same pose, whose kinematics are computed once on the CPU.

Conventions: quaternions are MuJoCo's (w, x, y, z); positions in metres; the palm frame is the ShadowHand palm
body's frame (z along the fingers, -y the palm normal); the "hand base" is the forearm's mount on the arm flange,
the frame the 6-D base action moves.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

import mutual_reward
from assets import scene
from assets.backend import check_impl, mjx, quiet_solver_warnings, select, warp_buffer_sizes  # mjx: imported quietly
from assets.rotations import (
    quat_canonical,
    quat_conj,
    quat_from_rotvec,
    quat_mul,
    quat_to_mat,
    random_quat,
    to_unit_range,
)
from assets.tasks import GoalPool, TaskSet, digest, draw_goal, make_goal_pool
from mutual_reward import distances, is_success  # noqa: F401 (E.distances, E.is_success)

ACTION_DIM = 26  # 6 hand-base delta + 20 hand joint-target deltas (the authors' code)
# The paper's 208-D teacher vector, then the 20 hand actuators' targets (scaled to [-1, 1] by their ranges). Not in
# the paper: its PhysX hand drives (stiffness 30) keep each joint near its target, where the ShadowHand model's
# servos (kp 1, under 1 N m) leave a gap of about 0.4 rad (L2, median over the goals' hold targets), larger than
# the 0.2 rad success threshold, that the policy would otherwise not see: the targets are relative. The student's
# vector is the paper's 69-D one with the same 20 targets (a real robot knows the targets it commanded).
TEACHER_OBS_DIM = 208 + 20
STUDENT_OBS_DIM = 69 + 20
STUDENT_SEEN_POSE = slice(37, 44)  # the observed object pose in the palm frame in the student vector (position, quat)
NUM_FINGER_JOINTS = len(scene.FINGER_JOINTS)  # 18

# Action scales of the authors' code: translation a * 1 m/s * dt, norm-clipped to 1/30 m; rotation a * pi * dt;
# hand targets += a * 20 * dt rad; damped least squares, damping 0.05.
BASE_SPEED = 1.0
BASE_MAX_STEP = 0.0333
BASE_ANGULAR_SPEED = np.pi
HAND_SPEED = 20.0
IK_DAMPING = 0.05
ARM_MAX_LAG = 0.1  # rad: arm targets stay this close to the joints, so a blocked arm winds up no further
VELOCITY_SCALE = 0.2  # joint velocities in observations (authors' code)
OBS_CLIP = 5.0
# m/s or rad/s: a speed above this is a diverged simulation, reset as a non-finite one (the robot and a flung object
# move at a few per second; MJX blow-ups pass through finite nonsense before they turn NaN: RESULTS.md section 1)
MAX_SPEED = 1e3


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Episode, success and noise settings. Defaults are the paper's."""

    episode_length: int = 300
    """Maximum control steps per episode (Sec. V-A)."""
    pos_threshold: float = 0.01
    """Success: object position distance (m) (Sec. V-B: 1 cm)."""
    ori_threshold: float = 0.1
    """Success: object orientation distance (rad) (Sec. V-B: 0.1 rad)."""
    joint_threshold: float = 0.2
    """Success: finger-joint L2 distance (rad) (Sec. V-B: 0.2 rad)."""
    reward: str = "mutual"
    """Reward: mutual (ours), sum (PPO-Sum) or authors (the early code's variant)."""
    obs_noise_pos_cm: float = 0.0
    """Std of Gaussian noise on the observed object position, in cm (Table V: 2 or 5)."""
    obs_noise_rot_deg: float = 0.0
    """Std of Gaussian noise on the observed object orientation, in degrees (Table V: 2 or 5)."""
    mass_range: tuple[float, float] = (0.01, 0.5)
    """Object mass (kg), uniform in this range at each reset (Sec. V-A)."""
    nominal_orientation_prob: float = 0.2
    """Share of resets with the object at its nominal orientation; the rest are uniform (authors' code)."""
    object_xy_range: tuple[float, float] = (0.1, 0.1)
    """Half-widths (m) of the uniform x/y placement around the table centre."""
    fall_depth: float = 0.1
    """Done when the object is this far below the table top (authors' code: 0.1 m)."""
    escape_margin: float = 0.5
    """Also done (a fall) when the object's centre is this far outside the table's footprint or above its top.
    Not in the paper: an impact can launch the object, flying tens of metres before the depth test ends it."""
    resample_goal: bool = True
    """At auto-reset, draw a new goal from the env's goal set (else keep the env's goal: evaluation)."""
    point_cloud: bool = False
    """Add the object's point cloud, placed by its observed pose in the palm frame, to the observations that
    PregraspEnv.observations gives (not to State.obs: the step is the same program with or without it)."""
    num_substeps: int = scene.N_SUBSTEPS  # physics steps per 1/30 s control step
    impl: str = "jax"
    """MJX backend: jax (everywhere) or warp (MuJoCo Warp, NVIDIA GPUs; it also runs, slowly, on a CPU)."""
    warp_envs: int = 16384
    """impl="warp" only: the most envs one vmapped call steps (per device). MuJoCo Warp holds the contacts of all
    the envs of a call in one buffer, sized from this and the scene's contact cap (warp_buffer_sizes)."""
    rest_start_prob: float = 0.0
    """Ours (a start curriculum; 0: the paper's resets): the share of resets that drop the object, at a random yaw,
    in a resting pose from which the goal is reachable on the table (assets/reachability.py; a task set with
    rest_poses=True); goals without one keep the paper's draw. Data (env.Settings): a trainer anneals it."""
    action_rate_coef: float = 0.0
    """Ours (0: the paper's reward): the reward adds -C ||a_t - a_{t-1}||^2 over the 26 dimensions of the executed
    (clipped) actions, a_{-1} = 0 at an episode's start, for a smoother teacher. Data (env.Settings)."""
    finger_action_scale: float = HAND_SPEED
    """rad/s at full hand action: a step moves each of the 20 hand targets by a * this * dt (the authors' 20: 0.667
    rad per step at full action). Lower is ours, for a smoother teacher; a constant of the compiled step."""
    robot_table: str = "plane"
    """What the robot collides with: the table-top plane (ours: cheaper; the hand never goes below the top, not even
    beyond the edge) or "box", the table's box, as in the authors' scene (assets/scene.py)."""


class Settings(NamedTuple):
    """An episode's success thresholds, observation noise, reward kind, start curriculum and action-rate weight
    (EnvConfig's), as data: Table V's cells, PPO-Sum and smoothed teachers share compiled programs."""

    thresholds: jax.Array  # (3,) position (m), orientation (rad), finger joints (rad)
    obs_noise: jax.Array  # (2,) std of the observed object position (m) and orientation (rad)
    reward: jax.Array  # () int32: the reward kind, an index into mutual_reward.KINDS
    rest_start_prob: jax.Array  # () share of resets in a reachable resting pose (EnvConfig.rest_start_prob)
    action_rate_coef: jax.Array  # () weight of the action-rate penalty (EnvConfig.action_rate_coef; ours)


SETTINGS_FIELDS = ("pos_threshold", "ori_threshold", "joint_threshold", "obs_noise_pos_cm", "obs_noise_rot_deg",
                   "reward", "rest_start_prob", "action_rate_coef")  # the EnvConfig fields that become data


class EnvParams(NamedTuple):
    """What an episode runs with, as data (gymnax's EnvParams): carried by the state, kept through auto-resets."""

    pool: GoalPool  # the goals resets draw from
    settings: Settings


def make_settings(config: EnvConfig) -> Settings:
    """The Settings of a config (noise converted to m and rad)."""
    return Settings(thresholds=jnp.asarray([config.pos_threshold, config.ori_threshold, config.joint_threshold],
                                           jnp.float32),
                    obs_noise=jnp.asarray([config.obs_noise_pos_cm / 100.0, np.deg2rad(config.obs_noise_rot_deg)],
                                          jnp.float32),
                    reward=jnp.asarray(mutual_reward.KINDS.index(config.reward), jnp.int32),
                    rest_start_prob=jnp.asarray(config.rest_start_prob, jnp.float32),
                    action_rate_coef=jnp.asarray(config.action_rate_coef, jnp.float32))


@struct.dataclass
class State:
    data: mjx.Data
    obs: dict[str, jax.Array]
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]


# The Data fields a reset sets: the state, and the kinematics observations and IK read before the next mjx.step
# recomputes everything. Selecting only these between a stepped and a reset env keeps constants out of the step.
_RESET_FIELDS = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "time", "xpos", "xquat", "xmat", "site_xpos",
                 "site_xmat", "subtree_com", "cdof", "cvel", "qacc")


class PregraspEnv:
    """Batched functional pre-grasp environment. `reset` and `step` act on one env; `vmap` them."""

    def __init__(self, tasks: TaskSet, config: EnvConfig = EnvConfig(), goal_ids=None,
                 mj_model: mujoco.MjModel | None = None):
        """
        Args:
          tasks: the objects and goals (assets/tasks.py: make_task_set, or tasks_from_dataset of a data set).
          config: episode, success and noise settings.
          goal_ids: the goals of the env's default params.pool (default: all of `tasks`).
          mj_model: a scene from assets.scene.build_model with the task set's slot counts (default: built).
        """
        if config.impl not in ("jax", "warp"):
            raise ValueError(f"unknown MJX backend {config.impl!r}; use 'jax' or 'warp'")
        check_impl(config.impl)
        if config.impl == "warp" and config.warp_envs < 1:
            raise ValueError(f"warp_envs must be the number of envs stepped at once (>= 1), got {config.warp_envs}")
        if config.reward not in mutual_reward.KINDS:
            raise ValueError(f"unknown reward {config.reward!r}; use one of {', '.join(mutual_reward.KINDS)}")
        if not (0 <= config.action_rate_coef < np.inf and 0 < config.finger_action_scale < np.inf):
            raise ValueError(f"action_rate_coef must be finite and >= 0 ({config.action_rate_coef}), "
                             f"finger_action_scale finite and > 0 ({config.finger_action_scale})")
        nb, nc = tasks.box_size.shape[1], tasks.capsule_size.shape[1]
        self.config = config
        self.tasks = tasks
        self.goal_pool = make_goal_pool(np.arange(tasks.num_goals) if goal_ids is None else goal_ids, tasks.num_goals)
        self.settings = make_settings(config)
        self.params = EnvParams(self.goal_pool, self.settings)
        self.mj_model = scene.build_model(nb, nc, robot_table=config.robot_table) if mj_model is None else mj_model
        m = self.mj_model
        self.mjx_model = mjx.put_model(m, impl=config.impl)
        if config.impl == "warp":
            self.mjx_model = quiet_solver_warnings(self.mjx_model)
        self._program_key = None
        self.dt = scene.CTRL_DT
        self._substeps = config.num_substeps

        # ids, cached once (algorithm files never touch them)
        name = lambda obj, n: mujoco.mj_name2id(m, obj, n)  # noqa: E731
        self._box_geoms = np.array([name(mujoco.mjtObj.mjOBJ_GEOM, f"object_box{i}") for i in range(nb)])
        self._cap_geoms = np.array([name(mujoco.mjtObj.mjOBJ_GEOM, f"object_capsule{i}") for i in range(nc)])
        if (self._box_geoms < 0).any() or (self._cap_geoms < 0).any():
            raise ValueError(f"the scene has fewer object slots than the task set ({nb} boxes, {nc} capsules)")
        self._obj_body = m.body("object").id
        obj_joint = m.joint("object_joint")
        self._obj_qpos = int(obj_joint.qposadr[0])
        self._obj_dof = int(obj_joint.dofadr[0])
        self._hand_qpos = np.array([m.joint(scene.HAND_PREFIX + j).qposadr[0] for j in scene.HAND_JOINTS])
        self._hand_dof = np.array([m.joint(scene.HAND_PREFIX + j).dofadr[0] for j in scene.HAND_JOINTS])
        self._finger_qpos = np.array([m.joint(scene.HAND_PREFIX + j).qposadr[0] for j in scene.FINGER_JOINTS])
        # the joint each hand actuator drives (qpos address), in actuator order
        self._hand_act_qpos = m.jnt_qposadr[m.actuator_trnid[6:, 0]]
        self._arm_qpos = np.array([m.joint(j).qposadr[0] for j in scene.ARM_JOINTS])
        self._arm_dof = np.array([m.joint(j).dofadr[0] for j in scene.ARM_JOINTS])
        if not (np.array_equal(self._arm_dof, np.arange(6)) and np.array_equal(self._arm_qpos, np.arange(6))):
            raise ValueError("the scene's first six dofs must be the arm's")
        self._base_site = m.site("hand_base").id
        self._base_body = int(m.site_bodyid[self._base_site])
        self._palm_site = m.site("palm").id
        self._palm_body = int(m.site_bodyid[self._palm_site])
        self._tip_sites = np.array([m.site(scene.HAND_PREFIX + "S_" + t).id for t in scene.FINGERTIPS])
        self._tip_bodies = m.site_bodyid[self._tip_sites]
        self._tip_roots = m.body_rootid[self._tip_bodies]
        hand_jnt = [m.joint(scene.HAND_PREFIX + j).id for j in scene.HAND_JOINTS]
        # (low, high) limits of the arm joints, the hand joints and the hand actuators' targets
        self._arm_lo, self._arm_hi = jnp.asarray(m.jnt_range[self._arm_qpos]).T
        self._hand_lo, self._hand_hi = jnp.asarray(m.jnt_range[hand_jnt]).T
        self._ctrl_lo, self._ctrl_hi = jnp.asarray(m.actuator_ctrlrange[6:]).T
        key = m.key("home")
        self._home_qpos, self._home_ctrl = jnp.asarray(key.qpos), jnp.asarray(key.ctrl)
        # Every episode starts with the robot at the same pose, so its kinematics are computed once, here,
        # on the CPU; a reset only moves the object (whose own kinematics mjx.step recomputes).
        home = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, home, key.id)
        mujoco.mj_forward(m, home)
        sizes = warp_buffer_sizes(m, config.warp_envs) if config.impl == "warp" else {}
        self._home_data = mjx.put_data(m, home, impl=config.impl, **sizes)
        self._tmpl_mass = float(m.body_mass[self._obj_body])
        self._tmpl_inertia = float(np.mean(m.body_inertia[self._obj_body]))
        self._tmpl_body_invweight = jnp.asarray(m.body_invweight0[self._obj_body])
        self._tmpl_dof_invweight = jnp.asarray(m.dof_invweight0[self._obj_dof:self._obj_dof + 6])
        self.table_top = scene.TABLE_TOP_Z
        self._table_xy = jnp.asarray(scene.TABLE_CENTER[:2])
        self._table_half_xy = jnp.asarray(scene.TABLE_SIZE[:2]) / 2

    # ------------------------------------------------------------------------------------------------------
    # per-env physics model

    def physics_model(self, obj: jax.Array, mass: jax.Array) -> mjx.Model:
        """The shared model with object `obj`'s geometry in the slots and mass `mass` (inertia scaled)."""
        t, mx = self.tasks, self.mjx_model
        bs, cs = t.box_size[obj], t.capsule_size[obj]  # (NB, 3), (NC, 2)
        cap_size = jnp.concatenate([cs, jnp.zeros((cs.shape[0], 1))], axis=-1)
        geoms = np.concatenate([self._box_geoms, self._cap_geoms])
        size = jnp.concatenate([bs, cap_size])
        pos = jnp.concatenate([t.box_pos[obj], t.capsule_pos[obj]])
        quat = jnp.concatenate([t.box_quat[obj], t.capsule_quat[obj]])
        rbound = jnp.concatenate([jnp.linalg.norm(bs, axis=-1), cs[:, 0] + cs[:, 1]])
        half = jnp.concatenate([bs, jnp.stack([cs[:, 0], cs[:, 0], cs[:, 0] + cs[:, 1]], -1)])
        # the box around each geom, (centre, half-size): MJX-JAX keeps it as 6 numbers a geom, MJX-Warp as 2 x 3
        aabb = jnp.stack([jnp.zeros_like(half), half], axis=-2).reshape((-1, *mx.geom_aabb.shape[1:]))
        inertia = t.inertia[obj] * (mass / t.mass[obj])
        inv_mass_ratio = self._tmpl_mass / mass
        inv_inertia_ratio = self._tmpl_inertia / jnp.mean(inertia)
        b = self._obj_body
        return mx.tree_replace({
            "geom_size": jnp.asarray(mx.geom_size).at[geoms].set(size),
            "geom_pos": jnp.asarray(mx.geom_pos).at[geoms].set(pos),
            "geom_quat": jnp.asarray(mx.geom_quat).at[geoms].set(quat),
            "geom_rbound": jnp.asarray(mx.geom_rbound).at[geoms].set(rbound),
            "geom_aabb": jnp.asarray(mx.geom_aabb).at[geoms].set(aabb),
            "body_mass": jnp.asarray(mx.body_mass).at[b].set(mass),
            # the object's subtree is itself, the world's all bodies: MuJoCo Warp divides by these (subtree_com)
            # where MJX-JAX sums body_mass
            "body_subtreemass": jnp.asarray(mx.body_subtreemass).at[b].set(mass).at[0].add(mass - self._tmpl_mass),
            "body_inertia": jnp.asarray(mx.body_inertia).at[b].set(inertia),
            "body_iquat": jnp.asarray(mx.body_iquat).at[b].set(t.iquat[obj]),
            "body_ipos": jnp.asarray(mx.body_ipos).at[b].set(jnp.zeros(3)),
            "body_invweight0": jnp.asarray(mx.body_invweight0).at[b].set(
                self._tmpl_body_invweight * jnp.stack([inv_mass_ratio, inv_inertia_ratio])),
            "dof_invweight0": jnp.asarray(mx.dof_invweight0).at[self._obj_dof:self._obj_dof + 6].set(
                self._tmpl_dof_invweight * jnp.repeat(jnp.stack([inv_mass_ratio, inv_inertia_ratio]), 3)),
        })

    def _lowest_point(self, obj, quat):
        """Height of the object's lowest point below its centre of mass at orientation `quat`."""
        t = self.tasks
        rot = quat_to_mat(quat)
        box_rot = rot @ quat_to_mat(t.box_quat[obj])  # (NB, 3, 3)
        box_z = (rot @ t.box_pos[obj].T).T[:, 2] - jnp.sum(jnp.abs(box_rot[:, 2, :]) * t.box_size[obj], -1)
        cap_rot = rot @ quat_to_mat(t.capsule_quat[obj])
        cap_c = (rot @ t.capsule_pos[obj].T).T[:, 2]
        r, hl = t.capsule_size[obj][:, 0], t.capsule_size[obj][:, 1]
        cap_z = cap_c - jnp.abs(cap_rot[:, 2, 2]) * hl - r
        return -jnp.minimum(box_z.min(), cap_z.min())

    # ------------------------------------------------------------------------------------------------------
    # ids a renderer or a scripted controller needs (videos.py)

    @property
    def object_geoms(self) -> tuple[np.ndarray, np.ndarray]:
        """Geom ids of the object's box slots and capsule slots in the model, in the task set's slot order."""
        return self._box_geoms, self._cap_geoms

    @property
    def object_qpos_adr(self) -> int:
        """Where the object's free joint starts in qpos: position (3), then quaternion (4, w x y z)."""
        return self._obj_qpos

    # ------------------------------------------------------------------------------------------------------
    # reset / step

    def program_key(self, pool_as_data: bool = False) -> tuple:
        """What programs closing over this env depend on (equal keys: the same programs, traced once per process by
        common.shared): its task set and MuJoCo model, its config but SETTINGS_FIELDS and, unless the programs
        take their params as an argument (pool_as_data), its goal pool."""
        if self._program_key is None:
            model = np.zeros(mujoco.mj_sizeModel(self.mj_model), np.uint8)
            mujoco.mj_saveModel(self.mj_model, None, model)
            unused = ("warp_envs",) if self.config.impl != "warp" else ()
            config = dataclasses.replace(self.config, **{f: getattr(EnvConfig(), f)
                                                         for f in (*SETTINGS_FIELDS, "point_cloud", *unused)})
            self._program_key = (digest(self.tasks), hashlib.sha1(model).hexdigest(), config)
        return self._program_key + (() if pool_as_data else (digest(self.goal_pool),))

    def reset(self, key: jax.Array, params: EnvParams | None = None, *, goal: jax.Array | None = None) -> State:
        """A new episode on `goal`, or one drawn from params.pool (default params: the env's goal ids and config,
        kept through auto-resets): the object dropped at a random x/y, orientation and mass, the robot at home."""
        params = self.params if params is None else params
        k_goal, k_mass, k_xy, k_rot, k_nom, k_next = jax.random.split(key, 6)
        goal = draw_goal(k_goal, params.pool) if goal is None else goal
        return self._reset(goal, k_mass, k_xy, k_rot, k_nom, k_next, params)

    def _reset(self, goal, k_mass, k_xy, k_rot, k_nom, k_next, params: EnvParams,
               data: mjx.Data | None = None) -> State:
        settings = params.settings
        cfg = self.config
        obj = self.tasks.goal_object[goal]
        mass = jax.random.uniform(k_mass, (), minval=cfg.mass_range[0], maxval=cfg.mass_range[1])
        quat = jnp.where(jax.random.uniform(k_nom) < cfg.nominal_orientation_prob,
                         jnp.array([1.0, 0.0, 0.0, 0.0]), random_quat(k_rot))
        # the start curriculum (ours): a reachable resting pose, by drop probability, at a random yaw; keys
        # folded from k_rot, so that the paper's draw above is the same with or without it
        k_use, k_pose, k_yaw = jax.random.split(jax.random.fold_in(k_rot, 1), 3)
        cdf = self.tasks.goal_rest_cdf[goal]
        pose = jnp.minimum(jnp.searchsorted(cdf, jax.random.uniform(k_pose)), cdf.shape[0] - 1)
        yaw = jax.random.uniform(k_yaw, (), minval=-jnp.pi, maxval=jnp.pi)
        turn = jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)])
        rest = quat_mul(turn, self.tasks.goal_rest_quat[goal, pose])
        quat = jnp.where((cdf[-1] > 0) & (jax.random.uniform(k_use) < settings.rest_start_prob), rest, quat)
        xy = jax.random.uniform(k_xy, (2,), minval=-1.0, maxval=1.0) * jnp.asarray(cfg.object_xy_range)
        z = self.table_top + self._lowest_point(obj, quat) + 0.002
        qpos = self._home_qpos.at[self._obj_qpos:self._obj_qpos + 7].set(jnp.concatenate([xy, z[None], quat]))
        info = {"goal": goal, "object": obj, "mass": mass, "step": jnp.zeros((), jnp.int32),
                "arm_target": self._home_ctrl[:6], "hand_target": self._home_ctrl[6:], "rng": k_next,
                "truncation": jnp.zeros(()), "nan_resets": jnp.zeros((), jnp.int32), "params": params,
                "prev_action": jnp.zeros(ACTION_DIM)}  # the action-rate penalty's a_{t-1}: zero at the start
        data = self._home_data if data is None else data
        home = {f: getattr(self._home_data, f) for f in _RESET_FIELDS}
        b = self._obj_body
        home.update(qpos=qpos, xpos=home["xpos"].at[b].set(qpos[self._obj_qpos:][:3]),
                    xquat=home["xquat"].at[b].set(quat))
        data = data.replace(**home)
        obs, pose = self._observe(data, info, jax.random.fold_in(k_next, 1))  # noise key apart from the env's rng
        dist = distances(*pose, *self._goal(goal))
        info["final_obs"] = obs
        metrics = self._metrics(dist, jnp.zeros(()), jnp.zeros(6), jnp.zeros((), bool), jnp.zeros((), bool))
        return State(data=data, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()), metrics=metrics, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """One 1/30 s control step; an env that is done is reset (its last observation in info["final_obs"]), onto
        a goal drawn from info["params"].pool if config.resample_goal."""
        if action.shape != (ACTION_DIM,):
            raise ValueError(f"an action must have shape ({ACTION_DIM},) per env (6 base + 20 hand), "
                             f"got {action.shape}; vmap step over a batch")
        cfg, info = self.config, dict(state.info)
        settings = info["params"].settings
        action = jnp.clip(action, -1.0, 1.0)
        model = self.physics_model(info["object"], info["mass"])
        data = state.data

        # ARM: relative hand-base motion -> arm joint targets by damped least squares on the MJX Jacobian
        move = action[:3] * BASE_SPEED * self.dt
        move = move * jnp.minimum(1.0, BASE_MAX_STEP / jnp.maximum(jnp.linalg.norm(move), 1e-9))
        turn = action[3:6] * BASE_ANGULAR_SPEED * self.dt  # a world-frame rotation vector
        dq = self._ik(model, data, move, turn)
        arm_q = data.qpos[:6]
        arm_target = jnp.clip(info["arm_target"] + dq, arm_q - ARM_MAX_LAG, arm_q + ARM_MAX_LAG)
        arm_target = jnp.clip(arm_target, self._arm_lo, self._arm_hi)
        # HAND: relative joint targets, clipped to the actuators' ranges
        hand_target = self.hand_target_after(info["hand_target"], action[6:])
        data = data.replace(ctrl=jnp.concatenate([arm_target, hand_target]))
        data = jax.lax.fori_loop(0, self._substeps, lambda _, d: mjx.step(model, d), data)

        info.update(arm_target=arm_target, hand_target=hand_target, step=info["step"] + 1)
        key, k_noise, k_reset = jax.random.split(info["rng"], 3)
        info["rng"] = key
        obs, pose = self._observe(data, info, k_noise)
        dist = distances(*pose, *self._goal(info["goal"]))
        success = is_success(*dist, settings.thresholds)
        obj_pos = data.qpos[self._obj_qpos:self._obj_qpos + 3]
        outside = jnp.abs(obj_pos[:2] - self._table_xy) - self._table_half_xy
        fell = ((obj_pos[2] < self.table_top - cfg.fall_depth) | (obj_pos[2] > self.table_top + cfg.escape_margin)
                | jnp.any(outside > cfg.escape_margin))
        # the kind is data (settings.reward): under vmap the switch computes the three and selects one
        terms = jax.lax.switch(settings.reward,
                               [functools.partial(mutual_reward.reward_terms, kind=k) for k in mutual_reward.KINDS],
                               *dist, action[:6], success)
        # ours, weight 0 by default (then this adds -0.0: the paper's reward exactly)
        rate = mutual_reward.action_rate_penalty(action, info["prev_action"], settings.action_rate_coef)
        change, info["prev_action"] = mutual_reward.action_change(action, info["prev_action"]), action
        reward = terms.total + rate
        # non-finite or diverged (a NaN speed fails the comparison too)
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.abs(data.qvel) <= MAX_SPEED)
        timeout = info["step"] >= cfg.episode_length
        done = success | fell | timeout | ~finite
        reward = jnp.where(finite, reward, 0.0)
        # a non-finite env's last observation is the one it acted on: a truncation bootstraps from its value
        obs = jax.tree_util.tree_map(lambda x, last: jnp.where(finite, x, last), obs, state.obs)
        metrics = self._metrics(dist, reward, action[:6], success, fell, terms, rate, change)
        metrics["timeout"] = (timeout & ~success & ~fell).astype(jnp.float32)

        # AUTO-RESET: done envs start over; non-finite or diverged envs too, counted, never passed on
        info["truncation"] = ((timeout | ~finite) & ~success & ~fell).astype(jnp.float32)
        info["nan_resets"] = info["nan_resets"] + (~finite).astype(jnp.int32)
        info["final_obs"] = obs
        k_goal, k_mass, k_xy, k_rot, k_nom, k_next = jax.random.split(k_reset, 6)
        goal = draw_goal(k_goal, info["params"].pool) if cfg.resample_goal else info["goal"]
        fresh = self._reset(goal, k_mass, k_xy, k_rot, k_nom, k_next, info["params"], data=data)
        fresh.info.update(nan_resets=info["nan_resets"], truncation=info["truncation"], final_obs=obs)
        stepped = State(data=data, obs=obs, reward=reward, done=done.astype(jnp.float32), metrics=metrics, info=info)
        out = select(done, fresh, stepped)
        out.info["params"] = info["params"]  # the same on both sides: passed through, not copied per step
        metrics["nan_reset"] = (~finite).astype(jnp.float32)
        return out.replace(reward=reward, done=done.astype(jnp.float32), metrics=metrics)

    # ------------------------------------------------------------------------------------------------------
    # pieces

    def set_state(self, state: State, qpos: jax.Array, qvel: jax.Array | None = None) -> State:
        """`state` moved to `qpos` (and `qvel`, default zero), its kinematics and observations recomputed
        and its joint targets set to the new joint positions: for tests and scripted starts."""
        model = self.physics_model(state.info["object"], state.info["mass"])
        qvel = jnp.zeros(self.mj_model.nv) if qvel is None else qvel
        data = mjx.forward(model, state.data.replace(qpos=qpos, qvel=qvel))
        info = dict(state.info, arm_target=qpos[:6], hand_target=qpos[self._hand_act_qpos])
        obs, pose = self._observe(data, info, jax.random.fold_in(info["rng"], 1))
        dist = distances(*pose, *self._goal(info["goal"]))
        metrics = dict(state.metrics, **{"dist/pos": dist[0], "dist/ori": dist[1], "dist/joint": dist[2]})
        return state.replace(data=data.replace(ctrl=jnp.concatenate([qpos[:6], qpos[self._hand_act_qpos]])), obs=obs,
                             metrics=metrics, info=info)

    def goal_grasp_in_air(self, state: State, hand_joints: jax.Array, hold_ctrl: jax.Array) -> tuple[State, mjx.Model]:
        """`state` set to its goal's grasp in the air (hand at `hand_joints` (24), object where the goal puts it in the
        palm frame, arm servos at their joints, the hand's at `hold_ctrl` (20)), and the model with the table 10 m
        down (MJX fixes the colliding pairs when it traces): does a goal hold under MJX (benchmarks/contact_budget)."""
        model = self.physics_model(state.info["object"], state.info["mass"])
        qpos = state.data.qpos.at[self._hand_qpos].set(hand_joints)
        # forward kinematics alone (a whole mjx.forward more would double the compile time on a CPU): the palm
        # where the goal's wrist puts it
        palm_pos, palm_quat = self.palm_pose(mjx.kinematics(model, state.data.replace(qpos=qpos)))
        goal_pos, goal_quat, _ = self._goal(state.info["goal"])
        obj_qpos = jnp.concatenate([palm_pos + quat_to_mat(palm_quat) @ goal_pos, quat_mul(palm_quat, goal_quat)])
        placed = self.set_state(state, qpos.at[self._obj_qpos:self._obj_qpos + 7].set(obj_qpos))
        placed = placed.replace(data=placed.data.replace(ctrl=jnp.concatenate([qpos[:6], hold_ctrl])))
        table = np.array([self.mj_model.geom("table").id, self.mj_model.geom("table_plane").id])
        return placed, model.replace(geom_pos=model.geom_pos.at[table, 2].add(-10.0))

    def hand_target_after(self, hand_target, hand_action):
        """The 20 hand actuators' targets after a step's hand action in [-1, 1]: moved by a * finger_action_scale *
        dt (EnvConfig), clipped to the actuators' ranges."""
        scale = self.config.finger_action_scale
        return jnp.clip(hand_target + hand_action * scale * self.dt, self._ctrl_lo, self._ctrl_hi)

    def _ik(self, model, data, move, turn):
        """dq = J^T (J J^T + lambda^2 I)^-1 [dx; dtheta] for the hand base, arm columns only."""
        jacp, jacr = mjx.jac(model, data, data.site_xpos[self._base_site], self._base_body)
        jac = jnp.concatenate([jacp[:6].T, jacr[:6].T])  # (6, 6)
        err = jnp.concatenate([move, turn])
        return jac.T @ jnp.linalg.solve(jac @ jac.T + IK_DAMPING**2 * jnp.eye(6), err)

    def _goal(self, goal):
        t = self.tasks
        return t.goal_pos[goal], t.goal_quat[goal], t.goal_joints[goal]

    def palm_pose(self, data):
        return data.site_xpos[self._palm_site], data.xquat[self._palm_body]

    def object_pose(self, data):
        """The object's pose from the kinematics of `data`, consistent in time with the palm's."""
        return data.xpos[self._obj_body], data.xquat[self._obj_body]

    def to_palm(self, data, pos, quat):
        """A world pose in the palm frame."""
        palm_pos, palm_quat = self.palm_pose(data)
        rot = quat_to_mat(palm_quat)
        return (pos - palm_pos) @ rot, quat_mul(quat_conj(palm_quat), quat)

    def _observe(self, data, info, key):
        """Teacher (228), student (89) and geometry observations; and the true object pose in the palm frame
        with the finger joints, for distances."""
        t = self.tasks
        obj, goal = info["object"], info["goal"]
        obj_pos, obj_quat = self.object_pose(data)
        pose_palm = self.to_palm(data, obj_pos, obj_quat)
        finger_q = data.qpos[self._finger_qpos]
        # observed object pose: the true one, with Gaussian noise if configured (Table V)
        k_pos, k_rot = jax.random.split(key)
        noise = info["params"].settings.obs_noise
        seen_pos = obj_pos + noise[0] * jax.random.normal(k_pos, (3,))
        seen_quat = quat_mul(quat_from_rotvec(noise[1] * jax.random.normal(k_rot, (3,))), obj_quat)
        seen_pos_palm, seen_quat_palm = self.to_palm(data, seen_pos, seen_quat)

        base_pos, base_quat = data.site_xpos[self._base_site], data.xquat[self._base_body]
        arm_q = to_unit_range(data.qpos[:6], self._arm_lo, self._arm_hi)
        hand_q = to_unit_range(data.qpos[self._hand_qpos], self._hand_lo, self._hand_hi)
        arm_v = VELOCITY_SCALE * data.qvel[:6]
        hand_v = VELOCITY_SCALE * data.qvel[self._hand_dof]
        palm_pos, palm_quat = self.palm_pose(data)
        palm_rot = quat_to_mat(palm_quat)
        tip_pos = (data.site_xpos[self._tip_sites] - palm_pos) @ palm_rot  # (5, 3)
        tip_quat = quat_mul(quat_conj(palm_quat)[None], data.xquat[self._tip_bodies])  # (5, 4)
        cvel = data.cvel[self._tip_bodies]  # (5, 6) [angular, linear at the root's subtree com]
        offset = data.site_xpos[self._tip_sites] - data.subtree_com[self._tip_roots]
        tip_lin = cvel[:, 3:] + jnp.cross(cvel[:, :3], offset)
        tip_ang = cvel[:, :3]
        obj_lin = data.qvel[self._obj_dof:self._obj_dof + 3]
        # body -> world; scaled like the joint velocities (the authors' code tags it a velocity, not the linear one)
        obj_ang = VELOCITY_SCALE * quat_to_mat(obj_quat) @ data.qvel[self._obj_dof + 3:self._obj_dof + 6]
        bbox = t.bbox[obj].reshape(6)
        goal_pos, goal_quat, goal_joints = self._goal(goal)
        # every observed quaternion with w >= 0 (not in the paper: one input per rotation, not two)
        seen_quat_palm = quat_canonical(seen_quat_palm)
        q_base, q_tip, q_seen, q_goal = (quat_canonical(q) for q in (base_quat, tip_quat, seen_quat, goal_quat))
        q_diff = quat_canonical(quat_mul(seen_quat_palm, quat_conj(goal_quat)))
        hand_target = to_unit_range(info["hand_target"], self._ctrl_lo, self._ctrl_hi)
        teacher = jnp.concatenate([
            base_pos, q_base, arm_q, arm_v, hand_q, hand_v,
            tip_pos.reshape(-1), q_tip.reshape(-1), tip_lin.reshape(-1), tip_ang.reshape(-1),
            seen_pos, q_seen, seen_pos_palm, seen_quat_palm, obj_lin, obj_ang, bbox,
            goal_pos, goal_pos - seen_pos_palm, q_goal, q_diff, goal_joints, goal_joints - finger_q,
            hand_target])
        student = jnp.concatenate([base_pos, q_base, arm_q, hand_q, seen_pos_palm, seen_quat_palm,
                                   goal_pos, q_goal, goal_joints, hand_target])
        obs = {"teacher": jnp.clip(teacher, -OBS_CLIP, OBS_CLIP), "student": jnp.clip(student, -OBS_CLIP, OBS_CLIP),
               "bbox": bbox}
        return obs, (pose_palm[0], pose_palm[1], finger_q)

    def observations(self, state: State) -> dict:
        """state.obs and, with EnvConfig.point_cloud, "points" (..., P, 3): the object's surface points placed by
        its observed pose in the palm frame (the student's, noise included). Computed from the state outside
        step, so that envs with and without the cloud compile one step program; any batch shape."""
        if not self.config.point_cloud:
            return state.obs
        seen = state.obs["student"][..., STUDENT_SEEN_POSE]

        def place(obj, pose):
            return self.tasks.points[obj] @ quat_to_mat(pose[3:]).T + pose[:3]

        points = jnp.vectorize(place, signature="(),(n)->(p,d)")(state.info["object"], seen)
        return dict(state.obs, points=points)

    @staticmethod
    def _metrics(dist, reward, base_action, success, fell, terms=None, rate=None, change=None):
        """Distances; the reward, its terms as added (mutual_reward.RewardTerms, the action rate) and the psi's;
        reward/action: ||a_base||; action/change: ||a_t - a_{t-1}||^2 at any weight. Terms are 0 at a reset."""
        zero = jnp.zeros(())
        terms = terms._asdict() if terms is not None else dict.fromkeys(mutual_reward.RewardTerms._fields, zero)
        return {"dist/pos": dist[0], "dist/ori": dist[1], "dist/joint": dist[2], "reward/total": reward,
                **{f"reward/{k}": v for k, v in terms.items() if k != "total"},
                "reward/action_rate": zero if rate is None else rate, "reward/action": jnp.linalg.norm(base_action),
                "action/change": zero if change is None else change, "success": success.astype(jnp.float32),
                "fell": fell.astype(jnp.float32), "timeout": zero, "nan_reset": zero}
