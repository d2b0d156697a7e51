"""env.py: reset/step under jit, per-env objects, IK, distances, robustness (CPU, BATCH envs)."""

from __future__ import annotations

import dataclasses
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import BATCH

import common
import env as E
import mutual_reward
from assets import objects, scene
from assets.rotations import orientation_distance, quat_canonical, quat_conj, quat_from_rotvec, quat_mul, quat_to_mat
from assets.tasks import make_task_set


def _keys(seed, n=BATCH):
    return jax.random.split(jax.random.PRNGKey(seed), n)


def _zeros():
    return jnp.zeros((BATCH, E.ACTION_DIM))


def test_reset_step_shapes_and_finite(env, fns):
    state = fns["reset"](_keys(0))
    assert state.obs["teacher"].shape == (BATCH, E.TEACHER_OBS_DIM)
    assert state.obs["student"].shape == (BATCH, E.STUDENT_OBS_DIM)
    assert state.obs["bbox"].shape == (BATCH, 6)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (BATCH, E.ACTION_DIM), minval=-1, maxval=1)
    for _ in range(5):
        state = fns["step"](state, actions)
    for leaf in jax.tree_util.tree_leaves(state.obs) + [state.reward, state.data.qpos, state.data.qvel]:
        assert bool(jnp.all(jnp.isfinite(leaf)))
    assert state.reward.shape == (BATCH,) and state.done.shape == (BATCH,)
    assert np.all(np.asarray(state.info["step"]) == 5)
    # the student's vector is a subset of what the teacher sees: base pose, arm and hand joints, goal, hand targets
    t, s = np.asarray(state.obs["teacher"]), np.asarray(state.obs["student"])
    np.testing.assert_allclose(s[:, :13], t[:, :13])  # base pos, base quat, arm joints
    np.testing.assert_allclose(s[:, 13:37], t[:, 19:43])  # hand joints
    np.testing.assert_allclose(s[:, 51:69], t[:, 172:190])  # goal finger joints: the end of the paper's 69
    np.testing.assert_allclose(s[:, 69:], t[:, 208:])  # the hand actuators' targets
    # after the paper's 208: the hand actuators' targets, scaled to [-1, 1] by the actuators' ranges
    lo, hi = (np.asarray(r) for r in env.mj_model.actuator_ctrlrange[6:].T)
    np.testing.assert_allclose(t[:, 208:], 2 * (np.asarray(state.info["hand_target"]) - lo) / (hi - lo) - 1,
                               rtol=1e-5, atol=1e-6)
    # observed quaternions have w >= 0 (student: base, object w.r.t. palm, goal; teacher: the fingertips too)
    assert np.all(s[:, [3, 40, 47]] >= 0) and np.all(t[:, 3] >= 0) and np.all(t[:, 82:102:4] >= 0)
    # the teacher's parts a student may read beside its own vector (students.TEACHER_PARTS)
    import students

    parts = students.TEACHER_PARTS
    np.testing.assert_allclose(t[:, parts["arm_v"]], E.VELOCITY_SCALE * np.asarray(state.data.qvel[:, :6]), atol=1e-5)
    np.testing.assert_allclose(t[:, parts["errors"][:3]], t[:, 158:161] - s[:, 37:40], atol=1e-5)  # goal - object
    np.testing.assert_allclose(np.linalg.norm(t[:, parts["errors"][3:7]], axis=1), 1.0, atol=1e-5)  # a quaternion
    assert len(parts["hand_v"]) == len(parts["errors"][7:]) + 6 == 24 and len(parts["object_v"]) == 6


def test_point_cloud_is_placed_by_the_observed_pose(env, tasks, fns):
    """EnvConfig.point_cloud adds, through env.observations, the object's points placed by its observed pose in
    the palm frame (without noise, the true pose); it leaves the step's program as it is."""
    cloud = E.PregraspEnv(tasks, dataclasses.replace(env.config, point_cloud=True), mj_model=env.mj_model)
    assert cloud.program_key() == env.program_key()
    state = fns["reset"](_keys(0))
    assert env.observations(state) is state.obs and "points" not in state.obs
    points = np.asarray(cloud.observations(state)["points"])
    pos, quat = jax.vmap(lambda d: env.to_palm(d, *env.object_pose(d)))(state.data)
    rot = np.asarray(jax.vmap(quat_to_mat)(quat))
    expected = np.einsum("bpj,bij->bpi", np.asarray(tasks.points)[np.asarray(state.info["object"])], rot)
    np.testing.assert_allclose(points, expected + np.asarray(pos)[:, None], atol=1e-5)


