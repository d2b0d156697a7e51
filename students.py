"""What every student shares: the diffusion policy (diffusion_student.py), BC (baselines/bc.py) and DAgger's
learner (baselines/dagger.py) read the same observations, are trained on the same demonstration windows with the
same normaliser, optimiser schedule and EMA, resume and log the same way, and are evaluated by the same closed loop.
Only the model and its loss differ (the comparison Table III makes), so each of those files holds just that. Some
of diffusion_student.py's main is here too: its flag checks (check_diffusion_args, check_plan) and, for
--distill-from, the teacher and what the distilled student takes from it (distill_teacher, distill_args,
init_from_teacher).

    feats = students.observe(env_obs, "pose")                  # the student's input at one step
    state = students.fit(args, demos, out_dir, make_trainer, check)  # train on demos.windows, or resume
    success = students.evaluate(args, env, state, goal_ids, key, plan, action_steps, action_dim)
    teacher = students.evaluate_experts(args, env, experts, expert_of_goal, goal_ids, key)  # same goals and resets
    run = students.eval_setup(args, data, demos_dir, demo_set, point_cloud)  # a main's evaluation, refused early
    report = students.evaluate_run(args, data, run, state, plan, action_steps, action_dim, settings, out_dir)

Shapes: B batch, T_o observation steps (2), T_p prediction horizon (4), D_o observation size (89, +6 with the
bounding box), D_a action size (26), P points, S demonstration steps, W windows.

Training windows (demos.windows): every length-T_p slice of every demonstration, padded at the start as Chi et
al.'s SequenceSampler does (pad_before = T_o - 1 repeats the first step, so the first action is learnt from the
history the policy sees at an episode's start: the first observation repeated; pad_after = T_a - 1 = 0):
L - T_p + T_o windows per trajectory of length L; --no-pad gives the paper's unpadded L - T_p + 1.

A student's `args` (its Args dataclass) carries the fields these functions read: geometry, vector, obs_steps,
horizon, pad, pad_end, obs_clip, seed, batch_size, train_steps, steps_per_call, checkpoint_every, max_to_keep,
device_data_gb, learning_rate, warmup_steps, progress, eval_episodes, eval_envs, rollout, data, experts,
demos_dir, demos, nominal_orientation_prob.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
from flax import struct
from tensorboardX import SummaryWriter
from tqdm import tqdm

import common
import demos as D
import env as E
from assets import dataset
from assets.tasks import tasks_from_dataset
from common import UsageError
from experts import Expert, expert_action

GEOMETRY_KEYS = {"pose": (), "pose+bbox": ("bbox",), "pose+pointcloud": ("points",)}  # beside the vector's key
PAPER_STUDENT_DIM = E.STUDENT_OBS_DIM - 20  # the paper's 69-D student vector: ours without the 20 hand targets
# parts of the 228-D teacher vector (env.py's layout): the arm's and hand's joint velocities, the object's linear and
# angular velocity, and the goal errors (position, orientation quaternion, finger joints)
TEACHER_PARTS = {"arm_v": np.r_[13:19], "hand_v": np.r_[43:67], "object_v": np.r_[146:152],
                 "errors": np.r_[161:164, 168:172, 190:208]}
# Args.vector -> the (obs key, indices or None: all) pieces concatenated
VECTORS = {"student": (("student", None),), "paper": (("student", np.r_[:PAPER_STUDENT_DIM]),),
           "teacher": (("teacher", None),),
           "student+velocities": (("student", None), ("teacher", np.concatenate(
               [TEACHER_PARTS[k] for k in ("arm_v", "hand_v", "object_v")]))),
           "student+errors": (("student", None), ("teacher", TEACHER_PARTS["errors"]))}
ACTION_STEPS = 1  # T_a: actions executed per prediction (paper: 1); the executed one is index T_o - 1
RANGE_EPS = 1e-4  # Chi's LinearNormalizer: a dimension with a smaller range is only shifted


# ----------------------------------------------------------------------------------------------------------
# STATE CONTAINERS (a checkpoint holds TrainState)


@struct.dataclass
class Normalizer:
    """y = x * scale + offset, per dimension (Chi's LinearNormalizer, mode "limits", output [-1, 1])."""

    scale: jax.Array  # (D,)
    offset: jax.Array  # (D,)


@struct.dataclass
class Norms:
    obs: Normalizer  # (D_o,)
    action: Normalizer  # (D_a,)
    points: Normalizer  # (3,) the same for every point; identity without a point cloud


@struct.dataclass
class TrainState:
    """Everything a checkpoint holds."""

    params: dict
    ema_params: dict  # Chi's EMAModel of params: what is evaluated
    opt_state: optax.OptState
    norm: Norms
    step: jax.Array  # () int32 gradient steps done
    key: jax.Array


class Batch(NamedTuple):
    obs: jax.Array  # (B, T_o, D_o) normalised
    points: jax.Array | None  # (B, T_o, P, 3) normalised, or None
    action: jax.Array  # (B, T_p, D_a) normalised


class TrainData(NamedTuple):
    """The demonstrations, normalised, and the windows into them; device or host arrays."""

    obs: Any  # (S, D_o)
    points: Any  # (S, P, 3) or None
    actions: Any  # (S, D_a)
    win_obs: Any  # (W, T_o) int32 step indices
    win_act: Any  # (W, T_p) int32


def restore_args(cls, raw: dict):
    """A student's Args dataclass `cls` from the "args" of its config.json (lists back to tuples; a field the run
    predates keeps its default)."""
    return cls(**{f.name: tuple(raw[f.name]) if isinstance(raw[f.name], list) else raw[f.name]
                  for f in dataclasses.fields(cls) if f.name in raw})


class Student(NamedTuple):
    """A trained student, restored (diffusion_student.load_student, bc.load_policy: read_run, restore_student)."""

    policy: Callable  # policy(params, norm, obs_history, key) -> action
    params: dict  # EMA parameters
    norm: Norms
    args: Any  # its Args

# ----------------------------------------------------------------------------------------------------------
# THE MIN-MAX NORMALISER (Chi's LinearNormalizer), ADAMW'S SCHEDULE, THE EMA


def fit_normalizer(x: np.ndarray) -> Normalizer:
    """Min-max to [-1, 1] over the rows of x (N, D); a dimension with a range below 1e-4 is only shifted (to 0)."""
    x = np.asarray(x, np.float64).reshape(-1, np.shape(x)[-1])
    lo, hi = x.min(axis=0), x.max(axis=0)
    span = hi - lo
    flat = span < RANGE_EPS
    scale = 2.0 / np.where(flat, 2.0, span)
    offset = np.where(flat, -lo, -1.0 - scale * lo)
    return Normalizer(scale=jnp.asarray(scale, jnp.float32), offset=jnp.asarray(offset, jnp.float32))


def identity_normalizer(dim: int) -> Normalizer:
    return Normalizer(scale=jnp.ones(dim), offset=jnp.zeros(dim))


def normalize(norm: Normalizer, x):
    return x * norm.scale + norm.offset


def normalize_obs(args, norm: Normalizer, x):
    """An observation as the policy reads it: min-max normalised (the demos span [-1, 1]), and with --obs-clip
    clipped to +-obs_clip, so that a dimension the demos barely moved cannot blow up at evaluation."""
    y = normalize(norm, x)
    return jnp.clip(y, -args.obs_clip, args.obs_clip) if args.obs_clip > 0 else y


def identity_norms(obs_dim: int, action_dim: int) -> Norms:
    """Norms that change nothing: the structure a checkpoint's normaliser is restored into."""
    return Norms(obs=identity_normalizer(obs_dim), action=identity_normalizer(action_dim),
                 points=identity_normalizer(3))


def unnormalize(norm: Normalizer, y):
    return (y - norm.offset) / norm.scale


def host_normalizer(norm: Normalizer) -> Normalizer:
    """The normaliser as numpy arrays (the demos are normalised on the host, once)."""
    return Normalizer(scale=np.asarray(norm.scale), offset=np.asarray(norm.offset))


def lr_schedule(peak: float, warmup: int, total: int) -> Callable:
    """diffusers' "cosine" with warm-up: linear 0 -> peak over `warmup` steps, then half a cosine to 0 at `total`."""

    def schedule(step):
        step = jnp.asarray(step, jnp.float32)
        progress = jnp.clip((step - warmup) / max(1, total - warmup), 0.0, 1.0)
        return peak * jnp.where(step < warmup, step / max(1, warmup), 0.5 * (1.0 + jnp.cos(jnp.pi * progress)))

    return schedule


def decay_mask(params):
    """Weight decay on weight matrices only (Chi's get_optim_groups: not biases, norms, position embeddings)."""
    return jax.tree_util.tree_map_with_path(lambda path, _: path[-1].key == "kernel", params)


def ema_decay(step, power: float, max_value: float):
    """Chi's EMAModel.get_decay (inv_gamma 1, min 0, update_after_step 0) at the update after `step` steps."""
    s = jnp.maximum(step - 1, 0).astype(jnp.float32)
    return jnp.where(s <= 0, 0.0, jnp.clip(1.0 - (1.0 + s) ** -power, 0.0, max_value))

# ----------------------------------------------------------------------------------------------------------
# OBSERVATIONS AND THEIR HISTORY (the policy's input; demos.make_rollout's act)


def input_keys(geometry: str, vector: str = "student") -> tuple[str, ...]:
    """The observation keys a student with this geometry and vector reads."""
    return (*dict.fromkeys(k for k, _ in VECTORS[vector]), *GEOMETRY_KEYS[geometry])


def check_demo_shapes(demos_dir, demo_set: D.Demos, env, geometry: str, vector: str) -> None:
    """Refuses demonstrations whose observations (those this student reads; the point cloud, which the env adds
    outside its state, aside) have other shapes than this env's."""
    env_obs = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs
    for key in (k for k in input_keys(geometry, vector) if k != "points"):
        if key in demo_set.obs and demo_set.obs[key].shape[1:] != env_obs[key].shape:
            raise UsageError(f"{demos_dir} holds {demo_set.obs[key].shape[1:]} {key} observations, this env gives "
                             f"{env_obs[key].shape}; collect the demonstrations again with this version of env.py")


def observe(obs: dict, geometry: str, vector: str = "student") -> dict:
    """The student's input at one step from an env observation (or demo step) dict: {"obs": (..., D_o)} and, with
    a point cloud, {"points": (..., P, 3)}."""
    parts = [obs[k] if idx is None else obs[k][..., idx] for k, idx in VECTORS[vector]]
    parts += [obs["bbox"]] if geometry == "pose+bbox" else []
    concatenate = np.concatenate if isinstance(parts[0], np.ndarray) else jnp.concatenate
    vec = parts[0] if len(parts) == 1 else concatenate(parts, axis=-1)
    return {"obs": vec, "points": obs["points"]} if geometry == "pose+pointcloud" else {"obs": vec}


def push_history(history: dict, new: dict, first) -> dict:
    """The last T_o steps' inputs (B, T_o, ...) with `new` (B, ...) appended; where `first` (B,) (an episode
    starts), the history is `new` repeated, as Chi's MultiStepWrapper pads at reset."""

    def push(h, x):
        fresh = jnp.repeat(x[:, None], h.shape[1], axis=1)
        shifted = jnp.concatenate([h[:, 1:], x[:, None]], axis=1)
        return jnp.where(first.reshape(first.shape + (1,) * (h.ndim - 1)), fresh, shifted)

    return jax.tree.map(push, history, new)


def history_act(policy: Callable, geometry: str, vector: str = "student") -> Callable:
    """demos.make_rollout's act(params, obs, history, first, key) for a student: params = (ema_params, norm)."""

    def act(params, obs, history, first, key):
        history = push_history(history, observe(obs, geometry, vector), first)
        return policy(params[0], params[1], history, key), history

    return act


def chunk_act(plan: Callable, geometry: str, vector: str = "student") -> Callable:
    """demos.make_rollout's act for a student that executes T_a actions per sampled sequence, as Chi et al.'s
    MultiStepWrapper: carry = (history, queue (B, T_a, D_a), left (B,) actions of the queue not yet executed).
    A slot plans afresh when its queue is spent or its episode starts; the plan is sampled only on steps where
    some slot needs one (every T_a steps when the slots' episodes start together). T_a = 1 runs the policy of
    history_act with the same draws."""

    def act(params, obs, carry, first, key):
        history, queue, left = carry
        history = push_history(history, observe(obs, geometry, vector), first)
        need = first | (left <= 0)
        queue, left = jax.lax.cond(
            jnp.any(need),
            lambda: (jnp.where(need[:, None, None], plan(params[0], params[1], history, key), queue),
                     jnp.where(need, queue.shape[1], left)),
            lambda: (queue, left))
        now = jnp.take_along_axis(queue, (queue.shape[1] - left)[:, None, None], axis=1)[:, 0]
        return now, (history, queue, left - 1)

    return act


def init_chunk_carry(history: dict, action_steps: int, action_dim: int):
    """chunk_act's carry at the start of a rollout, around an observation history: an empty queue."""
    batch = jax.tree.leaves(history)[0].shape[0]
    return history, jnp.zeros((batch, action_steps, action_dim)), jnp.zeros((batch,), jnp.int32)

# ----------------------------------------------------------------------------------------------------------
# TRAINING ON DEMONSTRATION WINDOWS


def draw(data: TrainData, idx) -> Batch:
    """The windows `idx` (B,) as a batch (works on device and on host arrays)."""
    wo, wa = data.win_obs[idx], data.win_act[idx]
    return Batch(obs=data.obs[wo], points=None if data.points is None else data.points[wo], action=data.actions[wa])


def demo_arrays(demos: D.Demos, geometry: str, vector: str = "student") -> tuple[dict, np.ndarray, np.ndarray,
                                                                                 np.ndarray]:
    """The selected trajectories' steps, contiguous: ({"obs": (S, D_o)[, "points"]}, actions (S, D_a)) and the
    new trajectory table (start, length)."""
    if geometry == "pose+bbox" and "bbox" not in demos.obs:
        raise UsageError(f"{demos.root} has no bounding boxes; collect it with python demos.py")
    if geometry == "pose+pointcloud" and "points" not in demos.obs:
        raise UsageError(f"{demos.root} has no point clouds; collect it with python demos.py --point-cloud")
    if missing := [k for k in input_keys("pose", vector) if k not in demos.obs]:
        raise UsageError(f"{demos.root} has no {missing[0]} observations; collect it with python demos.py "
                         "--teacher-obs")
    steps = np.concatenate([np.arange(s, s + n) for s, n in zip(demos.traj_start, demos.traj_len, strict=True)]) \
        if demos.num_trajectories else np.zeros(0, np.int64)
    raw = {k: np.asarray(demos.obs[k][steps], np.float32) for k in input_keys(geometry, vector)}
    feats = observe(raw, geometry, vector)
    start = np.cumsum(demos.traj_len) - demos.traj_len
    return feats, np.asarray(demos.actions[steps], np.float32), start, np.asarray(demos.traj_len)


def pad_after(args) -> int:
    """Steps the training windows run past a trajectory's end (Args.pad, Args.pad_end; the students' and BC's)."""
    if args.pad_end:
        return args.horizon - args.obs_steps
    return ACTION_STEPS - 1 if args.pad else 0


SCHEDULE_FIELDS = ("learning_rate", "warmup_steps", "train_steps")


def schedule_check(args) -> dict:
    """The learning-rate schedule's settings, which a resumed run must share (another --train-steps would move
    the cosine decay under the steps already taken)."""
    return {k: getattr(args, k) for k in SCHEDULE_FIELDS}


def check_resumable(ckpt_dir, meta: dict, check: dict) -> None:
    """A resumed run must match its checkpoint's settings; one sentence names the first that differs. The
    schedule's settings are compared where the checkpoint records them (older checkpoints do not)."""
    for k, v in check.items():
        if meta.get(k, v if k in SCHEDULE_FIELDS else None) != v:
            raise UsageError(f"{ckpt_dir} was trained with {k} = {meta.get(k)!r}, this run has {v!r}; "
                             "pass the same options or another --out-dir")


def write_config(out_dir: pathlib.Path, args, check: dict, num_steps: int, step: int) -> None:
    """config.json: every argument, the settings a resumed run must share, the devices. An evaluation-only rerun
    of a finished run (with another --eval-file or sampler) keeps its training's."""
    path = out_dir / "config.json"
    if step < args.train_steps or not path.exists():
        dataset.write_json(path, {"args": dataclasses.asdict(args), **check, "num_steps": num_steps,
                                  "devices": [str(d) for d in jax.devices()],
                                  "device_kind": jax.devices()[0].device_kind})


def fit(args, demos: D.Demos, out_dir, make_trainer: Callable, check: dict, norm: Norms | None = None,
        init: Callable | None = None, extra: tuple = (), what: str = "training", note: str = "") -> TrainState:
    """Trains a student on the windows of `demos` (already selected), or resumes the run in out_dir; returns the
    train state. Writes checkpoints (every --checkpoint-every steps and at the end), config.json, metrics.jsonl and
    TensorBoard events into out_dir.

    Args:
      make_trainer: (obs_dim, action_dim, num_points) -> the student's trainer: init(key, norm) -> TrainState,
        chunk(state, TrainData, *extra) and chunk_batches(state, Batch (K, B, ...), *extra) -> (state, metrics
        with "loss", "lr" and "ema_decay" per step), K = --steps-per-call.
      check: the student's own settings a resumed run must share (its model's); the demonstrations', the
        shapes' and the schedule's are added.
      norm: the normaliser to train with (a distilled student's teacher's); default: fitted on the demos.
      init: applied to the fresh train state (a distilled student starts from its teacher's weights).
      extra: the trainer's further arguments (a distilled student's teacher parameters).
      what, note: the run, as its first line names it ("training", "BC"), and what that line ends with.
    """
    out_dir = pathlib.Path(out_dir)
    feats, actions, start, length = demo_arrays(demos, args.geometry, args.vector)
    win = D.windows(dataclasses.replace(demos, traj_start=start), args.obs_steps, args.horizon,
                    pad_before=args.obs_steps - 1 if args.pad else 0, pad_after=pad_after(args))
    num_windows = len(win.traj)
    if num_windows == 0:
        raise UsageError(f"the {demos.num_trajectories} demonstrations give no training window of {args.horizon} "
                         f"steps (they are at most {int(length.max(initial=0))} steps long); collect longer ones or "
                         "lower --horizon")
    obs_dim, action_dim = feats["obs"].shape[-1], actions.shape[-1]
    num_points = feats["points"].shape[-2] if "points" in feats else 0
    trainer = make_trainer(obs_dim, action_dim, num_points)

    # NORMALISER fitted on the demos, or the one given (copied: a chunk donates the state; a resumed run restores)
    norm = jax.tree.map(jnp.copy, norm) if norm is not None else Norms(
        obs=fit_normalizer(feats["obs"]), action=fit_normalizer(actions),
        points=fit_normalizer(feats["points"].reshape(-1, 3)) if num_points else identity_normalizer(3))
    ckpt_dir = out_dir / "checkpoints"
    check = {"demos_dir": str(demos.root.resolve()), "num_trajectories": int(demos.num_trajectories),
             "num_windows": num_windows, "obs_dim": obs_dim, "action_dim": action_dim, "geometry": args.geometry,
             **({"vector": args.vector} if args.vector != "student" else {}), **check, **schedule_check(args)}
    state = trainer.init(jax.random.PRNGKey(args.seed), norm)
    if init is not None:
        state = init(state)
    resume = common.latest_checkpoint(ckpt_dir)
    if resume is not None:
        check_resumable(ckpt_dir, resume[1], check)
        state = common.restore_checkpoint(ckpt_dir, resume[0], state)
        print(f"resuming from step {int(state.step)}")
    step = int(state.step)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_config(out_dir, args, check, len(actions), step)
    metrics_path = out_dir / "metrics.jsonl"
    dataset.trim_jsonl(metrics_path, "step", step)

    # DATA on the device if it fits, else batches from the host
    normed = TrainData(obs=np.asarray(normalize(host_normalizer(state.norm.obs), feats["obs"]), np.float32),
                       points=np.asarray(normalize(host_normalizer(state.norm.points), feats["points"]), np.float32)
                       if num_points else None,
                       actions=np.asarray(normalize(host_normalizer(state.norm.action), actions), np.float32),
                       win_obs=win.obs.astype(np.int32), win_act=win.action.astype(np.int32))
    nbytes = sum(x.nbytes for x in jax.tree.leaves(normed))
    on_device = nbytes <= args.device_data_gb * 2**30
    data = jax.device_put(normed) if on_device else normed
    rng = np.random.default_rng(args.seed + step)

    # TRAIN: chunks of --steps-per-call steps; logs and checkpoints between them
    num_chunks = -(-(args.train_steps - step) // args.steps_per_call)
    mgr = ocp.CheckpointManager(ckpt_dir.resolve(), options=ocp.CheckpointManagerOptions(max_to_keep=args.max_to_keep))
    if num_chunks > 0:
        where = "on the device" if on_device else "host batches"
        print(f"{what} on {demos.num_trajectories} demonstrations, {len(actions)} steps, {num_windows} windows "
              f"({nbytes / 2**20:.0f} MiB, {where}); writing {out_dir}{note}")
        writer = SummaryWriter(str(out_dir))
        if args.progress:
            print("training (the first chunk of steps compiles first)", flush=True)
        bar = tqdm(total=num_chunks * args.steps_per_call + step, initial=step, unit="step", dynamic_ncols=True,
                   disable=not args.progress)
        for _ in range(num_chunks):
            t0 = time.time()
            if on_device:
                state, metrics = trainer.chunk(state, data, *extra)
            else:
                batch = draw(normed, rng.integers(0, num_windows, (args.steps_per_call, args.batch_size)))
                state, metrics = trainer.chunk_batches(state, jax.device_put(batch), *extra)
            metrics = jax.device_get(metrics)
            previous, step = step, int(state.step)
            row = {"step": step, "loss": float(np.mean(metrics["loss"])), "lr": float(metrics["lr"][-1]),
                   "ema_decay": float(metrics["ema_decay"][-1]),
                   "steps_per_s": args.steps_per_call / (time.time() - t0)}
            if not np.isfinite(row["loss"]):  # diverged: nothing of this chunk is logged or saved
                mgr.wait_until_finished()
                raise UsageError(f"the training loss became {row['loss']} by step {step}; the run diverged and "
                                 "its last checkpoint is kept: lower --learning-rate (or check the demonstrations)")
            with open(metrics_path, "a") as f:
                f.write(json.dumps(row) + "\n")
            for name, v in row.items():
                if name != "step":
                    writer.add_scalar(name, v, step)
            bar.update(step - previous)
            bar.set_postfix(loss=f"{row['loss']:.4f}")
            if step // args.checkpoint_every > previous // args.checkpoint_every or step >= args.train_steps:
                mgr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                                       meta=ocp.args.JsonSave({"update": step, **check})))
        bar.close()
        writer.close()
    mgr.wait_until_finished()
    mgr.close()
    return state

