"""DAgger (Ross, Gordon and Bagnell, AISTATS 2011) as Table III's baseline (Wu et al., RA-L 2024): the student
rolls out, the experts relabel every state it visits, the student is retrained on everything gathered so far.

    python -m baselines.dagger --iterations 5                      # DAgger-MoE: each goal's cluster expert labels
    python -m baselines.dagger --iterations 5 --experts single     # DAgger-SE: the single expert labels
    python -m baselines.dagger --student diffusion --sampler ddim --inference-steps 10   # a diffusion student
    python -m baselines.dagger --expert-run runs/g640-expert        # one expert run labels its own goals

The teacher is found as demos.py finds it (demos.expert_jobs: ppo_expert.py's out-dir naming,
runs/experts/{dataset}-c{k}-mutual-teacher-s{seed} per cluster k, -call- for the single expert); each expert runs
on its cluster's training goals and labels only them, so a goal is always labelled by the expert of its cluster.
--expert-run DIR instead takes one run directory (demos.py --expert-run): it labels the training goals of its
config.json, from resets like its training's, and the last student is evaluated on those goals.

Iteration i = 0, 1, ..., --iterations - 1:

    1. ROLL OUT the mixture pi_i = beta_i pi* + (1 - beta_i) pi_hat_{i-1}, beta_i = --beta-decay^i (0.5^i: the
       issue's schedule; beta_0 = 1, so iteration 0 is pure expert data and its student is plain BC on it). With
       --mixing step (default, Ross et al.'s stochastic mixing policy) a coin with P(expert) = beta_i is thrown at
       every step; with --mixing episode once per episode. --episodes-per-goal episodes per training goal, each in
       its own env slot reset onto its goal (demos.make_env: the goal is kept at auto-reset); only each slot's
       first episode is kept, all of it, successful or not.
    2. RELABEL: every kept step stores the student observation and, as the action, the expert's deterministic
       action at that state (the Gaussian's mean, clipped to [-1, 1] as demos.py stores executed actions),
       whoever acted there.
    3. AGGREGATE: the iteration's episodes are written as demos.py shards, one per rollout batch
       (data/shards/i{i:03d}-{expert}-b{batch:04d}), and the whole data set is reassembled in demos.py's format
       (data/: demos.load reads it); the trajectories of iterations 0..i are the set's first ones.
    4. RETRAIN the student from scratch on the aggregate (baselines/bc.py's regressor by default, or the diffusion
       student, each with its own fit: the same windows, normaliser, optimiser, EMA) into iter_{i:02d}/.
    5. EVALUATE the student alone (the mixture at beta = 0, through the same compiled rollout) on the training
       goals, --iteration-eval-episodes per goal.

At the end the last student is evaluated on the training and test goals (--eval-episodes per goal: eval.json).
Evaluation follows students.evaluate's protocol: one slot per episode, episode_length steps, only each
slot's first episode counts, the last T_o observations with the first repeated at an episode's start.

Output, in --out-dir (default runs/baselines/dagger-{dataset}-{moe|single|run dir name}-{student}-s{seed}):

    config.json       every argument and the teacher; a rerun with other settings is refused
    data/             the aggregated data set (demos.py's format) and its shards, one per rollout batch
    iter_{i:02d}/      iteration i's student (config.json, checkpoints/, metrics.jsonl, TensorBoard events) and
                      eval.json: the iteration's summary ("dagger") and the student's success on the training goals
                      (written last: an iteration with it is done)
    metrics.jsonl     one line per finished iteration (beta, data size, the mixture's and the student's success,
                      timings); TensorBoard events beside it
    eval.json         the last student's success per goal and per category, training and test goals

A killed run loses nothing written: a rerun skips finished iterations, the rollout batches already on disk and
the student's finished training steps (its checkpoints), and reproduces what was lost (rollout keys are folded
from iteration, expert and batch).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
import time
import zlib
from collections.abc import Callable, Sequence
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import tyro
from tensorboardX import SummaryWriter
from tqdm import tqdm

import common
import demos as D
import diffusion_student as S
import env as E
import students
from assets import dataset
from assets.tasks import tasks_from_dataset
from baselines import bc as BC
from common import UsageError


@dataclasses.dataclass
class Args:
    # TEACHER (demos.py's)
    data: str = "default"
    """Data set: a preset name (tiny, default, paper) or a data-set directory (as ppo_expert.py --data)."""
    experts: Literal["moe", "single"] = "moe"
    """moe: each goal cluster's expert labels its cluster's training goals (DAgger-MoE); single: the --cluster all
    expert labels every training goal (DAgger-SE)."""
    experts_dir: str = "runs/experts"
    """Where the experts' run directories are (ppo_expert.py's default --out-dir's parent)."""
    expert_seed: int = 0
    """The experts' --seed, part of their directory names."""
    expert_suffix: str = ""
    """What follows -s{seed} in the experts' directory names (experts.run_name): e.g. -rest0.5 for experts trained
    with --rest-start-prob 0.5, -nom1 with --nominal-orientation-prob 1."""
    expert_run: str = ""
    """One expert run directory (python ppo_expert.py's --out-dir) that labels the training goals of its
    config.json instead of --experts, from resets with its --nominal-orientation-prob (demos.py --expert-run)."""

    # DAGGER (Ross et al. 2011; the schedule is the issue's, the data budget ours)
    iterations: int = 5
    """DAgger iterations N (rollout, relabel, aggregate, retrain); a rerun with a larger N continues."""
    beta_decay: float = 0.5
    """beta_i = beta_decay^i: the probability that the expert's action is executed at iteration i (beta_0 = 1)."""
    mixing: Literal["step", "episode"] = "step"
    """Where the coin for the expert is thrown: at every step (Ross et al.'s mixture policy) or once per episode."""
    episodes_per_goal: int = 4
    """Episodes per training goal per iteration (ours: 5 iterations x 4 = 20, Table III's largest demo budget;
    unlike demos.py's, failed episodes are kept too)."""
    num_envs: int = 1024
    """Parallel envs per rollout batch (rollouts and evaluations)."""
    episode_length: int = 300
    """Maximum control steps per episode, and the length of a rollout (Sec. V-A: 300)."""
    success_scale: float = 1.0
    """Multiplies the success thresholds (1 cm, 0.1 rad, 0.2 rad; Sec. V-B); a larger one for smoke tests."""

    # STUDENT (retrained from scratch on the aggregate each iteration)
    student: Literal["bc", "diffusion"] = "bc"
    """bc: baselines/bc.py's MLP regressor; diffusion: diffusion_student.py's (slow to roll out: one reverse
    diffusion per step and env)."""
    geometry: Literal["pose", "pose+bbox"] = "pose"
    """Student observation: the 89-D student vector, or with the object's bounding box (6)."""
    obs_steps: int = 2
    """T_o (the student's: 2)."""
    horizon: int = 4
    """T_p (the student's: 4)."""
    hidden_sizes: tuple[int, ...] = (512, 512, 512)
    """bc: hidden layers of the regressor (baselines/bc.py's)."""
    train_steps: int = 100_000
    """Gradient steps per iteration (the students' default)."""
    batch_size: int = 256
    """Windows per gradient step (the students': 256)."""
    learning_rate: float = 1e-4
    """AdamW peak learning rate (the students': 1e-4)."""
    warmup_steps: int = 1000
    """Linear warm-up steps, then cosine decay (the students': 1000)."""
    steps_per_call: int = 100
    """Training steps per jitted call."""
    checkpoint_every: int = 5000
    """The student's checkpoint interval, in training steps."""
    n_layer: int = 8
    """diffusion: transformer layers (diffusion_student.py --n-layer, Chi: 8)."""
    n_emb: int = 256
    """diffusion: token width (diffusion_student.py --n-emb, Chi: 256)."""
    sampler: Literal["ddpm", "ddim"] = "ddpm"
    """diffusion: the reverse process (diffusion_student.py --sampler)."""
    inference_steps: int = 0
    """diffusion: denoising steps (0: all 100; diffusion_student.py --inference-steps)."""

    # RUN
    seed: int = 0
    """Seed of rollouts, students and evaluation."""
    out_dir: str | None = None
    """Output directory (default runs/baselines/dagger-{dataset}-{moe|single|run dir name}-{student}-s{seed});
    rerunning resumes it."""
    rollout: Literal["auto", "scan", "loop"] = "auto"
    """Rollouts: one compiled scan, or policy and env step dispatched per step (demos.py --rollout)."""
    impl: Literal["jax", "warp"] = "jax"
    """MJX backend: jax or warp."""
    progress: bool = True
    """Show tqdm progress bars."""

    # EVALUATION
    iteration_eval_episodes: int = 2
    """Episodes per training goal to evaluate each iteration's student (0: none; the learning curve)."""
    eval_episodes: int = 10
    """Episodes per goal to evaluate the last student on (0: none): eval.json."""
    eval_splits: tuple[str, ...] = ("train", "test")
    """Goal splits of the last evaluation: train (the rollouts' goals) and test (unseen objects)."""
    eval_goals: tuple[int, ...] = ()
    """Evaluate the last student on these goal ids only (diffusion_student.py --eval-goals: for example an
    expert's own test goals, not every test goal of the data set)."""