def test_objects_differ_per_env_and_come_to_rest(env, fns):
    """Block, ball, knife and bar in one batch: each comes to rest on the table at the height its own
    geometry gives (so the batched sizes are honoured), and the four heights differ."""
    goals = jnp.array([0, 2, 4, 5])  # goal i is on object i: block, ball, knife, bar
    state = fns["reset"](_keys(2), goals)
    for _ in range(60):  # 2 s
        state = fns["step"](state, _zeros())
    z = np.asarray(state.data.qpos[:, env._obj_qpos + 2])
    quat = state.data.qpos[:, env._obj_qpos + 3:env._obj_qpos + 7]
    expected = scene.TABLE_TOP_Z + np.asarray(jax.vmap(env._lowest_point)(state.info["object"], quat))
    np.testing.assert_allclose(z, expected, atol=0.004)
    assert np.all(np.linalg.norm(np.asarray(state.data.qvel[:, env._obj_dof:env._obj_dof + 3]), axis=1) < 0.02)
    assert np.all(np.asarray(state.done) == 0)
    assert np.diff(np.sort(z)).min() > 0.003, z  # four objects, four rest heights


def test_ik_reaches_commanded_palm_pose(env, fns):
    """100 random commanded deltas of up to 1 cm and 0.05 rad in free space: the palm lands within 2 mm
    and 0.02 rad of the target (the hand base's commanded motion carried to the palm)."""
    rng = np.random.default_rng(0)
    pos_err, rot_err = [], []
    for trial in range(100 // BATCH):
        state = fns["reset"](_keys(100 + trial), jnp.array([0, 2, 0, 2]))  # block and ball: well clear of the hand
        move = rng.uniform(-1, 1, (BATCH, 3))
        move *= rng.uniform(0, 0.01, (BATCH, 1)) / np.linalg.norm(move, axis=1, keepdims=True)
        turn = rng.uniform(-1, 1, (BATCH, 3))
        turn *= rng.uniform(0, 0.05, (BATCH, 1)) / np.linalg.norm(turn, axis=1, keepdims=True)
        action = np.zeros((BATCH, E.ACTION_DIM))
        action[:, :3] = move / (E.BASE_SPEED * env.dt)
        action[:, 3:6] = turn / (E.BASE_ANGULAR_SPEED * env.dt)
        d = state.data
        base_pos, base_quat = d.site_xpos[:, env._base_site], d.xquat[:, env._base_body]
        palm_pos, palm_quat = jax.vmap(env.palm_pose)(d)
        # palm target: the rigid base->palm transform applied to the commanded base pose
        rel_pos = jnp.einsum("bji,bj->bi", quat_to_mat(base_quat), palm_pos - base_pos)
        rel_quat = quat_mul(quat_conj(base_quat), palm_quat)
        target_base_quat = quat_mul(quat_from_rotvec(jnp.asarray(turn)), base_quat)
        target_pos = base_pos + move + jnp.einsum("bij,bj->bi", quat_to_mat(target_base_quat), rel_pos)
        target_quat = quat_mul(target_base_quat, rel_quat)
        state = fns["step"](state, jnp.asarray(action, jnp.float32))
        for _ in range(20):
            state = fns["step"](state, _zeros())
        d = state.data
        palm_pos, palm_quat = jax.vmap(env.palm_pose)(d)
        pos_err.append(np.linalg.norm(np.asarray(palm_pos - target_pos), axis=1))
        rot_err.append(np.asarray(orientation_distance(palm_quat, target_quat)))
    pos_err, rot_err = np.concatenate(pos_err), np.concatenate(rot_err)
    assert pos_err.max() < 0.002, pos_err.max()
    assert rot_err.max() < 0.02, rot_err.max()


def _np_geodesic(q1, q2):
    """Angle of R1^T R2 from rotation matrices, a reference independent of the quaternion formula."""
    def mat(q):
        w, x, y, z = q
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return np.arccos(np.clip((np.trace(mat(q1).T @ mat(q2)) - 1) / 2, -1, 1))


def test_distances_and_success_match_numpy():
    rng = np.random.default_rng(1)
    n = 256
    q1 = rng.normal(size=(n, 4))
    q1 /= np.linalg.norm(q1, axis=1, keepdims=True)
    small = rng.normal(size=(n, 3)) * rng.uniform(0, 0.2, (n, 1))
    q2 = np.array(quat_mul(quat_from_rotvec(jnp.asarray(small)), jnp.asarray(q1)))
    q2[::2] = rng.normal(size=(n // 2, 4))
    q2 /= np.linalg.norm(q2, axis=1, keepdims=True)
    p1 = rng.normal(size=(n, 3)) * 0.02
    p2 = p1 + rng.normal(size=(n, 3)) * rng.uniform(0, 0.01, (n, 1))
    j1 = rng.normal(size=(n, 18)) * 0.5
    j2 = j1 + rng.normal(size=(n, 18)) * rng.uniform(0, 0.08, (n, 1))
    dp, do, dj = (np.asarray(x) for x in E.distances(p1, q1, j1, p2, q2, j2))
    np.testing.assert_allclose(dp, np.linalg.norm(p1 - p2, axis=1), rtol=1e-5)
    np.testing.assert_allclose(do, [_np_geodesic(a, b) for a, b in zip(q1, q2, strict=True)], atol=2e-3)
    np.testing.assert_allclose(dj, np.linalg.norm(j1 - j2, axis=1), rtol=1e-5)
    ok = np.asarray(E.is_success(dp, do, dj))
    np.testing.assert_array_equal(ok, (dp <= 0.01) & (do <= 0.1) & (dj <= 0.2))
    assert ok.any() and not ok.all()
    # the orientation distance ignores the quaternion's sign (q and -q are one rotation)
    np.testing.assert_allclose(np.asarray(orientation_distance(q1, -q1)), 0.0, atol=2e-3)
    c = np.asarray(quat_canonical(q1))
    assert np.all(c[:, 0] >= 0) and np.allclose(np.abs(np.sum(c * q1, axis=1)), 1.0, atol=1e-6)


def test_nan_or_diverged_state_is_reset_and_counted(fns):
    state = fns["reset"](_keys(3))
    bad = state.data.qvel.at[1, 0].set(jnp.nan).at[2, 7].set(1e6)  # env 2: diverged, still finite
    state = state.replace(data=state.data.replace(qvel=bad))
    last_obs = state.obs["teacher"][1]
    state = fns["step"](state, _zeros())
    assert np.asarray(state.metrics["nan_reset"]).tolist() == [0, 1, 1, 0]
    # its time-out bootstraps from the observation it acted on, not from a made-up one
    np.testing.assert_array_equal(np.asarray(state.info["final_obs"]["teacher"][1]), np.asarray(last_obs))
    assert np.asarray(state.info["nan_resets"]).tolist() == [0, 1, 1, 0]
    assert float(state.done[1]) == 1.0 and float(state.info["truncation"][1]) == 1.0
    assert bool(jnp.all(jnp.isfinite(state.data.qvel))) and bool(jnp.all(jnp.isfinite(state.obs["teacher"])))
    assert int(state.info["step"][1]) == 0  # that env starts over
    state = fns["step"](state, _zeros())
    assert bool(jnp.all(jnp.isfinite(state.data.qpos)))


def test_object_off_the_table_ends_the_episode_as_a_fall(env, fns):
    state = fns["reset"](_keys(4))
    a = env._obj_qpos
    qpos = state.data.qpos
    qpos = qpos.at[1, a:a + 3].set(jnp.array([0.0, 0.0, env.table_top - 0.2]))  # below the table top
    qpos = qpos.at[2, a:a + 3].set(jnp.array([2.0, 0.0, env.table_top + 0.1]))  # beside the table, launched
    qpos = qpos.at[3, a:a + 3].set(jnp.array([0.0, 0.0, env.table_top + 3.0]))  # high above it
    state = fns["step"](state.replace(data=state.data.replace(qpos=qpos)), _zeros())
    assert np.asarray(state.metrics["fell"]).tolist() == [0, 1, 1, 1]
    assert np.asarray(state.done).tolist() == [0, 1, 1, 1]
    assert np.asarray(state.info["truncation"]).tolist() == [0, 0, 0, 0]  # a fall has no future to bootstrap


def test_bad_arguments_get_one_clear_error(env, tasks):
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="shape"):
        env.step(state, jnp.zeros(25))
    with pytest.raises(ValueError, match="goal set is empty"):
        E.PregraspEnv(tasks, goal_ids=[], mj_model=env.mj_model)
    with pytest.raises(ValueError, match="out of range"):
        E.PregraspEnv(tasks, goal_ids=[99], mj_model=env.mj_model)
    with pytest.raises(ValueError, match="names object"):
        make_task_set(objects.primitive_objects()[:1], [3], [[0, 0, 0]], [[1, 0, 0, 0]], [np.zeros(18)])
    with pytest.raises(ValueError, match="empty"):
        make_task_set([], [], np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 18)))
    with pytest.raises(ValueError, match="reward"):
        E.PregraspEnv(tasks, E.EnvConfig(reward="max"), mj_model=env.mj_model)
    for bad in (dict(action_rate_coef=-0.1), dict(action_rate_coef=np.nan), dict(finger_action_scale=0.0)):
        with pytest.raises(ValueError, match="action_rate_coef must be finite and >= 0"):
            E.PregraspEnv(tasks, E.EnvConfig(**bad), mj_model=env.mj_model)
    with pytest.raises(ValueError, match="max_contact_points"):
        scene.build_spec(max_contact_points=-1)


