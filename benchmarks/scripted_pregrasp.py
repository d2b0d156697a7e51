"""Can the task be solved in this env? A scripted controller that reads the object's true pose tries each goal.

    python benchmarks/scripted_pregrasp.py --data default --goals 640 --nominal

No learning: every control step the controller computes where the palm must be for the goal (the object's
current pose composed with the inverse of the goal's object pose in the palm frame) and sends the base and
hand actions that move there at the env's own speed limits, in three phases:

1. approach: the palm to a point `--standoff` metres behind that pose (along the back of the hand), the
   wrist at the goal's targets, the fingers open;
2. slide in: the palm to the goal pose, at `--slow` of the base's speed limit;
3. close: the hand servos to the goal's finger joints (`--close-to goal`) or its hold targets (`hold`: past
   the joints, the squeeze the goals were validated with) at `--slow` of the hand's speed limit, the palm
   held at the goal pose.

`--phases timed` switches phases at fixed steps (`--approach-steps`, twice that). `--phases state` reads the
phase from the state alone, so that a student that sees no clock can imitate it: slide in while the palm is
within `--align-pos` of the approach line and `--align-rot` of the goal orientation (else back to the
standoff point at full speed), close while it is within `--close-pos` of the goal pose (else open).

An episode succeeds when the env reports success (1 cm, 0.1 rad, 0.2 rad) before it ends. The object is not
lifted or reoriented, so a goal is only within reach of this controller where the hand at the goal pose
clears the table with the object resting as reset left it (`assets/reachability.py`); `--nominal` resets
the object upright, where the reachability figures say which goals clear the table. The success rate is
a lower bound on what a policy can reach in the env, and the distances at the end say what stopped the rest.

With `--demos-out DIR` it also collects its successful episodes as a demonstration set in demos.py's format
(up to `--per-goal` per goal, in the env the students are evaluated in, demos.make_env), so that the student
and BC can be trained on a teacher that succeeds without a trained PPO expert:

    python benchmarks/scripted_pregrasp.py --goals 640 --nominal --phases state --gain 0.3 --slow 0.1 \
        --slow-by cap --action-noise 0.03 --demos-out runs/demos/default-scripted640c
    python baselines/bc.py --demos-dir runs/demos/default-scripted640c --demos 20 --eval-goals 640 \
        --nominal-orientation-prob 1

(the settings a student imitates best so far, results/RESULTS.md section 4: phases it can read from what it
sees, fine actions large enough that its error is small beside them, and DART noise to show it corrections).
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import tyro
from record import stamp, write_report  # benchmarks/record.py, beside this script

import common
import demos as D
import env as E
from assets import build
from assets.rotations import quat_canonical, quat_conj, quat_mul, quat_to_mat, rotvec_from_quat
from assets.tasks import tasks_from_dataset


@dataclasses.dataclass
class Args:
    data: str = "default"
    """A data set preset (tiny, default, paper: built if missing) or a data set directory."""
    goals: tuple[int, ...] = (640,)
    """Goal ids to try (each with --episodes episodes)."""
    all_goals: bool = False
    """Try every goal of the data set instead."""
    episodes: int = 16
    """Episodes per goal, from distinct resets."""
    nominal: bool = False
    """Reset every object upright (the env's nominal orientation) instead of 20% of them."""
    standoff: float = 0.08
    """Metres the approach stops short of the goal pose."""
    slow: float = 0.1
    """Base and hand speed in phases 2 and 3, as a share of the env's limits (the object is not to be knocked)."""
    close_to: Literal["hold", "goal"] = "goal"
    """Phase 3's hand targets: the goal joints, or the goal's hold targets."""
    slow_by: Literal["scale", "cap"] = "scale"
    """How --slow applies: `scale` multiplies the actions by it, `cap` clips them to +-slow, so that near the goal
    the actions keep the size --gain gives them (a student's error of a fixed size then moves the hand less)."""
    gain: float = 1.0
    """Share of the remaining pose error the base action asks for in one control step (before the speed
    limits; 1: all of it, which the lagging arm overshoots)."""
    phases: Literal["timed", "state"] = "timed"
    """Phase switches at fixed steps, or from the state (see above)."""
    approach_steps: int = 90
    """timed: control steps of phase 1; phase 2 runs as long again, then phase 3 to the episode's end."""
    align_pos: float = 0.02
    """state: metres off the approach line within which the palm slides in."""
    align_rot: float = 0.2
    """state: radians from the goal orientation within which the palm slides in."""
    close_pos: float = 0.01
    """state: metres from the goal position within which the fingers close."""
    seed: int = 0
    out: str = "results/scripted_pregrasp.json"
    """Where the figures are written ('' to skip)."""
    demos_out: str = ""
    """Also collect the successful episodes here as a demonstration set (demos.py's format; '' to skip)."""
    per_goal: int = 20
    """Demonstrations per goal to collect with --demos-out."""
    num_envs: int = 64
    """Parallel envs of each collection round (every goal repeated over them)."""
    max_rounds: int = 10
    """Collection rounds at most (each one episode_length rollout)."""
    action_noise: float = 0.0
    """Std of Gaussian noise on the executed actions while collecting; the controller's own actions are recorded
    (demos.make_rollout, DART): demonstrations of its corrections, for a student that drifts."""
    noise_sweep: tuple[float, ...] = ()
    """Also run the episodes with Gaussian noise of each of these stds on the executed actions that --noise-on
    names, as a PPO policy explores (ppo_expert.py's initial std is the authors' 0.8): how much noise the task
    tolerates before a noisy policy stops meeting the success bonus."""
    noise_on: Literal["all", "base", "hand"] = "all"
    """Which actions --noise-sweep's noise is put on: all 26, the 6 base ones or the 20 hand ones."""


CONTROLLER_FIELDS = ("nominal", "phases", "gain", "standoff", "slow", "slow_by", "close_to", "approach_steps",
                     "align_pos", "align_rot", "close_pos")


def controller(env: E.PregraspEnv, hold_ctrl, standoff: float, approach_steps: int, slow: float,
               by_state: tuple[float, float, float] | None = None, gain: float = 1.0, cap: bool = False):
    """(state) -> action for one env: the three phases above, from the true object pose; switched at fixed
    steps, or by the state where `by_state` = (align_pos, align_rot, close_pos); slowed by scaling the actions by
    `slow`, or by capping them at it (`cap`)."""

    def limit(action, share):
        return jnp.clip(action, -share, share) if cap else jnp.clip(action, -1.0, 1.0) * share

    home_hand = env._home_ctrl[6:]
    open_hand = home_hand.at[:2].set(hold_ctrl[:2])  # the goal's wrist, the fingers open
    dt = env.dt

    def act(state: E.State) -> jax.Array:
        data, info = state.data, state.info
        goal_pos, goal_quat, _ = env._goal(info["goal"])
        obj_pos, obj_quat = env.object_pose(data)
        # object = palm * goal  =>  palm = object * goal^-1
        palm_quat_goal = quat_mul(obj_quat, quat_conj(goal_quat))
        palm_pos_goal = obj_pos - quat_to_mat(palm_quat_goal) @ goal_pos
        away = quat_to_mat(palm_quat_goal)[:, 1]  # the back of the hand: the palm faces -y
        palm_pos, palm_quat = env.palm_pose(data)
        d_rot = rotvec_from_quat(quat_canonical(quat_mul(palm_quat_goal, quat_conj(palm_quat))))
        if by_state is None:
            t = info["step"]
            approach, close = t < approach_steps, t >= 2 * approach_steps
        else:
            align_pos, align_rot, close_pos = by_state
            off = palm_pos - palm_pos_goal
            off_line = off - jnp.dot(off, away) * away
            aligned = (jnp.linalg.norm(off_line) < align_pos) & (jnp.linalg.norm(d_rot) < align_rot)
            approach, close = ~aligned, aligned & (jnp.linalg.norm(off) < close_pos)
        target_pos = jnp.where(approach, palm_pos_goal + standoff * away, palm_pos_goal)
        base_pos = data.site_xpos[env._base_site]
        d_pos = target_pos - palm_pos
        # a world rotation turn of the base about its own origin also swings the palm: compensate
        move = d_pos - jnp.cross(d_rot, palm_pos - base_pos)
        base = gain * jnp.concatenate([move / (E.BASE_SPEED * dt), d_rot / (E.BASE_ANGULAR_SPEED * dt)])
        base = limit(base, jnp.where(approach, 1.0, slow))
        hand = jnp.where(close, hold_ctrl, open_hand)
        hand_action = limit((hand - info["hand_target"]) / (E.HAND_SPEED * dt),
                            jnp.where(approach & (by_state is None), 1.0, slow))
        return jnp.concatenate([base, hand_action])

    return act


def collect_demos(args: Args, env: E.PregraspEnv, close: np.ndarray, goal_ids: np.ndarray, data_root: str) -> dict:
    """The controller's successful episodes as a demonstration set in args.demos_out (demos.collect: sharded,
    resumable), recording the student's observations and the bounding box as demos.py does."""
    hold_table = jnp.asarray(close, jnp.float32)

    def act(table, state, carry, first, key):
        del first, key
        return jax.vmap(lambda s: policy(env, table[s.info["goal"]], args)(s))(state), carry

    obs_keys = ["student", "bbox"]
    rollout = D.make_rollout(env, act, env.config.episode_length, obs_keys, D.resolve_mode("auto"),
                             observe=lambda state: state, action_noise=args.action_noise)
    settings = {"data_root": data_root, "data_name": pathlib.Path(data_root).name, "experts_kind": "scripted",
                "expert_dirs": {}, "obs_keys": obs_keys, "episode_length": env.config.episode_length,
                "success_scale": 1.0, "expert_obs": "state",
                "controller": {k: getattr(args, k) for k in CONTROLLER_FIELDS}, "action_noise": args.action_noise}
    job = D.Job(label="scripted", params=hold_table, goals=np.asarray(goal_ids), source=__file__)
    meta = D.collect(args.demos_out, rollout, [job], env.tasks.num_goals, args.per_goal, args.num_envs,
                     args.max_rounds, settings, seed=args.seed)
    print(f"demonstrations: {meta['goals_reached']} of {meta['num_goals']} goals have {args.per_goal} "
          f"({meta['num_trajectories']} trajectories) in {args.demos_out}")
    return meta


def policy(env: E.PregraspEnv, hold_ctrl, args: Args):
    by_state = (args.align_pos, args.align_rot, args.close_pos) if args.phases == "state" else None
    return controller(env, hold_ctrl, args.standoff, args.approach_steps, args.slow, by_state, args.gain,
                      args.slow_by == "cap")


def noise_mask(on: str) -> jax.Array:
    """(26,) 1 on the actions --noise-on names (base: the first 6, hand: the last 20), 0 elsewhere."""
    dims = {"all": slice(None), "base": slice(0, 6), "hand": slice(6, None)}[on]
    return jnp.zeros(E.ACTION_DIM).at[dims].set(1.0)


def main(args: Args) -> dict:
    data, _ = build.load(args.data)
    goal_ids = np.arange(data.num_goals) if args.all_goals else np.asarray(args.goals)
    if goal_ids.min() < 0 or goal_ids.max() >= data.num_goals:
        raise ValueError(f"--goals must lie in [0, {data.num_goals}) for this data set")
    tasks = tasks_from_dataset(data)
    env = D.make_env(tasks, nominal_orientation_prob=1.0 if args.nominal else E.EnvConfig.nominal_orientation_prob)
    episode_length = env.config.episode_length
    goals = jnp.asarray(np.repeat(goal_ids, args.episodes))
    if args.close_to == "hold":
        close = data.goals["hold_ctrl"]
    else:  # each hand actuator's joint, from the goal's hand joints (scene.HAND_JOINTS order)
        column = {int(a): i for i, a in enumerate(env._hand_qpos)}
        close = data.goals["hand_joints"][:, [column[int(a)] for a in env._hand_act_qpos]]
    hold = jnp.asarray(close)[goals]
    n = goals.shape[0]

    mask = noise_mask(args.noise_on)

    @jax.jit
    def run(key, noise):
        k_reset, k_noise = jax.random.split(key)
        state = jax.vmap(lambda k, g: env.reset(k, goal=g))(jax.random.split(k_reset, n), goals)

        def body(carry, k):
            state, ended, success, last = carry
            action = jax.vmap(lambda s, h: policy(env, h, args)(s))(state, hold)
            nxt = jax.vmap(env.step)(state, D.perturb(action, noise, k, mask))
            live = ~ended
            success = success | (live & (nxt.metrics["success"] > 0))
            last = jax.tree_util.tree_map(lambda a, b: jnp.where(live, b, a), last, nxt.metrics)
            return (nxt, ended | (nxt.done > 0), success, last), ()

        init = (state, jnp.zeros(n, bool), jnp.zeros(n, bool), state.metrics)
        (_, _, success, last), _ = jax.lax.scan(body, init, jax.random.split(k_noise, episode_length))
        return success, last

    key = jax.random.PRNGKey(args.seed)
    success, last = jax.device_get(run(key, jnp.float32(0.0)))
    per_goal = {}
    for i, g in enumerate(goal_ids):
        sl = slice(i * args.episodes, (i + 1) * args.episodes)
        per_goal[int(g)] = {
            "success_rate": float(success[sl].mean()),
            "fell": float(last["fell"][sl].mean()),
            "final_dist_median": {k: float(np.nanmedian(last[f"dist/{k}"][sl])) for k in ("pos", "ori", "joint")}}
        d = per_goal[int(g)]["final_dist_median"]
        if len(goal_ids) <= 20:
            print(f"goal {g}: success {success[sl].sum()}/{args.episodes}; at the end (median) {d['pos'] * 100:.1f} "
                  f"cm, {d['ori']:.2f} rad, {d['joint']:.2f} rad; fell {last['fell'][sl].sum()}")
    rates = np.array([v["success_rate"] for v in per_goal.values()])
    if len(goal_ids) > 1:
        print(f"goals with at least one success: {int((rates > 0).sum())}/{len(goal_ids)}")
    report = {**{k: getattr(args, k) for k in CONTROLLER_FIELDS}, "episodes": args.episodes,
              "success_rate": float(success.mean()),
              "goals_with_a_success": int((rates > 0).sum()), "goals": per_goal,
              **stamp()}
    print(f"scripted controller: {success.sum()}/{n} episodes succeed")
    if args.noise_sweep:  # the same resets, each std with its own noise
        report["noise_sweep"] = []
        for std in args.noise_sweep:
            ok, end = jax.device_get(run(key, jnp.float32(std)))
            d = {k: float(np.nanmedian(end[f"dist/{k}"])) for k in ("pos", "ori", "joint")}
            report["noise_sweep"].append({"action_noise": std, "noise_on": args.noise_on,
                                          "success_rate": float(ok.mean()), "fell": float(end["fell"].mean()),
                                          "final_dist_median": d})
            print(f"action noise {std:g}: {ok.sum()}/{n} episodes succeed; at the end (median) {d['pos'] * 100:.1f} "
                  f"cm, {d['ori']:.2f} rad, {d['joint']:.2f} rad")
    write_report(args.out, report)
    if args.demos_out:
        report["demos"] = collect_demos(args, env, close, goal_ids, str(data.root.resolve()))
    return report


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    main(cli_args)