# changing these does not change what an iteration collects or trains: a rerun may pass other values
FREE_ARGS = ("iterations", "progress", "iteration_eval_episodes", "eval_episodes", "eval_splits", "eval_goals",
             "out_dir", "rollout", "impl")


# ----------------------------------------------------------------------------------------------------------
# STATE CONTAINERS


class MixCarry(NamedTuple):
    """What the mixture policy carries from step to step, (B, ...)."""

    history: dict  # the student's last T_o inputs: {"obs": (B, T_o, D_o)}
    expert: jax.Array  # (B,) bool: the expert acted at the last step (--mixing episode: it acts all episode)


class StudentKind(NamedTuple):
    """A student's functions; both kinds keep a students.TrainState (EMA params and normaliser)."""

    fit: Callable  # (args, demos, out_dir) -> TrainState, resumable
    make_policy: Callable  # (args, action_dim) -> policy(params, norm, obs_history, key) -> action
    init: Callable  # (args, obs_dim, action_dim) -> init(key, norm) -> TrainState
    load: Callable  # run_dir -> students.Student


STUDENTS = {
    "bc": StudentKind(BC.fit, BC.make_policy, lambda a, o, d: BC.make_train(a, o, d).init, BC.load_policy),
    "diffusion": StudentKind(S.fit, S.make_policy, lambda a, o, d: S.make_train(a, o, d).init, S.load_student),
}


