"""A trained PPO expert as the later stages use it: its networks and observation normaliser, its run directory's
name, its checkpoint and compact record (record.npz), and acting with it. ppo_expert.py trains experts;
demos.py, DAgger, videos.py and the tables harness read them through this module, never through the trainer.

    expert = experts.load_expert("runs/experts/default-c3-mutual-teacher-s0")
    action = experts.expert_action(expert, state.obs)     # the deterministic policy, (..., 26)

An expert run directory (ppo_expert.py's --out-dir) holds config.json (every argument), checkpoints/ (orbax: the
whole TrainState below and a JSON part), record.npz (the compact record a run continues from on another machine)
and eval.json.
"""

from __future__ import annotations

import json
import math
import pathlib
from collections.abc import Sequence
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

import env as E
from assets import dataset
from common import UsageError, latest_checkpoint, restore_checkpoint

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
             rest_start_prob: float = 0.0) -> str:
    """The name of an expert's run directory (ppo_expert.py's default --out-dir under EXPERTS_DIR), by which
    demos.py and the tables find it: {data}-c{cluster}-{reward}-{obs}-s{seed}, e.g. default-c3-mutual-teacher-s0;
    a cluster list is written c1-4-7, --goals 3,5 gives g3-5 in place of the cluster, --objects N appends -o{N},
    --init-from -ft, a --nominal-orientation-prob other than the env's -nom{p}, --rest-start-prob -rest{p}."""
    which = f"g{goals.replace(',', '-')}" if goals else f"c{cluster.replace(',', '-')}"
    name = f"{data_name}-{which}-{reward}-{obs}-s{seed}"
    name += f"-o{objects}" if objects else ""
    name += "-ft" if fine_tuned else ""
    name += f"-nom{nominal_orientation_prob:g}" if nominal_orientation_prob != E.EnvConfig.nominal_orientation_prob \
        else ""
    return name + (f"-rest{rest_start_prob:g}" if rest_start_prob else "")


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
