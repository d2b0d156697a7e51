"""Videos of evaluation episodes of any policy, rendered offscreen with MuJoCo, the goal grasp shown as a ghost.

    python videos.py runs/experts/default-c3-mutual-teacher-s0                 # 4 of the expert's training goals
    python videos.py runs/students/default-moe-d20-pose-s0 --split test --episodes 8
    python videos.py runs/experts/default-g2-mutual-teacher-s0 --goals 2 --episodes 2 --out-dir videos/

The run directory is an expert's (ppo_expert.py), a diffusion student's (diffusion_student.py) or a BC
regressor's (baselines/bc.py); its config.json says which. Each episode runs in the batched env exactly as
the policy is evaluated (its goal kept, a random placement, deterministic expert actions or the student's
sampled ones) until its first episode ends, then is replayed on the CPU model and written as one MP4 per
episode, `{goal}-{object}-{intent}-{n}.mp4`, into `<run>/videos/` (or --out-dir), with `videos.json` listing
each file's goal, success and length.

The ghost is the ShadowHand at the goal's joint angles, translucent, placed where the palm must be for the
object's current pose to be the goal pose: when the real hand covers the ghost, the episode has succeeded.
Rendering uses MUJOCO_GL=egl unless MUJOCO_GL is set (Mesa's software EGL works on a machine without a GPU).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import warnings
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")
# imageio-ffmpeg starts ffmpeg with fork + exec; Python warns about any fork in a process with threads (JAX's),
# which does not apply to a fork that execs at once
warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)

import imageio.v2 as imageio  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402

import common  # noqa: E402
import demos as D  # noqa: E402
import env as E  # noqa: E402
from assets import dataset, scene  # noqa: E402
from assets.tasks import tasks_from_dataset  # noqa: E402
from common import UsageError  # noqa: E402
from experts import load_expert  # noqa: E402

GHOST_RGBA = (0.2, 0.85, 0.3, 0.35)


@dataclasses.dataclass
class Args:
    run: tyro.conf.Positional[str]
    """Run directory of an expert (ppo_expert.py) or a diffusion student (diffusion_student.py)."""
    goals: str = ""
    """Comma-separated goal ids; default: the first goals of --split (an expert's: those it trained on)."""
    split: str = "train"
    """Which goals by default: train or test (of the data set; for an expert, of its clusters)."""
    episodes: int = 4
    """Episodes to render (spread over the goals, one env slot each)."""
    episode_length: int = 300
    """Maximum control steps per episode (Sec. V-A: 300)."""
    width: int = 640
    height: int = 480
    success_scale: float = 1.0
    """Multiplies the success thresholds, as diffusion_student.py --success-scale (the paper's: 1)."""
    fps: int = 30
    """Frames per second of the MP4 (30: real time at the 30 Hz control rate)."""
    out_dir: str | None = None
    """Where the MP4s go (default: <run>/videos)."""
    data: str | None = None
    """The data set (default: the directory the run recorded); pass a copy of it for a run made elsewhere."""
    seed: int = 0
    """Seed of the resets and of the student's sampling."""
    nominal_orientation_prob: float | None = None
    """Share of resets with the object upright (default: the run's own, as its evaluation uses: an expert's
    training resets, a student's demonstrations'; else the authors' 0.2)."""


# ----------------------------------------------------------------------------------------------------------
# POLICIES: what a run directory holds, as demos.make_rollout's act(params, obs, carry, first, key)


@dataclasses.dataclass(frozen=True)
class Policy:
    act: Callable  # act(params, obs, carry, first, key) -> (action, carry), on a batch
    params: object
    carry: Callable[[E.PregraspEnv, int], object]  # (env, batch) -> the initial carry
    record: dict  # what names the run's data set (data_root, data_digest): its config.json or its demos' meta.json
    goals: dict[str, list[int]] | None  # default goals per split; None: the data set's
    point_cloud: bool
    nominal: float  # share of upright resets the run is evaluated with
    dynamics: dict = dataclasses.field(default_factory=dict)  # the env settings its expert trained with (demos)


def load_policy(run) -> Policy:
    run = pathlib.Path(run)
    config_path = run / "config.json"
    if not config_path.exists():
        raise UsageError(f"{run} is not a run directory (no config.json); pass an expert's or a student's")
    config = json.loads(config_path.read_text())
    args = config.get("args", {})
    if "clip_eps" in args:  # ppo_expert.py
        expert = load_expert(run)
        return Policy(act=D.stateless(D.expert_policy(expert)), params=(expert.actor_params, expert.obs_norm),
                      carry=lambda env, batch: (), record=config,
                      goals={"train": config["train_goals"], "test": config["test_goals"]}, point_cloud=False,
                      nominal=float(args.get("nominal_orientation_prob", E.EnvConfig.nominal_orientation_prob)),
                      dynamics=D.expert_dynamics(args))
    if "num_train_timesteps" in args or config.get("model") == "bc":  # diffusion_student.py, baselines/bc.py
        import diffusion_student as DS
        import students

        if config.get("model") == "bc":
            from baselines import bc

            student = bc.load_policy(run)
        else:
            student = DS.load_student(run)

        def carry(env, batch):
            a = student.args
            shapes = jax.eval_shape(lambda k: students.observe(env.reset(k).obs, a.geometry, a.vector),
                                    jax.random.PRNGKey(0))
            return {k: jnp.zeros((batch, student.args.obs_steps, *s.shape), s.dtype) for k, s in shapes.items()}

        demos_meta = json.loads((pathlib.Path(config["demos_dir"]) / "meta.json").read_text())
        return Policy(act=students.history_act(student.policy, student.args.geometry, student.args.vector),
                      params=(student.params, student.norm),
                      carry=carry, record=demos_meta, goals=None,
                      point_cloud=student.args.geometry == "pose+pointcloud",
                      nominal=students.eval_nominal_prob(student.args, demos_meta),
                      dynamics=D.expert_dynamics(demos_meta))
    raise UsageError(f"{config_path} is neither an expert's nor a student's; pass a ppo_expert.py, "
                     "diffusion_student.py or baselines/bc.py run directory")


# ----------------------------------------------------------------------------------------------------------
# ROLLOUT on the device, then REPLAY and RENDER on the CPU


def rollout(env: E.PregraspEnv, policy: Policy, goals: np.ndarray, key) -> dict[str, np.ndarray]:
    """Runs every slot until its first episode ends; (T, B, ...) joint positions, done and success (the state
    after the step that ended an episode is the reset one, so its last frame is the one before)."""
    reset = jax.jit(jax.vmap(lambda k, g: env.reset(k, goal=g)))
    step = jax.jit(jax.vmap(env.step))
    act = jax.jit(lambda p, state, c, first, k: policy.act(p, env.observations(state), c, first, k))
    # every input committed to one device, as demos.make_rollout does: the same compiled step serves both
    device = jax.devices()[0]
    params, carry, goals, key = jax.device_put((policy.params, policy.carry(env, len(goals)),
                                                jnp.asarray(goals, jnp.int32), key), device)
    k_reset, k_act = jax.random.split(key)
    state = reset(jax.random.split(k_reset, goals.shape[0]), goals)
    first = jax.device_put(jnp.ones(goals.shape, bool), device)
    qpos, done, success = [np.asarray(state.data.qpos)], [], []
    finished = np.zeros(len(goals), bool)
    for t in range(env.config.episode_length):
        action, carry = act(params, state, carry, first, jax.random.fold_in(k_act, t))
        state = step(state, jnp.clip(action, -1.0, 1.0))
        first = state.done > 0
        done.append(np.asarray(state.done) > 0)
        success.append(np.asarray(state.metrics["success"]) > 0)
        qpos.append(np.asarray(state.data.qpos))
        finished |= done[-1]
        if finished.all():
            break
    return {"qpos": np.stack(qpos), "done": np.stack(done), "success": np.stack(success)}


class Renderer:
    """The scene with one env's object, its state set from joint positions, and the ghost hand of a goal."""

    def __init__(self, env: E.PregraspEnv, data: dataset.Dataset, width: int, height: int):
        self.env, self.data = env, data
        self.model = env.mj_model.__copy__()
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
        self.mjdata = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.lookat[:] = [0.0, 0.0, scene.TABLE_TOP_Z + 0.08]
        self.camera.distance, self.camera.azimuth, self.camera.elevation = 1.1, 150.0, -25.0
        # the ghost: the hand alone (palm frame at the origin), its visual geoms drawn as scene geoms
        self.hand = scene.build_grasp_model(data.objects[0])
        self.hand_data = mujoco.MjData(self.hand)
        self._hand_qpos = [self.hand.jnt_qposadr[self.hand.joint(scene.HAND_PREFIX + j).id] for j in scene.HAND_JOINTS]
        h = self.hand
        skip = {0, h.body("object").id, h.body(scene.HAND_PREFIX + "forearm").id}  # world, object, forearm
        self._ghost_geoms = [g for g in range(h.ngeom) if h.geom_contype[g] == 0 and h.geom_conaffinity[g] == 0
                             and h.geom_rgba[g, 3] > 0 and h.geom_bodyid[g] not in skip]

    def set_object(self, obj: int) -> None:
        t = self.env.tasks
        m = self.model
        boxes, capsules = self.env.object_geoms
        for slots, size, pos, quat in ((boxes, np.asarray(t.box_size[obj]), t.box_pos, t.box_quat),
                                       (capsules, np.asarray(t.capsule_size[obj]), t.capsule_pos, t.capsule_quat)):
            m.geom_size[slots, :size.shape[1]] = size
            m.geom_pos[slots] = np.asarray(pos[obj])
            m.geom_quat[slots] = np.asarray(quat[obj])

    def set_goal(self, goal: int) -> None:
        g = self.data.goals
        self.hand_data.qpos[:] = 0
        self.hand_data.qpos[self._hand_qpos] = g["hand_joints"][goal]
        mujoco.mj_kinematics(self.hand, self.hand_data)
        # the palm's pose w.r.t. the object at the goal: inverse of the object's pose w.r.t. the palm
        self._palm_in_obj = (np.zeros(3), np.zeros(4))
        mujoco.mju_negPose(*self._palm_in_obj, g["obj_pos"][goal], g["obj_quat"][goal])

    def frame(self, qpos: np.ndarray) -> np.ndarray:
        self.mjdata.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.mjdata)
        self.renderer.update_scene(self.mjdata, self.camera)
        # where the palm must be for the object's current pose to be the goal pose
        a = self.env.object_qpos_adr
        palm_pos, palm_quat = np.zeros(3), np.zeros(4)
        mujoco.mju_mulPose(palm_pos, palm_quat, qpos[a:a + 3], qpos[a + 3:a + 7], *self._palm_in_obj)
        palm_rot = np.zeros(9)
        mujoco.mju_quat2Mat(palm_rot, palm_quat)
        palm_rot = palm_rot.reshape(3, 3)
        scn = self.renderer.scene
        for g in self._ghost_geoms:
            if scn.ngeom >= scn.maxgeom:
                break
            geom = scn.geoms[scn.ngeom]
            pos = palm_pos + palm_rot @ self.hand_data.geom_xpos[g]
            mat = palm_rot @ self.hand_data.geom_xmat[g].reshape(3, 3)
            mujoco.mjv_initGeom(geom, int(self.hand.geom_type[g]), self.hand.geom_size[g], pos, mat.ravel(),
                                np.asarray(GHOST_RGBA, np.float32))
            if self.hand.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                name = mujoco.mj_id2name(self.hand, mujoco.mjtObj.mjOBJ_MESH, int(self.hand.geom_dataid[g]))
                geom.dataid = 2 * self.model.mesh(name).id  # mjvGeom: 2 x mesh id (the mesh, not its hull)
            scn.ngeom += 1
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def load_data(policy: Policy, path: str | None) -> dataset.Dataset:
    """The run's data set: `path` (--data) or the directory it recorded, checked to be the one it was made from."""
    recorded = policy.record.get("data_root")
    if path is not None and not pathlib.Path(path).is_dir():
        raise UsageError(f"--data {path} is not a directory; pass a data set's (python -m assets builds one)")
    path = path or recorded
    if not pathlib.Path(path).is_dir():
        raise UsageError(f"the run's data set {path} is not on this machine; pass a copy of it with --data")
    data = dataset.load(path)
    if not dataset.made_from(data, policy.record):
        raise UsageError(f"the run was made from the data set {recorded}, not {data.root.resolve()} (nor a copy of "
                         "it); pass that data set with --data")
    return data


