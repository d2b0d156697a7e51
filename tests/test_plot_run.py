"""benchmarks/plot_run.py: the learning curves of one run or of several overlaid (finding 2's mutual vs sum)."""

from __future__ import annotations

import gzip
import importlib.util
import json
import pathlib
import sys

import pytest

_PATH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "plot_run.py"
_spec = importlib.util.spec_from_file_location("plot_run", _PATH)
plot_run = sys.modules["plot_run"] = importlib.util.module_from_spec(_spec)  # dataclasses look it up
_spec.loader.exec_module(plot_run)


def _metrics(path, scale):
    path.parent.mkdir(parents=True)
    rows = [{"global_step": 32 * (i + 1), "env/reward/total": scale * i, "env/dist/pos": 0.1 / (i + 1),
             "env/dist/ori": 1.0, "env/dist/joint": None, "success_rate": 0.0, "episode_length": 8.0}
            for i in range(5)]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return str(path)


def test_one_or_several_runs_and_bad_input(tmp_path):
    mutual = _metrics(tmp_path / "mutual" / "metrics.jsonl", 1.0)
    summed = _metrics(tmp_path / "sum" / "metrics.jsonl", 3.0)
    out = tmp_path / "one.png"
    plot_run.main(plot_run.Args(metrics=(mutual,), out=str(out)))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = tmp_path / "two.png"
    plot_run.main(plot_run.Args(metrics=(mutual, summed), out=str(out)))
    assert out.stat().st_size > 0
    with pytest.raises(SystemExit, match="2 --labels for 1 runs"):
        plot_run.main(plot_run.Args(metrics=(mutual,), labels=("a", "b"), out=str(out)))
    with pytest.raises(SystemExit, match="does not exist"):
        plot_run.main(plot_run.Args(metrics=(str(tmp_path / "nope.jsonl"),), out=str(out)))


def test_a_gzipped_run_reads_as_its_plain_file(tmp_path):
    plain = pathlib.Path(_metrics(tmp_path / "run" / "metrics.jsonl", 2.0))
    packed = plain.with_suffix(".jsonl.gz")
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    rows = plot_run.read_metrics(packed)
    assert rows == plot_run.read_metrics(plain) and [r["global_step"] for r in rows] == [32, 64, 96, 128, 160]
    plot_run.main(plot_run.Args(metrics=(str(packed),), out=str(tmp_path / "packed.png")))


def test_goal_success_curves_pool_each_goals_episodes_over_the_window():
    """Goal 5 ends 2 episodes an update and wins one from update 3 on; goal 9 ends none until update 4."""
    rows = [{"global_step": 10 * (i + 1), "goal/5/episodes": 2.0, "goal/5/success_rate": 0.5 if i >= 2 else 0.0,
             "goal/9/episodes": 1.0 if i >= 3 else 0.0, "goal/9/success_rate": 1.0 if i >= 3 else None}
            for i in range(5)]
    curves = plot_run.goal_success_curves(rows, window=2)
    assert sorted(curves) == [5, 9]
    assert curves[5] == ([20, 30, 40, 50], [0.0, 0.25, 0.5, 0.5])
    assert curves[9] == ([40, 50], [1.0, 1.0])
    assert plot_run.goal_success_curves([{"global_step": 1, "success_rate": 0.0}]) == {}
