"""benchmarks/student_openloop.py: every demonstration step's observation history, as the student sees it."""

from __future__ import annotations

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))  # its `record` import
import student_openloop as SO  # noqa: E402


def test_histories_repeat_each_trajectorys_first_step():
    feats = {"obs": np.arange(5, dtype=np.float32)[:, None]}  # trajectories of 3 and 2 steps: 0 1 2 | 3 4
    hist = SO.histories(feats, np.array([0, 3]), np.array([3, 2]), obs_steps=2)["obs"][..., 0]
    np.testing.assert_array_equal(hist, [[0, 0], [0, 1], [1, 2], [3, 3], [3, 4]])
    hist = SO.histories(feats, np.array([0, 3]), np.array([3, 2]), obs_steps=3)["obs"][..., 0]
    np.testing.assert_array_equal(hist[2], [0, 1, 2])
    np.testing.assert_array_equal(hist[4], [3, 3, 4])
