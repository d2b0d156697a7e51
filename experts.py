"""A trained PPO expert as the later stages use it: its networks and observation normaliser, its run directory's
name, its checkpoint and compact record (record.npz), and acting with it. ppo_expert.py trains experts;
demos.py, DAgger, videos.py and the tables harness read them through this module, never through the trainer.

    expert = experts.load_expert("runs/experts/default-c3-mutual-teacher-s0")
    action = experts.expert_action(expert, state.obs)     # the deterministic policy, (..., 26)

An expert run directory (ppo_expert.py's --out-dir) holds config.json (every argument), checkpoints/ (orbax: the
whole TrainState below and a JSON part), record.npz (the compact record a run continues from on another machine),
metrics.jsonl and eval.json. ppo_expert.py's evaluate is this module's: the deterministic policy's success per goal,
one episode per env slot. The last part of this module is the bookkeeping of ppo_expert.py's main around its
compiled update: its flag checks (check_args), which experts a command trains and where (expert_runs), what they
start from (start: resume a checkpoint, continue a record, fine-tune, or fresh, every check before anything
compiles), their run directories' config.json (open_runs) and the loop of compiled chunks that logs and checkpoints
between them (train_runs), what a rollout's metrics count (goal_slots, step_log, episode_metrics), and around it
the env and devices a run trains on (training_tasks, rest_starts, make_mesh), the programs runs of one process share
(program_key), the env it is evaluated on and the reports of that evaluation (evaluation_env, run_reports); the
algorithm itself is ppo_expert.py's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
from flax import struct
from jax.experimental import multihost_utils
from jax.sharding import PartitionSpec as P
from tensorboardX import SummaryWriter
from tqdm import tqdm

import env as E
from assets import dataset
from assets.tasks import GoalPool, TaskSet, tasks_from_dataset
from common import (
    AXIS,
    CLUSTERS_FILE,
    GoalSelection,
    UsageError,
    as_flag,
    check_impl,
    check_nominal_prob,
    check_numbers,
    data_mesh,
    eval_report,
    latest_checkpoint,
    read_clusters,
    restore_checkpoint,
    save_checkpoint,
    select_goals,
    shard_map,
    shared,
)

if TYPE_CHECKING:  # the trainer's types, for annotations only: ppo_expert.py imports this module
    from jax.sharding import Mesh

    from ppo_expert import Args, Runner, Trainer

NORM_CLIP = 5.0  # normalised observations are clipped to +-5 (rl_games)


# ----------------------------------------------------------------------------------------------------------
# NETWORKS (the authors' separate actor and critic MLPs, ELU)


class MLP(nn.Module):
    hidden_sizes: Sequence[int]
    out_dim: int
    out_scale: float

    @nn.compact
    def __call__(self, x):
        for h in self.hidden_sizes:
            x = nn.elu(nn.Dense(h, kernel_init=nn.initializers.orthogonal(math.sqrt(2)))(x))
        return nn.Dense(self.out_dim, kernel_init=nn.initializers.orthogonal(self.out_scale))(x)


class Actor(nn.Module):
    """Gaussian policy: an MLP for the mean, a learnt state-independent log-std."""

    action_dim: int
    hidden_sizes: Sequence[int]
    init_std: float
    bounded_mean: bool = False  # ours (Args.bounded_mean): tanh on the mean; no parameter changes

    @nn.compact
    def __call__(self, obs):
        # a small last layer: the first actions are exploration noise around zero, not a random direction
        mean = MLP(self.hidden_sizes, self.action_dim, out_scale=0.01)(obs)
        if self.bounded_mean:
            mean = jnp.tanh(mean)
        log_std = self.param("log_std", nn.initializers.constant(math.log(self.init_std)), (self.action_dim,))
        return mean, log_std


class Critic(nn.Module):
    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs):
        return MLP(self.hidden_sizes, 1, out_scale=1.0)(obs)[..., 0]


# ----------------------------------------------------------------------------------------------------------
# OBSERVATION NORMALISER AND TRAIN STATE


@struct.dataclass
class RunningMeanStd:
    """Running mean and variance of the observations (Welford / Chan et al.'s parallel update)."""

    mean: jax.Array  # (D,)
    var: jax.Array  # (D,)
    count: jax.Array  # ()

    @classmethod
    def create(cls, dim: int) -> RunningMeanStd:
        # a tiny prior count, as rl_games: the first batch replaces the prior almost entirely. Explicitly
        # float32, not weakly typed: a chunk's outputs must have its inputs' types, or a later call with them
        # (or with a restored state) would need another compiled program
        return cls(jnp.zeros(dim), jnp.ones(dim), jnp.asarray(1e-4, jnp.float32))


def standardize(norm: RunningMeanStd, x):
    """x in units of norm's std around its mean, unclipped (the value targets of --normalize-value)."""
    return (x - norm.mean) / jnp.sqrt(norm.var + 1e-8)


def normalize(norm: RunningMeanStd, x):
    """An observation as the networks read it: standardised, clipped to +-NORM_CLIP."""
    return jnp.clip(standardize(norm, x), -NORM_CLIP, NORM_CLIP)


def destandardize(norm: RunningMeanStd, x):
    return x * jnp.sqrt(norm.var + 1e-8) + norm.mean


def update_normalizer(norm: RunningMeanStd, x, axis_name: str | None = None) -> RunningMeanStd:
    """`norm` with the rows of x (B, D) added; with `axis_name`, the rows of every device (equal B each)."""
    batch_mean, batch_var = jnp.mean(x, axis=0), jnp.var(x, axis=0)
    batch_count = jnp.asarray(x.shape[0], jnp.float32)
    if axis_name is not None:
        mean = jax.lax.pmean(batch_mean, axis_name)
        batch_var = jax.lax.pmean(batch_var + (batch_mean - mean) ** 2, axis_name)
        batch_mean, batch_count = mean, batch_count * jax.lax.psum(1, axis_name)
    total = norm.count + batch_count
    delta = batch_mean - norm.mean
    m2 = norm.var * norm.count + batch_var * batch_count + delta**2 * norm.count * batch_count / total
    return RunningMeanStd(mean=norm.mean + delta * batch_count / total, var=m2 / total, count=total)


@struct.dataclass
class TrainState:
    """Everything a checkpoint holds (env steps go in its JSON part, as a Python int: int32 would overflow)."""

    params: dict  # {"actor": ..., "critic": ...}
    opt_state: optax.OptState
    obs_norm: RunningMeanStd
    value_norm: RunningMeanStd  # () statistics of the value targets (--normalize-value; else mean 0, var 1)
    lr: jax.Array  # () the adaptive learning rate
    update: jax.Array  # () int32 PPO updates done
    key: jax.Array  # PRNG key, the same on every device


# ----------------------------------------------------------------------------------------------------------
# RUN DIRECTORIES


EXPERTS_DIR = pathlib.Path("runs") / "experts"  # where ppo_expert.py writes runs and the later stages look


def run_name(data_name: str, cluster: str = "all", seed: int = 0, *, goals: str = "", reward: str = "mutual",
             obs: str = "teacher", objects: int = 0, fine_tuned: bool = False,
             nominal_orientation_prob: float = E.EnvConfig.nominal_orientation_prob,
             rest_start_prob: float = 0.0, failure_goals: bool = False) -> str:
    """The name of an expert's run directory (ppo_expert.py's default --out-dir under EXPERTS_DIR), by which
    demos.py and the tables find it: {data}-c{cluster}-{reward}-{obs}-s{seed}, e.g. default-c3-mutual-teacher-s0;
    a cluster list is written c1-4-7, --goals 3,5 gives g3-5 in place of the cluster, --objects N appends -o{N},
    --init-from -ft, a --nominal-orientation-prob other than the env's -nom{p}, --rest-start-prob -rest{p},
    --goal-sampling failure -fail."""
    which = f"g{goals.replace(',', '-')}" if goals else f"c{cluster.replace(',', '-')}"
    name = f"{data_name}-{which}-{reward}-{obs}-s{seed}"
    name += f"-o{objects}" if objects else ""
    name += "-ft" if fine_tuned else ""
    name += f"-nom{nominal_orientation_prob:g}" if nominal_orientation_prob != E.EnvConfig.nominal_orientation_prob \
        else ""
    name += f"-rest{rest_start_prob:g}" if rest_start_prob else ""
    return name + ("-fail" if failure_goals else "")


# ----------------------------------------------------------------------------------------------------------
# COMPACT RECORDS: what continuing a run on another machine needs, small enough to keep in the repository


RECORD_FILE = "record.npz"


def save_record(out_dir: pathlib.Path, train: TrainState, meta: dict, data_digest: str) -> None:
    """`record.npz` beside the checkpoints: the actor's and critic's parameters (float16: about 1.3 MB for the
    default network), the observation normaliser, the learning rate and the counts, and the data set's digest.
    A run directory holding it (and config.json) but no checkpoints continues from it; Adam's moments start
    afresh. Written atomically, replaced at every checkpoint."""
    leaves = jax.tree_util.tree_leaves_with_path(train.params)
    arrays = {f"params{jax.tree_util.keystr(p)}": np.asarray(x, np.float16) for p, x in leaves}
    arrays.update({"obs_mean": np.asarray(train.obs_norm.mean, np.float32),
                   "obs_var": np.asarray(train.obs_norm.var, np.float32),
                   "obs_count": np.asarray(train.obs_norm.count, np.float32), "lr": np.asarray(train.lr, np.float32),
                   **{f"value_{k}": np.asarray(getattr(train.value_norm, k), np.float32)
                      for k in ("mean", "var", "count")},
                   "meta": np.asarray(json.dumps({**meta, "data_digest": data_digest}))})
    dataset.write_npz(out_dir / RECORD_FILE, arrays)


def read_record(path: pathlib.Path) -> tuple[dict, dict]:
    """A compact record's arrays and its meta (the checkpoint meta and the data digest), refused in one sentence
    when it cannot be read."""
    try:
        with np.load(path) as f:
            arrays = {k: f[k] for k in f.files}
        meta = json.loads(str(arrays["meta"]))
        if missing := {"update", "obs", "obs_dim", "action_dim", "hidden_sizes"} - meta.keys():
            raise KeyError(", ".join(sorted(missing)))
    except (OSError, ValueError, KeyError) as e:
        raise UsageError(f"{path} is not a readable compact record ({e}); delete it, or copy it again") from None
    return arrays, meta


def load_record(path: pathlib.Path, like: TrainState, data_digest: str | None,
                record: tuple[dict, dict] | None = None) -> tuple[TrainState, dict]:
    """The train state of a compact record (save_record), in `like`'s structure, with `like`'s optimizer
    state (a fresh one), and the record's meta; refused if it was made on another data set (data_digest None:
    the caller checks the data set). `record`: the file as read_record already read it."""
    arrays, meta = read_record(path) if record is None else record
    if data_digest is not None and meta.get("data_digest") != data_digest:
        raise UsageError(f"{path} was trained on another data set (digest {str(meta.get('data_digest'))[:12]}, this "
                         f"one {data_digest[:12]}); pass the --data it was made with, or another --out-dir")
    leaves = jax.tree_util.tree_leaves_with_path(like.params)
    names = [f"params{jax.tree_util.keystr(p)}" for p, _ in leaves]
    if any(k not in arrays or arrays[k].shape != x.shape for k, (_, x) in zip(names, leaves, strict=True)):
        raise UsageError(f"{path} holds another network than this run's (--hidden-sizes, --obs); pass the "
                         "arguments it was trained with")
    values = [jnp.asarray(arrays[k], x.dtype) for k, (_, x) in zip(names, leaves, strict=True)]
    params = jax.tree_util.tree_unflatten(jax.tree.structure(like.params), values)
    obs_norm = RunningMeanStd(jnp.asarray(arrays["obs_mean"]), jnp.asarray(arrays["obs_var"]),
                              jnp.asarray(arrays["obs_count"]))
    value_norm = like.value_norm  # records from before --normalize-value: the identity it leaves unused
    if "value_mean" in arrays:
        value_norm = RunningMeanStd(*(jnp.asarray(arrays[f"value_{k}"]) for k in ("mean", "var", "count")))
    state = like.replace(params=params, obs_norm=obs_norm, value_norm=value_norm, lr=jnp.asarray(arrays["lr"]),
                         update=jnp.asarray(meta["update"], jnp.int32))
    return jax.device_put(state, jax.tree.map(lambda x: x.sharding, like)), meta


# ----------------------------------------------------------------------------------------------------------
# A TRAINED EXPERT AS A POLICY (demos.py, DAgger, videos): the actor and its normaliser, no env, no Trainer


class Expert(NamedTuple):
    """What acting with a trained expert needs."""

    actor_params: dict  # the Actor's variables
    obs_norm: RunningMeanStd  # the observation statistics it was trained with
    args: dict  # the run's config.json "args" (hidden_sizes, init_std, cluster, obs, ...)
    obs: str  # the observation key the policy reads: "teacher" or "student"
    step: int  # the checkpoint's update count


def expert_state_like(obs_dim: int, action_dim: int, hidden_sizes: Sequence[int], init_std: float = 0.8,
                      key: jax.Array | None = None) -> TrainState:
    """A TrainState with make_train's structure and shapes, built without an env: the target a checkpoint is
    restored into (orbax's StandardRestore needs the saved tree's structure), or an untrained expert."""
    key = jax.random.PRNGKey(0) if key is None else key
    k_actor, k_critic, k_train = jax.random.split(key, 3)
    dummy = jnp.zeros(obs_dim)
    params = {"actor": Actor(action_dim, tuple(hidden_sizes), init_std).init(k_actor, dummy),
              "critic": Critic(tuple(hidden_sizes)).init(k_critic, dummy)}
    tx = optax.chain(optax.clip_by_global_norm(1.0), optax.scale_by_adam())  # make_train's optimizer structure
    return TrainState(params=params, opt_state=tx.init(params), obs_norm=RunningMeanStd.create(obs_dim),
                      value_norm=RunningMeanStd.create(()), lr=jnp.asarray(3e-4, jnp.float32),
                      update=jnp.zeros((), jnp.int32), key=k_train)


def has_weights(run_dir) -> bool:
    """Whether an expert run directory holds a checkpoint or a compact record (what load_expert reads)."""
    run_dir = pathlib.Path(run_dir)
    return latest_checkpoint(run_dir / "checkpoints") is not None or (run_dir / RECORD_FILE).exists()


def load_expert(run_dir) -> Expert:
    """The policy of an expert run directory (ppo_expert.py's --out-dir), from its latest checkpoint, or from
    its compact record where it has no checkpoint (a run brought from another machine)."""
    run_dir = pathlib.Path(run_dir)
    config_path, ckpt_dir = run_dir / "config.json", run_dir / "checkpoints"
    if not config_path.exists():
        raise UsageError(f"{run_dir} is not an expert run (no config.json); train one with python ppo_expert.py")
    args = json.loads(config_path.read_text())["args"]
    found = latest_checkpoint(ckpt_dir)
    if found is None and (run_dir / RECORD_FILE).exists():
        record = read_record(run_dir / RECORD_FILE)
        meta = record[1]
        like = expert_state_like(meta["obs_dim"], meta["action_dim"], meta["hidden_sizes"], args["init_std"])
        # the caller checks the data set (config.json)
        state, _ = load_record(run_dir / RECORD_FILE, like, None, record)
        step = meta["update"]
    elif found is None:
        raise UsageError(f"{run_dir} holds no checkpoint yet; train it with python ppo_expert.py --out-dir {run_dir}")
    else:
        step, meta = found
        like = expert_state_like(meta["obs_dim"], meta["action_dim"], meta["hidden_sizes"], args["init_std"])
        state = restore_checkpoint(ckpt_dir, step, like)
    return Expert(actor_params=state.params["actor"], obs_norm=state.obs_norm, args=args, obs=meta["obs"],
                  step=int(step))


def expert_action(expert: Expert, obs) -> jax.Array:
    """The expert's deterministic action (the Gaussian's mean, as `evaluate` runs it; the env clips it).

    Args:
      expert: from load_expert (its arrays may be tracers: replace them inside a jitted function).
      obs: the env's observation dict, or the array the expert reads; (..., D).
    Returns:
      (..., A) actions.
    """
    x = obs[expert.obs] if isinstance(obs, dict) else obs
    action_dim = expert.actor_params["params"]["log_std"].shape[-1]
    actor = Actor(action_dim, tuple(expert.args["hidden_sizes"]), expert.args["init_std"],
                  expert.args.get("bounded_mean", False))  # runs from before --bounded-mean: unbounded
    mean, _ = actor.apply(expert.actor_params, normalize(expert.obs_norm, x))
    return mean


# ----------------------------------------------------------------------------------------------------------
# EVALUATION (ppo_expert.py's): the deterministic policy's success per goal, one episode per env slot


class EvalCarry(NamedTuple):
    state: E.State
    finished: jax.Array  # (B,) bool: the slot's first episode has ended
    success: jax.Array  # (B,) bool: ... and succeeded
    distance: jax.Array  # (B, 3): ... with these position, orientation and finger-joint distances at its end


def evaluate(args: Args, env, train: TrainState, goal_ids, key, mesh: Mesh | None = None,
             share: bool = False, distances: bool = False, experts=None,
             progress: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Success rate of the deterministic policy (the Gaussian's mean) on each goal.

    Every goal is run for args.eval_episodes episodes, each in its own env slot: an env is reset onto its
    goal and stepped env.config.episode_length times, which ends its first episode for certain; only that
    episode counts. `env` should keep its goal at auto-reset (EnvConfig(resample_goal=False)).

    The steps are dispatched from Python, one compiled step for any episode length: XLA:CPU compiled this
    loop of MJX steps as one program about 3x slower than one step (226 s vs 63-78 s, 300 steps, on this
    scene), and dispatch is asynchronous, so the host loop costs next to nothing on an accelerator. The policy
    and the env step are two programs, so that every policy evaluated on one env (teacher or student
    observations, any network) runs the same compiled env step.

    With `experts` (one index per goal), `train` is a stacked train state (ppo_expert.make_train's num_experts): each
    goal is run with its expert's policy: every policy acts on every env of the batch and each env takes its
    own's action (an MLP costs little beside the physics).

    With `share`, the compiled programs are those of an earlier evaluation in this process with the same env
    (PregraspEnv.program_key) and batch (env.PregraspEnv envs only); the policy's also needs the same network.

    Returns:
      (len(goal_ids),) success rates, in goal_ids' order; with `distances` also the (len(goal_ids),
      args.eval_episodes, 3) position, orientation and finger-joint distances at the end of each episode (NaN
      for an env without the "dist/*" metrics).
    """
    mesh = data_mesh() if mesh is None else mesh
    goal_ids = np.asarray(goal_ids, np.int32)
    slots = np.repeat(goal_ids, args.eval_episodes)  # (G E,)
    devices = mesh.size
    # always this many envs, whatever the number of slots, so every expert's evaluation is one compiled program
    batch = -(-(args.eval_envs or args.num_envs) // devices) * devices
    padded = np.resize(slots, -(-len(slots) // batch) * batch)  # the padding repeats slots and is dropped
    which = np.resize(np.repeat(np.asarray(experts if experts is not None else np.zeros(len(goal_ids)), np.int32),
                                args.eval_episodes), len(padded))  # each slot's expert
    actor = Actor(getattr(env, "action_dim", E.ACTION_DIM), tuple(args.hidden_sizes), args.init_std, args.bounded_mean)

    def reset_local(keys, goals, params) -> EvalCarry:
        no = jnp.zeros(goals.shape, bool)
        return EvalCarry(state=jax.vmap(lambda k, g: env.reset(k, params, goal=g))(keys, goals), finished=no,
                         success=no, distance=jnp.full(goals.shape + (3,), jnp.nan, jnp.float32))

    def policy_local(actor_params, obs_norm, obs):
        return actor.apply(actor_params, normalize(obs_norm, obs))[0]  # the Gaussian's mean

    def policies_local(actor_params, obs_norm, obs, which):  # stacked experts: (X, B, A), each env its own's
        every = jax.vmap(policy_local, in_axes=(0, 0, None))(actor_params, obs_norm, obs)
        return jnp.take_along_axis(every, which[None, :, None], axis=0)[0]

    def step_local(carry: EvalCarry, action) -> EvalCarry:
        state = jax.vmap(env.step)(carry.state, action)
        ended = state.done > 0
        first = ended & ~carry.finished  # only each slot's first episode counts
        dist = jnp.stack([state.metrics.get(f"dist/{k}", jnp.full(ended.shape, jnp.nan))
                          for k in ("pos", "ori", "joint")], -1)
        return EvalCarry(state=state, finished=carry.finished | ended,
                         success=jnp.where(first, state.metrics["success"] > 0, carry.success),
                         distance=jnp.where(first[:, None], dist, carry.distance))

    def build_env():
        return (jax.jit(shard_map(reset_local, mesh, (P(AXIS), P(AXIS), P()), P(AXIS))),
                jax.jit(shard_map(step_local, mesh, (P(AXIS), P(AXIS)), P(AXIS)), donate_argnums=0))

    def build_policy():
        if experts is not None:
            stacked = jax.jit(shard_map(policies_local, mesh, (P(), P(), P(AXIS), P(AXIS)), P(AXIS)))
            return lambda params, norm, obs, which: stacked(params, norm, obs, which)
        single = jax.jit(shard_map(policy_local, mesh, (P(), P(), P(AXIS)), P(AXIS)))
        return lambda params, norm, obs, which: single(params, norm, obs)

    if share:
        # with the env's goal pool: the step closes over it (unused while resample_goal is off)
        where = (env.program_key(pool_as_data=False), batch, tuple(d.id for d in mesh.devices.flat))
        (reset, step), _ = shared(("evaluate/env",) + where, build_env)
        policy, _ = shared(("evaluate/policy", args.obs, tuple(args.hidden_sizes), args.init_std, args.bounded_mean,
                            experts is not None) + where, build_policy)
    else:
        (reset, step), policy = build_env(), build_policy()
    keys = jax.random.split(key, len(padded))
    success, dist = [], []
    bar = tqdm(total=len(padded) // batch * env.config.episode_length, desc="evaluating", unit="step",
               dynamic_ncols=True, disable=not progress)
    for i in range(0, len(padded), batch):
        carry = reset(keys[i:i + batch], jnp.asarray(padded[i:i + batch]), env.params)
        expert = jnp.asarray(which[i:i + batch])
        for t in range(env.config.episode_length):
            carry = step(carry, policy(train.params["actor"], train.obs_norm, carry.state.obs[args.obs], expert))
            if progress and t % 10 == 9:  # the bar waits for the step: only every 10th
                jax.block_until_ready(carry.finished)
                bar.update(10)
        bar.update((i // batch + 1) * env.config.episode_length - bar.n)
        success.append(multihost_utils.process_allgather(carry.success, tiled=True))  # every host's slots
        dist.append(multihost_utils.process_allgather(carry.distance, tiled=True))
    bar.close()
    shape = (len(goal_ids), args.eval_episodes)
    rates = np.concatenate(success)[:len(slots)].reshape(shape).mean(axis=1)
    return (rates, np.concatenate(dist)[:len(slots)].reshape(shape + (3,))) if distances else rates


# ----------------------------------------------------------------------------------------------------------
# TRAINING RUNS (ppo_expert.py's main): what defines a run, the checks before it resumes, its logs

GOAL_SLOTS = 16  # metrics.jsonl splits episodes and successes by goal for goal pools of at most this many goals


def goal_slots(pool: GoalPool) -> tuple[jax.Array, jax.Array]:
    """The goals whose episodes each expert's metrics count apart (step_log's slots): the first GOAL_SLOTS of its
    pool (count, start: (X,)), as (X, S) goal ids and whether each slot is one of its pool's (S = min(GOAL_SLOTS,
    the pool's ids))."""
    slots = min(GOAL_SLOTS, pool.ids.shape[0])
    slot_idx = pool.start[:, None] + jnp.arange(slots)[None]
    slot_ids = pool.ids[jnp.minimum(slot_idx, pool.ids.shape[0] - 1)]  # (X, S)
    slot_ok = jnp.arange(slots)[None] < pool.count[:, None]
    return slot_ids, slot_ok


def step_log(goal, done, ret, length, env_metrics: dict, slots: tuple[jax.Array, jax.Array]) -> dict:
    """What one rollout step of ppo_expert.py logs, (X, n) per expert and env: `goal` the goal each env's step
    acted in, `ret` and `length` its episode's so far (this step included), `env_metrics` the env's. The episodes
    that ended, their returns, lengths and successes, the env's metrics, and per goal slot (goal_slots') the
    episodes, successes and final distances, (X, S); episode_metrics sums them up."""
    slot_ids, slot_ok = slots
    # (X, n, S): which of its expert's pool's first slots each env's goal is; all zero past the count
    slot = (goal[..., None] == slot_ids[:, None, :]) & slot_ok[:, None, :]
    ended = done[..., None] * slot
    # the distances at the end of each goal's episodes, but those of envs reset for non-finite physics
    kept = ended * (1 - env_metrics.get("nan_reset", jnp.zeros_like(done)))[..., None]
    # summed over each expert's envs here, so the rollout stacks (X, S) per step, not (X, n, S)
    by_goal = {"goal/episodes": ended, "goal/successes": env_metrics["success"][..., None] * ended,
               "goal/kept": kept,
               **{f"goal/final/{name[5:]}": jnp.where(kept > 0, env_metrics[name][..., None], 0.0)
                  for name in env_metrics if name.startswith("dist/")}}
    return {"done": done, "return": done * ret, "length": done * length,
            "success": done * env_metrics["success"],
            **{k: jnp.sum(x, 1) for k, x in by_goal.items()},
            **{f"env/{name}": x for name, x in env_metrics.items()}}


def episode_metrics(log: dict, axis: str) -> dict:
    """One expert's episode statistics from its rollout's step_log (T, n, ...), replicated: summed or averaged over
    the devices of mesh axis `axis`. They are over the episodes that ended in this rollout; until the first
    time-outs (episode_length steps in) those are only the short ones, successes and falls, so the early success
    rate reads high."""
    episodes = jax.lax.psum(jnp.sum(log["done"]), axis)

    def finite_mean(x):  # envs whose physics went non-finite (counted in env/nan_reset) are left out
        finite = jnp.isfinite(x)
        total = jax.lax.psum(jnp.sum(jnp.where(finite, x, 0.0)), axis)
        return total / jnp.maximum(jax.lax.psum(jnp.sum(finite), axis), 1)

    def per_episode(x):  # NaN if no episode ended
        return jnp.where(episodes > 0, jax.lax.psum(jnp.sum(x), axis) / jnp.maximum(episodes, 1), jnp.nan)

    def per_goal(log):
        sums = {k: jax.lax.psum(jnp.sum(x, 0), axis) for k, x in log.items() if k.startswith("goal/")}
        kept = sums.pop("goal/kept")
        return {k: x / jnp.maximum(kept, 1) if k.startswith("goal/final/") else x for k, x in sums.items()}

    return {"episodes": episodes, "success_rate": per_episode(log["success"]),
            # per pool slot (GOAL_SLOTS,): episodes that ended, those that succeeded, and the mean distances at
            # their ends
            **per_goal(log),
            "episode_return": per_episode(log["return"]), "episode_length": per_episode(log["length"]),
            **{name: finite_mean(x) for name, x in log.items() if name.startswith("env/")}}


def default_out_dir(args: Args, data_name: str) -> pathlib.Path:
    """runs/experts/{experts.run_name}: the directory the later stages find this run's expert in."""
    return EXPERTS_DIR / run_name(data_name, args.cluster, args.seed, goals=args.goals, reward=args.reward,
                                  obs=args.obs, objects=args.objects, fine_tuned=bool(args.init_from),
                                  nominal_orientation_prob=args.nominal_orientation_prob,
                                  rest_start_prob=args.rest_start_prob,
                                  failure_goals=args.goal_sampling == "failure")


def check_finite_loss(metrics: dict, update: int, managers: Sequence[ocp.CheckpointManager]) -> None:
    """Stops a run whose PPO loss went non-finite (diverged), before that chunk is logged or checkpointed (the
    checkpoints being written are finished first)."""
    loss = np.asarray(metrics["loss/total"])
    if not np.all(np.isfinite(loss)):
        for m in managers:
            m.wait_until_finished()
        raise UsageError(f"the PPO loss became non-finite after update {update}; the run diverged and its last "
                         "checkpoint is kept: lower --learning-rate or --max-grad-norm")


def checkpoint_meta(args: Args, trainer: Trainer, update: int, env_steps: int) -> dict:
    """A checkpoint's JSON part: the counts and what a restore checks."""
    return {"update": update, "env_steps": env_steps, "obs": args.obs, "obs_dim": trainer.obs_dim,
            "action_dim": trainer.action_dim, "hidden_sizes": list(args.hidden_sizes), "cluster": args.cluster,
            "run": run_defining(args)}


def run_defining(args: Args) -> dict:
    """The RUN_DEFINING arguments as JSON values (what a checkpoint records and a resume checks)."""
    return json.loads(json.dumps({k: getattr(args, k) for k in RUN_DEFINING}))


# a flag whose default changed after runs were kept: a config without its key ran with this value (the
# behaviour before the flag existed), not with today's default
FORMER_DEFAULTS = {"normalize_value": False}


def recorded_args(before: dict) -> dict:
    """A config's or a checkpoint's recorded arguments, with FORMER_DEFAULTS for the keys it predates (an
    empty record, from before arguments were recorded, stays empty)."""
    return {**FORMER_DEFAULTS, **before} if before else before


def changed_run_args(before: dict, args: Args) -> list[str]:
    """The RUN_DEFINING arguments whose recorded JSON values (`before`: a config's or a checkpoint's) differ from
    `args`'; a fine-tuned run continues without its --init-from (its own checkpoint or record holds what it
    learnt), so a missing --init-from is no change. A key the record lacks is no change, except for a flag
    whose default has changed since (FORMER_DEFAULTS)."""
    now, before = run_defining(args), recorded_args(before)
    return [k for k in RUN_DEFINING if k in before and before[k] != now[k]
            and not (k == "init_from" and now[k] is None)]


def check_checkpoint_run(meta: dict, where, args: Args) -> None:
    """Refuses to resume a checkpoint trained with other run-defining arguments (the reward, the goals, ...)
    than `args`; checkpoints from before they were recorded pass (config.json is checked for them)."""
    before, now = recorded_args(meta.get("run", {})), run_defining(args)
    changed = changed_run_args(before, args)
    if changed:
        k = changed[0]
        raise UsageError(f"{where} was trained with {as_flag(k, before[k])}, not {as_flag(k, now[k])}; pass the "
                         "same arguments to resume it, or another --out-dir")


def check_compatible(meta: dict, where, trainer: Trainer, args: Args) -> None:
    if meta["obs_dim"] != trainer.obs_dim:
        raise UsageError(f"{where} was trained on {meta['obs_dim']}-D observations ({meta['obs']}) but this "
                         f"run's policy sees {trainer.obs_dim}-D ({args.obs}); use an expert trained with "
                         f"--obs {args.obs}")
    if list(meta["hidden_sizes"]) != list(args.hidden_sizes) or meta["action_dim"] != trainer.action_dim:
        raise UsageError(f"{where} has hidden sizes {meta['hidden_sizes']} and {meta['action_dim']} actions, this "
                         f"run {list(args.hidden_sizes)} and {trainer.action_dim}; pass matching --hidden-sizes")


# the arguments that define what a run learns: a rerun into the same directory must repeat them to resume it
RUN_DEFINING = ("data", "cluster", "goals", "objects", "objects_seed", "reward", "obs", "init_from", "seed",
                "episode_length", "hidden_sizes", "nominal_orientation_prob", "normalize_value", "action_rate_coef",
                "bounded_mean", "finger_action_scale", "robot_table")


def check_same_run(config_path: pathlib.Path, args: Args) -> None:
    """Refuses to resume a run directory with arguments that would make it another run."""
    if not config_path.exists():
        return
    before = recorded_args(json.loads(config_path.read_text())["args"])
    now = dataclasses.asdict(args)
    changed = changed_run_args(before, args)
    if changed:
        k = changed[0]
        raise UsageError(f"{config_path.parent} is a run with {as_flag(k, before[k])}, not {as_flag(k, now[k])}; "
                         "pass the same arguments to resume it, or another --out-dir")


def scalars(metrics: dict, i: int, pool_goals=None) -> dict:
    """Update i's metrics as JSON numbers (NaN, e.g. a success rate with no finished episode, as null). The
    per-slot goal metrics become "goal/<id>/episodes", "goal/<id>/success_rate" and "goal/<id>/final/<dist>"
    (mean distances at the ends of that goal's episodes) for each of `pool_goals` (the pool's goal ids, in
    slot order) if there are at most GOAL_SLOTS of them, and are left out otherwise."""
    out = {}
    for name, x in metrics.items():
        if name.startswith("goal/"):
            continue
        v = np.asarray(x[i]).item()
        out[name] = None if isinstance(v, float) and not math.isfinite(v) else v
    if pool_goals is not None and 0 < len(pool_goals) <= GOAL_SLOTS and "goal/episodes" in metrics:
        for k, goal in enumerate(pool_goals):
            n, won = float(metrics["goal/episodes"][i][k]), float(metrics["goal/successes"][i][k])
            out[f"goal/{int(goal)}/episodes"] = n
            out[f"goal/{int(goal)}/success_rate"] = won / n if n else None
            for name in metrics:
                if name.startswith("goal/final/"):
                    v = float(metrics[name][i][k])
                    out[f"goal/{int(goal)}/{name[5:]}"] = v if n and math.isfinite(v) else None
    return out


# ----------------------------------------------------------------------------------------------------------
# A RUN DIRECTORY'S FILES: config.json, metrics.jsonl, checkpoints, eval.json; --init-from


def write_config(out_dir: pathlib.Path, args: Args, data: dataset.Dataset, digest: str, goals: GoalSelection,
                 trainer: Trainer, **extra) -> None:
    """A run directory's config.json: every argument, the data set (path and content digest), the goals and
    objects trained on, the devices."""
    out_dir.mkdir(parents=True, exist_ok=True)
    dataset.write_json(out_dir / "config.json", {
        "args": dataclasses.asdict(args), "data_root": str(data.root.resolve()), "data_digest": digest,
        "train_goals": goals.train.tolist(), "test_goals": goals.test.tolist(),
        "objects": [data.objects[o].name for o in goals.objects], "devices": [str(d) for d in jax.devices()],
        "steps_per_update": trainer.steps_per_update, **extra})


def log_chunk(metrics: dict, env_steps: int, steps_per_update: int, sps: float, pool_goals,
              metrics_path: pathlib.Path | None = None, writer=None) -> tuple[int, float | None]:
    """One chunk's metrics (K,) as K metrics.jsonl rows and TensorBoard scalars (when a path and writer are
    given); returns the env steps after it and the success rate of the episodes that ended in it (None if
    none ended)."""
    rows = []
    for i in range(len(metrics["update"])):
        env_steps += steps_per_update
        rows.append({"global_step": env_steps, **scalars(metrics, i, pool_goals), "sps": sps})
    if metrics_path is not None:
        with open(metrics_path, "a") as f:
            f.write("".join(json.dumps(row) + "\n" for row in rows))
        for row in rows:
            for name, v in row.items():
                if v is not None and name not in ("global_step", "update"):
                    writer.add_scalar(name, v, row["global_step"])
    episodes = float(np.sum(metrics["episodes"]))
    success = float(np.nansum(metrics["success_rate"] * metrics["episodes"])) / episodes if episodes else None
    return env_steps, success


def checkpoint_due(args: Args, previous: int, update: int, num_updates: int, out_of_time: bool) -> bool:
    """Whether the chunk that took the run from `previous` to `update` updates ends with a checkpoint."""
    return (update // args.checkpoint_every > previous // args.checkpoint_every or update >= num_updates
            or out_of_time)


def expert_report(data: dataset.Dataset, goals: GoalSelection, update: int, env_steps: int, args: Args,
                  success: np.ndarray, dist: np.ndarray) -> dict:
    """eval.json of one expert: success and distances on its training goals, then its test goals (the rows of
    `success` and `dist`, in that order)."""
    n = len(goals.train)
    return {"update": update, "env_steps": env_steps, "episodes_per_goal": args.eval_episodes,
            "train": eval_report(data, goals.train, success[:n], dist[:n]),
            "test": eval_report(data, goals.test, success[n:], dist[n:]) if len(goals.test) else None}


def initial_expert(args: Args, trainer: Trainer, digest: str) -> Callable[[TrainState], TrainState]:
    """--init-from: the other expert's parameters and normalisers (from its newest checkpoint, else its compact
    record), checked against this run's network before anything compiles; returns what puts them into a fresh
    train state (its optimizer, learning rate and counts kept). A stacked state (--cluster each) gets them in
    every expert: the paper's MoEF, cluster experts fine-tuned from one expert trained on all the goals."""
    path = pathlib.Path(args.init_from)
    config_path = path / "config.json" if (path / "config.json").exists() else path.parent / "config.json"
    if config_path.exists():  # a critic trained on raw returns predicts other units than standardised ones
        theirs = recorded_args(json.loads(config_path.read_text()).get("args", {})).get("normalize_value")
        if theirs is not None and theirs != args.normalize_value:
            flag, ours = ("--normalize-value", "--no-normalize-value")[::1 if theirs else -1]
            raise UsageError(f"--init-from {args.init_from} was trained with {flag} and this run has {ours}: its "
                             f"critic predicts values in other units; pass {flag} to fine-tune from it")
    ckpt_dir = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    found = latest_checkpoint(ckpt_dir)
    if found is not None:
        check_compatible(found[1], ckpt_dir, trainer, args)
    elif not (path / RECORD_FILE).exists():
        raise UsageError(f"--init-from {args.init_from}: no checkpoint or {RECORD_FILE} there; give an expert's "
                         "run directory")
    like = expert_state_like(trainer.obs_dim, trainer.action_dim, args.hidden_sizes, args.init_std)
    if found is None:
        record = read_record(path / RECORD_FILE)
        check_compatible(record[1], path / RECORD_FILE, trainer, args)
        other, _ = load_record(path / RECORD_FILE, like, digest, record)
        where = f"{path / RECORD_FILE} (update {record[1]['update']})"
    else:
        other = restore_checkpoint(ckpt_dir, found[0], like)
        where = f"{ckpt_dir} (update {found[0]})"

    def put(train: TrainState) -> TrainState:
        many = train.lr.size > 1  # (X,) learning rates: one per stacked expert
        def like_train(o, t):  # the fresh state's shape (X copies when stacked), dtype and sharding
            return jax.device_put(jnp.broadcast_to(jnp.asarray(o, t.dtype), t.shape), t.sharding)
        print(f"fine-tuning from {where}" + (f", every one of the {train.lr.size} experts" if many else ""))
        return train.replace(**{k: jax.tree.map(like_train, getattr(other, k), getattr(train, k))
                                for k in ("params", "obs_norm", "value_norm")})
    return put


# ----------------------------------------------------------------------------------------------------------
# THE EXPERTS OF A RUN: one (--cluster 3, 1,4,7, all, --goals), or every cluster's in one program (--cluster each)


@dataclasses.dataclass(frozen=True)
class ExpertRun:
    args: Args  # the expert's own arguments (of --cluster each: --cluster its id, --seed its seed)
    goals: GoalSelection
    out_dir: pathlib.Path


def expert_runs(args: Args, data: dataset.Dataset, data_name: str) -> list[ExpertRun]:
    """The experts a command trains: the one of --cluster / --goals (in --out-dir); or, for `--cluster each`
    (every cluster with training goals) or `each:1,4,7` (those), one per cluster times --stack-seeds seeds from
    --seed, each in the run directory a single-expert run of it would use (under --out-dir, when given)."""
    if not args.cluster.startswith("each"):
        goals = select_goals(data, args.cluster, args.objects, args.objects_seed, args.goals)
        out = pathlib.Path(args.out_dir) if args.out_dir else default_out_dir(args, data_name)
        return [ExpertRun(args, goals, out)]
    labels = read_clusters(data)
    if labels is None:
        raise UsageError(f"{data.root} has no {CLUSTERS_FILE}: run `python cluster_ae.py` first")
    if args.goals or args.objects:
        raise UsageError("--cluster each trains every cluster's expert on all its goals: leave out --goals and "
                         "--objects")
    which, split = args.cluster[len("each"):], data.goal_split()
    malformed = UsageError(f"--cluster {args.cluster!r}: write each, or each: and comma-separated cluster ids "
                           "(each:1,4,7)")
    if which == "":
        clusters = [int(c) for c in np.unique(labels) if np.any((labels == c) & (split == "train"))]
    elif which.startswith(":"):
        try:
            clusters = sorted({int(c) for c in which[1:].split(",")})
        except ValueError:
            raise malformed from None
    else:
        raise malformed
    runs = []
    for c in clusters:
        for seed in range(args.seed, args.seed + args.stack_seeds):
            one = dataclasses.replace(args, cluster=str(c), seed=seed, out_dir=None, stack_seeds=1)
            goals = select_goals(data, one.cluster)  # refuses unknown clusters and clusters without training goals
            out = default_out_dir(one, data_name)
            out = pathlib.Path(args.out_dir) / out.name if args.out_dir else out
            runs.append(ExpertRun(dataclasses.replace(one, out_dir=str(out)), goals, out))
    return runs


def runs_pool(runs: list[ExpertRun], num_goals: int) -> GoalPool:
    """One goal pool per expert over one shared ids array: expert x draws ids[start[x]:start[x] + count[x]]."""
    ids = np.concatenate([r.goals.train for r in runs]).astype(np.int32)
    counts = np.array([len(r.goals.train) for r in runs], np.int32)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32)
    padded = np.resize(ids, -(-len(ids) // num_goals) * num_goals)  # a multiple of the task set's size
    return GoalPool(ids=jnp.asarray(padded), count=jnp.asarray(counts), start=jnp.asarray(starts))


def start(args: Args, runs: list[ExpertRun], trainer: Trainer, env: E.PregraspEnv, num_goals: int,
          digest: str) -> tuple[Runner, int, int]:
    """The runner (X experts stacked), update and env steps a run starts from: each expert RESUMED from its last
    checkpoint (the whole train state) or CONTINUED from its compact record (parameters, normalisers, learning
    rate, counts; Adam anew), all at the same update; else FINE-TUNED from --init-from (parameters and
    normalisers), or fresh. Every check before anything compiles."""
    found = []
    for r in runs:
        ckpt = latest_checkpoint(r.out_dir / "checkpoints")
        # a compact record brought from another machine (save_record) continues the run it belongs to, whatever
        # that run was fine-tuned from
        if ckpt is not None or (r.out_dir / RECORD_FILE).exists():
            check_same_run(r.out_dir / "config.json", r.args)
        if ckpt is not None:
            check_compatible(ckpt[1], r.out_dir / "checkpoints", trainer, r.args)
            check_checkpoint_run(ckpt[1], r.out_dir / "checkpoints", r.args)
        found.append(ckpt)
    like = expert_state_like(trainer.obs_dim, trainer.action_dim, args.hidden_sizes, args.init_std)
    starts, records = [], {}
    for x, (r, ckpt) in enumerate(zip(runs, found, strict=True)):
        if ckpt is not None:
            starts.append(("checkpoint", int(ckpt[1]["update"]), int(ckpt[1]["env_steps"])))
        elif (r.out_dir / RECORD_FILE).exists():
            records[x] = load_record(r.out_dir / RECORD_FILE, like, digest)  # read once, used below
            starts.append(("record", int(records[x][1]["update"]), int(records[x][1]["env_steps"])))
        else:
            starts.append(("new", 0, 0))
    if len({s[1:] for s in starts}) > 1:
        at = ", ".join(f"{r.out_dir.name} at update {s[1]}" for r, s in zip(runs, starts, strict=True))
        raise UsageError(f"the experts of one --cluster each run train in lockstep, but {at}; continue them one "
                         "by one (--cluster ID) to the same update, or delete the odd ones")
    update, env_steps = starts[0][1], starts[0][2]
    finetune = initial_expert(args, trainer, digest) if args.init_from and update == 0 else None

    if args.cluster.startswith("each"):  # each expert's key from its seed, folded with its cluster
        keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(r.args.seed), int(r.args.cluster)) for r in runs])
    else:
        keys = jax.random.PRNGKey(args.seed)[None]
    runner = trainer.init(keys, runs_pool(runs, num_goals), env.settings)
    if finetune is not None:
        runner = runner.replace(train=finetune(runner.train))
    if update == 0:
        return runner, 0, 0
    states = []
    one = jax.tree.map(lambda v: v[0], runner.train)  # one expert's structure, shapes and shardings
    for x, (r, ckpt) in enumerate(zip(runs, found, strict=True)):
        if ckpt is not None:
            state, meta = restore_checkpoint(r.out_dir / "checkpoints", ckpt[0], one, with_meta=True)
            if int(meta["update"]) != update:  # an unreadable newest checkpoint: fell back to an older one
                if len(runs) == 1:
                    update, env_steps = int(meta["update"]), int(meta["env_steps"])
                else:
                    raise UsageError(f"{r.out_dir}'s newest readable checkpoint is at update {meta['update']}, the "
                                     f"other experts' at {update}; continue it alone (--cluster {r.args.cluster}) "
                                     "to that update first")
            states.append(state)
        else:
            states.append(records[x][0])
    kinds = sorted({s[0] for s in starts})
    if len(runs) > 1:
        print(f"resuming {len(runs)} experts from update {update} ({', '.join(kinds)})")
    elif kinds == ["record"]:
        print(f"continuing from the compact record {runs[0].out_dir / RECORD_FILE} (update {update}, {env_steps} env "
              "steps)")
    else:
        print(f"resuming from update {update} ({env_steps} env steps)")
    return runner.replace(train=jax.tree.map(lambda *xs: jnp.stack(xs), *states)), update, env_steps


