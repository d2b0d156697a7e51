"""env.py with impl="warp" (MuJoCo Warp through MJX): the physics tests of test_env.py on the Warp backend, which
also runs on a CPU. Skipped where warp-lang is not installed (`pip install -e ".[warp]"`); CI does not install
it (its wheel is about 150 MB and its kernels take minutes to build on a CPU)."""

from __future__ import annotations

import copy

import jax
import numpy as np
import pytest
import test_env as T
from conftest import BATCH

import env as E

pytest.importorskip("warp", reason="warp-lang is not installed: pip install -e '.[warp]'")


@pytest.fixture(scope="module")
def warp_env(tasks):
    return E.PregraspEnv(tasks, E.EnvConfig(impl="warp", warp_envs=BATCH))


@pytest.fixture(scope="module")
def warp_fns(warp_env):
    return {"reset": jax.jit(jax.vmap(lambda key, goal=None: warp_env.reset(key, goal=goal))),
            "step": jax.jit(jax.vmap(warp_env.step))}


def test_warp_buffers_hold_every_envs_contacts(warp_env):
    """MuJoCo Warp's contact buffer is one for the whole vmapped batch: the env sizes it for warp_envs envs at
    the scene's cap each (MuJoCo Warp's default leaves room for 48 contacts in all)."""
    contacts = warp_env._home_data._impl.contact__dist.shape[0]
    assert contacts == BATCH * E.scene.MAX_CONTACT_POINTS
    with pytest.raises(ValueError, match="warp_envs"):
        E.PregraspEnv(warp_env.tasks, E.EnvConfig(impl="warp", warp_envs=0), mj_model=warp_env.mj_model)


def test_warp_reset_step_shapes_and_finite(warp_env, warp_fns):
    T.test_reset_step_shapes_and_finite(warp_env, warp_fns)


def test_warp_objects_differ_per_env_and_come_to_rest(warp_env, warp_fns):
    T.test_objects_differ_per_env_and_come_to_rest(warp_env, warp_fns)


def test_warp_rest_poses_match_the_jax_backend(env, fns, warp_env, warp_fns):
    """The same resets and 1 s at rest on both backends: the robot holds the same pose and each object comes to
    rest at the same height; where it lands, after tumbling from a random orientation, agrees to a few mm."""
    goals = jax.numpy.array([0, 1, 3, 5])  # block, can, mug, bar
    ends = []
    for f in (fns, warp_fns):
        state = f["reset"](T._keys(5), goals)
        for _ in range(30):
            state = f["step"](state, T._zeros())
        ends.append(np.asarray(state.data.qpos))
    jax_q, warp_q = ends
    o = env._obj_qpos
    np.testing.assert_allclose(warp_q[:, :o], jax_q[:, :o], atol=1e-4)  # arm and hand joints
    np.testing.assert_allclose(warp_q[:, o + 2], jax_q[:, o + 2], atol=1e-3)  # object heights
    np.testing.assert_allclose(warp_q[:, o:o + 2], jax_q[:, o:o + 2], atol=5e-3)


def test_warp_ik_reaches_commanded_palm_pose(warp_env, warp_fns):
    T.test_ik_reaches_commanded_palm_pose(warp_env, warp_fns)


def test_warp_nan_or_diverged_state_is_reset_and_counted(warp_fns):
    T.test_nan_or_diverged_state_is_reset_and_counted(warp_fns)


def test_warp_goal_round_trip_holds(warp_env, warp_fns, tiny_data):
    T.test_goal_round_trip_holds_in_mjx(warp_env, warp_fns, tiny_data)


def test_warp_rotated_anisotropic_inertia_matches_jax(env, fns, warp_env, warp_fns):
    """An object with a toothbrush's principal moments (1:125) about rotated axes: MuJoCo Warp keeps the
    off-diagonal terms of its mass-matrix block (scene.TEMPLATE_IQUAT), so its first physics step from rest on
    the table is finite and gives MJX-JAX's velocities."""
    obj = 5  # the bar, goal 5
    iquat = np.array([0.5068, 0.4931, 0.4931, 0.5068])
    tasks = env.tasks.replace(inertia=env.tasks.inertia.at[obj].set(np.array([4.24e-5, 4.23e-5, 3.4e-7]) * 5.8),
                              iquat=env.tasks.iquat.at[obj].set(iquat / np.linalg.norm(iquat)))
    velocities = []
    for e, f in ((env, fns), (warp_env, warp_fns)):
        other = copy.copy(e)
        other.tasks = tasks  # physics_model reads the task set when traced
        state = f["reset"](T._keys(9), jax.numpy.full((BATCH,), obj))
        step = jax.jit(jax.vmap(lambda s, e=other: E.mjx.step(e.physics_model(s.info["object"], s.info["mass"]),
                                                             s.data)))
        velocities.append(np.asarray(step(state).qvel))
    assert np.isfinite(velocities[1]).all()
    np.testing.assert_allclose(velocities[1], velocities[0], atol=1e-3)


def test_warp_solver_iteration_warnings_are_quiet(warp_env):
    """MuJoCo Warp prints a line whenever an env of a step reaches the solver's iteration cap, as the scene's 6
    iterations do under random actions (25 lines in 40 steps of 64 envs of the default data set, none with the
    flags below); the env's model leaves those out and keeps the warnings of buffer overflows."""
    from mujoco import mjx
    from mujoco.mjx.third_party.mujoco_warp import OverflowType

    iterations = int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    assert int(mjx.put_model(warp_env.mj_model, impl="warp").opt._impl.warn_overflow) & iterations  # the default
    flags = int(warp_env.mjx_model.opt._impl.warn_overflow)
    assert not flags & iterations
    assert flags & int(OverflowType.NEFC) and flags & int(OverflowType.NARROWPHASE)
