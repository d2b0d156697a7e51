"""How many of the scene's contact slots are ever in use: the evidence for MJX's contact caps.

    python benchmarks/contact_budget.py --data default

MJX-JAX evaluates every candidate geom pair of the scene at every physics step and hands every contact it
emits to the constraint solver, touching or not (222 contacts, 946 constraint rows for the 2-box, 3-capsule
object template). Two custom numerics of the model bound that work (mujoco/mjx/_src/collision_driver.py):
`max_geom_pairs` keeps, per collision function, the k pairs whose bounding spheres are closest, and
`max_contact_points` keeps the k most penetrating contacts per condim. Both leave the physics exactly as it
was while k is at least the number of pairs whose bounding spheres overlap (a touching pair's spheres
overlap), and at least the number of touching contacts. This script measures both over:

- grasps: every goal of the data set set up exactly (hand at the goal's joints, object at the goal's pose in
  the palm), held for `--hold-s` of simulation with the goal's hold targets, table out of reach;
- rollouts: `--envs` envs from the env's reset distribution under random actions for `--steps` control steps.

It prints, per collision function, the most pairs with overlapping bounding spheres and the most touching
contacts seen in any one env at any one step, and writes them as JSON to `--out`.
"""

from __future__ import annotations

import collections
import dataclasses
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import tyro
from mujoco.mjx._src import collision_driver
from record import stamp, write_report  # benchmarks/record.py, beside this script

import common
import env as E
from assets import build
from assets.rotations import orientation_distance
from assets.tasks import tasks_from_dataset


@dataclasses.dataclass
class Args:
    data: str = "default"
    """A data set preset (tiny, default, paper: built if missing) or a data set directory."""
    batch: int = 128
    """Goals set up at once."""
    hold_s: float = 0.5
    """Seconds of simulation each grasp is held."""
    envs: int = 256
    """Envs in the random-action rollout (0: none)."""
    steps: int = 150
    """Control steps of the rollout."""
    x64: bool = False
    """Simulate in float64, to tell rounding from physics when comparing the capped scene with the full one."""
    out: str = "results/contact_budget.json"
    """Where the figures are written ('' to skip)."""


def contact_groups(m: mujoco.MjModel) -> tuple[list[str], np.ndarray, list[np.ndarray]]:
    """The collision functions' names, each contact's function index (in MJX's contact order) and each
    function's geom pairs: MJX emits contacts function by function, `ncon` per pair, in this order."""
    names, contact_group, pairs = [], [], []
    for i, (key, group) in enumerate(collision_driver._geom_groups(m).items()):
        ncon = collision_driver._COLLISION_FUNC[key.types].ncon
        names.append("-".join(mujoco.mjtGeom(t).name[len("mjGEOM_"):].lower() for t in key.types))
        contact_group += [i] * (ncon * len(group))
        pairs.append(np.array([(g1, g2) for g1, g2, _ in group]))
    return names, np.array(contact_group), pairs


def usage(model, data, contact_group, pairs, num_groups):
    """Per collision function: pairs whose bounding spheres overlap, and contacts that touch (dist < 0); and
    the touching contacts in all."""
    touching = jax.ops.segment_sum((data._impl.contact.dist < 0).astype(jnp.int32), contact_group, num_groups)
    overlap = []
    for p in pairs:
        gap = (jnp.linalg.norm(data.geom_xpos[p[:, 0]] - data.geom_xpos[p[:, 1]], axis=-1)
               - model.geom_rbound[p[:, 0]] - model.geom_rbound[p[:, 1]])
        overlap.append(jnp.sum(gap <= 0, dtype=jnp.int32))
    return jnp.stack(overlap), touching, touching.sum(-1, dtype=jnp.int32)


