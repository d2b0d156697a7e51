"""mutual_reward.py against a plain-numpy reference, and the property the paper relies on."""

from __future__ import annotations

import numpy as np
import pytest

import mutual_reward as R


def _np_psi(d, eps):
    return eps / (d + eps)


def _inputs(n=512, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.uniform(0, 0.2, n), rng.uniform(0, np.pi, n), rng.uniform(0, 2.0, n),
            rng.uniform(-1, 1, (n, 6)), rng.uniform(size=n) < 0.1)


def test_rewards_match_numpy():
    p, o, j, a, s = _inputs()
    psi = np.stack([_np_psi(p, 0.01), _np_psi(o, 0.1), _np_psi(j, 0.2)])
    weighted = 3 * psi.sum(0)
    np.testing.assert_allclose(R.sum_distance_reward(p, o, j), weighted, rtol=1e-5)
    np.testing.assert_allclose(R.mutual_distance_reward(p, o, j), psi.min(0) * weighted, rtol=1e-5)
    expect = psi.min(0) * weighted - 0.01 * np.linalg.norm(a, axis=1) + 800 * s
    np.testing.assert_allclose(R.total_reward(p, o, j, a, s), expect, rtol=1e-5, atol=1e-5)
    expect_sum = weighted - 0.01 * np.linalg.norm(a, axis=1) + 800 * s
    np.testing.assert_allclose(R.total_reward(p, o, j, a, s, kind="sum"), expect_sum, rtol=1e-5, atol=1e-5)
    authors = 0.3 * psi.min(0) * (1 / (o + 0.1) + 0.1 / (p + 0.01) + 2 / (j + 0.2))
    expect_authors = authors - 0.01 * np.linalg.norm(a, axis=1) ** 2 + 800 * s
    np.testing.assert_allclose(R.total_reward(p, o, j, a, s, kind="authors"), expect_authors, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(R.normalize(np.array([0.0, 0.01]), 0.01), [1.0, 0.5])


def test_mutual_reward_resists_the_sum_rewards_local_minimum():
    """With the orientation far off, closing the position and joint gaps raises the sum reward a lot and
    the mutual reward hardly at all (Sec. III-B: the sum reward's local minimum)."""
    far = np.pi / 2
    before = dict(pos_dist=0.1, ori_dist=far, joint_dist=1.0)
    after = dict(pos_dist=0.0, ori_dist=far, joint_dist=0.0)
    gain_sum = float(R.sum_distance_reward(**after) - R.sum_distance_reward(**before))
    gain_mutual = float(R.mutual_distance_reward(**after) - R.mutual_distance_reward(**before))
    assert gain_sum > 4.0
    assert gain_mutual < 0.1 * gain_sum


def test_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="unknown reward"):
        R.total_reward(0.0, 0.0, 0.0, np.zeros(6), False, kind="max")


@pytest.mark.parametrize("kind", R.KINDS)
def test_reward_terms_match_numpy_and_add_up_to_the_reward(kind):
    """reward_terms gives psi_p, psi_theta, psi_j, their min, the distance term, the action penalty and the success
    bonus (what env.py logs as reward/<term>); they add up to total_reward bit for bit."""
    p, o, j, a, s = _inputs(seed=1)
    t = R.reward_terms(p, o, j, a, s, kind=kind)
    psi = np.stack([_np_psi(p, 0.01), _np_psi(o, 0.1), _np_psi(j, 0.2)])
    for got, want in zip((t.psi_pos, t.psi_ori, t.psi_joint, t.psi_min), (*psi, psi.min(0)), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-5)
    norm = np.linalg.norm(a, axis=1)
    np.testing.assert_allclose(t.action_penalty, -0.01 * (norm**2 if kind == "authors" else norm), rtol=1e-5)
    np.testing.assert_array_equal(t.bonus, 800.0 * s)
    np.testing.assert_array_equal(np.asarray(t.total), np.asarray(t.distance + t.action_penalty + t.bonus))
    np.testing.assert_array_equal(np.asarray(t.total), np.asarray(R.total_reward(p, o, j, a, s, kind=kind)))


def test_action_rate_penalty_matches_numpy_and_is_nothing_at_weight_zero():
    """-C ||a_t - a_{t-1}||^2 over every action dimension (ours); at C = 0 adding it leaves a reward as it is, bit
    for bit (the paper's reward is the default)."""
    rng = np.random.default_rng(2)
    a, prev = rng.uniform(-1, 1, (2, 64, 26)).astype(np.float32)
    coef = rng.uniform(0, 2, 64).astype(np.float32)
    np.testing.assert_allclose(R.action_rate_penalty(a, prev, coef), -coef * ((a - prev) ** 2).sum(1), rtol=1e-5)
    np.testing.assert_allclose(R.action_change(a, prev), ((a - prev) ** 2).sum(1), rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(R.action_rate_penalty(a, a, 1.0)), 0.0)
    reward = np.asarray(R.total_reward(*_inputs(64, seed=3)))
    np.testing.assert_array_equal(np.asarray(reward + R.action_rate_penalty(a, prev, 0.0)), reward)
