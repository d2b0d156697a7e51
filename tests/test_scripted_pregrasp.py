"""benchmarks/scripted_pregrasp.py: the controller's speed limits (--slow scaling or capping its actions)."""

from __future__ import annotations

import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
from conftest import BATCH

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))  # its `record` import
import scripted_pregrasp as SP  # noqa: E402

import demos as D  # noqa: E402


def _actions(env, state, hold, slow, by_state, cap):
    act = lambda s, h: SP.controller(env, h, 0.08, 90, slow, by_state, 0.3, cap)(s)  # noqa: E731
    return np.asarray(jax.jit(jax.vmap(act))(state, hold))


def test_slow_scales_or_caps_the_slide_in_and_close_actions(env, fns):
    state = fns["reset"](jax.random.split(jax.random.PRNGKey(0), BATCH), jnp.arange(BATCH))
    hold = jnp.tile(env._home_ctrl[6:] + 0.5, (BATCH, 1))  # finger targets far from where they are
    slow = 0.1
    # thresholds no state misses: every env slides in and closes, where --slow applies to base and hand
    everywhere = (1e3, 1e3, 1e3)
    scaled = _actions(env, state, hold, slow, everywhere, cap=False)
    capped = _actions(env, state, hold, slow, everywhere, cap=True)
    assert np.abs(scaled).max() <= slow + 1e-6 and np.abs(capped).max() <= slow + 1e-6
    # scaled: slow x the action clipped to [-1, 1]; capped: the action clipped to [-slow, slow]
    np.testing.assert_allclose(capped, np.clip(scaled / slow, -slow, slow), atol=1e-6)
    assert (np.abs(capped) > np.abs(scaled) + 1e-3).any()  # small actions keep their size when capped
    # in the approach (no state aligned) the base runs at full speed either way
    nowhere = (0.0, 0.0, 0.0)
    base = [_actions(env, state, hold, slow, nowhere, cap)[:, :6] for cap in (False, True)]
    np.testing.assert_allclose(base[0], base[1], atol=1e-6)
    assert np.abs(base[0]).max() > slow


def test_noise_sweep_perturbs_only_the_chosen_actions():
    action = jnp.tile(jnp.linspace(-0.9, 0.9, 26), (64, 1))
    key = jax.random.PRNGKey(0)
    np.testing.assert_array_equal(D.perturb(action, 0.0, key, SP.noise_mask("all")), action)
    for on, moved in (("all", slice(None)), ("base", slice(0, 6)), ("hand", slice(6, None))):
        out = np.asarray(D.perturb(action, 0.3, key, SP.noise_mask(on)))
        kept = np.ones(26, bool)
        kept[moved] = False
        np.testing.assert_array_equal(out[:, kept], np.asarray(action)[:, kept])
        assert np.abs(out[:, moved] - np.asarray(action)[:, moved]).mean() > 0.1
        assert np.abs(out).max() <= 1.0
