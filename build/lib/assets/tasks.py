"""A data set's objects and goals as device arrays (TaskSet): the objects packed into the scene's template of geom
slots (assets/scene.py), the goals stacked with their reachable resting poses; the goal subsets an env draws from
(GoalPool); and a content digest of such trees, which keys the programs that close over them
(env.PregraspEnv.program_key)."""

from __future__ import annotations

import hashlib
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from assets import scene
from assets.objects import UNUSED_SIZE, ObjectGeometry


@struct.dataclass
class TaskSet:
    """Objects (O) and goals (G) as device arrays. Object slots: NB boxes, NC capsules."""

    box_size: jax.Array  # (O, NB, 3) half-extents
    box_pos: jax.Array  # (O, NB, 3)
    box_quat: jax.Array  # (O, NB, 4)
    capsule_size: jax.Array  # (O, NC, 2) radius, half-length
    capsule_pos: jax.Array  # (O, NC, 3)
    capsule_quat: jax.Array  # (O, NC, 4)
    mass: jax.Array  # (O,) nominal mass at the authors' density
    inertia: jax.Array  # (O, 3) principal moments at the nominal mass
    iquat: jax.Array  # (O, 4) principal axes
    bbox: jax.Array  # (O, 2, 3) min/max corners in the object frame
    points: jax.Array  # (O, P, 3) surface points in the object frame
    goal_object: jax.Array  # (G,) int object index
    goal_pos: jax.Array  # (G, 3) object centre of mass w.r.t. the palm
    goal_quat: jax.Array  # (G, 4) object orientation w.r.t. the palm
    goal_joints: jax.Array  # (G, 18) the actuated finger joints, scene.FINGER_JOINTS order
    # the resting poses of each goal's object from which the goal is reachable on the table (EnvConfig.
    # rest_start_prob): orientations (object -> world, before a random yaw) and their cumulative drop
    # probabilities, normalised; a goal with none has an all-zero row (one identity slot without rest poses)
    goal_rest_quat: jax.Array  # (G, R, 4)
    goal_rest_cdf: jax.Array  # (G, R)

    @property
    def num_objects(self) -> int:
        return self.mass.shape[0]

    @property
    def num_goals(self) -> int:
        return self.goal_object.shape[0]


def make_task_set(objects: list[ObjectGeometry], goal_object, goal_pos, goal_quat, goal_joints,
                  num_boxes: int = scene.NUM_BOX_SLOTS, num_capsules: int = scene.NUM_CAPSULE_SLOTS,
                  rest_quat=None, rest_prob=None) -> TaskSet:
    """Packs objects into the scene's slot template and stacks the goals; `rest_quat` (G, R, 4) and
    `rest_prob` (G, R) are the goals' reachable resting poses and their drop probabilities (TaskSet)."""
    goal_object = np.asarray(goal_object, np.int32).reshape(-1)
    if len(objects) == 0 or goal_object.size == 0:
        raise ValueError("the task set is empty: give at least one object and one goal")
    if goal_object.min() < 0 or goal_object.max() >= len(objects):
        raise ValueError(f"a goal names object {int(goal_object.max())} but there are {len(objects)} objects")
    unused = (np.full(3, UNUSED_SIZE), np.zeros(3), np.array([1.0, 0, 0, 0]))

    def slots(parts, count, width, name):
        if len(parts) > count:
            raise ValueError(f"object {name} has {len(parts)} parts of one kind but the scene has {count} slots; "
                             "build the scene with more slots")
        filled = [(np.asarray(s, float)[:width], p, q) for s, p, q in parts]
        filled += [(unused[0][:width], unused[1], unused[2])] * (count - len(parts))
        return [np.stack([f[i] for f in filled]) for i in range(3)]

    boxes = [slots(o.boxes, num_boxes, 3, o.name) for o in objects]
    caps = [slots(o.capsules, num_capsules, 2, o.name) for o in objects]
    f32 = lambda x: jnp.asarray(np.asarray(x), jnp.float32)  # noqa: E731
    if rest_quat is None:
        rest_quat = np.tile(np.array([1.0, 0, 0, 0]), (goal_object.size, 1, 1))
        rest_prob = np.zeros((goal_object.size, 1))
    rest_prob = np.asarray(rest_prob, np.float64)
    total = rest_prob.sum(axis=1, keepdims=True)
    rest_cdf = np.where(total > 0, np.cumsum(rest_prob, axis=1) / np.maximum(total, 1e-12), 0.0)
    return TaskSet(
        box_size=f32([b[0] for b in boxes]), box_pos=f32([b[1] for b in boxes]), box_quat=f32([b[2] for b in boxes]),
        capsule_size=f32([c[0] for c in caps]), capsule_pos=f32([c[1] for c in caps]),
        capsule_quat=f32([c[2] for c in caps]),
        mass=f32([o.mass for o in objects]), inertia=f32([o.inertia for o in objects]),
        iquat=f32([o.iquat for o in objects]), bbox=f32([o.bbox for o in objects]),
        points=f32([o.points for o in objects]),
        goal_object=jnp.asarray(goal_object), goal_pos=f32(np.reshape(goal_pos, (-1, 3))),
        goal_quat=f32(np.reshape(goal_quat, (-1, 4))),
        goal_joints=f32(np.reshape(goal_joints, (-1, len(scene.FINGER_JOINTS)))),
        goal_rest_quat=f32(rest_quat), goal_rest_cdf=f32(rest_cdf))


