"""Expert demonstrations for the student (Wu et al., RA-L 2024, Sec. IV-B and IV-C; as the
authors' code: successful rollouts only, up to 20 per goal, student observations and executed actions).

    python demos.py --data default --per-goal 20             # MoE: each cluster's expert on its training goals
    python demos.py --data default --experts single          # the single expert (SE, --cluster all) on every one
    python demos.py --per-goal 20 --point-cloud              # also record the observed object point cloud
    python demos.py --expert-run runs/experts/default-g640-mutual-teacher-s0-nom1   # one run, e.g. a --goals one

The experts are found by ppo_expert.py's out-dir naming: runs/experts/{dataset}-c{k}-mutual-teacher-s{seed} for
cluster k (clusters.npz of the data set, python cluster_ae.py), -call- for the single expert; --expert-run names
one run directory instead (an expert of any goal subset, such as ppo_expert.py --goals), which collects on the
training goals of its config.json from resets like its training's (its --nominal-orientation-prob). Each expert runs on
its cluster's training goals in one batched env: every env slot holds one goal (EnvConfig(resample_goal=False)),
reset afresh at a random object placement and mass; the action is the policy's mean, clipped to [-1, 1]. A
rollout is episode_length steps, so every slot's first episode ends inside it. With --episodes first (the
default) each slot's first episode is a demonstration if it ends in success; with --episodes all every
successful episode that ends inside the rollout is one (a slot's later episodes too: a quick success leaves room
for more), which is cheaper but biased: an episode that must end inside what is left of the rollout is more
often a quick one (on goal 640 the lengths came out alike: results/RESULTS.md section 4). Demonstrations are
kept in rollout order until their goal has --per-goal. Rollouts repeat, each on the goals still short of demos
(those tried least first, leaving out those the expert failed in --give-up-after first episodes without a
success), until every goal has them or an expert has had --max-rounds. The experts' success
rate reported is over each slot's first episode (as experts.evaluate counts it).

Output, in --out-dir (default runs/demos/{dataset}-{moe|single}):

    collection.json           the settings; a rerun with other settings (another data set) is refused
    shards/{expert}-r{round}/ one directory per rollout, written to a temporary name and renamed into place
                              (the arrays below for its kept demos, and stats.json: its slots' goals, first-
                              episode attempts and successes); a killed run loses nothing written, and a rerun
                              reads the counts per goal from the shards and continues
    obs_student.npy  (S, 89)  per step: the student observation the action was chosen from (obs["student"])
    bbox.npy         (S, 6)   obs["bbox"], the object's bounding box (min, max corners, object frame)
    points.npy       (S, P, 3) with --point-cloud: obs["points"], the observed point cloud in the palm frame
    actions.npy      (S, 26)  the executed action, clipped to [-1, 1]
    traj_start.npy, traj_len.npy, traj_goal.npy (K,)  trajectory k is steps traj_start[k] ... + traj_len[k] - 1;
                              its goal is a goal id of the data set; the last step is the one that succeeded
    meta.json                 format version, data root, N, counts per goal, experts and their success rates;
                              written last (the arrays are assembled from the shards, each renamed into place)

`load(path) -> Demos` reads them memory-mapped; `windows(demos, T_o, T_p)` gives the training slices.

Collection is generic over the env (reset/step/observations/State as env.PregraspEnv) and the policy
(`act(params, obs, carry, first, key) -> (action, carry)`, see make_rollout), so the tests drive it with
tests/toy_env.py's ToyEnv.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import pathlib
import shutil
import tempfile
import time
import zlib
from collections.abc import Callable, Sequence
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import tyro
from tqdm import tqdm

import common
import env as E
from assets import dataset
from assets.tasks import TaskSet, tasks_from_dataset
from common import UsageError
from experts import EXPERTS_DIR, Expert, expert_action, has_weights, load_expert, run_name


@dataclasses.dataclass
class Args:
    data: str = "default"
    """Data set: a preset name (tiny, default, paper) or a data-set directory (as ppo_expert.py --data)."""
    experts: Literal["moe", "single"] = "moe"
    """moe: each goal cluster's expert on its cluster's training goals (the paper's teacher); single: the
    `--cluster all` expert (SE) on every training goal."""
    experts_dir: str = str(EXPERTS_DIR)
    """Where the experts' run directories are (ppo_expert.py's default --out-dir's parent)."""
    expert_seed: int = 0
    """The experts' --seed, part of their directory names."""
    expert_suffix: str = ""
    """What follows -s{seed} in the experts' directory names (experts.run_name): e.g. -rest0.5 for experts trained
    with --rest-start-prob 0.5, -nom1 with --nominal-orientation-prob 1."""
    expert_run: str | None = None
    """One expert run directory (ppo_expert.py's --out-dir) to collect from instead of --experts: it runs on the
    training goals in its config.json, with the object upright in its --nominal-orientation-prob of the resets."""
    per_goal: int = 20
    """Successful demonstrations to keep per goal (paper: up to 5 / 10 / 20; the authors' code: 20)."""
    episodes: Literal["first", "all"] = "first"
    """Which successful episodes are demonstrations: each slot's first (from a fresh reset, as evaluation counts
    them), or also a slot's later ones that end inside the rollout (more per rollout, biased to quick ones)."""
    num_envs: int = 4096
    """Parallel envs per rollout; every env slot holds one goal."""
    max_rounds: int = 10
    """Rollouts per expert at most, counting those a previous run wrote."""
    give_up_after: int = 256
    """Leave out of the later rollouts a goal whose expert has succeeded in none of this many first episodes
    (0: never; ours, the paper does not say how long to try): a rollout spends all --num-envs slots on the goals
    still short of demos, so without it an expert's last rounds can go to goals it never solves."""
    episode_length: int = 300
    """Maximum control steps per episode, and the length of a rollout (Sec. V-A: 300)."""
    point_cloud: bool = False
    """Also record obs["points"] (EnvConfig.point_cloud: the object's 512 points placed by its observed pose in
    the palm frame) per step: 6 KB a step, on the device for a whole rollout too."""
    action_noise: float = 0.0
    """Ours (DART, Laskey et al., CoRL 2017; the paper collects without): std of Gaussian noise on the executed
    action, the expert's own action recorded, so that the demonstrations show its corrections from states a
    little off its path (a student drifts there). Only successful episodes are kept, as always."""
    teacher_obs: bool = False
    """Also record the expert's own input, obs["teacher"] (228 floats a step), so that a student or BC can be
    trained on it (--vector teacher): what the student's smaller vector costs, apart from imitation itself."""
    success_scale: float = 1.0
    """Multiplies the success thresholds (1 cm, 0.1 rad, 0.2 rad; Sec. V-B). The paper's is 1; a larger one
    accepts looser final grasps as demonstrations (smoke tests)."""
    out_dir: str | None = None
    """Output directory (default runs/demos/{dataset}-{moe|single}, or runs/demos/{dataset}-{run directory name}
    with --expert-run); rerunning it continues the collection."""
    seed: int = 0
    """Seed of the resets; each rollout folds in its expert and round."""
    rollout: Literal["auto", "scan", "loop"] = "auto"
    """scan: a rollout is one compiled lax.scan of episode_length steps; loop: policy and env step compiled
    separately and dispatched step by step (XLA:CPU compiles a scan of this scene's MJX steps very slowly: 315 s
    for a 3-step scan against 63 s for one step on 2 cores); auto: loop on a CPU, scan elsewhere."""
    impl: Literal["jax", "warp"] = "jax"
    """MJX backend: jax (everywhere) or warp (MuJoCo Warp, NVIDIA GPUs)."""
    progress: bool = True
    """Show a tqdm progress bar."""


FORMAT_VERSION = 1
OBS_FILES = {"student": "obs_student", "bbox": "bbox", "points": "points"}  # observation key -> file name
TRAJ_FILES = ("traj_start", "traj_len", "traj_goal")


def obs_file(key: str) -> str:
    return OBS_FILES.get(key, f"obs_{key}")


# ----------------------------------------------------------------------------------------------------------
# STATE CONTAINERS


class Records(NamedTuple):
    """A rollout's per-step buffers, (T, B, ...): step t's observation, the action taken from it, and what the
    step did."""

    obs: dict[str, Any]  # key -> (T, B, ...) the observation the action was chosen from
    action: Any  # (T, B, A) executed, clipped to [-1, 1]
    done: Any  # (T, B) bool: the step ended the episode (the env then reset itself)
    success: Any  # (T, B) bool: ... in success
    goal: Any  # (T, B) int: the goal of the episode the step belongs to


class Episodes(NamedTuple):
    """The episodes that ended inside a rollout (host arrays, (N,)), in slot then time order."""

    slot: np.ndarray
    start: np.ndarray  # first step
    end: np.ndarray  # last step (inclusive): the one with done
    success: np.ndarray  # bool
    goal: np.ndarray
    first: np.ndarray  # bool: the slot's first episode


class Job(NamedTuple):
    """One expert and the goals it collects on."""

    label: str  # "c3" (cluster 3) or "call" (the single expert): shard names, meta.json
    params: Any  # the policy's parameters (a pytree of arrays)
    goals: np.ndarray  # goal ids
    source: str  # where the expert came from (its run directory)


@dataclasses.dataclass
class Demos:
    """A demonstration set: step arrays (memory-mapped from disk) and the trajectory table."""

    root: pathlib.Path
    meta: dict
    obs: dict[str, np.ndarray]  # observation key ("student", "bbox", "points") -> (S, ...)
    actions: np.ndarray  # (S, A)
    traj_start: np.ndarray  # (K,) int64
    traj_len: np.ndarray  # (K,) int64
    traj_goal: np.ndarray  # (K,) int64 goal ids of the data set

    @property
    def num_trajectories(self) -> int:
        return len(self.traj_start)


class Windows(NamedTuple):
    """Training slices as indices into a demo set's step arrays."""

    obs: np.ndarray  # (W, T_o) steps of the observation window; the last is the current step t
    action: np.ndarray  # (W, T_p) steps of the action sequence, t - T_o + 1 ... t - T_o + T_p
    traj: np.ndarray  # (W,) the trajectory of each window


# ----------------------------------------------------------------------------------------------------------
# PURE FUNCTIONS: env, policy, rollout


def make_env(tasks: TaskSet, episode_length: int = 300, success_scale: float = 1.0, point_cloud: bool = False,
             obs_noise_pos_cm: float = 0.0, obs_noise_rot_deg: float = 0.0, impl: str = "jax",
             mj_model=None, nominal_orientation_prob: float = E.EnvConfig.nominal_orientation_prob,
             finger_action_scale: float = E.EnvConfig.finger_action_scale,
             robot_table: str = E.EnvConfig.robot_table) -> E.PregraspEnv:
    """The env that collects demonstrations and evaluates students: every env keeps its goal at auto-reset,
    success thresholds scaled by `success_scale`, the object upright in `nominal_orientation_prob` of the resets
    (the authors' 0.2), hand actions scaled and the table touched as the expert's (expert_dynamics). Built the same
    way for both, so
    that on a CPU the student's evaluation finds the demonstrations' compiled env step in the persistent
    compilation cache."""
    paper = E.EnvConfig()
    config = E.EnvConfig(episode_length=episode_length, resample_goal=False, point_cloud=point_cloud,
                         nominal_orientation_prob=nominal_orientation_prob,
                         pos_threshold=paper.pos_threshold * success_scale,
                         ori_threshold=paper.ori_threshold * success_scale,
                         joint_threshold=paper.joint_threshold * success_scale,
                         obs_noise_pos_cm=obs_noise_pos_cm, obs_noise_rot_deg=obs_noise_rot_deg, impl=impl,
                         finger_action_scale=finger_action_scale, robot_table=robot_table)
    return E.PregraspEnv(tasks, config, mj_model=mj_model)


def expert_dynamics(record: dict) -> dict:
    """The env settings an expert trained with that its demonstrations, students and videos run too (make_env's
    finger_action_scale and robot_table), from its config.json "args" or a demonstration set's meta.json; the
    defaults where it records none (made before the option)."""
    return {"finger_action_scale": float(record.get("finger_action_scale", E.EnvConfig.finger_action_scale)),
            "robot_table": str(record.get("robot_table", E.EnvConfig.robot_table))}


def expert_policy(template: Expert) -> Callable:
    """policy(params, obs, key) -> action of an expert whose params are (actor_params, obs_norm): experts of the
    same architecture share one compiled rollout, their weights passed as arguments."""

    def policy(params, obs, key):
        del key  # deterministic: the Gaussian's mean
        return expert_action(template._replace(actor_params=params[0], obs_norm=params[1]), obs)

    return policy


def stateless(policy: Callable) -> Callable:
    """act(params, obs, carry, first, key) -> (action, carry) of a policy(params, obs, key) that has no memory."""
    return lambda params, obs, carry, first, key: (policy(params, obs, key), carry)


def resolve_mode(mode: str) -> str:
    return ("loop" if jax.default_backend() == "cpu" else "scan") if mode == "auto" else mode


def perturb(action: jax.Array, std, key: jax.Array, mask=1.0) -> jax.Array:
    """The executed (..., 26) action: `action` plus Gaussian noise of std `std` where `mask` is 1 (all of it by
    default), clipped to [-1, 1]; `action` itself at std 0 (DART's collection noise, and the noise sweeps of
    benchmarks/scripted_pregrasp.py)."""
    noisy = jnp.clip(action + std * mask * jax.random.normal(key, action.shape), -1.0, 1.0)
    return jnp.where(std > 0, noisy, action)


def make_rollout(env, act: Callable, num_steps: int, record: Sequence[str] = (), mode: str = "scan",
                 observe: Callable | None = None, action_noise: float = 0.0) -> Callable:
    """rollout(params, carry, goals, key) -> Records (T = num_steps, B = len(goals), on the device).

    Every env slot b is reset onto goals[b] (distinct keys) and stepped num_steps times; done envs reset
    themselves (keeping their goal if env.config.resample_goal is off).

    Args:
      env: reset(key, goal) / step(state, action) for one env and observations(state) (env.PregraspEnv,
        tests/toy_env.py's ToyEnv).
      act: act(params, obs, carry, first, key) -> (action (B, A), carry), on the batch: obs is the env's batched
        observation dict, carry the policy's memory (any pytree, e.g. an observation history), first (B,) bool
        marks slots whose observation starts an episode.
      num_steps: steps per rollout.
      record: observation keys to record per step.
      mode: "scan" (one compiled lax.scan) or "loop" (jitted policy and jitted env step, dispatched per step;
        the env step is jax.jit(jax.vmap(env.step)), the same program as the test fixtures').
      observe: what `act` is given as obs, from the batched State: by default env.observations(state), its
        observation dict with the point cloud if the env adds one (a policy), or for example the whole
        state (a scripted controller that reads the true object pose: benchmarks/scripted_pregrasp.py).
      action_noise: std of Gaussian noise on the executed action (then clipped), the recorded action staying the
        policy's own (DART, Laskey et al., CoRL 2017): the demonstrations then show the policy's corrections
        from states a little off its own path, which a student that drifts there needs.

    The env's `params` (env.EnvParams: its goal pool and settings, e.g. success thresholds and observation noise)
    enter the compiled reset as an argument: rollouts that differ only in them (Table V's cells) share one
    compilation.
    """
    mode = resolve_mode(mode)
    env_params = env.params
    step = jax.vmap(env.step)
    reset = jax.vmap(lambda key, goal, p: env.reset(key, p, goal=goal), in_axes=(0, 0, None))
    # every input committed to one device: a jitted function called with uncommitted arrays (fresh jnp values,
    # whatever they derive from) and later with committed ones (outputs of restored checkpoints) compiles twice
    device = jax.devices()[0]

    def policy_step(params, state, carry, first, key):
        k_act, k_noise = jax.random.split(key) if action_noise else (key, None)
        obs = env.observations(state)
        action, carry = act(params, obs if observe is None else observe(state), carry, first, k_act)
        action = jnp.clip(action, -1.0, 1.0)
        executed = perturb(action, action_noise, k_noise) if action_noise else action
        return action, executed, carry, {k: obs[k] for k in record}

    if mode == "scan":

        @jax.jit
        def scanned(params, carry, goals, key, env_params):
            k_reset, k_act = jax.random.split(key)
            state = reset(jax.random.split(k_reset, goals.shape[0]), goals, env_params)

            def body(c, k):
                state, carry, first = c
                action, executed, carry, obs = policy_step(params, state, carry, first, k)
                goal = state.info["goal"]
                state = step(state, executed)
                done = state.done > 0
                rec = Records(obs=obs, action=action, done=done, success=state.metrics["success"] > 0, goal=goal)
                return (state, carry, done), rec

            first = jnp.ones(goals.shape, bool)
            _, recs = jax.lax.scan(body, (state, carry, first), jax.random.split(k_act, num_steps))
            return recs

        return lambda params, carry, goals, key: scanned(*jax.device_put((params, carry, goals, key, env_params),
                                                                         device))

    if mode != "loop":
        raise UsageError(f"unknown rollout mode {mode!r}; use auto, scan or loop")
    # the env's programs do not depend on the policy: every loop rollout of this process on an env of the same
    # program_key shares them (tracing the scene's step takes seconds)
    def env_programs():
        return jax.jit(reset), jax.jit(step)

    if hasattr(env, "program_key"):
        (reset_j, step_j), _ = common.shared(("rollout", env.program_key()), env_programs)
    else:
        reset_j, step_j = env_programs()
    policy_j = jax.jit(policy_step)

    def rollout(params, carry, goals, key):
        params, carry, goals, key, s = jax.device_put((params, carry, goals, key, env_params), device)
        k_reset, k_act = jax.random.split(key)
        state = reset_j(jax.random.split(k_reset, goals.shape[0]), goals, s)
        first = jax.device_put(jnp.ones(goals.shape, bool), device)
        keys = jax.random.split(k_act, num_steps)
        recs = []
        for t in range(num_steps):
            action, executed, carry, obs = policy_j(params, state, carry, first, keys[t])
            goal = state.info["goal"]
            state = step_j(state, executed)
            first = state.done > 0
            recs.append(Records(obs=obs, action=action, done=first, success=state.metrics["success"] > 0, goal=goal))
        return jax.tree.map(lambda *xs: jnp.stack(xs), *recs)

    return rollout


def episodes(done: np.ndarray, success: np.ndarray, goal: np.ndarray) -> Episodes:
    """The episodes that end inside a rollout, from its (T, B) done, success and goal buffers."""
    slot, end = np.nonzero(np.asarray(done).T)  # sorted by slot, then time
    same_slot = np.zeros(len(slot), bool)
    same_slot[1:] = slot[1:] == slot[:-1]
    after_previous = np.zeros(len(end), np.int64)
    after_previous[1:] = end[:-1] + 1
    start = np.where(same_slot, after_previous, 0)
    return Episodes(slot=slot, start=start, end=end, success=np.asarray(success)[end, slot],
                    goal=np.asarray(goal)[start, slot], first=~same_slot)


def first_episode_success(done: np.ndarray, success: np.ndarray) -> np.ndarray:
    """(B,) bool: each slot's first episode ended inside the rollout, in success."""
    ep = episodes(done, success, np.zeros_like(done, np.int32))
    out = np.zeros(np.shape(done)[1], bool)
    out[ep.slot[ep.first]] = ep.success[ep.first]
    return out


def windows(demos, obs_steps: int, horizon: int, pad_before: int = 0, pad_after: int = 0) -> Windows:
    """Every length-T_p slice of every trajectory, as step indices.

    The slice starting at step s of a trajectory of length L covers its steps s ... s + T_p - 1, for s from
    -pad_before to L - T_p + pad_after; steps before the trajectory's start repeat its first step, steps after
    its end its last (Chi et al.'s SequenceSampler; their diffusion policy pads with pad_before = T_o - 1 and
    pad_after = T_a - 1). Its observation window is the slice's first T_o steps, s ... t with the current step
    t = s + T_o - 1; its action sequence is all T_p steps, t - T_o + 1 ... t - T_o + T_p, so the action executed
    at t is index T_o - 1. A trajectory gives L - T_p + 1 + pad_before + pad_after slices (the paper's
    L - T_p + 1 unpadded), none if that is not positive.

    Args:
      demos: anything with traj_start and traj_len (K,) (a Demos).
      obs_steps: T_o. horizon: T_p (>= T_o).
    """
    if not 1 <= obs_steps <= horizon:
        raise UsageError(f"the observation steps ({obs_steps}) must be between 1 and the horizon ({horizon})")
    start, length = np.asarray(demos.traj_start, np.int64), np.asarray(demos.traj_len, np.int64)
    count = np.maximum(length - horizon + 1 + pad_before + pad_after, 0)
    traj = np.repeat(np.arange(len(length)), count)
    first = np.repeat(np.cumsum(count) - count, count)  # index of each trajectory's first window
    s = np.arange(count.sum()) - first - pad_before  # (W,) slice start within the trajectory
    steps = np.clip(s[:, None] + np.arange(horizon)[None], 0, length[traj][:, None] - 1) + start[traj][:, None]
    return Windows(obs=steps[:, :obs_steps], action=steps, traj=traj)


# ----------------------------------------------------------------------------------------------------------
# ON DISK: shards, assembly, loading


def _shard_dirs(root: pathlib.Path) -> list[pathlib.Path]:
    shards = root / "shards"
    return sorted(p for p in shards.iterdir() if p.is_dir() and not p.name.startswith(".")) if shards.is_dir() else []


def write_shard(root: pathlib.Path, name: str, arrays: dict[str, np.ndarray], stats: dict) -> pathlib.Path:
    """One rollout's kept demos and statistics, as shards/{name}: written to a temporary directory, renamed."""
    shards = root / "shards"
    shards.mkdir(parents=True, exist_ok=True)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{name}.", dir=shards))
    try:
        for key, array in arrays.items():
            np.save(tmp / f"{key}.npy", array)
        (tmp / "stats.json").write_text(json.dumps(stats))
        final = shards / name
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def read_progress(root: pathlib.Path, num_goals: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """From the shards: demos, first-episode attempts and first-episode successes per goal, and rollouts per
    expert label."""
    demos, attempts, successes = (np.zeros(num_goals, np.int64) for _ in range(3))
    rounds: dict[str, int] = {}
    for shard in _shard_dirs(root):
        stats = json.loads((shard / "stats.json").read_text())
        np.add.at(demos, np.load(shard / "traj_goal.npy"), 1)
        goals = np.asarray(stats["goal_ids"], np.int64)
        np.add.at(attempts, goals, stats["attempts"])
        np.add.at(successes, goals, stats["first_successes"])
        rounds[stats["expert"]] = rounds.get(stats["expert"], 0) + 1
    return demos, attempts, successes, rounds


def assemble(root: pathlib.Path, per_goal: int, obs_keys: Sequence[str], meta: dict) -> dict:
    """The demo set from the shards: up to per_goal trajectories per goal, in shard order, into memory-mapped
    arrays renamed into place one by one; meta.json goes last (it is removed first, so a set being rewritten
    never looks complete)."""
    with contextlib.suppress(FileNotFoundError):
        (root / "meta.json").unlink()
    # PLAN: which trajectories of which shard, and where their steps go
    plan, counts, total = [], {}, 0
    trailing: dict[str, tuple] = {}
    for shard in _shard_dirs(root):
        goals, lengths = np.load(shard / "traj_goal.npy"), np.load(shard / "traj_len.npy")
        keep = []
        for k, g in enumerate(goals.tolist()):
            if counts.get(g, 0) < per_goal:
                counts[g] = counts.get(g, 0) + 1
                keep.append(k)
        if len(goals):
            for key in (*obs_keys, "actions"):
                name = obs_file(key) if key != "actions" else key
                trailing[name] = np.load(shard / f"{name}.npy", mmap_mode="r").shape[1:]
        plan.append((shard, np.asarray(keep, np.int64), goals, lengths))
        total += int(lengths[keep].sum()) if keep else 0
    if not counts:
        raise UsageError(f"no successful demonstrations in {root / 'shards'}: the experts succeeded in none of "
                         "their episodes; train them further (python ppo_expert.py) or check --experts")
    # FILL: one memory-mapped temporary file per array, shard by shard
    names = list(trailing)
    tmps = {n: root / f".{n}.npy.tmp" for n in names}
    out = {n: np.lib.format.open_memmap(tmps[n], mode="w+", dtype=np.float32, shape=(total, *trailing[n]))
           for n in names}
    traj_start, traj_len, traj_goal = [], [], []
    at = 0
    for shard, keep, goals, lengths in plan:
        if not len(keep):
            continue
        starts = np.cumsum(lengths) - lengths
        steps = np.concatenate([np.arange(starts[k], starts[k] + lengths[k]) for k in keep])
        for n in names:
            out[n][at:at + len(steps)] = np.load(shard / f"{n}.npy", mmap_mode="r")[steps]
        traj_start.append(at + np.cumsum(lengths[keep]) - lengths[keep])
        traj_len.append(lengths[keep])
        traj_goal.append(goals[keep])
        at += len(steps)
    for n in names:
        out[n].flush()
        del out[n]
        os.replace(tmps[n], root / f"{n}.npy")
    for name, parts in zip(TRAJ_FILES, (traj_start, traj_len, traj_goal), strict=True):
        dataset.write_npy(root / f"{name}.npy", np.concatenate(parts).astype(np.int64))
    meta = dict(meta, format_version=FORMAT_VERSION, per_goal=per_goal, obs_keys=list(obs_keys),
                num_trajectories=int(sum(len(p) for p in traj_len)), num_steps=int(total),
                shapes={n: list(trailing[n]) for n in names})
    dataset.write_json(root / "meta.json", meta)
    return meta


def load(path) -> Demos:
    """A demonstration set written by this module, memory-mapped."""
    root = pathlib.Path(path)
    meta_path = root / "meta.json"
    if not meta_path.exists():
        hint = " (its collection is unfinished: rerun python demos.py to continue it)" if (root / "shards").is_dir() \
            else ""
        raise UsageError(f"{root} holds no demonstration set{hint}; collect one with python demos.py")
    meta = json.loads(meta_path.read_text())
    if meta.get("format_version") != FORMAT_VERSION:
        raise UsageError(f"{meta_path} has format version {meta.get('format_version')!r}, this code reads "
                         f"{FORMAT_VERSION}; collect the demonstrations again")
    S, K = meta["num_steps"], meta["num_trajectories"]

    def read(name, shape):
        try:
            array = np.load(root / f"{name}.npy", mmap_mode="r")
        except (OSError, ValueError) as e:
            raise UsageError(f"{root / name}.npy cannot be read ({e}); rerun python demos.py to reassemble the "
                             "set from its shards") from e
        if array.shape != shape:
            raise UsageError(f"{root / name}.npy has shape {array.shape}, meta.json says {shape}; rerun python "
                             "demos.py to reassemble the set from its shards")
        return array

    obs = {k: read(obs_file(k), (S, *meta["shapes"][obs_file(k)])) for k in meta["obs_keys"]}
    actions = read("actions", (S, *meta["shapes"]["actions"]))
    start, length, goal = (np.asarray(read(n, (K,))) for n in TRAJ_FILES)
    if K and (start.min() < 0 or (start + length).max() > S or length.min() < 1):
        raise UsageError(f"{root}: the trajectory table does not fit the step arrays; rerun python demos.py")
    return Demos(root=root, meta=meta, obs=obs, actions=actions, traj_start=start, traj_len=length, traj_goal=goal)


def select(demos: Demos, per_goal: int | None = None, goals=None) -> Demos:
    """The first `per_goal` trajectories of each goal (all if None), of `goals` only if given; the step arrays
    are shared, not copied."""
    keep = np.ones(demos.num_trajectories, bool) if goals is None else np.isin(demos.traj_goal, goals)
    if per_goal is not None:
        order = np.argsort(demos.traj_goal, kind="stable")
        rank = np.empty(len(order), np.int64)
        g = demos.traj_goal[order]
        group_start = np.r_[0, np.flatnonzero(g[1:] != g[:-1]) + 1]
        rank[order] = np.arange(len(order)) - np.repeat(group_start, np.diff(np.r_[group_start, len(order)]))
        keep &= rank < per_goal
    return dataclasses.replace(demos, traj_start=demos.traj_start[keep], traj_len=demos.traj_len[keep],
                               traj_goal=demos.traj_goal[keep])


def write(root, obs: dict[str, np.ndarray], actions: np.ndarray, traj_len, traj_goal, meta: dict) -> Demos:
    """A demo set from in-memory trajectories (tests, imports of other data): one shard, then assembled."""
    root = pathlib.Path(root)
    traj_goal = np.asarray(traj_goal, np.int64)
    arrays = {obs_file(k): np.asarray(v, np.float32) for k, v in obs.items()}
    arrays.update(actions=np.asarray(actions, np.float32), traj_len=np.asarray(traj_len, np.int64),
                  traj_goal=traj_goal)
    goals = np.unique(traj_goal)
    write_shard(root, "import-r0000", arrays, {"expert": "import", "goal_ids": goals.tolist(),
                                               "attempts": [0] * len(goals), "first_successes": [0] * len(goals)})
    per_goal = int(np.bincount(traj_goal).max())
    assemble(root, per_goal, list(obs), meta)
    return load(root)


# ----------------------------------------------------------------------------------------------------------
# COLLECTION


def check_data_root(root: pathlib.Path, data_root: str | None) -> None:
    """Refuses a demos folder that holds (part of) a collection on another data set."""
    path = root / "collection.json"
    old = json.loads(path.read_text()).get("data_root") if path.exists() else data_root
    if old != data_root:
        raise UsageError(f"{root} holds demonstrations of the data set {old}, not {data_root}; pass another "
                         "--out-dir (or delete that folder)")


def _check_settings(root: pathlib.Path, settings: dict) -> None:
    """Writes collection.json on the first run; refuses a rerun with other settings."""
    path = root / "collection.json"
    if not path.exists():
        root.mkdir(parents=True, exist_ok=True)
        dataset.write_json(path, settings)
        return
    check_data_root(root, settings.get("data_root"))
    old = json.loads(path.read_text())
    for key in sorted(set(old) | set(settings) - ({"data_digest"} - set(old))):  # collections from before the digest
        if old.get(key) != settings.get(key):
            raise UsageError(f"{root} was collected with {key} = {old.get(key)!r}, this run has "
                             f"{settings.get(key)!r}; pass the same options or another --out-dir")


def collect(root, rollout: Callable, jobs: Sequence[Job], num_goals: int, per_goal: int, num_envs: int,
            max_rounds: int, settings: dict, seed: int = 0, carry=None, progress: bool = True,
            on_shard: Callable[[pathlib.Path], None] | None = None, first_only: bool = False,
            give_up_after: int = 0) -> dict:
    """Collects demonstrations into `root` until every job's goals have per_goal or each job has had max_rounds
    rollouts, then assembles the set. Resumable: what the shards hold counts.

    Args:
      root: the output directory.
      rollout: from make_rollout, recording the observation keys of settings["obs_keys"].
      jobs: one per expert.
      num_goals: goal ids run from 0 to num_goals - 1.
      settings: what the collection was made with (data_root, obs_keys, ...): collection.json and meta.json.
      carry: the policy's initial memory for a batch of num_envs (None for a stateless policy).
      on_shard: called with each new shard's path (tests use it to interrupt a run).
      first_only: keep only each slot's first episode (--episodes first); else every successful one.
      give_up_after: a goal with this many first-episode attempts and no success is tried no more (0: never).
    Returns:
      meta.json's contents.
    """
    root = pathlib.Path(root)
    _check_settings(root, settings)
    for stale in (root / "shards").glob(".*"):  # temporary directories of a killed run
        shutil.rmtree(stale, ignore_errors=True)
    obs_keys = list(settings["obs_keys"])
    demos, attempts, successes, rounds = read_progress(root, num_goals)
    wanted = int(sum(len(j.goals) for j in jobs)) * per_goal
    have = lambda: int(sum(np.minimum(demos[j.goals], per_goal).sum() for j in jobs))  # noqa: E731
    bar = tqdm(total=wanted, initial=have(), unit="demo", dynamic_ncols=True, disable=not progress)

    def hopeless(goals):  # tried give_up_after times without a success
        return (successes[goals] == 0) & (attempts[goals] >= give_up_after) if give_up_after else np.zeros(
            len(goals), bool)

    rolled_out = False
    for job in jobs:
        while rounds.get(job.label, 0) < max_rounds:
            needy = job.goals[(demos[job.goals] < per_goal) & ~hopeless(job.goals)]
            if not len(needy):
                break
            r = rounds.get(job.label, 0)
            needy = needy[np.argsort(attempts[needy], kind="stable")]  # the goals tried least first
            slots = np.resize(needy, num_envs)  # every slot one goal; goals repeat over the slots
            job_key = jax.random.fold_in(jax.random.PRNGKey(seed), zlib.crc32(job.label.encode()) % 2**31)
            key = jax.random.fold_in(job_key, r)  # the same rollout whether or not a run was interrupted before it
            # a round is one compiled call (the first also compiles it): say what runs while the bar waits
            bar.set_postfix_str(f"{job.label}, round {r}: {num_envs} envs rolling out"
                                + ("" if rolled_out else " (compiling the rollout first: minutes on a CPU)"))
            recs = jax.device_get(rollout(job.params, carry, jnp.asarray(slots, jnp.int32), key))
            rolled_out = True

            # KEEP the successful episodes, in slot then time order, until each goal has per_goal
            ep = episodes(recs.done, recs.success, recs.goal)
            kept, room = [], {}
            for i in np.flatnonzero(ep.success & ep.first if first_only else ep.success):
                g = int(ep.goal[i])
                room.setdefault(g, per_goal - int(demos[g]))
                if room[g] > 0:
                    room[g] -= 1
                    kept.append(i)
            kept = np.asarray(kept, np.int64)
            steps = [np.arange(ep.start[i], ep.end[i] + 1) for i in kept]
            t = np.concatenate(steps) if len(kept) else np.zeros(0, np.int64)
            b = np.repeat(ep.slot[kept], [len(s) for s in steps]) if len(kept) else np.zeros(0, np.int64)
            arrays = {obs_file(k): np.asarray(recs.obs[k][t, b], np.float32) for k in obs_keys}
            arrays.update(actions=np.asarray(recs.action[t, b], np.float32),
                          traj_len=(ep.end[kept] - ep.start[kept] + 1).astype(np.int64),
                          traj_goal=ep.goal[kept].astype(np.int64))
            firsts = ep.first
            goal_ids, inverse = np.unique(slots, return_inverse=True)
            tried = np.bincount(inverse[ep.slot[firsts]], minlength=len(goal_ids))
            won = np.bincount(inverse[ep.slot[firsts & ep.success]], minlength=len(goal_ids))
            stats = {"expert": job.label, "round": r, "source": job.source, "slots": int(num_envs),
                     "goal_ids": goal_ids.tolist(), "attempts": tried.tolist(), "first_successes": won.tolist(),
                     "episodes": int(len(ep.slot)), "successful_episodes": int(ep.success.sum()),
                     "kept": int(len(kept))}
            shard = write_shard(root, f"{job.label}-r{r:04d}", arrays, stats)

            np.add.at(demos, arrays["traj_goal"], 1)
            np.add.at(attempts, goal_ids, tried)
            np.add.at(successes, goal_ids, won)
            rounds[job.label] = r + 1
            bar.update(have() - bar.n)
            rate = successes[job.goals].sum() / max(attempts[job.goals].sum(), 1)
            bar.set_postfix(expert=job.label, round=r, success=f"{rate:.3f}")
            if on_shard is not None:
                on_shard(shard)
    bar.close()

    # MANIFEST
    experts = {}
    for job in jobs:
        a, s = int(attempts[job.goals].sum()), int(successes[job.goals].sum())
        experts[job.label] = {"source": job.source, "goals": len(job.goals), "rounds": rounds.get(job.label, 0),
                              "reached": int(np.sum(demos[job.goals] >= per_goal)), "episodes": a,
                              "success_rate": s / a if a else None,
                              "given_up": int(np.sum(hopeless(job.goals) & (demos[job.goals] < per_goal)))}
    all_goals = np.unique(np.concatenate([j.goals for j in jobs]))
    a, s = int(attempts[all_goals].sum()), int(successes[all_goals].sum())
    meta = dict(settings, goals=all_goals.tolist(), counts=np.minimum(demos[all_goals], per_goal).tolist(),
                goals_reached=int(np.sum(demos[all_goals] >= per_goal)), num_goals=len(all_goals),
                expert_success_rate=s / a if a else None, expert_episodes=a, experts=experts,
                assembled=time.strftime("%Y-%m-%d %H:%M:%S"))
    return assemble(root, per_goal, obs_keys, meta)


# ----------------------------------------------------------------------------------------------------------
# MAIN


def default_out_dir(data_name: str, experts: str, expert_run: str | None = None) -> pathlib.Path:
    which = pathlib.Path(expert_run).resolve().name if expert_run else experts
    return pathlib.Path("runs") / "demos" / f"{data_name}-{which}"


def expert_run_job(data: dataset.Dataset, run_dir) -> tuple[tuple[str, np.ndarray, pathlib.Path], float]:
    """(label, training goal ids, run directory) of --expert-run, and the share of upright resets it trained on,
    from its config.json."""
    run = pathlib.Path(run_dir)
    config_path = run / "config.json"
    if not config_path.exists():
        raise UsageError(f"--expert-run {run}: no config.json there; give a run directory of python ppo_expert.py")
    config = json.loads(config_path.read_text())
    if not dataset.made_from(data, config):
        raise UsageError(f"--expert-run {run} was trained on the data set {config['data_root']}, not "
                         f"{data.root.resolve()} (nor a copy of it); pass that data set with --data")
    goals = np.asarray(config.get("train_goals", []), np.int64)
    if not len(goals) or goals.min() < 0 or goals.max() >= data.num_goals:
        raise UsageError(f"--expert-run {run}: its config.json lists no training goals of {data.root} "
                         f"({len(goals)} goals); train it with this data set's python ppo_expert.py")
    nominal = float(config["args"].get("nominal_orientation_prob", E.EnvConfig.nominal_orientation_prob))
    return ("run", goals, run), nominal


def expert_jobs(data: dataset.Dataset, data_name: str, experts: str, experts_dir, expert_seed: int = 0,
                suffix: str = "") -> list[tuple[str, np.ndarray, pathlib.Path]]:
    """(label, training goal ids, expert run directory) per expert, by ppo_expert.py's out-dir naming (run_name,
    then `suffix`: --expert-suffix)."""
    train = np.flatnonzero(data.goal_split() == "train")
    if not len(train):
        raise UsageError(f"{data.root} has no training goals; rebuild the data set")
    if experts == "single":
        groups = [("all", train)]
    else:
        labels = common.read_clusters(data)
        if labels is None:
            raise UsageError(f"{data.root} has no {common.CLUSTERS_FILE}: run `python cluster_ae.py` first, or collect "
                             "from the single expert with --experts single")
        groups = [(str(k), train[labels[train] == k]) for k in np.unique(labels[train])]
    jobs = []
    for cluster, goals in groups:
        run = pathlib.Path(experts_dir) / (run_name(data_name, cluster, expert_seed) + suffix)
        if not has_weights(run):
            what = "no single expert (SE)" if cluster == "all" else f"no expert for cluster {cluster}"
            # the same expert under another variant's name (trained with --rest-start-prob, ...)
            others = sorted(p.name[len(run.name):] for p in run.parent.glob(run.name + "-*") if has_weights(p))
            hint = f"; there is {run.name}{others[0]}: pass --expert-suffix {others[0]}" if others else ""
            raise UsageError(f"{what} ({run} holds no checkpoint nor record{hint}); train it with `python "
                             f"ppo_expert.py --data {data_name} --cluster {cluster} --seed {expert_seed}`"
                             + ("" if cluster == "all" else " or collect with --experts single"))
        config = run / "config.json"
        trained = json.loads(config.read_text()).get("train_goals") if config.exists() else None
        if trained is not None and sorted(trained) != goals.tolist():
            whose = "the data set" if cluster == "all" else f"cluster {cluster}"
            raise UsageError(f"{run} was trained on other goals than the training goals of {whose} in {data.root} "
                             f"(rebuilt or clustered again since); move it away and train it again with `python "
                             f"ppo_expert.py --data {data_name} --cluster {cluster} --seed {expert_seed}`")
        jobs.append((f"c{cluster}", goals, run))
    return jobs


def find_experts(data: dataset.Dataset, data_name: str, args, user: str,
                 ) -> tuple[list[tuple[str, np.ndarray, pathlib.Path]], list, float]:
    """The teacher of `args` (demos.py's or DAgger's: --expert-run, else --experts by ppo_expert.py's out-dir
    naming), loaded: ([(label, training goal ids, run directory)], [Expert], the share of upright resets to run
    them with). `user` names the caller in the message when the experts differ in architecture."""
    nominal = E.EnvConfig.nominal_orientation_prob
    if args.expert_run:
        job, nominal = expert_run_job(data, args.expert_run)
        found = [job]
    else:
        found = expert_jobs(data, data_name, args.experts, args.experts_dir, args.expert_seed, args.expert_suffix)
    return found, load_experts([run for _, _, run in found], user), nominal


def load_experts(runs: Sequence, user: str) -> list[Expert]:
    """The experts of these run directories, refused in one sentence unless they share one architecture and the
    env settings they trained with (one compiled policy and env serve them all); `user` names the caller."""
    experts = [load_expert(run) for run in runs]
    template, first_run = experts[0], runs[0]
    for run, ex in zip(runs, experts, strict=True):
        if ex.obs != template.obs or list(ex.args["hidden_sizes"]) != list(template.args["hidden_sizes"]):
            raise UsageError(f"the experts differ: {run} reads {ex.obs} with hidden sizes {ex.args['hidden_sizes']}, "
                             f"{first_run} {template.obs} with {template.args['hidden_sizes']}; {user} runs "
                             "experts of one architecture")
        # one policy and one env serve all experts
        for k, default in (("bounded_mean", False), ("finger_action_scale", E.EnvConfig.finger_action_scale),
                           ("robot_table", E.EnvConfig.robot_table)):
            mine, first = ex.args.get(k, default), template.args.get(k, default)
            if mine != first:
                raise UsageError(f"the experts differ: {run} was trained with --{k.replace('_', '-')} {mine}, "
                                 f"{first_run} with {first}; {user} runs experts trained with the same")
    return experts


def check_expert_obs(env, expert) -> None:
    """Refuses experts whose observation size is not this env's."""
    obs_shapes = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs
    obs_dim = expert.obs_norm.mean.shape[-1]
    if obs_shapes[expert.obs].shape[-1] != obs_dim:
        raise UsageError(f"the experts read {obs_dim}-D {expert.obs} observations, this env gives "
                         f"{obs_shapes[expert.obs].shape[-1]}-D; retrain them with this version of env.py")


def main(args: Args) -> dict:
    """Collects (or continues collecting) the demonstrations; returns meta.json's contents."""
    if args.per_goal < 1 or args.num_envs < 1 or args.episode_length < 1:
        raise UsageError("--per-goal, --num-envs and --episode-length must be positive")
    if not (math.isfinite(args.action_noise) and args.action_noise >= 0):
        raise UsageError(f"--action-noise {args.action_noise}: pass a standard deviation >= 0 (0: the paper's, none)")
    data, data_name = common.load_data(args.data)
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else default_out_dir(data_name, args.experts,
                                                                                 args.expert_run)
    check_data_root(out_dir, str(data.root.resolve()))
    found, experts, nominal = find_experts(data, data_name, args, "one collection")
    template = experts[0]
    dynamics = expert_dynamics(template.args)
    env = make_env(tasks_from_dataset(data), args.episode_length, args.success_scale, args.point_cloud,
                   impl=args.impl, nominal_orientation_prob=nominal, **dynamics)
    check_expert_obs(env, template)
    obs_keys = ["student", "bbox", *(["points"] if args.point_cloud else []),
                *(["teacher"] if args.teacher_obs else [])]
    settings = {"data_root": str(data.root.resolve()), "data_digest": dataset.content_digest(data),
                "data_name": data_name, "experts_kind": "run" if args.expert_run else args.experts,
                "nominal_orientation_prob": nominal,
                "expert_dirs": {label: str(run) for label, _, run in found}, "obs_keys": obs_keys,
                "episode_length": args.episode_length, "success_scale": args.success_scale,
                "expert_obs": template.obs, "episodes": args.episodes,
                **({"action_noise": args.action_noise} if args.action_noise else {}),
                **{k: v for k, v in dynamics.items() if v != getattr(E.EnvConfig, k)}}
    jobs = [Job(label=label, params=(ex.actor_params, ex.obs_norm), goals=goals, source=str(run))
            for (label, goals, run), ex in zip(found, experts, strict=True)]
    rollout = make_rollout(env, stateless(expert_policy(template)), args.episode_length, obs_keys, args.rollout,
                           action_noise=args.action_noise)
    print(f"collecting up to {args.per_goal} demos on each of {sum(len(j.goals) for j in jobs)} training goals from "
          f"{len(jobs)} expert(s), {args.num_envs} envs; writing {out_dir}")
    meta = collect(out_dir, rollout, jobs, data.num_goals, args.per_goal, args.num_envs, args.max_rounds, settings,
                   seed=args.seed, progress=args.progress, first_only=args.episodes == "first",
                   give_up_after=args.give_up_after)
    rate = meta["expert_success_rate"]
    print(f"{meta['goals_reached']} of {meta['num_goals']} goals have {args.per_goal} demos "
          f"({meta['num_trajectories']} trajectories, {meta['num_steps']} steps); the experts succeeded in "
          + (f"{rate:.3f}" if rate is not None else "-") + f" of {meta['expert_episodes']} first episodes")
    for label, e in meta["experts"].items():
        if e["reached"] < e["goals"]:
            r = "-" if e["success_rate"] is None else f"{e['success_rate']:.3f}"
            print(f"  {label}: {e['reached']} of {e['goals']} goals reached {args.per_goal} after {e['rounds']} "
                  f"rounds (success {r}; {e['given_up']} given up after {args.give_up_after} attempts without a "
                  "success)")
    return meta


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"demos.py: {e}") from None