def open_runs(args: Args, runs: list[ExpertRun], data: dataset.Dataset, digest: str, trainer: Trainer, update: int,
              devices: int, logs: bool) -> None:
    """Each run directory's config.json (with `logs`; a --cluster each expert's names the others) and its
    metrics.jsonl cut back to the `update` the run starts from (start's), and a line saying what trains where."""
    X, each = len(runs), args.cluster.startswith("each")
    for r in runs:
        if logs:
            write_config(r.out_dir, r.args, data, digest, r.goals, trainer,
                         **({"stacked": {"experts": [o.out_dir.name for o in runs], "command_cluster": args.cluster}}
                            if each else {}))
            dataset.trim_jsonl(r.out_dir / "metrics.jsonl", "update", update)
    if each:
        print(f"{X} experts in one program ({', '.join(f'c{r.args.cluster}/s{r.args.seed}' for r in runs)}), "
              f"{args.num_envs} envs each, {X * args.num_envs} in all on {devices} device(s)")
    else:
        print(f"expert on {len(runs[0].goals.train)} training goals ({len(runs[0].goals.objects)} objects), "
              f"{len(runs[0].goals.test)} test goals; {args.num_envs} envs on {devices} device(s); writing "
              f"{runs[0].out_dir}")


def train_runs(args: Args, runs: list[ExpertRun], trainer: Trainer, runner: Runner, key: tuple, update: int,
               env_steps: int, num_updates: int, digest: str, logs: bool) -> tuple[Runner, int, int]:
    """TRAIN the experts to the run's last update or --time-limit: chunks of --updates-per-call updates, each one
    call of the compiled chunk; between calls each expert's metrics (metrics.jsonl, TensorBoard), and when due its
    checkpoint and compact record, in its own run directory, to `num_updates` (ppo_expert.count_updates: the
    shared trainer's num_updates may be another run's). Returns the runner, update and env steps reached."""
    X = len(runs)
    managers = [ocp.CheckpointManager((r.out_dir / "checkpoints").resolve(),  # atomic, asynchronous
                                      options=ocp.CheckpointManagerOptions(max_to_keep=args.max_to_keep))
                for r in runs]
    num_chunks = -(-(num_updates - update) // args.updates_per_call)
    t_start = time.time()
    if num_chunks > 0:
        t0 = time.time()
        print(f"compiling the update chunk{f' of {X} experts' if X > 1 else ''} (about a minute on a CPU; seconds "
              "from the compilation cache)", flush=True)
        chunk, reused = shared(("chunk",) + key, lambda: trainer.update_chunk.lower(runner).compile())
        print("the update chunk is an earlier run's (same program)" if reused
              else f"compiled the update chunk in {time.time() - t0:.0f} s")
        writers = [SummaryWriter(str(r.out_dir)) if logs else None for r in runs]
        total_per_update = X * trainer.steps_per_update
        bar = tqdm(total=num_updates * total_per_update, initial=X * env_steps, unit="step", unit_scale=True,
                   dynamic_ncols=True, disable=not (args.progress and logs))
        for _ in range(num_chunks):
            t0 = time.time()
            runner, metrics = chunk(runner)
            # the metrics are replicated: this process's copy (waits for the chunk); (K, X, ...)
            metrics = jax.tree.map(lambda x: np.asarray(x.addressable_data(0)), metrics)
            check_finite_loss(metrics, update, managers)
            sps = args.updates_per_call * total_per_update / (time.time() - t0)
            rates = []
            for x, r in enumerate(runs):
                mine = jax.tree.map(lambda v, x=x: v[:, x], metrics)
                steps, rate = log_chunk(mine, env_steps, trainer.steps_per_update, sps, r.goals.train,
                                        r.out_dir / "metrics.jsonl" if logs else None, writers[x])
                rates.append(rate)
            env_steps = steps
            previous, update = update, int(metrics["update"][-1, 0])
            seen = [r for r in rates if r is not None]
            success = f"{np.mean(seen):.3f}" if seen else "-"
            bar.update(args.updates_per_call * total_per_update)
            bar.set_postfix(sps=f"{sps:.3g}", success=success,
                            **({"learning": f"{sum(bool(r) for r in rates)}/{X}"} if X > 1 else {}))
            out_of_time = args.time_limit > 0 and time.time() - t_start > args.time_limit
            if checkpoint_due(args, previous, update, num_updates, out_of_time):
                if not args.progress and logs:
                    print(f"update {update}: {X * env_steps} env steps, {sps:.3g}/s, {time.time() - t_start:.0f} s; "
                          f"training success {success}" + (f" (mean over the experts), {sum(bool(r) for r in rates)} "
                                                           f"of {X} experts succeed" if X > 1 else ""), flush=True)
                for x, r in enumerate(runs):
                    one = jax.tree.map(lambda v, x=x: v[x], runner.train)
                    meta = checkpoint_meta(r.args, trainer, update, env_steps)
                    save_checkpoint(managers[x], one, meta)
                    if logs:
                        save_record(r.out_dir, one, meta, digest)
            if out_of_time:
                break
        bar.close()
        for w in writers:
            if w is not None:
                w.close()
    for m in managers:
        m.wait_until_finished()
        m.close()
    return runner, update, env_steps


# ----------------------------------------------------------------------------------------------------------
# SETTING A RUN UP AND REPORTING ITS EVALUATION (ppo_expert.py's main): the env and devices it trains on, the
# programs runs of one process share, the env it is evaluated on and the reports of that evaluation


def check_args(args: Args) -> None:
    """The flags ppo_expert.py's main refuses before anything loads or is written."""
    check_nominal_prob(args.nominal_orientation_prob)
    check_impl(args.impl)
    if not 0.0 <= args.rest_start_prob <= 1.0:
        raise UsageError(f"--rest-start-prob {args.rest_start_prob} is a probability; pass one in [0, 1]")
    if not 0.0 <= args.failure_decay < 1.0:
        raise UsageError(f"--failure-decay {args.failure_decay} must be in [0, 1): the counts of past episodes "
                         "shrink by it every update")
    check_numbers(args, counts=("num_envs", "num_steps", "num_epochs", "num_minibatches", "updates_per_call",
                                "checkpoint_every", "max_to_keep", "episode_length", "total_timesteps",
                                "stack_seeds", "hidden_sizes"),
                  nonnegative=("eval_episodes", "eval_envs", "objects", "rest_start_updates"),
                  positive=("learning_rate", "target_kl", "clip_eps", "max_grad_norm", "init_std"),
                  finite=("vf_coef", "ent_coef", "time_limit", "action_rate_coef"),
                  fractions=("gamma", "gae_lambda", "failure_mix"))
    if not 0 < args.finger_action_scale < math.inf:  # NaN too
        raise UsageError(f"--finger-action-scale {args.finger_action_scale}: pass a speed above 0 in rad/s at full "
                         f"action ({E.EnvConfig.finger_action_scale:g}, the authors', moves a target 0.667 rad a step)")


def training_tasks(args: Args, data: dataset.Dataset, envs: int = 0) -> tuple[TaskSet, E.EnvConfig]:
    """The task set (with the goals' reachable resting poses when the start curriculum is on) and env config
    of a training run; evaluation takes the config with rest_start_prob 0, the paper's resets."""
    tasks = tasks_from_dataset(data, rest_poses=args.rest_start_prob > 0)
    config = E.EnvConfig(reward=args.reward, impl=args.impl, episode_length=args.episode_length,
                         nominal_orientation_prob=args.nominal_orientation_prob,
                         warp_envs=max(envs or args.num_envs, args.eval_envs),
                         rest_start_prob=args.rest_start_prob, action_rate_coef=args.action_rate_coef,
                         finger_action_scale=args.finger_action_scale, robot_table=args.robot_table)
    return tasks, config


def rest_starts(args: Args, env_state: E.State, update) -> tuple[E.State, jax.Array]:
    """Ours, the start curriculum (--rest-start-prob; off: the paper's resets): the share of training resets from a
    reachable resting pose at this update (annealed linearly to 0 over --rest-start-updates, if given), and the
    envs with it in their settings when it is on (an env without env.Settings, the tests' ToyEnv, as it is)."""
    if args.rest_start_updates <= 0:
        p = jnp.asarray(args.rest_start_prob, jnp.float32)
    else:
        p = args.rest_start_prob * jnp.clip(1.0 - update / args.rest_start_updates, 0.0, 1.0)
    info = env_state.info
    s = info["params"].settings
    if not args.rest_start_prob > 0 or not isinstance(s, E.Settings):
        return env_state, p
    return env_state.replace(info={**info, "params": info["params"]._replace(settings=s._replace(
        rest_start_prob=jnp.full_like(s.rest_start_prob, p)))}), p


def goal_outcomes(stats: jax.Array, goal, done, success, decay: float, axis: str) -> jax.Array:
    """Ours, --goal-sampling failure: the decayed counts of episodes and successes per goal id, (2, L), updated
    with one rollout's ended episodes (goal, done, success: (T, X, n), goal ids into the task set's L goals), summed
    over the devices of mesh axis `axis` so that every device draws from the same counts."""
    goal, ended = goal.reshape(-1), done.reshape(-1)
    counts = jnp.stack([jax.ops.segment_sum(ended, goal, stats.shape[-1]),
                        jax.ops.segment_sum(ended * success.reshape(-1), goal, stats.shape[-1])])
    return decay * stats + jax.lax.psum(counts, axis)


def failure_goals(args: Args, env_state: E.State, pool: GoalPool, stats: jax.Array, keys: jax.Array,
                  n: int, axis: str) -> tuple[E.State, jax.Array]:
    """Ours, --goal-sampling failure: the goal each env's next reset takes, drawn for every env slot once per update
    from its expert's pool (count, start: (X,)), a share args.failure_mix of the draws in proportion to the goals'
    failure rates in `stats` (goal_outcomes') and the rest uniformly; it becomes the env's pool (one goal), so the
    env's own reset draws it. `keys` (X,): one per expert, whose n env slots on this device are consecutive
    (make_train's layout). Also returns the mean failure rate of the drawn goals
    over that of the pools' goals (1: no preference; logged), averaged over the devices of mesh axis `axis`."""
    L = pool.ids.shape[0]
    position = jnp.arange(L)
    in_pool = (position >= pool.start[:, None]) & (position < (pool.start + pool.count)[:, None])  # (X, L)
    episodes, successes = stats[0][pool.ids], stats[1][pool.ids]  # (L,) at each pool position
    fail = jnp.where(episodes > 0, 1.0 - successes / jnp.maximum(episodes, 1e-9), 1.0)
    uniform = in_pool / pool.count[:, None]
    weight = in_pool * fail
    total = weight.sum(-1, keepdims=True)
    by_failure = jnp.where(total > 0, weight / jnp.maximum(total, 1e-9), uniform)  # all solved: uniform
    cdf = jnp.cumsum((1 - args.failure_mix) * uniform + args.failure_mix * by_failure, axis=-1)
    X = len(keys)
    u = jax.vmap(lambda k: jax.random.uniform(k, (n,)))(keys) * cdf[:, -1:]
    drawn = jnp.clip(jax.vmap(jnp.searchsorted)(cdf, u), pool.start[:, None],
                     (pool.start + pool.count - 1)[:, None]).reshape(X * n).astype(jnp.int32)
    info = env_state.info
    env_pool = info["params"].pool._replace(start=drawn, count=jnp.ones_like(drawn))
    preference = jax.lax.pmean(jnp.mean(fail[drawn]), axis) / jnp.maximum(jnp.sum(uniform * fail, -1).mean(), 1e-9)
    return env_state.replace(info={**info, "params": info["params"]._replace(pool=env_pool)}), preference


def make_mesh(args: Args) -> tuple[Args, Mesh]:
    """The devices the envs are split over (every host's with --distributed), and args as they run there."""
    if args.cluster.startswith("each") and args.distributed:
        raise UsageError("--cluster each runs in one process: leave out --distributed")
    if args.distributed:
        jax.distributed.initialize()
    mesh = data_mesh()
    if args.updates_per_call > 1 and mesh.devices.flat[0].platform == "cpu":
        # XLA:CPU (jax 0.6.2) miscompiles a scan of several updates: about 40% of the envs launch their object
        # from the first step (results/RESULTS.md); one update per call computes the right physics
        print(f"on the CPU, --updates-per-call {args.updates_per_call} -> 1 (XLA:CPU miscompiles a chunk of several "
              "updates; docs/known_problems.md)")
        args = dataclasses.replace(args, updates_per_call=1)
    if args.num_envs % mesh.size:  # make_train checks it too; here before the data set loads
        raise UsageError(f"--num-envs {args.num_envs} does not split evenly over {mesh.size} devices; "
                         f"use a multiple of {mesh.size}")
    return args, mesh


# Tracing the scene's PPO update and evaluation step takes 10-20 s on a CPU for every run, even when the persistent
# compilation cache then holds the executable. Runs in one process (the tables harness, the tests) share them: a
# run whose program key equals an earlier run's reuses that run's jitted functions, whose env differs from its own
# only in what the programs take as data (the goal pool, env.Settings). HOST_FIELDS: the Args fields that change
# no program main runs (reward, action_rate_coef: env.Settings; total_timesteps only the length of the whole-run
# `train` scan, which main does not use: its runs share a trainer and count their own updates).
HOST_FIELDS = frozenset({"data", "cluster", "goals", "objects", "objects_seed", "reward", "init_from", "seed",
                         "stack_seeds", "out_dir", "checkpoint_every", "max_to_keep", "time_limit", "eval_at_stop",
                         "progress", "distributed", "eval_episodes", "total_timesteps", "action_rate_coef"})


def program_key(args: Args, env: E.PregraspEnv, mesh: Mesh, pool_as_data: bool = True) -> tuple:
    """What a run's programs depend on: its other arguments, the env's (E.PregraspEnv.program_key; the training
    programs take the goal pool as data) and the mesh's devices."""
    fields = tuple((k, v) for k, v in sorted(dataclasses.asdict(args).items()) if k not in HOST_FIELDS)
    return fields, env.program_key(pool_as_data), tuple(d.id for d in mesh.devices.flat)


def evaluates_now(args: Args, update: int, num_updates: int) -> bool:
    """Whether a run that trained to `update` evaluates: finished (or stopped with --eval-at-stop), with
    --eval-episodes; says so when the time limit stopped it."""
    if update < num_updates:
        print(f"stopped at update {update} of {num_updates} (--time-limit); run again to continue"
              + ("; evaluating the experts as they are now" if args.eval_at_stop else ""))
        if not args.eval_at_stop:
            return False
    return args.eval_episodes > 0


def evaluation_env(args: Args, tasks: TaskSet, config: E.EnvConfig, env: E.PregraspEnv,
                   training_envs: int) -> tuple[Args, E.PregraspEnv]:
    """The env evaluation runs on: the training env's, each slot keeping its goal, with the paper's resets; and args
    with its batch (--eval-envs, else the training envs but at most EnvConfig's default warp_envs, 16384), for
    which its Warp buffers are sized. MuJoCo Warp's collision scratch grows with the envs of a call and lives
    outside JAX's memory pool, beside the training program's: an H100 ran out of memory evaluating 40960 envs after
    training 40960 (2026-12-24)."""
    args = dataclasses.replace(args, eval_envs=args.eval_envs or min(training_envs, E.EnvConfig.warp_envs))
    config = dataclasses.replace(config, resample_goal=False, rest_start_prob=0.0, warp_envs=args.eval_envs)
    return args, E.PregraspEnv(tasks, config, mj_model=env.mj_model)


def run_reports(args: Args, data: dataset.Dataset, runs: list[ExpertRun], update: int, env_steps: int,
                success: np.ndarray, dist: np.ndarray, owner: np.ndarray, logs: bool, seconds: float) -> list[dict]:
    """Each expert's evaluation report from evaluate's per-goal `success` and `dist` (goals of expert
    x where owner == x), written to its eval.json (with `logs`) and printed in a line; the mixture's
    goal-weighted success too when there are several."""
    X = len(runs)
    reports = []
    for x, r in enumerate(runs):
        report = expert_report(data, r.goals, update, env_steps, args, success[owner == x], dist[owner == x])
        if logs:
            dataset.write_json(r.out_dir / "eval.json", report)
        reports.append(report)
        final = report["train"]["final_distance_median"]
        print((f"c{r.args.cluster} s{r.args.seed}: " if X > 1 else "")
              + f"success {report['train']['success']:.3f} on {len(r.goals.train)} training goals"
              + (f", {report['test']['success']:.3f} on {len(r.goals.test)} test goals" if report["test"] else "")
              + f"; median distances at the end of the training goals' episodes {100 * final['pos']:.1f} cm, "
              f"{final['ori']:.2f} rad, {final['joint']:.2f} rad")
    train_n = sum(r["train"]["num_goals"] for r in reports)
    mixture = sum(r["train"]["success"] * r["train"]["num_goals"] for r in reports) / train_n
    print(f"evaluated in {seconds:.0f} s"
          + (f"; goal-weighted over the experts: {mixture:.3f} on training goals" if X > 1 else ""))
    return reports
