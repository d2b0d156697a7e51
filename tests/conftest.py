"""Shared fixtures: one tiny task set and one compiled env for the whole test session (for each worker process
where pytest-xdist runs the modules in parallel: `-n 2 --dist loadfile`, as README and .ci/run do).

Compiling MJX programs for the arm + hand scene takes about a minute on a CPU, so every test reuses the
same jitted reset/step (one batch size, one config) and JAX's persistent compilation cache keeps them
between workers and runs.
"""

from __future__ import annotations

import fcntl
import os
import pathlib

import jax
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering (videos.py); read when mujoco is first imported

import common  # noqa: E402
import env as E  # noqa: E402
import experts  # noqa: E402
from assets import build, dataset, objects  # noqa: E402
from assets.tasks import make_task_set  # noqa: E402

# the persistent cache, and XLA:CPU's faster compiles (common.CPU_XLA_FLAGS), before jax starts its backend
common.enable_compilation_cache(os.environ.get("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".jax_cache")))

BATCH = 4  # every batched test uses this many envs, so that one compiled program serves all
NUM_PRIMITIVES = len(objects.primitive_objects())  # goals 0..5: placeholders on the primitive objects

@pytest.fixture(scope="session")
def tiny_data() -> dataset.Dataset:
    """The `tiny` preset, built once per version of the code that makes it (cached under .test_cache/)."""
    root = ROOT / ".test_cache" / f"tiny-{build.source_digest()}"
    root.parent.mkdir(exist_ok=True)
    with open(root.parent / f"{root.name}.lock", "w") as lock:  # pytest-xdist workers: one builds, the rest wait
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / "meta.json").exists():
            build.build("tiny", root, workers=2, progress=False)
    return dataset.load(root)


@pytest.fixture(scope="session")
def tasks(tiny_data):
    """The primitive objects with one placeholder goal each (goals 0..5, for physics tests), then the tiny
    data set's objects and validated goals (goals 6..)."""
    prims = objects.primitive_objects()
    g = len(prims)
    goals = tiny_data.goals
    return make_task_set(
        prims + list(tiny_data.objects), np.concatenate([np.arange(g), goals["object_id"] + g]),
        np.concatenate([np.tile([0.0, -0.05, 0.07], (g, 1)), goals["obj_pos"]]),
        np.concatenate([np.tile([1.0, 0, 0, 0], (g, 1)), goals["obj_quat"]]),
        np.concatenate([np.zeros((g, 18)), goals["finger_joints"]]))


@pytest.fixture(scope="session")
def env(tasks):
    return E.PregraspEnv(tasks)


@pytest.fixture(scope="session")
def fns(env):
    """Jitted, vmapped reset (keys, or keys and goals) and step of the session env."""
    return {"reset": jax.jit(jax.vmap(lambda key, goal=None: env.reset(key, goal=goal))),
            "step": jax.jit(jax.vmap(env.step))}


def _fake_expert(experts_dir: pathlib.Path, cluster: str, seed: int = 0) -> pathlib.Path:
    """An untrained teacher-observation expert where demos.expert_jobs looks for cluster `cluster`'s (tiny data
    set), saved as ppo_expert.main saves one: config.json and an update-1 checkpoint."""
    import dataclasses

    import orbax.checkpoint as ocp

    import ppo_expert as PE

    args = PE.Args(cluster=cluster, hidden_sizes=(32, 32), seed=seed)
    run = experts_dir / experts.default_out_dir(args, "tiny").name
    run.mkdir(parents=True)
    dataset.write_json(run / "config.json", {"args": dataclasses.asdict(args)})
    state = experts.expert_state_like(E.TEACHER_OBS_DIM, E.ACTION_DIM, (32, 32), key=jax.random.PRNGKey(len(cluster)))
    with ocp.CheckpointManager((run / "checkpoints").resolve()) as mgr:
        common.save_checkpoint(mgr, state, {"update": 1, "env_steps": 0, "obs": "teacher", "obs_dim": E.TEACHER_OBS_DIM,
                                            "action_dim": E.ACTION_DIM, "hidden_sizes": [32, 32], "cluster": cluster})
        mgr.wait_until_finished()
    return run


@pytest.fixture(scope="session")
def fake_expert():
    """_fake_expert(experts_dir, cluster, seed=0) -> its run directory (test_demos.py, test_baselines.py)."""
    return _fake_expert