def default_goals(policy: Policy, data: dataset.Dataset, split: str, count: int) -> list[int]:
    if split not in ("train", "test"):
        raise UsageError(f"--split {split!r}: use train or test")
    goals = policy.goals[split] if policy.goals is not None else np.flatnonzero(data.goal_split() == split).tolist()
    if not goals:
        raise UsageError(f"the run has no {split} goals; pass --split {'test' if split == 'train' else 'train'} or "
                         "--goals")
    return list(goals[:count])


def main(args: Args) -> list[dict]:
    if args.episodes < 1:
        raise UsageError(f"--episodes {args.episodes}: render at least one")
    policy = load_policy(args.run)
    data = load_data(policy, args.data)
    if args.goals:
        try:
            goals = [int(g) for g in args.goals.split(",")]
        except ValueError:
            raise UsageError(f"--goals {args.goals!r} is not a comma-separated list of goal ids") from None
        if min(goals) < 0 or max(goals) >= data.num_goals:
            raise UsageError(f"--goals {args.goals}: the data set has goals 0 to {data.num_goals - 1}")
    else:
        goals = default_goals(policy, data, args.split, args.episodes)
    slots = np.resize(np.asarray(goals, np.int32), args.episodes)
    nominal = policy.nominal if args.nominal_orientation_prob is None else \
        common.check_nominal_prob(args.nominal_orientation_prob)
    env = D.make_env(tasks_from_dataset(data), args.episode_length, args.success_scale, policy.point_cloud,
                     nominal_orientation_prob=nominal, **policy.dynamics)
    recs = rollout(env, policy, slots, jax.random.PRNGKey(args.seed))
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else pathlib.Path(args.run) / "videos"
    out_dir.mkdir(parents=True, exist_ok=True)
    renderer = Renderer(env, data, args.width, args.height)
    listing = []
    try:
        for b, goal in enumerate(slots.tolist()):
            ended = np.flatnonzero(recs["done"][:, b])
            end = int(ended[0]) if len(ended) else recs["done"].shape[0] - 1
            obj = int(data.goals["object_id"][goal])
            renderer.set_object(obj)
            renderer.set_goal(goal)
            name = f"{goal}-{data.objects[obj].name}-{dataset.INTENTS[int(data.goals['intent'][goal])]}-{b}.mp4"
            path = out_dir / name
            tmp = out_dir / f".{name}.tmp.mp4"
            with imageio.get_writer(tmp, fps=args.fps, macro_block_size=8) as writer:
                for t in range(end + 1):  # frame t: the state before step t; the reset after the last is not shown
                    writer.append_data(renderer.frame(recs["qpos"][t, b]))
            os.replace(tmp, path)
            listing.append({"file": name, "goal": goal, "object": data.objects[obj].name,
                            "success": bool(recs["success"][end, b]), "steps": end + 1})
            print(f"wrote {path} ({end + 1} steps, {'success' if listing[-1]['success'] else 'no success'})")
    finally:
        renderer.close()
    dataset.write_json(out_dir / "videos.json", listing)
    return listing


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"videos.py: {e}") from None