def test_the_robot_touches_the_table_plane_or_with_robot_table_box_the_table_box():
    """The palm 3 cm below the top, 12 cm beyond the table's +y edge: under the plane (ours) the hand touches
    it; with the box (the authors' scene) it is free there, and pressed onto the top it touches the box."""
    for mode in scene.ROBOT_TABLES:
        m = scene.build_model(robot_table=mode)
        d = mujoco.MjData(m)
        table = {m.geom("table").id: "table", m.geom("table_plane").id: "table_plane"}
        touched = []
        for pos in ((-0.1, 0.52, scene.TABLE_TOP_Z - 0.03), (-0.1, 0.0, scene.TABLE_TOP_Z + 0.02)):
            d.qpos[:] = m.qpos0
            d.qpos[:6] = scene.solve_arm_ik(m, np.asarray(pos), scene.HOME_PALM_MAT)
            adr = m.jnt_qposadr[m.body("object").jntadr[0]]
            d.qpos[adr:adr + 3] = (0.3, 0.3, 1.5)  # the object out of the way
            mujoco.mj_forward(m, d)
            touched.append({table.get(g) for c in d.contact[:d.ncon] for g in (c.geom1, c.geom2)} - {None})
        assert touched == ([{"table_plane"}, {"table_plane"}] if mode == "plane" else [set(), {"table"}])
    with pytest.raises(ValueError, match="robot_table must be one of"):
        scene.build_spec(robot_table="floor")


