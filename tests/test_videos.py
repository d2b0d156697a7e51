"""videos.py: an expert's episodes rendered offscreen to MP4 with the ghost hand (an untrained expert on the tiny
data set; 4 episodes of 3 steps, the env built as demos.py builds it, so its compiled step is reused)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import imageio.v2 as imageio
import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest

import common
import env as E
import experts
import ppo_expert as PE
import videos as V
from assets import dataset
from assets.tasks import tasks_from_dataset
from tests.test_demos import RELAXED


def _expert(run, data_root, train_goals):
    args = PE.Args(goals=",".join(map(str, train_goals)), hidden_sizes=(32, 32))
    run.mkdir(parents=True)
    dataset.write_json(run / "config.json", {"args": dataclasses.asdict(args), "data_root": str(data_root),
                                             "train_goals": train_goals, "test_goals": []})
    state = experts.expert_state_like(E.TEACHER_OBS_DIM, E.ACTION_DIM, (32, 32), key=jax.random.PRNGKey(0))
    with ocp.CheckpointManager((run / "checkpoints").resolve()) as mgr:
        common.save_checkpoint(mgr, state, {"update": 1, "env_steps": 0, "obs": "teacher",
                                            "obs_dim": E.TEACHER_OBS_DIM, "action_dim": E.ACTION_DIM,
                                            "hidden_sizes": [32, 32], "cluster": "all"})
        mgr.wait_until_finished()
    return run


def test_a_run_made_elsewhere_renders_with_a_copy_of_its_data_set(tiny_data, tmp_path):
    run = _expert(tmp_path / "expert", "/elsewhere/tiny", [0, 1])
    with pytest.raises(PE.UsageError, match="the run's data set /elsewhere/tiny is not on this machine; pass a copy"):
        V.load_data(V.load_policy(run), None)
    copy = shutil.copytree(tiny_data.root, tmp_path / "copy")
    with pytest.raises(PE.UsageError, match=r"made from the data set /elsewhere/tiny, not .*copy \(nor a copy of it\)"):
        V.load_data(V.load_policy(run), str(copy))
    config = json.loads((run / "config.json").read_text())
    dataset.write_json(run / "config.json", dict(config, data_digest=dataset.content_digest(tiny_data)))
    assert V.load_data(V.load_policy(run), str(copy)).num_goals == tiny_data.num_goals
    # its episodes start as its training's did: an expert trained from upright resets is shown from upright ones
    assert V.load_policy(run).nominal == PE.Args().nominal_orientation_prob
    config = json.loads((run / "config.json").read_text())
    dataset.write_json(run / "config.json", dict(config, args=dict(config["args"], nominal_orientation_prob=1.0)))
    assert V.load_policy(run).nominal == 1.0


def test_expert_episodes_become_mp4s_with_a_ghost(tiny_data, tmp_path):
    run = _expert(tmp_path / "expert", tiny_data.root, [0, 1])
    args = V.Args(run=str(run), episodes=4, episode_length=3, success_scale=RELAXED, width=160, height=120)
    listing = V.main(args)
    assert [e["goal"] for e in listing] == [0, 1, 0, 1]
    assert json.loads((run / "videos" / "videos.json").read_text()) == listing
    for e in listing:
        frames = [f for f in imageio.get_reader(run / "videos" / e["file"])]  # noqa: C416 (list() asks len: inf)
        assert len(frames) == e["steps"] and 1 <= e["steps"] <= 3
        assert frames[0].shape == (120, 160, 3) and frames[0].std() > 5  # a picture, not a blank frame
    assert not list((run / "videos").glob(".*.tmp.mp4"))

    # the ghost is drawn: the same frame without it differs where the goal hand is
    env = V.D.make_env(tasks_from_dataset(tiny_data), 3, RELAXED)
    renderer = V.Renderer(env, tiny_data, 160, 120)
    try:
        qpos = np.asarray(jax.jit(env.reset)(jax.random.PRNGKey(0), goal=0).data.qpos)
        renderer.set_object(int(tiny_data.goals["object_id"][0]))
        renderer.set_goal(0)
        with_ghost = renderer.frame(qpos)
        ghosts, renderer._ghost_geoms = renderer._ghost_geoms, []
        without = renderer.frame(qpos)
        assert len(ghosts) > 10 and np.abs(with_ghost.astype(int) - without).sum() > 0
    finally:
        renderer.close()


def test_bad_input_gets_one_sentence(tmp_path):
    with pytest.raises(PE.UsageError, match="not a run directory"):
        V.main(V.Args(run=str(tmp_path)))
    (tmp_path / "config.json").write_text(json.dumps({"args": {"something": 1}}))
    with pytest.raises(PE.UsageError, match="neither an expert's nor a student's"):
        V.main(V.Args(run=str(tmp_path)))
