"""PPO experts: one teacher policy per cluster of grasp goals (Wu et al., RA-L 2024, Sec. III-C, IV-B).

    python ppo_expert.py --cluster 3                  # the expert of cluster 3 of the default data set
    python ppo_expert.py --cluster 1,4,7              # one expert on the union of clusters 1, 4 and 7
    python ppo_expert.py --cluster all                # the single expert (SE) over every training goal
    python ppo_expert.py --cluster all --obs student --objects 9   # PPO-OS (Table II) on 9 objects
    python ppo_expert.py --cluster 3 --init-from runs/experts/default-call-mutual-teacher-s0  # MoEF
    python ppo_expert.py --cluster 3 --reward sum     # PPO-Sum (Table I)
    python ppo_expert.py --cluster each --num-envs 2048   # every cluster's expert at once, in one program

Hyperparameters are the Args defaults below, each with its source (the authors'
cfg/train/ShadowHandFunctionalManipulationUnderarmPPO.yaml and src/algorithms/ppo/, the paper's Sec. IV-C).
Clusters come from `python cluster_ae.py` (clusters.npz in the data set directory: one cluster id per goal, train
and test); `--cluster all` needs none.

Output, in `--out-dir` (default `runs/experts/{dataset}-c{cluster}-{reward}-{obs}-s{seed}`, experts.run_name: the
name by which the later stages find an expert, which they read through experts.py): config.json (every argument,
the goals and objects, the devices), checkpoints/ (orbax, every --checkpoint-every updates and at the end),
record.npz (the compact record a run continues from elsewhere), metrics.jsonl (one line per update, per training
goal too for at most GOAL_SLOTS goals; TensorBoard events beside it) and eval.json (the deterministic policy's
success per goal and per category, training and test goals). Running again with the same --out-dir resumes from
its last checkpoint (envs are reset afresh).

Structure. `make_train(args, env)` builds the pure functions; the jitted unit is `update_chunk`, a `lax.scan`
over K = --updates-per-call PPO updates (rollout scan, GAE, epochs x minibatches scans), so MJX runs for K
updates without a host round trip; `main` loops over chunks for logging and checkpoints. `train(key)` is the
same update scanned over the whole run, one program (PureJaxRL's form; the tests use it). Runs in one process
(the tables harness, the tests) trace these programs once: `shared` keeps them by `program_key`. The run's
bookkeeping around them is experts.py's (its directories, resuming, the loop of chunks with its logs and
checkpoints, what the metrics count, the evaluation's episodes and reports): this file is the algorithm.

Stacked experts (`--cluster each`). make_train(num_experts=X) stacks X experts' train states (vmap over the
update); each owns --num-envs env slots drawing goals from its own pool, and all slots step as one batch, so the
experts of a data set share one compiled program and the batch the simulator is fastest at. `main` trains every
run this way, one expert being X = 1 (expert_runs, start, train_runs, evaluate_runs), and writes each expert's run
directory as a single-expert run writes it; the experts move in lockstep (the same update count).

Data parallel. Envs are split across all devices with `shard_map` over a 1-D mesh axis "data": each device
steps its own envs and draws its own minibatches; gradients, the KL that drives the learning rate, the
advantage and observation statistics are averaged with `lax.pmean`, so the parameters stay identical on
every device. Several hosts (untested here): the same command on every host with `--distributed`, whose
`jax.distributed.initialize()` reads the coordinator from the cluster environment (SLURM, or JAX_COORDINATOR_ADDRESS,
JAX_NUM_PROCESSES, JAX_PROCESS_ID); the mesh spans every host's devices, --num-envs is the total, and only process
0 writes logs (checkpoints are written collectively).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import tyro
from flax import struct
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

import common
import env as E
from assets import dataset
from assets.tasks import GoalPool, TaskSet
from common import (
    AXIS,
    UsageError,
    data_mesh,
    load_data,
    shard_map,
    shared,
)
from experts import (
    Actor,
    Critic,
    ExpertRun,
    RunningMeanStd,
    TrainState,
    check_args,
    destandardize,
    episode_metrics,
    evaluate,
    evaluates_now,
    evaluation_env,
    expert_runs,
    failure_goals,
    goal_outcomes,
    goal_slots,
    make_mesh,
    normalize,
    open_runs,
    program_key,
    rest_starts,
    run_reports,
    standardize,
    start,
    step_log,
    train_runs,
    training_tasks,
    update_normalizer,
)


@dataclasses.dataclass
class Args:
    # WHAT TO TRAIN
    data: str = "default"
    """Data set: a preset name (tiny, default, paper; built if missing) or a data-set directory."""
    cluster: str = "all"
    """Goal cluster(s) to train on: an id (3), a comma-separated list (1,4,7: one expert on their union),
    'all' (the single expert, SE), or 'each' (one expert per cluster, all in one compiled program, each in its
    own run directory; 'each:1,4,7' for those clusters). Ids refer to clusters.npz in the data set (python
    cluster_ae.py). --num-envs is then each expert's."""
    goals: str = ""
    """Train on these goal ids only (comma-separated, e.g. 12 or 12,13), instead of --cluster: single-goal and
    single-object runs (results/RESULTS.md, finding 1). Their own test goals are none."""
    objects: int = 0
    """Train on a random subset of this many training objects, each with all its training goals in the
    cluster(s) (PPO-OS, Table II: 1, 9, 100 objects); 0: every object."""
    objects_seed: int = 0
    """Seed of the --objects subset (separate from --seed, so that seeds share one subset)."""
    reward: Literal["mutual", "sum", "authors"] = "mutual"
    """Reward: mutual (ours, Sec. III-B), sum (PPO-Sum) or authors (the early code's variant)."""
    obs: Literal["teacher", "student"] = "teacher"
    """What policy and critic see: the 228-D privileged teacher vector (the paper's 208 and the hand targets), or
    the 89-D student vector (the paper's 69 and the hand targets: PPO-OS)."""
    stack_seeds: int = 1
    """With --cluster each: train this many seeds of every cluster's expert (--seed, --seed + 1, ...) in the
    same program."""
    init_from: str | None = None
    """Fine-tune from another expert: its run directory or checkpoints directory (params and observation
    normaliser are taken, optimizer and step count start afresh; MoEF fine-tunes from the single expert)."""

    # RUN
    seed: int = 0
    """Seed of parameters, envs and minibatches."""
    out_dir: str | None = None
    """Output directory (default: runs/experts/{dataset}-c{cluster}-{reward}-{obs}-s{seed}); rerunning with
    the same directory resumes from its last checkpoint."""
    total_timesteps: int = 5_760_000_000
    """Env steps to train for (the paper trains until convergence and caps PPO-OS at 5.76e9 steps, Table II).
    Whole chunks of --updates-per-call updates are run, so a run may overshoot by less than one chunk."""
    num_envs: int = 12000
    """Parallel envs in total, split evenly over the devices (paper: 12000 per expert)."""
    updates_per_call: int = 10
    """PPO updates per jitted call (one lax.scan); logging and checkpoints happen between calls. On a CPU each
    call runs one update (XLA:CPU miscompiles longer chunks: docs/known_problems.md)."""
    checkpoint_every: int = 100
    """Save a checkpoint every this many updates (checked after each call) and at the end."""
    max_to_keep: int = 3
    """Checkpoints kept on disk."""
    impl: Literal["jax", "warp"] = "jax"
    """MJX backend: jax (everywhere) or warp (MuJoCo Warp, NVIDIA GPUs)."""
    episode_length: int = 300
    """Maximum control steps per episode (Sec. V-A: 300)."""
    nominal_orientation_prob: float = E.EnvConfig.nominal_orientation_prob
    """Share of resets with the object upright, in training and evaluation (the authors' code: 0.2; 1 trains on
    upright starts only, where benchmarks/scripted_pregrasp.py shows which goals a policy can reach without
    reorienting the object)."""
    rest_start_prob: float = 0.0
    """Ours, a start curriculum (0: the paper's resets): this share of training resets drops the object in a
    resting pose from which the goal is reachable on the table (assets/reachability.py), at a random yaw;
    evaluation always uses the paper's resets."""
    rest_start_updates: int = 0
    """Anneal --rest-start-prob linearly to 0 over this many updates (0: keep it)."""
    goal_sampling: Literal["uniform", "failure"] = "uniform"
    """Which goal a training reset draws from the expert's pool: uniform (the paper's), or, ours, failure: a share
    --failure-mix of the draws weighted by each goal's recent failure rate (1 - its success over the episodes
    of about the last 1 / (1 - --failure-decay) updates; a goal without episodes yet counts as failing), the rest
    uniform. Evaluation always takes the paper's uniform goals. The counts are kept per goal, so experts stacked in
    one program (--cluster each) that share goals (--stack-seeds) draw by their pooled counts."""
    failure_mix: float = 0.5
    """With --goal-sampling failure: the share of resets drawn by failure rate (1: all of them)."""
    failure_decay: float = 0.98
    """With --goal-sampling failure: each update multiplies the goals' episode and success counts by this."""
    stagger_starts: bool = True
    """Start each env's first episode at a random step of the time limit, so that the envs do not all time out
    together every episode_length steps (as Isaac Gym's legged_gym does; the paper does not say)."""
    time_limit: float = 0.0
    """Stop after this many seconds of training, with a checkpoint, and skip evaluation; run the same command
    again to continue (for time-limited jobs). 0: no limit."""
    eval_at_stop: bool = False
    """With --time-limit: evaluate when the limit stops the run too (eval.json records the update reached), so
    that a run continued over several GPU slots is measured at the end of each."""
    progress: bool = True
    """Show a tqdm progress bar."""
    distributed: bool = False
    """Call jax.distributed.initialize() first: one process per host, all hosts' devices in one mesh."""

    # PPO (the authors' code: cfg/train/ShadowHandFunctionalManipulationUnderarmPPO.yaml, src/algorithms/ppo/)
    num_steps: int = 12
    """Env steps per env per update (the authors' `nsteps: 12`; this project used 8 until 2026-12-24, and the
    runs kept under results/ before then name theirs in their config.json)."""
    num_epochs: int = 2
    """Passes over each rollout (the authors' `noptepochs: 2`; their comment names 5 as the alternative, which
    this project used until 2026-12-24)."""
    num_minibatches: int = 4
    """Minibatches per epoch."""
    learning_rate: float = 3e-4
    """Initial Adam learning rate; the adaptive-KL schedule moves it."""
    target_kl: float = 0.016
    """Target KL of the adaptive schedule (lr / 1.5 above twice this, x 1.5 below half of it)."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_eps: float = 0.2
    """PPO ratio clip (and value clip, with --clip-value-loss)."""
    vf_coef: float = 2.0
    """Value-loss coefficient."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient (the notes name none; the state-independent std is learnt freely)."""
    max_grad_norm: float = 1.0
    """Gradients are clipped to this global norm (of actor and critic together, as the authors' PPO)."""
    clip_separately: bool = False
    """Ours: clip the actor's and the critic's gradients to --max-grad-norm each, so that a large value error
    does not shrink the actor's step (off: the authors' one joint norm; both scales are logged)."""
    normalize_value: bool = True
    """Ours, on by default (rl_games' `normalize_value`, which the authors' config leaves off): the critic
    regresses the value targets standardised by their running mean and std (per expert, updated from each
    rollout's targets before its epochs), and its output is de-standardised where GAE reads it. The returns
    here are O(100-1000) with the +800 success bonus; on four clusters it beat the raw targets on two seeds
    each (results/RESULTS.md 7e). --no-normalize-value: the critic regresses them as they are (the paper's)."""
    clip_value_loss: bool = False
    """Clip the value update to +-clip_eps around the rollout's value. Off as in the authors' PPO
    (use_clipped_value_loss defaults to False there): returns here are unnormalised, O(100-1000), and a
    clip of 0.2 reward units lets the critic move only 0.2 per update."""
    hidden_sizes: tuple[int, ...] = (512, 256, 256)
    """Hidden layers of the actor and of the critic (separate networks, ELU)."""
    init_std: float = 0.8
    """Initial std of the state-independent Gaussian policy."""

    # SMOOTHER TEACHERS (ours, each off by default: the paper's teacher), for students that imitate it
    action_rate_coef: float = 0.0
    """Ours: the reward adds -C ||a_t - a_{t-1}||^2 over all 26 executed action dimensions (env.EnvConfig;
    logged as env/reward/action_rate, the unweighted change as env/action/change). 0: the paper's reward."""
    bounded_mean: bool = False
    """Ours: the policy's mean is tanh of the network's output, inside the action box [-1, 1], so that the
    deterministic policy (evaluation, demonstrations) cannot sit beyond the clip. Off: the paper's linear mean."""
    finger_action_scale: float = E.EnvConfig.finger_action_scale
    """rad/s at full hand action (env.EnvConfig): the authors' 20 moves a hand target by 0.667 rad per step;
    lower (ours) moves the 20 hand targets less per step. Demonstrations and students run the expert's."""
    robot_table: Literal["plane", "box"] = "plane"
    """What the arm and hand collide with (env.EnvConfig): the table-top plane (ours, cheaper contacts; the hand
    cannot reach below the top beyond the table's edge) or the table's box (the authors' scene: 78% instead of 57%
    of the default training goals reachable without a lift, results/RESULTS.md 7f). Demonstrations and students
    run the expert's."""

    # EVALUATION
    eval_episodes: int = 10
    """Episodes of the deterministic policy per goal after training (0: no evaluation)."""
    eval_envs: int = 0
    """Parallel envs for evaluation (0: --num-envs); fewer slots than this are padded, so that every expert's
    evaluation runs the same compiled program."""