def test_the_solver_gets_at_most_the_scenes_contact_cap(env):
    """MJX sizes its contact list from the model: the scene's cap, where the candidate pairs emit more."""
    capped = E.mjx.make_data(env.mj_model)._impl.contact.dist.shape[0]
    every = E.mjx.make_data(scene.build_model(max_contact_points=0))._impl.contact.dist.shape[0]
    assert capped == scene.MAX_CONTACT_POINTS < every


def test_the_object_template_keeps_a_full_mass_matrix_block(env):
    """The per-env inertias are anisotropic about rotated axes, so the object's 6 x 6 block of M must not be
    stored as a diagonal (what MuJoCo does for a "simple" body; MuJoCo Warp lays M out from that sparsity)."""
    m = env.mj_model
    dofs = slice(env._obj_dof, env._obj_dof + 6)
    assert m.body_simple[env._obj_body] == 0
    np.testing.assert_array_equal(m.M_rownnz[dofs], np.arange(1, 7))


def test_goal_round_trip_holds_in_mjx(env, fns, tiny_data):
    """A validated goal, set up exactly: the hand at the goal's joints and the object at the goal's pose
    w.r.t. the palm give distances of about zero and success; with the table removed, the grasp (servos at
    the goal's hold targets) holds the object for 1 s of MJX simulation with the arm at its start pose."""
    from conftest import NUM_PRIMITIVES

    n = min(BATCH, tiny_data.num_goals)
    assert n >= 1, "the tiny data set has no goals"
    goal_ids = np.arange(n) % tiny_data.num_goals
    pick = lambda a: jnp.asarray(np.resize(a[goal_ids], (BATCH, *a.shape[1:])))  # noqa: E731
    hand_joints, hold = pick(tiny_data.goals["hand_joints"]), pick(tiny_data.goals["hold_ctrl"])
    obj = tiny_data.goals["object_id"][np.resize(goal_ids, BATCH)]
    mass = jnp.asarray(np.clip([tiny_data.objects[o].mass for o in obj], 0.05, 0.5), jnp.float32)
    state = fns["reset"](_keys(7), jnp.asarray(np.resize(goal_ids, BATCH) + NUM_PRIMITIVES))

    @jax.jit
    @jax.vmap
    def place(state, hand_joints, hold, mass):
        placed, model = env.goal_grasp_in_air(state.replace(info=dict(state.info, mass=mass)), hand_joints, hold)
        rel0 = env.to_palm(placed.data, *env.object_pose(placed.data))
        return placed.metrics, model, placed.data, rel0

    @jax.jit
    @jax.vmap
    def drift(model, data, rel0):
        data = E.mjx.kinematics(model, data)
        rel1 = env.to_palm(data, *env.object_pose(data))
        return jnp.linalg.norm(rel1[0] - rel0[0]), orientation_distance(rel1[1], rel0[1])

    # 1 s of physics, one compiled step dispatched from Python
    step = jax.jit(jax.vmap(E.mjx.step))
    metrics, model, data, rel0 = place(state, hand_joints, hold, mass)
    for _ in range(int(round(1.0 / env.mj_model.opt.timestep))):
        data = step(model, data)
    drift_pos, drift_rot = drift(model, data, rel0)
    np.testing.assert_array_less(np.asarray(metrics["dist/pos"]), 1e-4)
    np.testing.assert_array_less(np.asarray(metrics["dist/ori"]), 1e-3)
    np.testing.assert_array_less(np.asarray(metrics["dist/joint"]), 1e-4)
    success = E.is_success(metrics["dist/pos"], metrics["dist/ori"], metrics["dist/joint"])
    assert np.all(np.asarray(success))
    print("MJX hold drift (m, rad):", np.asarray(drift_pos).round(4), np.asarray(drift_rot).round(3))
    np.testing.assert_array_less(np.asarray(drift_pos), 0.01)
    np.testing.assert_array_less(np.asarray(drift_rot), 0.1)