def make_hold(env, physics_steps, track):
    """Every goal set up exactly and held (table out of reach): per env, the velocities after the first physics
    step, the object's final pose in the palm frame and, with `track` = (contact_group, pairs, k), the most
    overlapping pairs and touching contacts."""
    @jax.jit
    @jax.vmap
    def hold(key, goal, hand_joints, hold_ctrl):
        placed, model = env.goal_grasp_in_air(env.reset(key, goal=goal), hand_joints, hold_ctrl)
        d = placed.data
        k = track[2] if track else 0

        def body(carry, _):
            d, worst = carry
            d = E.mjx.step(model, d)
            if track:
                worst = jax.tree_util.tree_map(jnp.maximum, worst, usage(model, d, *track))
            return (d, worst), ()

        zero = (jnp.zeros(k, jnp.int32), jnp.zeros(k, jnp.int32), jnp.zeros((), jnp.int32))
        first = E.mjx.step(model, d).qvel
        d, worst = jax.lax.scan(body, (d, zero), None, length=physics_steps)[0]
        d = E.mjx.kinematics(model, d)
        return worst, first, env.to_palm(d, *env.object_pose(d))

    return hold


def make_rollout(env, num_envs, steps, track):
    """Random actions from the reset distribution: the final joint positions and, with `track`, the most
    overlapping pairs and touching contacts per env."""
    @jax.jit
    def rollout(key):
        keys = jax.random.split(key, num_envs + 1)
        goals = jax.random.randint(keys[0], (num_envs,), 0, env.tasks.num_goals)
        state = jax.vmap(lambda k, g: env.reset(k, goal=g))(keys[1:], goals)
        k = track[2] if track else 0

        def body(carry, k_act):
            s, worst = carry
            a = jax.random.uniform(k_act, (num_envs, E.ACTION_DIM), minval=-1, maxval=1)
            s = jax.vmap(env.step)(s, a)
            if track:
                model = jax.vmap(env.physics_model)(s.info["object"], s.info["mass"])
                now = jax.vmap(usage, in_axes=(0, 0, None, None, None))(model, s.data, *track)
                worst = jax.tree_util.tree_map(jnp.maximum, worst, now)
            return (s, worst), s.done

        zero = (jnp.zeros((num_envs, k), jnp.int32), jnp.zeros((num_envs, k), jnp.int32),
                jnp.zeros(num_envs, jnp.int32))
        (s, worst), done = jax.lax.scan(body, (state, zero), jax.random.split(keys[0], steps))
        return worst, s.data.qpos, jnp.any(done, axis=0)

    return rollout


def quantiles(x: np.ndarray) -> dict:
    return {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}