# The adaptive-KL learning-rate schedule of rl_games and legged_gym (rsl_rl), as the authors' code uses it.
LR_FACTOR = 1.5
LR_MIN, LR_MAX = 1e-5, 1e-2
GOAL_DRAW = 0x60A1  # folded into an expert's key for --goal-sampling failure's draws (ours)


# ----------------------------------------------------------------------------------------------------------
# STATE CONTAINERS (the networks, the observation normaliser and its update, and TrainState, what a checkpoint
# holds, are experts.py's: MLP, Actor, Critic, RunningMeanStd, update_normalizer, TrainState)


@struct.dataclass
class EpisodeStats:
    """Return and length of each env's running episode, for logging."""

    ret: jax.Array  # (N,)
    length: jax.Array  # (N,)


@struct.dataclass
class Runner:
    """The state a chunk of updates carries: the train state and the goal pool (replicated), and the envs
    (split over devices). The pool is data, not a constant of the compiled chunk, so every cluster's expert
    of one data set runs the same compiled program (and the persistent compilation cache serves it)."""

    train: TrainState
    env_state: E.State
    episode: EpisodeStats
    pool: GoalPool
    goal_stats: jax.Array  # (2, L) decayed episodes and successes per goal id (--goal-sampling failure), replicated


class Transition(NamedTuple):
    """One env step of a rollout; (T, N, ...) once scanned."""

    obs: jax.Array  # (N, D) raw: normalised with the rollout's statistics when the update reads it
    action: jax.Array  # (N, A) the unclipped Gaussian sample (the env clips)
    log_prob: jax.Array  # (N,)
    value: jax.Array  # (N,)
    reward: jax.Array  # (N,)
    done: jax.Array  # (N,) 1 where the episode ended (success, fall, time-out); the env has reset
    truncation: jax.Array  # (N,) 1 where it ended by time-out only (implies done)
    bootstrap_value: jax.Array  # (N,) V(final_obs): what a time-out bootstraps from
    mean: jax.Array  # (N, A) the policy's mean, for the KL of the learning-rate schedule