def test_settings_are_data_of_the_compiled_programs(env, tasks, fns):
    """Envs that differ only in success thresholds, observation noise, reward kind and action-rate weight lower to
    the same reset (settings passed in) and step programs, so Table V's cells, PPO-Sum and smoothed teachers share
    one compilation; the settings act and stay through resets."""
    noisy = E.PregraspEnv(tasks, E.EnvConfig(obs_noise_pos_cm=5.0, obs_noise_rot_deg=5.0, pos_threshold=0.5,
                                             reward="sum", action_rate_coef=0.5), mj_model=env.mj_model)
    assert float(env.settings.action_rate_coef) == 0.0 and float(noisy.settings.action_rate_coef) == 0.5
    assert int(env.settings.reward) == mutual_reward.KINDS.index("mutual")
    assert int(noisy.settings.reward) == mutual_reward.KINDS.index("sum")
    np.testing.assert_allclose(np.asarray(noisy.settings.thresholds), [0.5, 0.1, 0.2])
    np.testing.assert_allclose(np.asarray(noisy.settings.obs_noise), [0.05, np.deg2rad(5.0)], rtol=1e-6)

    def reset(e):
        return jax.jit(jax.vmap(lambda k, s: e.reset(k, e.params._replace(settings=s)), in_axes=(0, None)))

    def step(e):
        return jax.jit(jax.vmap(e.step))

    keys = _keys(3)
    env_reset = reset(env)
    assert env_reset.lower(keys, env.settings).as_text() == reset(noisy).lower(keys, noisy.settings).as_text()
    shapes = jax.eval_shape(env_reset, keys, env.settings)
    assert step(env).lower(shapes, _zeros()).as_text() == step(noisy).lower(shapes, _zeros()).as_text()

    clean, seen = env_reset(keys, env.settings), env_reset(keys, noisy.settings)  # the same physics
    np.testing.assert_array_equal(np.asarray(clean.data.qpos), np.asarray(seen.data.qpos))
    assert not np.allclose(np.asarray(clean.obs["student"]), np.asarray(seen.obs["student"]))
    stepped = fns["step"](seen, _zeros())
    np.testing.assert_allclose(np.asarray(stepped.info["params"].settings.thresholds),
                               np.tile([0.5, 0.1, 0.2], (BATCH, 1)))
    rewards = {}
    for kind, state in (("sum", stepped), ("mutual", fns["step"](clean, _zeros()))):  # each as its settings say
        m = state.metrics
        rewards[kind] = mutual_reward.total_reward(m["dist/pos"], m["dist/ori"], m["dist/joint"],
                                                   jnp.zeros((BATCH, 6)), m["success"] > 0, kind=kind)
        np.testing.assert_allclose(np.asarray(state.reward), np.asarray(rewards[kind]), rtol=1e-5)
    assert not np.allclose(np.asarray(rewards["sum"]), np.asarray(rewards["mutual"]))