class Collector(NamedTuple):
    """The compiled pieces every iteration reuses."""

    rollout: Callable  # rollout((expert_params, student_params, norm, beta), carry, goals, key) -> Records
    label: Callable  # label(expert_params, obs (T, B, D)) -> (T, B, A) the expert's actions, clipped
    carry: MixCarry  # the mixture's initial carry for a batch of num_envs
    num_envs: int


class Result(NamedTuple):
    summaries: list[dict]  # one per finished iteration (metrics.jsonl's lines)
    student: tuple[Any, students.Norms]  # the last student's EMA params and normaliser
    collector: Collector


# ----------------------------------------------------------------------------------------------------------
# PURE FUNCTIONS


def beta(beta_decay: float, iteration: int) -> float:
    """beta_i = beta_decay^i, the probability of executing the expert's action (1 at i = 0, whatever the decay)."""
    return float(beta_decay) ** iteration if iteration else 1.0


def mixture_act(expert: Callable, student: Callable, geometry: str, mixing: str) -> Callable:
    """demos.make_rollout's act(params, obs, carry, first, key) for pi = beta pi* + (1 - beta) pi_hat.

    Args:
      expert: expert(params, obs, key) -> (B, A) on the env's observation dict (demos.expert_policy).
      student: policy(params, norm, obs_history, key) -> (B, A) (diffusion_student.make_policy, bc.make_policy).
      geometry: the student's observation (students.observe).
      mixing: "step" (a coin per step) or "episode" (a coin per episode, thrown at its first step).
    The act's params are (expert_params, student_params, student_norm, beta); its carry a MixCarry. The student's
    history is kept up to date whoever acts, so that it sees the episode's real past when it takes over.
    """

    def act(params, obs, carry: MixCarry, first, key):
        expert_params, student_params, norm, p_expert = params
        k_coin, k_student = jax.random.split(key)
        history = students.push_history(carry.history, students.observe(obs, geometry), first)
        coin = jax.random.bernoulli(k_coin, p_expert, first.shape)
        if mixing == "episode":
            coin = jnp.where(first, coin, carry.expert)
        a_expert = expert(expert_params, obs, None)
        a_student = student(student_params, norm, history, k_student)
        return jnp.where(coin[:, None], a_expert, a_student), MixCarry(history=history, expert=coin)

    return act