# ----------------------------------------------------------------------------------------------------------
# EVALUATION (closed loop, the paper's resets; each slot's first episode)


def closed_loop(args, env, goal_ids, key, act: Callable, carry, params_for: Callable) -> np.ndarray:
    """(len(goal_ids),) success rates of `act` (demos.make_rollout's) on each goal, in goal_ids' order.

    Every goal is run for args.eval_episodes episodes, each in its own env slot, reset onto its goal and stepped
    env.config.episode_length times; only each slot's first episode counts. The slots run in batches of
    args.eval_envs (always that many: the padding repeats slots and is dropped, so that every evaluation on one env
    is one compiled rollout, and on a CPU its env step is the demonstrations'), batch i from fold_in(key, i): two
    policies evaluated with one key on one env start from the same resets. `env` should keep its goal at
    auto-reset (demos.make_env). params_for(goals (B,)) -> the batch's rollout params; carry: act's at the start.
    """
    if args.eval_envs < 1:
        raise UsageError(f"--eval-envs {args.eval_envs}: an evaluation needs at least one env")
    goal_ids = np.asarray(goal_ids, np.int32)
    slots = np.repeat(goal_ids, args.eval_episodes)
    batch = args.eval_envs
    padded = np.resize(slots, -(-len(slots) // batch) * batch)
    rollout = D.make_rollout(env, act, env.config.episode_length, (), args.rollout)
    success = []
    if args.progress:
        print(f"evaluating {len(goal_ids)} goals x {args.eval_episodes} episodes in {len(padded) // batch} rollout(s) "
              f"of {batch} envs (the first compiles: minutes on a CPU, seconds from the cache)", flush=True)
    for i in tqdm(range(0, len(padded), batch), desc="evaluating", disable=not args.progress or len(padded) == batch):
        goals = padded[i:i + batch]
        recs = rollout(params_for(goals), carry, jnp.asarray(goals), jax.random.fold_in(key, i))
        success.append(D.first_episode_success(np.asarray(recs.done), np.asarray(recs.success)))
    return np.concatenate(success)[:len(slots)].reshape(len(goal_ids), args.eval_episodes).mean(axis=1)


def evaluate(args, env, state: TrainState, goal_ids, key, plan: Callable, action_steps: int,
             action_dim: int | None = None) -> np.ndarray:
    """Success rate of a student (state's EMA parameters and normaliser) on each goal, closed loop (closed_loop's
    protocol). Each slot keeps its last T_o observations (the first one repeated at the episode start) and executes
    `action_steps` actions of each plan (chunk_act; the paper's 1).

    Args:
      plan: plan(params, norm, obs_history, key) -> (B, action_steps, D_a), the actions to execute from now on
        (diffusion_student.make_plan; a one-action policy: one_action_plan).
    Returns:
      (len(goal_ids),) success rates, in goal_ids' order.
    """
    action_dim = getattr(env, "action_dim", E.ACTION_DIM) if action_dim is None else action_dim
    shapes = jax.eval_shape(lambda k: observe(env.observations(env.reset(k)), args.geometry, args.vector),
                            jax.random.PRNGKey(0))
    history = {k: jnp.zeros((args.eval_envs, args.obs_steps, *s.shape), s.dtype) for k, s in shapes.items()}
    carry = init_chunk_carry(history, action_steps, action_dim)
    return closed_loop(args, env, goal_ids, key, chunk_act(plan, args.geometry, args.vector), carry,
                       lambda goals: (state.ema_params, state.norm))


def one_action_plan(policy: Callable) -> Callable:
    """A policy(params, norm, obs_history, key) -> (B, D_a) as a plan of one action (evaluate's `plan`)."""
    return lambda params, norm, obs_history, key: policy(params, norm, obs_history, key)[:, None]


def evaluate_experts(args, env, teacher: Sequence[Expert], expert_of_goal: np.ndarray, goal_ids, key) -> np.ndarray:
    """Success rate of the experts' deterministic policies on each goal, each goal run by its own expert
    (teacher[expert_of_goal[goal]]), under closed_loop's protocol: with a student's args, env and key, on the same
    goals and from the same resets as the student's evaluation. The experts share one architecture; each acts on
    every slot and each slot takes its goal's expert's action."""
    template = teacher[0]
    stack = jax.tree.map(lambda *xs: jnp.stack(xs), *[(e.actor_params, e.obs_norm) for e in teacher])
    which_of = np.asarray(expert_of_goal, np.int32)

    def act(params, obs, carry, first, key):
        (actors, norms), which = params
        every = jax.vmap(lambda a, n: expert_action(template._replace(actor_params=a, obs_norm=n), obs))(actors, norms)
        return jnp.take_along_axis(every, which[None, :, None], axis=0)[0], carry

    return closed_loop(args, env, goal_ids, key, act, (), lambda goals: (stack, jnp.asarray(which_of[goals])))


def evaluate_splits(data: dataset.Dataset, eval_goals: dict, rates: Callable[[np.ndarray], np.ndarray],
                    keep: Callable[[np.ndarray], np.ndarray] | None = None) -> dict:
    """{"train": report, "test": report} (common.eval_report; None for a split not in eval_goals) from
    rates(goal ids) -> success rates, called once on every split's goals (one compiled rollout for all). With
    `keep` (goal ids -> a mask), a split's report covers its kept goals only (None if it keeps none)."""
    names = [n for n in ("train", "test") if n in eval_goals]
    success = rates(np.concatenate([np.asarray(eval_goals[n], np.int32) for n in names]))
    reports, i = {"train": None, "test": None}, 0
    for n in names:
        goals, rates_n = np.asarray(eval_goals[n], np.int64), success[i:i + len(eval_goals[n])]
        i += len(goals)
        ok = np.ones(len(goals), bool) if keep is None else keep(goals)
        reports[n] = common.eval_report(data, goals[ok], rates_n[ok]) if keep is None or ok.any() else None
    return reports


def demo_teacher(data: dataset.Dataset, demos_meta: dict) -> tuple[dict, list[Expert], np.ndarray]:
    """The experts a demonstration set was collected from (demos.py's meta.json "expert_dirs": {label: run}),
    loaded, and each goal's expert (num_goals,): the only one, or by the data set's clusters (label c{cluster},
    test goals too) for a mixture; -1 for a goal whose cluster has none."""
    dirs = demos_meta.get("expert_dirs")
    if not dirs:
        raise UsageError(f"the demonstrations of {demos_meta.get('data_name', 'this data set')} name no experts "
                         "(their meta.json has no expert_dirs: collected before demos.py recorded them, or not from "
                         "experts); collect them again with python demos.py, or leave out --eval-teacher")
    teacher = D.load_experts(list(dirs.values()), "--eval-teacher")
    if len(teacher) == 1:
        return dirs, teacher, np.zeros(data.num_goals, np.int32)
    labels = common.read_clusters(data)
    if labels is None:
        raise UsageError(f"{data.root} has no {common.CLUSTERS_FILE}, which says which of the demonstrations' "
                         f"{len(teacher)} experts runs which goal; run python cluster_ae.py or leave out "
                         "--eval-teacher")
    index = {label: i for i, label in enumerate(dirs)}
    return dirs, teacher, np.array([index.get(f"c{c}", -1) for c in labels], np.int32)


def teacher_report(args, env, data: dataset.Dataset, eval_goals: dict, found: tuple, key) -> dict:
    """eval.json's "teacher" (--eval-teacher): the demonstrations' experts (found: demo_teacher's) evaluated on the
    student's goals and resets (evaluate_experts with the student's args, env and key through evaluate_splits, as
    the student is, so that every slot is the student's), per split; a goal whose cluster has no expert is run by
    the first (keeping the layout), left out of the report and counted."""
    dirs, teacher, which = found
    reports = evaluate_splits(data, eval_goals, lambda ids: evaluate_experts(args, env, teacher, np.maximum(which, 0),
                                                                             ids, key), keep=lambda g: which[g] >= 0)
    missing = {n: int(np.sum(which[np.asarray(g, np.int64)] < 0)) for n, g in eval_goals.items()}
    return {**reports, "experts": dirs, "goals_without_expert": missing}


def summary(report: dict) -> str:
    """A student's eval.json in one line: success per split and, with a "teacher", the teacher's on the same goals
    and resets and the share of it the student keeps."""
    def kept(n):
        t = report.get("teacher", {}).get(n) if report.get("teacher") else None
        if t is None:
            return ""
        share = f", keeps {report[n]['success'] / t['success']:.0%}" if t["success"] > 0 else ""
        return f" (teacher {t['success']:.3f}{share})"
    return "success " + ", ".join(f"{report[n]['success']:.3f} on {n} goals{kept(n)}" for n in ("train", "test")
                                  if report.get(n))


def result_rows(run_dir, eval_file: str = "eval.json", *, student: str, teacher: str, demos_per_goal: int | None,
                teacher_report: dict | None = None) -> list[dict]:
    """The rows of results/students_*.json for one finished student run, one per split it evaluated: teacher (a
    name), teacher_success (teacher_report's, else the run's own eval.json "teacher": on the same goals and resets;
    None without one), student ("diffusion", "bc" or "dagger"), demos_per_goal, split, success, episodes, sampler,
    device (its config.json's device kind, e.g. "NVIDIA H100 80GB HBM3"; runs before 2026-12-25 name only the
    device, "cuda:0"; DAgger's come from its last iteration's student) and date (of its eval file)."""
    run_dir = pathlib.Path(run_dir)
    path, config = run_dir / eval_file, run_dir / "config.json"
    report = json.loads(path.read_text())
    config = json.loads(config.read_text()) if config.exists() else {}
    iterations = sorted(run_dir.glob("iter_*/config.json"))  # DAgger's students
    trained = json.loads(iterations[-1].read_text()) if iterations else config
    device = trained.get("device_kind") or (trained.get("devices") or [None])[0]
    ours = teacher_report if teacher_report is not None else report.get("teacher")
    sampler = {"bc": "regression", "dagger": f"{report.get('student')} student"}.get(student) or "-".join(
        str(report[k]) for k in ("sampler", "inference_steps") if k in report) or None
    date = time.strftime("%Y-%m-%d", time.localtime(path.stat().st_mtime))
    return [{"teacher": teacher, "teacher_success": ours[split]["success"] if ours and ours.get(split) else None,
             "student": student, "demos_per_goal": demos_per_goal, "split": split,
             "success": report[split]["success"], "episodes": report[split]["num_goals"] * report["episodes_per_goal"],
             "sampler": sampler, "device": device, "date": date}
            for split in ("train", "test") if report.get(split)]


def eval_goal_ids(data: dataset.Dataset, splits, eval_episodes: int, only=(), demo_goals=None,
                  ) -> dict[str, np.ndarray]:
    """{split: goal ids} of --eval-splits (train and/or test), refusing an unknown split or, when evaluating, an
    empty one; with `only` (--eval-goals), just those goal ids, each under its split (a split none of them is in
    is left out). The train split is the training goals the demonstrations were collected on (`demo_goals`,
    their meta.json's goals) if given: a student of one expert is evaluated on that expert's goals."""
    split = data.goal_split()
    if demo_goals is not None:
        split = np.where((split == "train") & ~np.isin(np.arange(data.num_goals), demo_goals), "", split)
    only = np.asarray(only, np.int64)
    if len(only) and (only.min() < 0 or only.max() >= data.num_goals):
        raise UsageError(f"--eval-goals must lie in [0, {data.num_goals}) for {data.root}")
    eval_goals = {}
    for name in splits:
        if name not in ("train", "test"):
            raise UsageError(f"--eval-splits {name!r}: use train and/or test")
        eval_goals[name] = np.flatnonzero(split == name)
        if len(only):
            eval_goals[name] = np.intersect1d(eval_goals[name], only)
            if not len(eval_goals[name]):
                del eval_goals[name]
        elif eval_episodes > 0 and not len(eval_goals[name]):
            raise UsageError(f"{data.root} has no {name} goals to evaluate on; pass --eval-splits without {name}")
    if len(only) and not eval_goals:
        raise UsageError(f"none of --eval-goals is a goal of --eval-splits {' '.join(splits)}")
    return eval_goals


def eval_nominal_prob(args, demos_meta: dict) -> float:
    """--nominal-orientation-prob, by default the demonstrations' (demos.py records it in their meta.json) or the
    authors' 0.2."""
    if args.nominal_orientation_prob is not None:
        return common.check_nominal_prob(args.nominal_orientation_prob)
    return float(demos_meta.get("nominal_orientation_prob", E.EnvConfig.nominal_orientation_prob))


def open_demos(args, data: dataset.Dataset, data_name: str) -> tuple[pathlib.Path, D.Demos]:
    """The demonstration set a student (or baselines/bc.py) trains on, refused with one sentence when it is
    missing, of another data set, too short for --demos, or when the windows cannot be cut (--obs-steps, --horizon).
    """
    demos_dir = pathlib.Path(args.demos_dir) if args.demos_dir else D.default_out_dir(data_name, args.experts)
    if not demos_dir.exists():
        raise UsageError(f"no demonstrations at {demos_dir}; collect them with python demos.py --data {args.data} "
                         f"--experts {args.experts} (or pass --demos-dir)")
    demo_set = D.load(demos_dir)
    if not dataset.made_from(data, demo_set.meta):
        raise UsageError(f"{demos_dir} holds demonstrations of the data set {demo_set.meta.get('data_root')}, not "
                         f"{data.root.resolve()}; pass that data set with --data or other demos with --demos-dir")
    if not 1 <= args.demos <= demo_set.meta["per_goal"]:
        raise UsageError(f"--demos {args.demos}: {demos_dir} holds at most {demo_set.meta['per_goal']} per goal; "
                         f"choose 1 to {demo_set.meta['per_goal']} or collect more with python demos.py --per-goal "
                         f"{args.demos}")
    if args.obs_steps > args.horizon:
        raise UsageError(f"--obs-steps {args.obs_steps} exceeds --horizon {args.horizon}: the executed action is "
                         "index T_o - 1 of the predicted sequence")
    return demos_dir, demo_set


def check_diffusion_args(args) -> None:
    """diffusion_student.py's flags refused before anything loads or is written (one sentence each)."""
    common.check_impl(args.impl)
    common.check_numbers(args, counts=("demos", "obs_steps", "horizon", "n_layer", "n_head", "n_emb",
                                       "num_train_timesteps", "batch_size", "train_steps", "steps_per_call",
                                       "checkpoint_every", "max_to_keep", "episode_length", "teacher_steps",
                                       "sample_steps"),
                         nonnegative=("inference_steps", "warmup_steps", "eval_episodes", "eval_envs",
                                      "point_features"),
                         positive=("learning_rate", "device_data_gb", "success_scale"),
                         finite=("weight_decay", "obs_noise_pos_cm", "obs_noise_rot_deg"),
                         fractions=("p_drop_emb", "p_drop_attn", "ema_power", "ema_max", "betas"))


def check_plan(args) -> None:
    """diffusion_student.py's --action-samples and --action-steps (T_a, at most T_p - T_o + 1), refused in one
    sentence each once its horizon is final (a distilled student's is its teacher's)."""
    if args.action_samples < 1:
        raise UsageError(f"--action-samples {args.action_samples}: at least one sequence must be sampled per step; "
                         "pass 1 (the paper's) or more")
    if not 1 <= args.action_steps <= args.horizon - args.obs_steps + 1:
        raise UsageError(f"--action-steps {args.action_steps}: the executed actions are indices T_o - 1 onwards of "
                         f"the {args.horizon} predicted, so choose 1 (the paper's) to "
                         f"{args.horizon - args.obs_steps + 1}, or raise --horizon")


# ----------------------------------------------------------------------------------------------------------
# A STUDENT'S RUN: main's evaluation (diffusion_student.py, baselines/bc.py), a trained run restored


class EvalSetup(NamedTuple):
    """What a student's main evaluates with (eval_setup's), made and refused before any training."""

    env: Any  # demos.make_env's, keeping each slot's goal at auto-reset
    eval_goals: dict  # {split: goal ids} (eval_goal_ids)
    nominal: float  # the share of upright resets (eval_nominal_prob)
    experts: tuple | None  # demo_teacher's with --eval-teacher, else None


def eval_setup(args, data: dataset.Dataset, demos_dir, demo_set: D.Demos, point_cloud: bool) -> EvalSetup:
    """A student's evaluation goals, upright share, the demonstrations' experts (--eval-teacher) and env (the
    experts' dynamics; with `point_cloud`, observed point clouds), each refused in one sentence now: before
    training, as are demonstrations whose observations this env's do not match (check_demo_shapes)."""
    eval_goals = eval_goal_ids(data, args.eval_splits, args.eval_episodes, args.eval_goals, demo_set.meta.get("goals"))
    nominal = eval_nominal_prob(args, demo_set.meta)
    experts = demo_teacher(data, demo_set.meta) if args.eval_teacher else None
    env = D.make_env(tasks_from_dataset(data), args.episode_length, args.success_scale, point_cloud,
                     args.obs_noise_pos_cm, args.obs_noise_rot_deg, args.impl, nominal_orientation_prob=nominal,
                     **D.expert_dynamics(demo_set.meta))
    check_demo_shapes(demos_dir, demo_set, env, args.geometry, args.vector)
    return EvalSetup(env=env, eval_goals=eval_goals, nominal=nominal, experts=experts)


def evaluate_run(args, data: dataset.Dataset, run: EvalSetup, state: TrainState, plan: Callable, action_steps: int,
                 action_dim: int, settings: dict, out_dir) -> dict:
    """A trained student's eval.json (args.eval_file in out_dir), returned and summed up in one printed line: the
    evaluation's settings (the student's own `settings` after the step and episodes, then the observation noise,
    thresholds, demonstrations and upright share), the success per split of evaluate(plan, action_steps) and,
    with --eval-teacher, the demonstrations' experts' on the same goals and resets (one key: seed + 1)."""
    t0 = time.time()
    key = jax.random.PRNGKey(args.seed + 1)
    report = {"step": int(state.step), "episodes_per_goal": args.eval_episodes, **settings,
              "obs_noise_pos_cm": args.obs_noise_pos_cm, "obs_noise_rot_deg": args.obs_noise_rot_deg,
              "success_scale": args.success_scale, "demos_per_goal": args.demos,
              "nominal_orientation_prob": run.nominal}
    report = {**report, **evaluate_splits(data, run.eval_goals, lambda ids: evaluate(
        args, run.env, state, ids, key, plan, action_steps, action_dim))}
    if args.eval_teacher:  # the same goals and resets (key)
        report["teacher"] = teacher_report(args, run.env, data, run.eval_goals, run.experts, key)
    print(f"evaluated in {time.time() - t0:.0f} s: {summary(report)}")
    dataset.write_json(pathlib.Path(out_dir) / args.eval_file, report)
    return report


def read_run(run_dir, cls, what: str, how: str, is_run: Callable[[dict], bool] = lambda meta: True
             ) -> tuple[dict, Any, int]:
    """A student run directory's config.json, its Args (`cls`, restore_args) and latest checkpoint step; refused
    ("{run_dir} holds no trained {what}; train one with {how}") without config.json or a checkpoint, or when
    is_run(the checkpoint's JSON part) is false."""
    run_dir = pathlib.Path(run_dir)
    found = common.latest_checkpoint(run_dir / "checkpoints")
    if not (run_dir / "config.json").exists() or found is None or not is_run(found[1]):
        raise UsageError(f"{run_dir} holds no trained {what}; train one with {how}")
    config = json.loads((run_dir / "config.json").read_text())
    return config, restore_args(cls, config["args"]), found[0]


def restore_student(run_dir, step: int, like: TrainState, policy: Callable, args) -> Student:
    """The Student (EMA parameters, normaliser) of checkpoint `step` of a run (read_run's), with `like`'s structure
    (its trainer's init)."""
    state = common.restore_checkpoint(pathlib.Path(run_dir) / "checkpoints", step, like)
    return Student(policy=policy, params=state.ema_params, norm=state.norm, args=args)


# ----------------------------------------------------------------------------------------------------------
# DISTILLATION (diffusion_student.py --distill-from, ours): the teacher, and what the distilled student takes
# from it: its arguments and its weights


# what a distilled student takes from its teacher (distill_args): the data, windows, observations and network
TEACHER_FIELDS = ("data", "experts", "demos_dir", "demos", "geometry", "vector", "pad", "pad_end", "obs_steps",
                  "horizon", "n_head", "n_emb", "p_drop_emb", "causal_attn", "point_features", "num_train_timesteps",
                  "clip_sample")


def distill_teacher(args, load: Callable[[pathlib.Path], Student], check_steps: Callable[[int, int, int], Any]
                    ) -> Student:
    """diffusion_student.py --distill-from: the trained student to distil (load: diffusion_student.load_student), its
    args naming the demonstrations it trained on; refused in one sentence when the directory holds none or holds a
    distilled one, when it has fewer layers than --n-layer, or by check_steps(its K, --teacher-steps,
    --sample-steps) (diffusion_student.distilled_timesteps)."""
    run = pathlib.Path(args.distill_from)
    config = json.loads((run / "config.json").read_text()) if (run / "config.json").is_file() else {}
    if "num_train_timesteps" not in config.get("args", {}) or common.latest_checkpoint(run / "checkpoints") is None:
        raise UsageError(f"--distill-from {run} is not a trained diffusion student (a diffusion_student.py run "
                         "directory with config.json and checkpoints/); pass one")
    if config["args"].get("distill_from"):
        raise UsageError(f"--distill-from {run} is itself distilled (from {config['args']['distill_from']}); "
                         "distil from that student instead")
    teacher = load(run)
    teacher = teacher._replace(args=dataclasses.replace(teacher.args, demos_dir=config["demos_dir"]))
    if args.n_layer > teacher.args.n_layer:
        raise UsageError(f"--n-layer {args.n_layer}: the distilled student starts from its teacher's layers and "
                         f"{run} has {teacher.args.n_layer}; pass at most {teacher.args.n_layer}")
    check_steps(teacher.args.num_train_timesteps, args.teacher_steps, args.sample_steps)  # refuses the flags
    return teacher


def distill_args(args, teacher: Student):
    """A distilled run's arguments (diffusion_student.Args): the teacher's TEACHER_FIELDS, the DDIM sampler with
    --sample-steps steps (over diffusion_student.distilled_timesteps), and this command's optimisation, run and
    evaluation flags."""
    return dataclasses.replace(args, **{k: getattr(teacher.args, k) for k in TEACHER_FIELDS}, sampler="ddim",
                               inference_steps=args.sample_steps)


def init_from_teacher(params: dict, teacher: dict) -> dict:
    """A distilled student's first parameters (ours, diffusion_student.py --distill-from): its teacher's, with
    n_layer of the teacher's decoder layers evenly spaced from its first to its last (DistilBERT's layer-dropping
    initialisation)."""
    def layers(p):  # the decoder layers' names, in order
        return sorted((k for k in p["params"] if k.startswith("DecoderLayer_")), key=lambda k: int(k.split("_")[1]))

    mine, theirs = layers(params), layers(teacher)
    keep = np.linspace(0, len(theirs) - 1, len(mine)).round().astype(int)
    picked = {**teacher["params"], **{m: teacher["params"][theirs[i]] for m, i in zip(mine, keep, strict=True)}}
    return {"params": jax.tree.map(jnp.copy, {k: picked[k] for k in params["params"]})}