class Minibatch(NamedTuple):
    obs: jax.Array  # (B, D) normalised
    action: jax.Array  # (B, A)
    log_prob: jax.Array  # (B,)
    value: jax.Array  # (B,)
    mean: jax.Array  # (B, A)
    advantage: jax.Array  # (B,) normalised over the whole rollout
    target: jax.Array  # (B,) the critic's regression target (advantage + value; standardised with
    # --normalize-value, as the critic's output and `value` then are)


class LossTerms(NamedTuple):
    policy: jax.Array
    value: jax.Array
    clip_frac: jax.Array


class LossInfo(NamedTuple):
    total: jax.Array
    policy: jax.Array
    value: jax.Array
    entropy: jax.Array
    clip_frac: jax.Array
    kl: jax.Array


class Trainer(NamedTuple):
    """What make_train returns."""

    init: Callable[..., Runner]  # (key, pool=env.goal_pool, settings=env.settings) -> Runner; jitted
    update_chunk: Callable[[Runner], tuple[Runner, dict]]  # K updates; metrics stacked (K,); jitted
    train: Callable[..., tuple[Runner, dict]]  # (key, pool, settings as init's): init and every update; jitted
    num_updates: int  # updates the whole run takes (count_updates)
    steps_per_update: int  # env steps per update, all devices (num_envs * num_steps)
    obs_dim: int
    action_dim: int