def tasks_from_dataset(data, goal_mask=None, extra_objects: list[ObjectGeometry] = (),
                       rest_poses: bool = False) -> TaskSet:
    """A TaskSet from an assets.dataset.Dataset: all its objects and the goals where `goal_mask` holds
    (default: all). `extra_objects` are appended after the data set's objects (with no goals). With
    `rest_poses`, the goals' reachable resting poses too (assets.reachability.reachable_rest_poses; what
    EnvConfig.rest_start_prob draws from)."""
    goals = data.goals if goal_mask is None else data.select(goal_mask)
    rest = {}
    if rest_poses:
        from assets import reachability  # noqa: PLC0415 (trimesh's stable poses, only when asked for)

        ids = np.arange(data.num_goals) if goal_mask is None else np.flatnonzero(goal_mask)
        rest_quat, rest_prob = reachability.reachable_rest_poses(data)
        rest = {"rest_quat": rest_quat[ids], "rest_prob": rest_prob[ids]}
    return make_task_set(list(data.objects) + list(extra_objects), goals["object_id"], goals["obj_pos"],
                         goals["obj_quat"], goals["finger_joints"], **rest)


def digest(tree) -> str:
    """A hash of a pytree's structure and array contents (a TaskSet): programs closing over trees with equal
    digests compute the same thing."""
    h = hashlib.sha1(repr(jax.tree.structure(tree)).encode())
    for leaf in jax.tree.leaves(tree):
        a = np.asarray(leaf)
        h.update(f"{a.shape}{a.dtype}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


class GoalPool(NamedTuple):
    """The goals an env draws at reset: ids[start:start + count]. `ids` is padded to the task set's size, so
    every goal subset of one task set has the same shapes and compiled programs taking a pool are shared
    between them; several pools can share one `ids` array, each with its own start (ppo_expert.py's stacked
    experts)."""

    ids: jax.Array  # (L,) int32
    count: jax.Array  # () int32
    start: jax.Array  # () int32


def make_goal_pool(goal_ids, num_goals: int) -> GoalPool:
    """A GoalPool of `goal_ids` (ids into a task set of `num_goals` goals), refused empty or out of range."""
    goal_ids = np.asarray(goal_ids, np.int32).reshape(-1)
    if goal_ids.size == 0:
        raise ValueError("the goal set is empty: pass at least one goal id")
    if goal_ids.min() < 0 or goal_ids.max() >= num_goals:
        raise ValueError(f"goal id {int(goal_ids.max())} is out of range: the task set has {num_goals} goals")
    padded = np.resize(goal_ids, num_goals)  # the padding repeats ids and is never drawn
    return GoalPool(ids=jnp.asarray(padded), count=jnp.asarray(len(goal_ids), jnp.int32),
                    start=jnp.zeros((), jnp.int32))


def draw_goal(key: jax.Array, pool: GoalPool) -> jax.Array:
    """A goal id drawn uniformly from the pool."""
    return pool.ids[pool.start + jax.random.randint(key, (), 0, pool.count)]