def main(args: Args) -> dict:
    if args.x64 and args.envs:
        raise ValueError("--x64 compares the grasps only (env.step's physics loop is not float64-clean in MJX); "
                         "add --envs 0")
    data, _ = build.load(args.data)
    tasks = tasks_from_dataset(data)
    nb, nc = tasks.box_size.shape[1], tasks.capsule_size.shape[1]
    config = E.EnvConfig(resample_goal=False)
    # usage is measured with every contact; the scene's cap is then checked against it
    env = E.PregraspEnv(tasks, config, mj_model=E.scene.build_model(nb, nc, max_contact_points=0))
    capped = E.PregraspEnv(tasks, config)
    names, contact_group, pairs = contact_groups(env.mj_model)
    if contact_group.size != env._home_data._impl.contact.dist.shape[0]:
        raise RuntimeError("MJX's contact layout is not the one this script assumes; update contact_groups")
    track = (jnp.asarray(contact_group), pairs, len(names))
    physics_steps = int(round(args.hold_s / env.mj_model.opt.timestep))

    goals = data.goals
    t0 = time.time()
    hold, hold_capped = make_hold(env, physics_steps, track), make_hold(capped, physics_steps, None)
    grasp = collections.defaultdict(list)
    for start in range(0, data.num_goals, args.batch):
        n = min(args.batch, data.num_goals - start)
        ids = np.resize(np.arange(start, start + n), args.batch)
        inputs = (jax.random.split(jax.random.PRNGKey(start), args.batch), jnp.asarray(ids),
                  jnp.asarray(goals["hand_joints"][ids]), jnp.asarray(goals["hold_ctrl"][ids]))
        (o, t, total), qvel, pose = hold(*inputs)
        _, qvel_capped, pose_capped = hold_capped(*inputs)
        for name, v in (("overlap", o), ("touching", t), ("total", total),
                        ("dqvel", jnp.max(jnp.abs(qvel - qvel_capped), axis=-1)),
                        ("dpos", jnp.linalg.norm(pose[0] - pose_capped[0], axis=-1)),
                        ("drot", orientation_distance(pose[1], pose_capped[1]))):
            grasp[name].append(np.asarray(v)[:n])
        print(f"grasps {start + n}/{data.num_goals} ({time.time() - t0:.0f} s)", flush=True)
    o, t, total, dqvel, dpos, drot = (np.concatenate(grasp[n])
                                      for n in ("overlap", "touching", "total", "dqvel", "dpos", "drot"))
    rollouts, ro, rt, rtotal, dq, same = None, np.full((1, len(names)), -1), np.full((1, len(names)), -1), -1, 0, 0
    if args.envs:
        (ro, rt, rtotal), qpos, reset = make_rollout(env, args.envs, args.steps, track)(jax.random.PRNGKey(1))
        _, qpos_capped, reset_capped = make_rollout(capped, args.envs, args.steps, None)(jax.random.PRNGKey(1))
        ro, rt, rtotal = np.asarray(ro), np.asarray(rt), int(np.max(rtotal))
        # envs that reset on both sides start over at the same pose; compare the others
        same = ~np.asarray(reset | reset_capped)
        dq = float(np.abs(np.asarray(qpos) - np.asarray(qpos_capped))[same].max()) if same.any() else float("nan")
        same = int(same.sum())
        rollouts = {"envs": args.envs, "steps": args.steps,
                    "max_overlapping_pairs": dict(zip(names, ro.max(0).tolist(), strict=True)),
                    "max_touching": dict(zip(names, rt.max(0).tolist(), strict=True)),
                    "max_touching_total": rtotal, "compared_envs": same, "capped_vs_all_max_qpos_diff": dq}
    cap = E.scene.MAX_CONTACT_POINTS
    report = {"max_contact_points": cap, "x64": args.x64,
              "candidate_pairs": {n: len(p) for n, p in zip(names, pairs, strict=True)},
              "contacts": {n: int((contact_group == i).sum()) for i, n in enumerate(names)},
              "grasps": {"goals": data.num_goals, "hold_s": args.hold_s,
                         "max_overlapping_pairs": dict(zip(names, o.max(0).tolist(), strict=True)),
                         "max_touching": dict(zip(names, t.max(0).tolist(), strict=True)),
                         "max_touching_total": int(total.max()),
                         "p99_touching_total": float(np.percentile(total, 99)),
                         "capped_vs_all_first_step_max_qvel_diff": float(dqvel.max()),
                         "capped_vs_all_object_pos_diff_m": quantiles(dpos),
                         "capped_vs_all_object_rot_diff_rad": quantiles(drot)},
              "rollouts": rollouts,
              **stamp()}
    print(f"{'function':<16}{'pairs':>6}{'contacts':>9}{'overlap: grasp':>16}{'rollout':>8}"
          f"{'touching: grasp':>17}{'rollout':>8}")
    for i, n in enumerate(names):
        print(f"{n:<16}{len(pairs[i]):>6}{(contact_group == i).sum():>9}{o.max(0)[i]:>16}{ro.max(0)[i]:>8}"
              f"{t.max(0)[i]:>17}{rt.max(0)[i]:>8}")
    print(f"touching contacts in one env, most at once: grasps {int(total.max())}, rollouts {rtotal} "
          f"(of {contact_group.size}; the scene keeps {cap})")
    print(f"capped ({cap}) against all contacts: velocities after one physics step differ by at most "
          f"{dqvel.max():.2e}; after {args.hold_s} s the held object's pose differs by (median, 99th percentile, "
          f"max) {np.percentile(dpos, 50) * 1e3:.4f}, {np.percentile(dpos, 99) * 1e3:.3f}, {dpos.max() * 1e3:.3f} mm "
          f"and {np.percentile(drot, 50):.5f}, {np.percentile(drot, 99):.4f}, {drot.max():.4f} rad", end="")
    print(f"; rollout joint positions by at most {dq:.2e} after {args.steps} steps ({same} envs that did not reset)"
          if args.envs else " (no rollouts, -1 above)")
    write_report(args.out, report)
    return report


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    jax.config.update("jax_enable_x64", cli_args.x64)
    common.enable_compilation_cache()
    main(cli_args)