# ----------------------------------------------------------------------------------------------------------
# PURE FUNCTIONS


def gaussian_log_prob(x, mean, log_std):
    """log N(x; mean, diag(exp(log_std)^2)), summed over the last axis."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), axis=-1)


def gaussian_entropy(log_std):
    return jnp.sum(log_std + 0.5 * math.log(2 * math.pi * math.e), axis=-1)


def gaussian_kl(mean_p, log_std_p, mean_q, log_std_q):
    """KL(p || q) of diagonal Gaussians, summed over the last axis (p: the rollout policy, q: the current)."""
    var_p, var_q = jnp.exp(2 * log_std_p), jnp.exp(2 * log_std_q)
    return jnp.sum(log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2 * var_q) - 0.5, axis=-1)


def compute_gae(reward, value, done, truncation, bootstrap_value, last_value, gamma: float, gae_lambda: float):
    """Generalised advantage estimation with time-out bootstrapping.

    After a done step the next observation belongs to a new episode, so nothing is bootstrapped from it.
    An episode cut by the time limit still had a future, worth V(final_obs) (`bootstrap_value`); one that
    ended by success or a fall had none.

    Args:
      reward, value, done, truncation, bootstrap_value: (T, N); done and truncation 0/1, truncation implies
        done.
      last_value: (N,) the value of the observation after the last step.
    Returns:
      advantage (T, N) and the critic's target advantage + value (T, N).
    """
    next_value = jnp.concatenate([value[1:], last_value[None]], axis=0)
    delta = reward + gamma * ((1.0 - done) * next_value + truncation * bootstrap_value) - value

    def backward(adv_next, step):
        delta_t, done_t = step
        adv = delta_t + gamma * gae_lambda * (1.0 - done_t) * adv_next
        return adv, adv

    _, advantage = jax.lax.scan(backward, jnp.zeros_like(last_value), (delta, done), reverse=True)
    return advantage, advantage + value


def ppo_loss_terms(log_prob, old_log_prob, advantage, value, old_value, target, clip_eps: float,
                   clip_value: bool = True) -> LossTerms:
    """The clipped surrogate and the (clipped) squared value error, as in rsl_rl.

    policy = -mean(min(r A, clip(r, 1 - eps, 1 + eps) A)), r = exp(log_prob - old_log_prob);
    value = mean(max((v - R)^2, (v_clip - R)^2)), v_clip = old_v + clip(v - old_v, -eps, eps).
    """
    ratio = jnp.exp(log_prob - old_log_prob)
    surrogate = jnp.minimum(ratio * advantage, jnp.clip(ratio, 1 - clip_eps, 1 + clip_eps) * advantage)
    value_err = (value - target) ** 2
    if clip_value:
        clipped = old_value + jnp.clip(value - old_value, -clip_eps, clip_eps)
        value_err = jnp.maximum(value_err, (clipped - target) ** 2)
    clip_frac = jnp.mean((jnp.abs(ratio - 1) > clip_eps).astype(jnp.float32))
    return LossTerms(policy=-jnp.mean(surrogate), value=jnp.mean(value_err), clip_frac=clip_frac)


def adapt_learning_rate(lr, kl, target_kl: float):
    """rl_games / legged_gym's adaptive schedule: lr / 1.5 if kl > 2 target, lr * 1.5 if 0 < kl < target / 2,
    kept within [1e-5, 1e-2]. A KL of exactly 0 (the first minibatch of an update, taken before any step) leaves
    the rate alone, as in the authors' PPO."""
    lr = jnp.where(kl > 2 * target_kl, lr / LR_FACTOR,
                   jnp.where((kl < target_kl / 2) & (kl > 0), lr * LR_FACTOR, lr))
    return jnp.clip(lr, LR_MIN, LR_MAX)


