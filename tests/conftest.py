"""Shared fixtures: one tiny task set and one compiled env for the whole test session.

Compiling MJX programs for the arm + hand scene takes about a minute on a CPU, so every test reuses the
same jitted reset/step (one batch size, one config) and JAX's persistent compilation cache keeps them
between runs.
"""

from __future__ import annotations

import os
import pathlib

import jax
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
jax.config.update("jax_compilation_cache_dir", os.environ.get("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".jax_cache")))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

import env as E  # noqa: E402
from assets import objects  # noqa: E402

BATCH = 4  # every batched test uses this many envs, so that one compiled program serves all


@pytest.fixture(scope="session")
def tasks():
    objs = objects.primitive_objects()
    g = len(objs)
    # placeholder goals (one per object) for physics tests; goal-driven tests build their own
    return E.make_task_set(objs, np.arange(g), np.tile([0.0, -0.05, 0.07], (g, 1)),
                           np.tile([1.0, 0, 0, 0], (g, 1)), np.zeros((g, 18)))


@pytest.fixture(scope="session")
def env(tasks):
    return E.PregraspEnv(tasks)


@pytest.fixture(scope="session")
def fns(env):
    """Jitted, vmapped reset (keys, or keys and goals) and step of the session env."""
    return {"reset": jax.jit(jax.vmap(env.reset)), "step": jax.jit(jax.vmap(env.step))}
