"""benchmarks/action_stats.py: the chatter statistics of a demonstration set's actions."""

from __future__ import annotations

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
import action_stats as AS  # noqa: E402


def test_alternating_actions_read_as_chatter_and_a_ramp_as_smooth():
    t = np.arange(40)
    chatter = np.where(t % 2 == 0, 1.0, -1.0)  # bang-bang, period 2
    ramp = np.linspace(-0.5, 0.5, 40)
    stats = AS.action_stats(np.stack([chatter, ramp], 1), np.array([0]), np.array([40]))
    np.testing.assert_allclose(stats["at_clip"], [1.0, 0.0])
    np.testing.assert_allclose(stats["sign_flips"][0], 1.0)
    np.testing.assert_allclose(stats["autocorr_1"][0], -1.0, atol=1e-9)
    np.testing.assert_allclose(stats["autocorr_2"][0], 1.0, atol=1e-9)
    np.testing.assert_allclose(stats["step_ms/var"][0], 4.0, rtol=1e-9)  # (2)^2 / 1
    assert stats["autocorr_1"][1] > 0.99 and stats["step_ms/var"][1] < 0.01


def test_step_pairs_never_straddle_two_trajectories():
    # two constant trajectories of opposite sign: within each, nothing changes
    actions = np.r_[np.full(5, 0.3), np.full(4, -0.3)][:, None]
    stats = AS.action_stats(actions, np.array([0, 5]), np.array([5, 4]))
    assert stats["sign_flips"][0] == 0.0 and stats["step_ms/var"][0] == 0.0