# ----------------------------------------------------------------------------------------------------------
# TRAINING


def count_updates(args: Args) -> int:
    """PPO updates a run of args.total_timesteps takes: ceil(total_timesteps / (num_envs * num_steps)), at least 1."""
    return max(1, -(-args.total_timesteps // (args.num_envs * args.num_steps)))


def make_train(args: Args, env, mesh: Mesh | None = None, num_experts: int | None = None) -> Trainer:
    """The PPO training functions for `env`, data parallel over `mesh` (default: every device).

    Args:
      args: the run's settings (Args).
      env: an env with `reset(key, params=None, goal=None) -> State` and `step(state, action) -> State` for one
        env and its `params` (env.EnvParams: goal pool and settings, carried by the state), auto-resetting, with
        `metrics["success"]`, `info["truncation"]` and `info["final_obs"]` (env.PregraspEnv, or the tests'
        ToyEnv); `env.action_dim` if it has one, else env.ACTION_DIM.
      mesh: a 1-D mesh with axis "data".
      num_experts: None: one expert, its train state and goal pool as they are. X: X experts trained side by
        side in one program (`--cluster each`): every leaf of the train state gets a leading (X,) axis, `init`
        takes (X,) keys and a pool whose count and start are (X,) over one shared ids array, args.num_envs is
        each expert's, and env slot i of a device belongs to expert i // (args.num_envs / devices). Metrics
        get an (X,) axis after the updates' one. One expert is the case X = 1 of the same code.
    """
    mesh = data_mesh() if mesh is None else mesh
    num_devices = mesh.size
    if args.num_envs % num_devices:
        lower = max(num_devices, args.num_envs // num_devices * num_devices)
        raise UsageError(f"--num-envs {args.num_envs} does not split evenly over {num_devices} devices; "
                         f"use a multiple of {num_devices} (e.g. {lower})")
    X = 1 if num_experts is None else num_experts
    n = args.num_envs // num_devices  # one expert's envs on one device
    N = X * n  # all the envs of one device
    batch_per_device = n * args.num_steps  # one expert's rollout on one device
    if batch_per_device % args.num_minibatches:
        raise UsageError(f"each device's rollout of {batch_per_device} steps ({n} envs x "
                         f"{args.num_steps} steps) does not split into {args.num_minibatches} minibatches")
    steps_per_update = args.num_envs * args.num_steps  # one expert's, all devices
    num_updates = count_updates(args)
    action_dim = getattr(env, "action_dim", E.ACTION_DIM)
    obs_dim = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs[args.obs].shape[-1]
    actor = Actor(action_dim, tuple(args.hidden_sizes), args.init_std, args.bounded_mean)
    critic = Critic(tuple(args.hidden_sizes))
    # Adam's step direction; the adaptive learning rate, kept in the train state, scales it. Gradients are
    # clipped in minibatch_step (one global norm, or each network's with --clip-separately); the chain keeps
    # a clip stage so that the optimizer state has the same structure either way
    tx = optax.chain(optax.identity(), optax.scale_by_adam())
    settings = env.params.settings  # env.Settings (None for the ToyEnv): data, not baked into the programs
    expert_of_env = np.arange(N) // n  # (N,) which expert each env slot of a device belongs to
    pool_axes = GoalPool(ids=None, count=0, start=0)  # the per-env pools env_pools makes share the ids

    def env_pools(pool: GoalPool) -> GoalPool:
        """The stacked pool (count, start: (X,)) as one pool per env slot (count, start: (N,))."""
        return GoalPool(ids=pool.ids, count=pool.count[expert_of_env], start=pool.start[expert_of_env])

    def by_expert(x):  # (N, ...) -> (X, n, ...)
        return x.reshape(X, n, *x.shape[1:])

    def init_local(keys, pool: GoalPool, settings) -> Runner:
        """X experts' train states and their envs on this device; keys (X,)."""
        device = jax.lax.axis_index(AXIS)

        def init_expert(key):
            k_actor, k_critic, k_env, k_train = jax.random.split(key, 4)
            dummy = jnp.zeros(obs_dim)
            params = {"actor": actor.init(k_actor, dummy), "critic": critic.init(k_critic, dummy)}
            train = TrainState(params=params, opt_state=tx.init(params), obs_norm=RunningMeanStd.create(obs_dim),
                               value_norm=RunningMeanStd.create(()), lr=jnp.asarray(args.learning_rate, jnp.float32),
                               update=jnp.zeros((), jnp.int32), key=k_train)
            env_keys = jax.random.split(jax.random.fold_in(k_env, device), n)
            start = jax.random.randint(jax.random.fold_in(k_env, num_devices + device), (n,), 0,
                                       env.config.episode_length)
            return train, env_keys, start

        train, env_keys, start = jax.vmap(init_expert)(keys)
        env_state = jax.vmap(lambda k, p: env.reset(k, E.EnvParams(p, settings)), in_axes=(0, pool_axes))(
            env_keys.reshape(N, *env_keys.shape[2:]), env_pools(pool))
        if args.stagger_starts:  # first episodes of random lengths: the envs' time-outs spread over the limit
            env_state = env_state.replace(info={**env_state.info, "step": start.reshape(N).astype(jnp.int32)})
        zeros = jnp.zeros(N)
        return Runner(train=train, env_state=env_state, episode=EpisodeStats(ret=zeros, length=zeros), pool=pool,
                      goal_stats=jnp.zeros((2, pool.ids.shape[0])))

    def clip_grads(grads):
        """Gradients clipped to args.max_grad_norm: jointly (the authors' PPO) or each network alone."""
        norms = {k: optax.global_norm(g) for k, g in grads.items()}
        joint = jnp.sqrt(sum(v**2 for v in norms.values()))
        scale = {k: jnp.minimum(1.0, args.max_grad_norm / jnp.maximum(v if args.clip_separately else joint, 1e-12))
                 for k, v in norms.items()}
        return {k: jax.tree.map(lambda g, s=scale[k]: g * s, grads[k]) for k in grads}, norms, scale

    def loss_fn(params, mb: Minibatch, old_log_std):
        mean, log_std = actor.apply(params["actor"], mb.obs)
        value = critic.apply(params["critic"], mb.obs)
        terms = ppo_loss_terms(gaussian_log_prob(mb.action, mean, log_std), mb.log_prob, mb.advantage, value,
                               mb.value, mb.target, args.clip_eps, args.clip_value_loss)
        entropy = gaussian_entropy(log_std)
        total = terms.policy + args.vf_coef * terms.value - args.ent_coef * entropy
        kl = jnp.mean(gaussian_kl(mb.mean, old_log_std, mean, log_std))
        return total, LossInfo(total, terms.policy, terms.value, entropy, terms.clip_frac, kl)

    def learn(train: TrainState, traj: Transition, advantage, target, log: dict, k_epochs, key):
        """One expert's PPO update from its rollout (T, n, ...) on this device; collectives over AXIS keep its
        train state replicated."""
        adv_mean = jax.lax.pmean(jnp.mean(advantage), AXIS)
        adv_std = jnp.sqrt(jax.lax.pmean(jnp.mean((advantage - adv_mean) ** 2), AXIS))
        advantage = (advantage - adv_mean) / (adv_std + 1e-8)
        value = traj.value
        if args.normalize_value:  # the targets' statistics move first; the critic then regresses in their units
            train = train.replace(value_norm=update_normalizer(train.value_norm, target.reshape(-1), AXIS))
            value, target = standardize(train.value_norm, value), standardize(train.value_norm, target)
        # the update sees the observations as the rollout's policy did (same statistics), so the ratios
        # start at exactly 1 and the first minibatch's KL measures the policy change alone
        batch = Minibatch(obs=normalize(train.obs_norm, traj.obs), action=traj.action, log_prob=traj.log_prob,
                          value=value, mean=traj.mean, advantage=advantage, target=target)
        batch = jax.tree.map(lambda x: x.reshape(batch_per_device, *x.shape[2:]), batch)  # (T, n, ..) -> (T n, ..)

        # UPDATE NETWORK
        old_log_std = train.params["actor"]["params"]["log_std"]

        def minibatch_step(train: TrainState, mb: Minibatch):
            grads, info = jax.grad(loss_fn, has_aux=True)(train.params, mb, old_log_std)
            grads, info = jax.lax.pmean((grads, info), AXIS)
            lr = adapt_learning_rate(train.lr, info.kl, args.target_kl)
            # one global norm clips actor and critic together (as the authors' PPO): a large value error
            # shrinks the actor's step too, so both norms and both scales are logged
            grads, norms, scale = clip_grads(grads)
            updates, opt_state = tx.update(grads, train.opt_state)
            params = optax.apply_updates(train.params, jax.tree.map(lambda u: -lr * u, updates))
            return train.replace(params=params, opt_state=opt_state, lr=lr), (info, norms, scale)

        def epoch(train: TrainState, k):
            perm = jax.random.permutation(k, batch_per_device)
            minibatches = jax.tree.map(lambda x: x[perm].reshape(args.num_minibatches, -1, *x.shape[1:]), batch)
            return jax.lax.scan(minibatch_step, train, minibatches)

        train, (info, norms, scale) = jax.lax.scan(  # each (E, M)
            epoch, train, jax.random.split(k_epochs, args.num_epochs))

        # UPDATE OBSERVATION NORMALISER (for the next rollout)
        obs_norm = update_normalizer(train.obs_norm, traj.obs.reshape(batch_per_device, -1), AXIS)
        train = train.replace(obs_norm=obs_norm, update=train.update + 1, key=key)

        # METRICS (replicated): the rollout's episodes (experts.episode_metrics), then the update's
        metrics = {"update": train.update, **episode_metrics(log, AXIS),
                   "lr": train.lr, "kl": jnp.mean(info.kl), "loss/total": jnp.mean(info.total),
                   "loss/policy": jnp.mean(info.policy), "loss/value": jnp.mean(info.value),
                   "entropy": jnp.mean(info.entropy), "clip_frac": jnp.mean(info.clip_frac),
                   "grad_norm/actor": jnp.mean(norms["actor"]), "grad_norm/critic": jnp.mean(norms["critic"]),
                   "grad_clip_scale": jnp.mean(scale["actor"]), "grad_clip_scale/critic": jnp.mean(scale["critic"]),
                   "policy_std": jnp.mean(jnp.exp(train.params["actor"]["params"]["log_std"])),
                   "value_norm/mean": train.value_norm.mean, "value_norm/std": jnp.sqrt(train.value_norm.var)}
        return train, metrics

    def update_local(runner: Runner, _) -> tuple[Runner, dict]:
        """One PPO update of every expert on this device's envs."""
        train = runner.train
        device = jax.lax.axis_index(AXIS)

        def expert_keys(k):  # each device draws its own action noise and minibatches; the carried key stays
            key, k_rollout, k_epochs = jax.random.split(k, 3)  # the same everywhere
            k_rollout, k_epochs = jax.random.fold_in(k_rollout, device), jax.random.fold_in(k_epochs, device)
            return key, jax.random.split(k_rollout, args.num_steps), k_epochs

        key, step_keys, k_epochs = jax.vmap(expert_keys)(train.key)  # step_keys (X, T, 2)
        slots = goal_slots(runner.pool)  # the goals each expert's per-goal metrics count: its pool's first ones
        normalize_x, actor_x = jax.vmap(normalize), jax.vmap(actor.apply)

        def critic_x(params, obs):  # (X, n) values in return units
            v = jax.vmap(critic.apply)(params, obs)
            if args.normalize_value:
                v = jax.vmap(destandardize)(train.value_norm, v)
            return v

        env_state, p_rest = rest_starts(args, runner.env_state, train.update[0])  # the experts update in lockstep
        if args.goal_sampling == "failure":  # the keys of the draws fold in a constant: the others' are unchanged
            goal_keys = jax.vmap(lambda k: jax.random.fold_in(jax.random.fold_in(k, GOAL_DRAW), device))(train.key)
            env_state, preference = failure_goals(args, env_state, runner.pool, runner.goal_stats, goal_keys, n,
                                                  AXIS)

        # COLLECT TRAJECTORIES
        def env_step(carry, k):  # k: (X, 2)
            env_state, episode = carry
            goal = by_expert(env_state.info["goal"])  # the goal of the episode this step acts in
            obs_raw = by_expert(env_state.obs[args.obs])  # (X, n, D)
            obs = normalize_x(train.obs_norm, obs_raw)
            mean, log_std = actor_x(train.params["actor"], obs)  # (X, n, A), (X, A)
            noise = jax.vmap(lambda kk: jax.random.normal(kk, (n, action_dim)))(k)
            action = mean + jnp.exp(log_std)[:, None] * noise
            value = critic_x(train.params["critic"], obs)
            env_state = jax.vmap(env.step)(env_state, action.reshape(N, -1))
            final_obs = normalize_x(train.obs_norm, by_expert(env_state.info["final_obs"][args.obs]))
            bootstrap_value = critic_x(train.params["critic"], final_obs)
            done, reward = by_expert(env_state.done), by_expert(env_state.reward)
            env_metrics = {name: by_expert(x) for name, x in env_state.metrics.items()}
            ret, length = by_expert(episode.ret) + reward, by_expert(episode.length) + 1
            log = step_log(goal, done, ret, length, env_metrics, slots)  # the episodes that ended, per goal too
            transition = Transition(obs=obs_raw, action=action,
                                    log_prob=gaussian_log_prob(action, mean, log_std[:, None]), value=value,
                                    reward=reward, done=done, truncation=by_expert(env_state.info["truncation"]),
                                    bootstrap_value=bootstrap_value, mean=mean)
            episode = EpisodeStats(ret=(ret * (1 - done)).reshape(N), length=(length * (1 - done)).reshape(N))
            outcome = (goal, done, env_metrics["success"])  # for --goal-sampling failure's counts
            return (env_state, episode), (transition, log, outcome)

        (env_state, episode), (traj, log, outcome) = jax.lax.scan(
            env_step, (env_state, runner.episode), jnp.swapaxes(step_keys, 0, 1))  # traj: (T, X, n, ...)

        # CALCULATE ADVANTAGE
        last_value = critic_x(train.params["critic"], normalize_x(train.obs_norm, by_expert(env_state.obs[args.obs])))
        advantage, target = compute_gae(traj.reward, traj.value, traj.done, traj.truncation, traj.bootstrap_value,
                                        last_value, args.gamma, args.gae_lambda)

        # UPDATE each expert on its own envs' rollout
        experts_first = lambda x: jnp.moveaxis(x, 1, 0)  # noqa: E731  (T, X, ...) -> (X, T, ...)
        train, metrics = jax.vmap(learn)(train, jax.tree.map(experts_first, traj), experts_first(advantage),
                                         experts_first(target), jax.tree.map(experts_first, log), k_epochs, key)
        metrics["rest_start_prob"] = jnp.broadcast_to(p_rest if args.rest_start_prob > 0 else 0.0, (X,))
        goal_stats = runner.goal_stats
        if args.goal_sampling == "failure":
            goal_stats = goal_outcomes(goal_stats, *outcome, args.failure_decay, AXIS)
            metrics["goal_draw/failure_preference"] = jnp.broadcast_to(preference, (X,))
        return runner.replace(train=train, env_state=env_state, episode=episode, goal_stats=goal_stats), metrics

    # the train state is replicated; envs and episode statistics are split along their leading axis
    spec = Runner(train=P(), env_state=P(AXIS), episode=P(AXIS), pool=P(), goal_stats=P())

    def chunk_local(runner):
        return jax.lax.scan(update_local, runner, None, length=args.updates_per_call)

    def train_local(keys, pool, settings):
        return jax.lax.scan(update_local, init_local(keys, pool, settings), None, length=num_updates)

    if num_experts is not None:  # the stacked form as it is
        init_s, chunk_s, train_s = init_local, chunk_local, train_local
    else:  # one expert: its train state and pool without the experts' axis, its metrics (K,) not (K, 1)
        stack = lambda tree: jax.tree.map(lambda x: x[None], tree)  # noqa: E731
        unstack = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731

        def stacked(runner: Runner) -> Runner:
            return runner.replace(train=stack(runner.train), pool=runner.pool._replace(
                count=runner.pool.count[None], start=runner.pool.start[None]))

        def single(runner: Runner) -> Runner:
            return runner.replace(train=unstack(runner.train), pool=runner.pool._replace(
                count=runner.pool.count[0], start=runner.pool.start[0]))

        def init_s(key, pool, settings):
            return single(init_local(key[None], pool._replace(count=pool.count[None], start=pool.start[None]),
                                     settings))

        def chunk_s(runner):
            runner, metrics = chunk_local(stacked(runner))
            return single(runner), jax.tree.map(lambda x: x[:, 0], metrics)

        def train_s(key, pool, settings):
            runner, metrics = train_local(key[None], pool._replace(count=pool.count[None], start=pool.start[None]),
                                          settings)
            return single(runner), jax.tree.map(lambda x: x[:, 0], metrics)

    init = jax.jit(shard_map(init_s, mesh, (P(), P(), P()), spec))
    train = jax.jit(shard_map(train_s, mesh, (P(), P(), P()), (spec, P())))
    return Trainer(
        init=lambda key, pool=env.goal_pool, settings=settings: init(key, pool, settings),
        update_chunk=jax.jit(shard_map(chunk_s, mesh, (spec,), (spec, P())), donate_argnums=0),
        train=lambda key, pool=env.goal_pool, settings=settings: train(key, pool, settings),
        num_updates=num_updates, steps_per_update=steps_per_update, obs_dim=obs_dim, action_dim=action_dim)


# ----------------------------------------------------------------------------------------------------------
# EVALUATION


def evaluate_runs(args: Args, data: dataset.Dataset, runs: list[ExpertRun], tasks: TaskSet, config: E.EnvConfig,
                  env: E.PregraspEnv, train: TrainState, update: int, env_steps: int, mesh: Mesh,
                  logs: bool) -> list[dict]:
    """EVALUATE every expert on its training goals and, if any, its test goals, in one batch, with the paper's
    resets: its deterministic policy, one episode per env slot (experts.evaluate); each expert's report (eval.json)."""
    eval_args, eval_env = evaluation_env(args, tasks, config, env, len(runs) * args.num_envs)
    goal_ids = np.concatenate([np.concatenate([r.goals.train, r.goals.test]) for r in runs])
    owner = np.concatenate([np.full(len(r.goals.train) + len(r.goals.test), x) for x, r in enumerate(runs)])
    t0 = time.time()
    print(f"evaluating {f'{len(runs)} experts ' if len(runs) > 1 else ''}on {len(goal_ids)} goals x "
          f"{args.eval_episodes} episodes", flush=True)
    success, dist = evaluate(eval_args, eval_env, train, goal_ids, jax.random.PRNGKey(args.seed + 1), mesh,
                             share=True, distances=True, experts=owner, progress=args.progress and logs)
    return run_reports(args, data, runs, update, env_steps, success, dist, owner, logs, time.time() - t0)


# ----------------------------------------------------------------------------------------------------------
# MAIN


def main(args: Args) -> dict | list[dict] | None:
    """Trains (or resumes) the experts of args and evaluates them: one (returns its eval report), or with
    --cluster each one per cluster side by side in one compiled program (make_train's num_experts), each written
    to its own run directory as a single-expert run writes it (returns their reports). None without evaluation."""
    check_args(args)
    args, mesh = make_mesh(args)
    data, data_name = load_data(args.data)
    runs = expert_runs(args, data, data_name)
    X, each = len(runs), args.cluster.startswith("each")
    logs = jax.process_index() == 0  # one process writes configs, metrics and TensorBoard; all write checkpoints
    tasks, config = training_tasks(args, data, envs=X * args.num_envs // mesh.size)
    env = E.PregraspEnv(tasks, config, goal_ids=np.unique(np.concatenate([r.goals.train for r in runs])))
    key = ("train", X, program_key(args, env, mesh))
    trainer, _ = shared(key, lambda: make_train(args, env, mesh, num_experts=X))
    digest = dataset.content_digest(data)

    runner, update, env_steps = start(args, runs, trainer, env, tasks.num_goals, digest)
    open_runs(args, runs, data, digest, trainer, update, mesh.size, logs)  # config.json, metrics.jsonl, a line
    runner, update, env_steps = train_runs(args, runs, trainer, runner, key, update, env_steps,
                                          count_updates(args), digest, logs)
    if not evaluates_now(args, update, count_updates(args)):
        return None
    reports = evaluate_runs(args, data, runs, tasks, config, env, runner.train, update, env_steps, mesh, logs)
    return reports if each else reports[0]


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"ppo_expert.py: {e}") from None