def slot_batches(goal_ids, episodes_per_goal: int, num_envs: int) -> list[tuple[np.ndarray, int]]:
    """Every goal repeated episodes_per_goal times (goal-major), cut into batches of num_envs slots; the last batch
    is padded by repeating slots from the start. Returns (slots (num_envs,), real slots in it) per batch."""
    slots = np.repeat(np.asarray(goal_ids, np.int32), episodes_per_goal)
    padded = np.resize(slots, -(-len(slots) // num_envs) * num_envs)
    return [(padded[i:i + num_envs], min(num_envs, len(slots) - i)) for i in range(0, len(slots), num_envs)]


def first_episodes(recs: D.Records, labels: np.ndarray, real: int, obs_keys: Sequence[str]) -> tuple[dict, dict]:
    """The first episode of each of the first `real` slots of a rollout (host arrays), as a shard's arrays (steps
    in slot order; the expert's labels as actions) and its per-goal statistics."""
    ep = D.episodes(recs.done, recs.success, recs.goal)
    keep = np.flatnonzero(ep.first & (ep.slot < real))
    lengths = (ep.end[keep] - ep.start[keep] + 1).astype(np.int64)
    t = np.concatenate([np.arange(ep.start[j], ep.end[j] + 1) for j in keep]) if len(keep) else np.zeros(0, int)
    b = np.repeat(ep.slot[keep], lengths)
    arrays = {D.obs_file(k): np.asarray(recs.obs[k][t, b], np.float32) for k in obs_keys}
    arrays.update(actions=np.asarray(labels[t, b], np.float32), traj_len=lengths,
                  traj_goal=ep.goal[keep].astype(np.int64))
    goal_ids, inverse = np.unique(ep.goal[keep], return_inverse=True)
    stats = {"goal_ids": goal_ids.tolist(), "attempts": np.bincount(inverse, minlength=len(goal_ids)).tolist(),
             "first_successes": np.bincount(inverse[ep.success[keep]], minlength=len(goal_ids)).tolist(),
             "episodes": int(len(keep)), "steps": int(lengths.sum())}
    return arrays, stats


def student_args(args: Args) -> BC.Args | S.Args:
    """The student's own Args (its fit, policy and checkpoint read them) from DAgger's."""
    common = dict(geometry=args.geometry, obs_steps=args.obs_steps, horizon=args.horizon, train_steps=args.train_steps,
                  batch_size=args.batch_size, learning_rate=args.learning_rate, warmup_steps=args.warmup_steps,
                  steps_per_call=args.steps_per_call, checkpoint_every=args.checkpoint_every, seed=args.seed,
                  progress=args.progress, episode_length=args.episode_length, success_scale=args.success_scale,
                  rollout=args.rollout, impl=args.impl)
    if args.student == "bc":
        return BC.Args(hidden_sizes=tuple(args.hidden_sizes), **common)
    return S.Args(n_layer=args.n_layer, n_emb=args.n_emb, sampler=args.sampler, inference_steps=args.inference_steps,
                  **common)


# ----------------------------------------------------------------------------------------------------------
# ROLLOUTS


def make_collector(args: Args, env, expert: Callable, obs_keys: Sequence[str], expert_obs: str) -> Collector:
    """The mixture's rollout (recording obs_keys and the expert's input expert_obs) and the relabelling function,
    compiled once for every iteration and evaluation."""
    action_dim = getattr(env, "action_dim", E.ACTION_DIM)
    policy = STUDENTS[args.student].make_policy(student_args(args), action_dim)
    act = mixture_act(expert, policy, args.geometry, args.mixing)
    record = tuple(dict.fromkeys([*obs_keys, expert_obs]))
    rollout = D.make_rollout(env, act, env.config.episode_length, record, args.rollout)
    label = jax.jit(lambda params, x: jnp.clip(expert(params, {expert_obs: x}, None), -1.0, 1.0))
    shapes = jax.eval_shape(lambda k: students.observe(env.reset(k).obs, args.geometry), jax.random.PRNGKey(0))
    history = {k: jnp.zeros((args.num_envs, args.obs_steps, *s.shape), s.dtype) for k, s in shapes.items()}
    return Collector(rollout=rollout, label=label, carry=MixCarry(history, jnp.zeros(args.num_envs, bool)),
                     num_envs=args.num_envs)


def student_success(col: Collector, expert_params, student: tuple, goal_ids, episodes: int, key) -> np.ndarray:
    """(len(goal_ids),) success rates of the student alone (the mixture at beta = 0), episodes per goal, each
    slot's first episode (students.evaluate's protocol). expert_params: any expert's (never executed)."""
    params, norm = student
    success = []
    for k, (slots, real) in enumerate(slot_batches(goal_ids, episodes, col.num_envs)):
        recs = col.rollout((expert_params, params, norm, np.float32(0.0)), col.carry, jnp.asarray(slots),
                           jax.random.fold_in(key, k))
        success.append(D.first_episode_success(np.asarray(recs.done), np.asarray(recs.success))[:real])
    return np.concatenate(success).reshape(len(goal_ids), episodes).mean(axis=1)


# ----------------------------------------------------------------------------------------------------------
# THE DAGGER LOOP


def _check_config(out_dir: pathlib.Path, args: Args, settings: dict) -> None:
    """Writes config.json on the first run; refuses a rerun that would collect or train differently."""
    path = out_dir / "config.json"
    new = json.loads(json.dumps({"args": dataclasses.asdict(args), "settings": settings}))
    if path.exists():
        old = json.loads(path.read_text())
        defaults = json.loads(json.dumps(dataclasses.asdict(Args())))  # a flag the run predates: its default
        for section in ("settings", "args"):
            for key in sorted(set(old[section]) | set(new[section])):
                before = old[section].get(key, defaults.get(key) if section == "args" else None)
                if key not in FREE_ARGS and before != new[section].get(key):
                    raise UsageError(f"{out_dir} was run with {key} = {old[section].get(key)!r}, this run has "
                                     f"{new[section].get(key)!r}; pass the same options or another --out-dir")
    out_dir.mkdir(parents=True, exist_ok=True)
    dataset.write_json(path, new)


def _simple_report(goal_ids, success) -> dict:
    return {"success": float(np.mean(success)), "num_goals": len(goal_ids),
            "per_goal": [{"goal": int(g), "success": float(s)} for g, s in zip(goal_ids, success, strict=True)]}


def run(args: Args, env, jobs: Sequence[D.Job], expert: Callable, out_dir, num_goals: int, settings: dict,
        report: Callable | None = None, on_shard: Callable[[pathlib.Path], None] | None = None) -> Result:
    """Runs (or resumes) args.iterations DAgger iterations.

    Args:
      env: reset(key, goal=g) / step(state, action) for one env, keeping its goal at auto-reset (demos.make_env,
        tests/toy_env.py's ToyEnv with resample_goal off).
      jobs: one per expert: its label, parameters (expert's first argument) and the training goals it labels.
      expert: expert(params, obs, key) -> actions on the env's observation dict (demos.expert_policy).
      num_goals: goal ids run from 0 to num_goals - 1.
      settings: what the teacher is (data_root, obs_keys to record, expert_obs: the key the expert reads, ...):
        config.json and the data set's meta.json.
      report: report(goal_ids, success) -> dict for each iteration's eval.json (common.eval_report).
      on_shard: called with each new shard's path (tests use it to interrupt a run).
    """
    out_dir = pathlib.Path(out_dir)
    data_dir = out_dir / "data"
    _check_config(out_dir, args, settings)
    for stale in (data_dir / "shards").glob(".*"):  # temporary directories of a killed run
        shutil.rmtree(stale, ignore_errors=True)
    report = report or _simple_report
    obs_keys = list(settings["obs_keys"])
    kind, sargs = STUDENTS[args.student], student_args(args)
    action_dim = getattr(env, "action_dim", E.ACTION_DIM)
    col = make_collector(args, env, expert, obs_keys, settings["expert_obs"])
    train_goals = np.unique(np.concatenate([j.goals for j in jobs]))

    # the student of iteration -1, which never acts (beta_0 = 1): an untrained one of the right structure
    obs_dim = col.carry.history["obs"].shape[-1]
    norm = students.identity_norms(obs_dim, action_dim)
    state = kind.init(sargs, obs_dim, action_dim)(jax.random.PRNGKey(args.seed), norm)
    student, student_iteration = (state.ema_params, state.norm), -1
    summaries = []
    writer = None
    for i in range(args.iterations):
        it_dir = out_dir / f"iter_{i:02d}"
        if (it_dir / "eval.json").exists():
            summaries.append(json.loads((it_dir / "eval.json").read_text())["dagger"])
            continue
        later = [p.name for p in (data_dir / "shards").glob(f"i{i + 1:03d}-*")] if data_dir.exists() else []
        if later:
            raise UsageError(f"{data_dir / 'shards'} holds rollouts of iteration {i + 1} but iteration {i} is "
                             f"unfinished ({it_dir / 'eval.json'} is missing); pass another --out-dir")
        if student_iteration != i - 1:  # resuming: the student that rolls out is the last finished iteration's
            loaded = kind.load(out_dir / f"iter_{i - 1:02d}")
            student, student_iteration = (loaded.params, loaded.norm), i - 1
        b = beta(args.beta_decay, i)

        # 1.-3. ROLL OUT THE MIXTURE, RELABEL, WRITE SHARDS
        t0 = time.time()
        work = [(job, k, slots, real) for job in jobs
                for k, (slots, real) in enumerate(slot_batches(job.goals, args.episodes_per_goal, args.num_envs))]
        bar = tqdm(work, desc=f"iteration {i}: rollouts (beta {b:.3g})", unit="batch", dynamic_ncols=True,
                   disable=not args.progress)
        for job, k, slots, real in bar:
            name = f"i{i:03d}-{job.label}-b{k:04d}"
            if (data_dir / "shards" / name).is_dir():
                continue
            key = jax.random.fold_in(jax.random.PRNGKey(args.seed), i)
            key = jax.random.fold_in(jax.random.fold_in(key, zlib.crc32(job.label.encode()) % 2**31), k)
            recs = col.rollout((job.params, *student, np.float32(b)), col.carry, jnp.asarray(slots), key)
            labels = col.label(job.params, recs.obs[settings["expert_obs"]])
            recs = recs._replace(obs={k_: recs.obs[k_] for k_ in obs_keys})  # the expert's input stays on the device
            recs, labels = jax.device_get((recs, labels))
            arrays, stats = first_episodes(recs, labels, real, obs_keys)
            stats.update(expert=job.label, iteration=i, batch=k, beta=b, source=job.source)
            shard = D.write_shard(data_dir, name, arrays, stats)
            if on_shard is not None:
                on_shard(shard)
        bar.close()
        counts = D.read_progress(data_dir, num_goals)[0]
        meta = D.assemble(data_dir, int(counts.max()), obs_keys, dict(settings, iterations=i + 1))
        shard_stats = [json.loads((p / "stats.json").read_text()) for p in (data_dir / "shards").glob(f"i{i:03d}-*")]
        episodes = sum(s["episodes"] for s in shard_stats)
        mixture_success = sum(sum(s["first_successes"]) for s in shard_stats) / max(episodes, 1)
        collect_s = time.time() - t0

        # 4. RETRAIN THE STUDENT from scratch on the aggregate
        t0 = time.time()
        state = kind.fit(sargs, D.load(data_dir), it_dir)
        student, student_iteration = (state.ema_params, state.norm), i
        fit_s = time.time() - t0
        rows = [json.loads(ln) for ln in (it_dir / "metrics.jsonl").read_text().splitlines() if ln]

        # 5. EVALUATE the student alone on the training goals
        t0 = time.time()
        ev = None
        if args.iteration_eval_episodes > 0:
            success = student_success(col, jobs[0].params, student, train_goals, args.iteration_eval_episodes,
                                      jax.random.fold_in(jax.random.PRNGKey(args.seed + 1), i))
            ev = report(train_goals, success)
        summary = {"iteration": i, "beta": b, "episodes": episodes, "mixture_success": mixture_success,
                   "num_trajectories": meta["num_trajectories"], "num_steps": meta["num_steps"],
                   "student_step": int(state.step), "student_loss": rows[-1]["loss"] if rows else None,
                   "student_success": ev["success"] if ev else None, "collect_s": collect_s, "fit_s": fit_s,
                   "eval_s": time.time() - t0}
        dataset.write_json(it_dir / "eval.json", {"dagger": summary, "train": ev, "test": None})
        summaries.append(summary)
        dataset.write_text(out_dir / "metrics.jsonl", "".join(json.dumps(s) + "\n" for s in summaries))
        writer = writer or SummaryWriter(str(out_dir))
        for name, v in summary.items():
            if v is not None and name != "iteration":
                writer.add_scalar(f"dagger/{name}", v, i)
        print(f"iteration {i}: beta {b:.3g}, {meta['num_trajectories']} trajectories ({meta['num_steps']} steps); "
              f"mixture success {mixture_success:.3f}"
              + (f", student success {ev['success']:.3f} on training goals" if ev else ""))
    if writer is not None:
        writer.close()
    if student_iteration != args.iterations - 1:  # every iteration was done before: the last one's student
        loaded = kind.load(out_dir / f"iter_{args.iterations - 1:02d}")
        student = (loaded.params, loaded.norm)
    return Result(summaries=summaries, student=student, collector=col)


# ----------------------------------------------------------------------------------------------------------
# MAIN


def default_out_dir(args: Args, data_name: str) -> pathlib.Path:
    teacher = pathlib.Path(args.expert_run).name if args.expert_run else args.experts
    return pathlib.Path("runs") / "baselines" / f"dagger-{data_name}-{teacher}-{args.student}-s{args.seed}"


def main(args: Args) -> dict | None:
    """Runs (or resumes) DAgger and evaluates its last student; returns the evaluation report (None without one)."""
    if args.iterations < 1 or args.episodes_per_goal < 1 or args.num_envs < 1 or args.episode_length < 1:
        raise UsageError("--iterations, --episodes-per-goal, --num-envs and --episode-length must be positive")
    if not 0.0 <= args.beta_decay <= 1.0:
        raise UsageError(f"--beta-decay {args.beta_decay}: choose a probability ratio in [0, 1] (0.5: 1, 0.5, 0.25 ..)")
    if args.obs_steps > args.horizon:
        raise UsageError(f"--obs-steps {args.obs_steps} exceeds --horizon {args.horizon}: the executed action is "
                         "index T_o - 1 of the predicted sequence")
    data, data_name = common.load_data(args.data)
    found, experts, nominal = D.find_experts(data, data_name, args, "DAgger")
    template = experts[0]
    eval_goals = students.eval_goal_ids(data, args.eval_splits, args.eval_episodes, args.eval_goals,
                                 demo_goals=found[0][1] if args.expert_run else None)
    env = D.make_env(tasks_from_dataset(data), args.episode_length, args.success_scale, impl=args.impl,
                     nominal_orientation_prob=nominal, **D.expert_dynamics(template.args))
    D.check_expert_obs(env, template)
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else default_out_dir(args, data_name)
    settings = {"data_root": str(data.root.resolve()), "data_name": data_name,
                "experts_kind": "run" if args.expert_run else args.experts, "nominal_orientation_prob": nominal,
                "expert_dirs": {label: str(run_dir) for label, _, run_dir in found},
                # the experts' checkpoints: an expert trained further since would label the rest of the data
                "expert_updates": {label: ex.step for (label, _, _), ex in zip(found, experts, strict=True)},
                "obs_keys": ["student", "bbox"],
                "expert_obs": template.obs, "episode_length": args.episode_length,
                "success_scale": args.success_scale}
    jobs = [D.Job(label=label, params=(ex.actor_params, ex.obs_norm), goals=goals, source=str(run_dir))
            for (label, goals, run_dir), ex in zip(found, experts, strict=True)]
    print(f"DAgger ({args.student} student) with {len(jobs)} expert(s) on {sum(len(j.goals) for j in jobs)} training "
          f"goals, {args.iterations} iterations of {args.episodes_per_goal} episodes per goal; writing {out_dir}")
    result = run(args, env, jobs, D.expert_policy(template), out_dir, data.num_goals, settings,
                 report=lambda goals, success: common.eval_report(data, goals, success))

    # EVALUATE the last student on the training goals and the test goals (unseen objects)
    if args.eval_episodes <= 0:
        return None
    t0 = time.time()
    last = result.summaries[-1]
    ev = {"iterations": len(result.summaries), "episodes_per_goal": args.eval_episodes, "student": args.student,
          "experts": settings["experts_kind"], "beta_decay": args.beta_decay, "mixing": args.mixing,
          "nominal_orientation_prob": nominal,
          "num_trajectories": last["num_trajectories"], "num_steps": last["num_steps"],
          "success_scale": args.success_scale}
    key = jax.random.PRNGKey(args.seed + 2)
    for name in ("train", "test"):
        if name in eval_goals:
            success = student_success(result.collector, jobs[0].params, result.student, eval_goals[name],
                                      args.eval_episodes, jax.random.fold_in(key, int(name == "test")))
            ev[name] = common.eval_report(data, eval_goals[name], success)
        else:
            ev[name] = None
    print(f"evaluated in {time.time() - t0:.0f} s: success " + ", ".join(
        f"{ev[n]['success']:.3f} on {n} goals" for n in ("train", "test") if ev[n]))
    dataset.write_json(out_dir / "eval.json", ev)
    return ev


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"baselines/dagger.py: {e}") from None