def test_cpu_compile_flags_only_where_jax_runs_on_the_cpu_alone(monkeypatch):
    """enable_compilation_cache adds common.CPU_XLA_FLAGS to $XLA_FLAGS once when jax may use the CPU alone, and
    leaves the flags of a process that may use an accelerator as they are."""
    if jax.config.jax_platforms:
        pytest.skip("jax_platforms is set for this session; the test sets $JAX_PLATFORMS")
    cache = jax.config.jax_compilation_cache_dir  # unchanged: the session's cache
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")
    common.enable_compilation_cache(cache)
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=1"
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    common.enable_compilation_cache(cache)
    common.enable_compilation_cache(cache)
    assert os.environ["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=1 {common.CPU_XLA_FLAGS}"
    assert jax.config.jax_compilation_cache_dir == cache


def _with_action_rate(state, coef):
    """`state` with per-env action-rate weights `coef` (BATCH,) in its settings: data of the session's step."""
    params = state.info["params"]
    settings = params.settings._replace(action_rate_coef=jnp.asarray(coef, jnp.float32))
    return state.replace(info={**state.info, "params": params._replace(settings=settings)})


def test_action_rate_penalty_weighs_the_change_of_the_executed_action(env, fns):
    """EnvConfig.action_rate_coef (ours), data of the session's compiled step: the reward adds -C ||a_t - a_{t-1}||^2
    over the 26 clipped actions, a_{-1} = 0 at an episode's start (the previous action restarts with it); C = 0 is
    the paper's reward bit for bit; the logged terms add up to the reward and the psi's are the paper's."""
    coef = np.array([0.0, 0.5, 1.0, 2.0], np.float32)
    state = fns["reset"](_keys(11))
    np.testing.assert_array_equal(np.asarray(state.info["prev_action"]), 0.0)
    rng = np.random.default_rng(0)
    a1, a2 = (jnp.asarray(rng.uniform(-1.5, 1.5, (BATCH, E.ACTION_DIM)), jnp.float32) for _ in range(2))
    c1, c2 = np.clip(np.asarray(a1), -1, 1), np.clip(np.asarray(a2), -1, 1)
    paper = fns["step"](state, a1)  # the session env's weight: 0
    s1 = fns["step"](_with_action_rate(state, coef), a1)
    np.testing.assert_array_equal(np.asarray(s1.data.qpos), np.asarray(paper.data.qpos))  # the same physics
    np.testing.assert_allclose(np.asarray(s1.metrics["reward/action_rate"]), -coef * (c1**2).sum(1), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(s1.reward - paper.reward), -coef * (c1**2).sum(1), rtol=1e-4, atol=1e-3)
    assert float(s1.reward[0]) == float(paper.reward[0]) and float(paper.metrics["reward/action_rate"][0]) == 0.0
    s2 = fns["step"](s1, a2)
    change = ((c2 - c1) ** 2).sum(1)
    np.testing.assert_allclose(np.asarray(s2.metrics["reward/action_rate"]), -coef * change, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(s2.metrics["action/change"]), change, rtol=1e-5)
    m = {k: np.asarray(v) for k, v in s2.metrics.items()}
    terms = m["reward/distance"] + m["reward/action_penalty"] + m["reward/bonus"] + m["reward/action_rate"]
    np.testing.assert_allclose(terms, np.asarray(s2.reward), rtol=1e-5, atol=1e-4)
    psi = [eps / (m[f"dist/{d}"] + eps) for d, eps in zip(("pos", "ori", "joint"), mutual_reward.EPS, strict=True)]
    for name, want in zip(("psi_pos", "psi_ori", "psi_joint", "psi_min"), (*psi, np.min(psi, 0)), strict=True):
        np.testing.assert_allclose(m[f"reward/{name}"], want, rtol=1e-5)
    np.testing.assert_allclose(m["reward/action_penalty"], -0.01 * np.linalg.norm(c2[:, :6], axis=1), rtol=1e-5)
    # env 1's episode ends at this step: its next starts against a zero previous action, with its weight kept
    last = s2.replace(info={**s2.info, "step": s2.info["step"].at[1].set(env.config.episode_length - 1)})
    s3 = fns["step"](last, a1)
    assert np.asarray(s3.done).tolist() == [0, 1, 0, 0]
    prev = np.asarray(s3.info["prev_action"])
    np.testing.assert_array_equal(prev[1], 0.0)
    np.testing.assert_array_equal(prev[[0, 2, 3]], c1[[0, 2, 3]])
    np.testing.assert_array_equal(np.asarray(s3.info["params"].settings.action_rate_coef), coef)


def test_a_hand_action_moves_its_targets_by_the_finger_action_scale(env, tasks, fns):
    """A full hand action moves each of the 20 hand targets by finger_action_scale * dt in a step (the authors'
    20 rad/s: 0.667 rad; the session's compiled step), clipped to the actuators' ranges and the action to [-1, 1];
    EnvConfig(finger_action_scale=10) (ours) moves them half as far."""
    state = fns["reset"](_keys(12))
    hand = jnp.asarray([[1.0], [-1.0], [0.5], [2.0]]) * jnp.ones((1, 20))  # env 3's 2.0 is clipped to 1
    stepped = fns["step"](state, jnp.zeros((BATCH, E.ACTION_DIM)).at[:, 6:].set(hand))
    before, after = np.asarray(state.info["hand_target"]), np.asarray(stepped.info["hand_target"])
    lo, hi = (np.asarray(r) for r in env.mj_model.actuator_ctrlrange[6:].T)
    unit = np.clip(np.asarray(hand), -1, 1)
    np.testing.assert_allclose(after, np.clip(before + unit * 20.0 / 30.0, lo, hi), atol=1e-6)
    assert np.sum(np.isclose(np.abs(after - before), 2 / 3, atol=1e-5)) >= 20  # not all of them at a range limit
    slow = E.PregraspEnv(tasks, E.EnvConfig(finger_action_scale=10.0), mj_model=env.mj_model)
    np.testing.assert_allclose(np.asarray(slow.hand_target_after(before, unit)),
                               np.clip(before + unit * 10.0 / 30.0, lo, hi), atol=1e-6)
    assert slow.program_key() != env.program_key()  # a constant of the compiled step, unlike the settings
