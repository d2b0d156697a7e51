"""demos.py and experts.load_expert: loading an expert from a checkpoint of a toy PPO run; the window index
arithmetic against hand-made trajectories; collection on the toy env with scripted policies (only successes,
per-goal caps, alignment of observations and actions, an interrupted run resumed to the same set, bad input);
end to end on the tiny data set with untrained experts and relaxed success thresholds (one MJX compile: the
env step, which test_diffusion_student.py's end-to-end run finds in the persistent cache)."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest
from toy_env import ToyEnv

import common
import demos as D
import env as E
import experts
import ppo_expert as PE
from assets import dataset
from assets.rotations import quat_canonical

TOY_CONFIG = E.EnvConfig(episode_length=25, resample_goal=False)
ROOT = pathlib.Path(__file__).resolve().parents[1]
RELAXED = 1e4  # success_scale of the end-to-end runs: every first step succeeds (thresholds 100 m, 1000 rad)


def reach(params, obs, key):
    """Scripted toy policy: straight to the target (lands on it once within a step), except on goal 3 (target
    (0, -0.6)), where it walks away: goal 3 never succeeds."""
    del params, key
    x = obs["teacher"]
    offset, target = x[..., 4:6], x[..., 2:4]
    away = -offset / jnp.maximum(jnp.linalg.norm(offset, axis=-1, keepdims=True), 1e-6)
    return jnp.where(target[..., 1:] < -0.5, away, offset / ToyEnv.step_size)


def toy_jobs(params=None):
    return [D.Job("c0", params, np.array([0, 1]), "scripted"), D.Job("c1", params, np.array([2, 3]), "scripted")]


def toy_collect(root, per_goal=5, policy=reach, max_rounds=3, **kw):
    env = ToyEnv(config=TOY_CONFIG)
    rollout = D.make_rollout(env, D.stateless(policy), TOY_CONFIG.episode_length, ("student",), "scan")
    return D.collect(root, rollout, toy_jobs(), num_goals=4, per_goal=per_goal, num_envs=8, max_rounds=max_rounds,
                     settings={"data_root": "toy", "obs_keys": ["student"]}, progress=False, **kw)


# ----------------------------------------------------------------------------------------------------------
# load_expert


def test_load_expert_restores_a_toy_run(tmp_path):
    """A 3-update PPO run on the toy env, checkpointed as ppo_expert.main does: load_expert gives back its actor
    and normaliser without building an env, and expert_action is the deterministic policy on normalised obs."""
    args = PE.Args(num_envs=16, num_steps=8, num_epochs=5, total_timesteps=16 * 8 * 3, hidden_sizes=(16, 16))
    runner, _ = PE.make_train(args, ToyEnv()).train(jax.random.PRNGKey(0))
    dataset.write_json(tmp_path / "config.json", {"args": dataclasses.asdict(args)})
    with ocp.CheckpointManager((tmp_path / "checkpoints").resolve()) as mgr:
        common.save_checkpoint(mgr, runner.train, {"update": 3, "env_steps": 384, "obs": "teacher", "obs_dim": 6,
                                                   "action_dim": 2, "hidden_sizes": [16, 16], "cluster": "all"})
        mgr.wait_until_finished()
    expert = experts.load_expert(tmp_path)
    assert expert.obs == "teacher" and expert.step == 3 and expert.args["hidden_sizes"] == [16, 16]
    for a, b in zip(jax.tree.leaves(expert.actor_params), jax.tree.leaves(runner.train.params["actor"]), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(expert.obs_norm.mean), np.asarray(runner.train.obs_norm.mean))
    assert float(expert.obs_norm.count) > 1  # trained statistics, not the prior

    obs = ToyEnv().reset(jax.random.PRNGKey(5)).obs
    actor = experts.Actor(2, (16, 16), args.init_std)
    expected, _ = actor.apply(runner.train.params["actor"], experts.normalize(runner.train.obs_norm, obs["teacher"]))
    np.testing.assert_allclose(np.asarray(experts.expert_action(expert, obs)), np.asarray(expected), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(experts.expert_action(expert, obs["teacher"])), np.asarray(expected),
                               rtol=1e-6)
    # demos.expert_policy: the same action with the weights passed as (traced) arguments
    act = jax.jit(D.expert_policy(expert))
    np.testing.assert_allclose(np.asarray(act((expert.actor_params, expert.obs_norm), obs, None)),
                               np.asarray(expected), rtol=1e-6)

    with pytest.raises(PE.UsageError, match="holds no checkpoint yet"):
        shutil.rmtree(tmp_path / "checkpoints")
        experts.load_expert(tmp_path)
    with pytest.raises(PE.UsageError, match="is not an expert run"):
        experts.load_expert(tmp_path / "nothing")


# ----------------------------------------------------------------------------------------------------------
# windows


def test_windows_by_hand():
    """Trajectories of 5, 3 and 1 steps at 0, 5 and 8; T_o = 2, T_p = 4."""
    table = D.Demos(root=pathlib.Path("."), meta={}, obs={}, actions=np.zeros((9, 1)), traj_start=np.array([0, 5, 8]),
                    traj_len=np.array([5, 3, 1]), traj_goal=np.array([0, 1, 2]))
    # the paper's: L - T_p + 1 per trajectory, none from the short ones
    w = D.windows(table, 2, 4)
    assert w.action.tolist() == [[0, 1, 2, 3], [1, 2, 3, 4]] and w.obs.tolist() == [[0, 1], [1, 2]]
    assert w.traj.tolist() == [0, 0]
    # Chi et al.'s padding for T_o = 2, T_a = 1: one window more per trajectory, starting before the first step,
    # which it repeats: the first action is learnt from the first observation seen twice
    w = D.windows(table, 2, 4, pad_before=1, pad_after=0)
    assert w.obs.tolist() == [[0, 0], [0, 1], [1, 2], [5, 5]]
    assert w.action.tolist() == [[0, 0, 1, 2], [0, 1, 2, 3], [1, 2, 3, 4], [5, 5, 6, 7]]
    assert w.traj.tolist() == [0, 0, 0, 1]
    # padding after repeats the last step; counts are L - T_p + 1 + pad_before + pad_after (3-step trajectory: 3)
    w = D.windows(table, 2, 4, pad_before=1, pad_after=2)
    assert np.bincount(w.traj).tolist() == [5, 3, 1]
    assert w.action[w.traj == 1].tolist() == [[5, 5, 6, 7], [5, 6, 7, 7], [6, 7, 7, 7]]
    assert w.action[w.traj == 2].tolist() == [[8, 8, 8, 8]]
    # --pad-end (the students' and BC's): every step of every trajectory is executed (index T_o - 1) by a window;
    # without it the last T_p - T_o steps never are (and a 1-step trajectory gives no window)
    import diffusion_student as S
    import students

    for pad_end, missed in ((True, set()), (False, {3, 4, 6, 7, 8})):
        args = S.Args(obs_steps=2, horizon=4, pad=True, pad_end=pad_end)
        w = D.windows(table, 2, 4, pad_before=1, pad_after=students.pad_after(args))
        assert set(range(9)) - set(w.action[:, 1].tolist()) == missed
    # alignment: the action executed at the current step (index T_o - 1) is that step's; all inside the trajectory
    for pad in [(0, 0), (1, 0), (1, 2)]:
        w = D.windows(table, 2, 4, *pad)
        assert np.array_equal(w.action[:, 1], w.obs[:, -1]) and np.array_equal(w.action[:, :2], w.obs)
        lo, hi = table.traj_start[w.traj], table.traj_start[w.traj] + table.traj_len[w.traj]
        assert np.all((w.action >= lo[:, None]) & (w.action < hi[:, None]))
    with pytest.raises(PE.UsageError, match="between 1 and the horizon"):
        D.windows(table, 5, 4)


def test_episodes_split_a_rollout():
    done = np.array([[0, 1], [1, 0], [0, 0], [1, 1]], bool)  # (T = 4, B = 2)
    success = np.array([[0, 1], [1, 0], [0, 0], [0, 1]], bool)
    goal = np.array([[7, 3], [7, 3], [7, 3], [7, 3]])
    ep = D.episodes(done, success, goal)
    assert list(zip(ep.slot.tolist(), ep.start.tolist(), ep.end.tolist(), ep.success.tolist(), ep.first.tolist(),
                    strict=True)) == [(0, 0, 1, True, True), (0, 2, 3, False, False), (1, 0, 0, True, True),
                                      (1, 1, 3, True, False)]
    assert D.first_episode_success(done, success).tolist() == [True, True]
    assert D.episodes(np.zeros((3, 2), bool), success[:3], goal[:3]).slot.shape == (0,)


# ----------------------------------------------------------------------------------------------------------
# collection on the toy env


@pytest.mark.parametrize("mode", ["scan", "loop"])
def test_a_controller_on_the_state_acts_as_the_policy_on_observations(mode):
    """make_rollout(observe=...) hands the policy the whole State (a scripted controller reads the true pose): a
    controller on the toy env's true position and goal takes the actions `reach` takes from the observations."""
    env = ToyEnv(config=TOY_CONFIG)

    def on_state(params, state, carry, first, key):
        return (env.targets[state.info["goal"]] - state.data) / ToyEnv.step_size, carry

    goals, key = jnp.array([0, 1, 2, 0, 1, 2]), jax.random.PRNGKey(3)
    by_state = D.make_rollout(env, on_state, 25, ("student",), mode, observe=lambda s: s)(None, None, goals, key)
    by_obs = D.make_rollout(env, D.stateless(reach), 25, ("student",), mode)(None, None, goals, key)
    np.testing.assert_allclose(by_state.action, by_obs.action, atol=1e-5)
    np.testing.assert_array_equal(by_state.obs["student"], by_obs.obs["student"])
    assert by_state.success.any() and np.array_equal(by_state.success, by_obs.success)


def test_action_noise_moves_the_env_not_the_recorded_action():
    """DART: the env steps on the perturbed action, the record keeps the policy's own (reach's, on the
    observation it was recorded with)."""
    env = ToyEnv(config=TOY_CONFIG)
    goals, key = jnp.array([0, 1, 2, 0]), jax.random.PRNGKey(4)
    recs = D.make_rollout(env, D.stateless(reach), 25, ("teacher",), "scan", action_noise=0.3)(None, None, goals, key)
    np.testing.assert_allclose(recs.action, np.clip(reach(None, {"teacher": recs.obs["teacher"]}, None), -1, 1),
                               atol=1e-5)
    pos, action, done = np.asarray(recs.obs["teacher"][..., :2]), np.asarray(recs.action), np.asarray(recs.done)
    gap = np.linalg.norm(pos[1:] - np.clip(pos[:-1] + ToyEnv.step_size * action[:-1], -1.5, 1.5), axis=-1)
    assert np.median(gap[~done[:-1]]) > 0.01  # the steps were not the recorded actions'
    for bad in (-0.1, float("nan")):  # demos.py --action-noise: refused in one sentence, before any work
        with pytest.raises(PE.UsageError, match="--action-noise .*: pass a standard deviation >= 0"):
            D.main(D.Args(action_noise=bad, data="no-such-data"))


def test_collect_keeps_only_successes_and_caps_per_goal(tmp_path):
    meta = toy_collect(tmp_path, per_goal=5)
    assert meta["counts"] == [5, 5, 5, 0] and meta["goals_reached"] == 3 and meta["num_goals"] == 4
    assert meta["experts"]["c0"]["success_rate"] == 1.0 and meta["experts"]["c0"]["rounds"] == 1
    # c1: round 0 splits its 8 slots between goals 2 and 3; rounds 1 and 2 give all 8 to goal 3, which never succeeds
    assert meta["experts"]["c1"]["rounds"] == 3 and meta["experts"]["c1"]["reached"] == 1
    assert meta["experts"]["c1"]["success_rate"] == 4 / 24 and meta["expert_episodes"] == 8 + 3 * 8
    shards = sorted(p.name for p in (tmp_path / "shards").iterdir())
    assert shards == ["c0-r0000", "c1-r0000", "c1-r0001", "c1-r0002"]  # no temporary directory left

    demos = D.load(tmp_path)
    assert np.bincount(demos.traj_goal, minlength=4).tolist() == [5, 5, 5, 0]
    assert demos.obs["student"].shape == (int(demos.traj_len.sum()), 4) and demos.actions.shape[1] == 2
    assert np.array_equal(demos.traj_start, np.cumsum(demos.traj_len) - demos.traj_len)
    targets = np.asarray(ToyEnv().targets)
    for s, n, g in zip(demos.traj_start, demos.traj_len, demos.traj_goal, strict=True):
        obs, action = demos.obs["student"][s:s + n], demos.actions[s:s + n]
        pos, target = obs[:, :2], obs[:, 2:]
        np.testing.assert_allclose(target, np.broadcast_to(targets[g], target.shape), atol=1e-6)  # the goal's
        assert np.all(np.abs(action) <= 1.0)  # executed actions are clipped
        after = np.clip(pos + ToyEnv.step_size * action, -1.5, 1.5)
        # each step's observation follows from the previous step's observation and action ...
        np.testing.assert_allclose(after[:-1], pos[1:], atol=1e-5)
        # ... the trajectory ends on the target and not before (every stored demo ends in success)
        dist = np.linalg.norm(after - target, axis=-1)
        assert dist[-1] < ToyEnv.radius and np.all(dist[:-1] >= ToyEnv.radius)

    # a rerun with a larger N continues from the shards; with the same N it only reassembles
    again = toy_collect(tmp_path, per_goal=5)
    assert again["counts"] == [5, 5, 5, 0] and len(list((tmp_path / "shards").iterdir())) == 4
    more = toy_collect(tmp_path, per_goal=8, max_rounds=5)
    assert more["counts"] == [8, 8, 8, 0] and D.load(tmp_path).num_trajectories == 24
    assert more["experts"]["c1"]["rounds"] == 5  # goal 3 keeps asking until --max-rounds
    # select: the first N per goal, sharing the arrays
    demos = D.load(tmp_path)
    few = D.select(demos, per_goal=2)
    assert np.bincount(few.traj_goal).tolist() == [2, 2, 2] and few.actions is demos.actions


def test_collect_gives_up_on_a_goal_its_expert_never_solves(tmp_path):
    """give_up_after (demos.py --give-up-after): goal 3, which c1 never solves, gets 4 slots in round 0 and all 8
    in round 1; with 8 attempts allowed it is left out after that, so c1 stops at 2 of its 3 rounds (4: at 1)."""
    meta = toy_collect(tmp_path / "a", per_goal=5, give_up_after=8)
    assert meta["counts"] == [5, 5, 5, 0] and meta["experts"]["c1"]["rounds"] == 2
    assert meta["experts"]["c1"]["given_up"] == 1 and meta["experts"]["c0"]["given_up"] == 0
    assert toy_collect(tmp_path / "b", per_goal=5, give_up_after=4)["experts"]["c1"]["rounds"] == 1
    assert toy_collect(tmp_path / "c", per_goal=5)["experts"]["c1"]["given_up"] == 0  # 0: never


def test_collect_first_only_keeps_one_episode_per_slot(tmp_path):
    """first_only (demos.py --episodes first): a slot gives at most its first episode, so c0's 4 slots per goal
    need two rounds for 5 demos per goal, where every episode (the 25-step rollout holds many) needs one."""
    meta = toy_collect(tmp_path, per_goal=5, first_only=True)
    assert meta["counts"] == [5, 5, 5, 0] and meta["experts"]["c0"]["rounds"] == 2
    kept = [json.loads((tmp_path / "shards" / f"c0-r{r:04d}" / "stats.json").read_text())["kept"] for r in (0, 1)]
    assert kept == [8, 2]  # round 0: one from each of its 8 slots; round 1: the 2 still missing


def test_interrupted_collection_resumes_to_the_same_set(tmp_path):
    full = toy_collect(tmp_path / "full")

    def crash(shard):
        raise KeyboardInterrupt(f"killed after {shard.name}")

    with pytest.raises(KeyboardInterrupt):
        toy_collect(tmp_path / "cut", on_shard=crash)
    assert [p.name for p in (tmp_path / "cut" / "shards").iterdir()] == ["c0-r0000"]
    with pytest.raises(PE.UsageError, match="unfinished: rerun python demos.py"):
        D.load(tmp_path / "cut")
    resumed = toy_collect(tmp_path / "cut")
    assert resumed["counts"] == full["counts"] and resumed["experts"] == full["experts"]
    a, b = D.load(tmp_path / "full"), D.load(tmp_path / "cut")
    for name in ("traj_start", "traj_len", "traj_goal", "actions"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.obs["student"], b.obs["student"])


def test_collect_bad_input(tmp_path):
    never = lambda params, obs, key: jnp.zeros(obs["teacher"].shape[:-1] + (2,))  # noqa: E731
    with pytest.raises(PE.UsageError, match="no successful demonstrations"):
        toy_collect(tmp_path / "none", policy=never)
    toy_collect(tmp_path / "ok", per_goal=1)
    env = ToyEnv(config=TOY_CONFIG)
    rollout = D.make_rollout(env, D.stateless(reach), 25, ("student",), "scan")
    with pytest.raises(PE.UsageError, match="holds demonstrations of the data set toy, not other; pass another"):
        D.collect(tmp_path / "ok", rollout, toy_jobs(), 4, 1, 8, 1, {"data_root": "other", "obs_keys": ["student"]},
                  progress=False)
    with pytest.raises(PE.UsageError, match="was collected with obs_keys"):
        D.collect(tmp_path / "ok", rollout, toy_jobs(), 4, 1, 8, 1, {"data_root": "toy", "obs_keys": ["teacher"]},
                  progress=False)
    with pytest.raises(PE.UsageError, match="holds no demonstration set; collect one"):
        D.load(tmp_path / "empty")
    # a truncated array is named
    np.save(tmp_path / "ok" / "actions.npy", np.zeros((1, 2), np.float32))
    with pytest.raises(PE.UsageError, match="actions.npy has shape"):
        D.load(tmp_path / "ok")


def test_write_and_load_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    obs = {"student": rng.normal(size=(9, 5)), "bbox": rng.normal(size=(9, 6))}
    actions = rng.uniform(-1, 1, size=(9, 3))
    demos = D.write(tmp_path, obs, actions, [4, 2, 3], [2, 0, 2], {"data_root": "x"})
    assert demos.meta["per_goal"] == 2 and demos.meta["format_version"] == D.FORMAT_VERSION
    assert demos.traj_start.tolist() == [0, 4, 6] and demos.traj_goal.tolist() == [2, 0, 2]
    np.testing.assert_allclose(demos.obs["student"], obs["student"], rtol=1e-6)
    np.testing.assert_allclose(demos.obs["bbox"], obs["bbox"], rtol=1e-6)
    np.testing.assert_allclose(demos.actions, actions, rtol=1e-6)
    assert isinstance(demos.actions, np.memmap)
    assert (tmp_path / "obs_student.npy").exists() and (tmp_path / "bbox.npy").exists()
    first = D.select(demos, per_goal=1)
    assert first.traj_goal.tolist() == [2, 0] and first.traj_start.tolist() == [0, 4]
    assert D.select(demos, goals=[2]).traj_len.tolist() == [4, 3]


# ----------------------------------------------------------------------------------------------------------
# the script on the tiny data set


@pytest.fixture(scope="module")
def clustered_data(tiny_data, tmp_path_factory) -> pathlib.Path:
    """A copy of the tiny data set with clusters: 0 holds the goals on objects 0 and 1, 2 the others."""
    root = tmp_path_factory.mktemp("data") / "tiny"
    shutil.copytree(tiny_data.root, root)
    dataset.save_clusters(root, np.where(tiny_data.goals["object_id"] < 2, 0, 2), source="test")
    return root


def tiny_args(data, tmp_path, **kw) -> D.Args:
    """4 envs and 3-step rollouts (as test_diffusion_student's evaluation: one compiled env step serves both),
    every successful episode kept (a slot's three 1-step episodes) unless told otherwise."""
    return D.Args(**{**dict(data=str(data), experts_dir=str(tmp_path / "experts"), per_goal=2, num_envs=4,
                            max_rounds=3, episode_length=3, success_scale=RELAXED, out_dir=str(tmp_path / "demos"),
                            rollout="loop", progress=False, episodes="all"), **kw})


def test_main_end_to_end_on_the_tiny_data_set(clustered_data, tmp_path, fake_expert):
    """Untrained experts on clusters 0 and 2, success thresholds relaxed so that every first step succeeds: each
    slot's 3-step rollout holds three 1-step demonstrations. The recorded student observations hold the goal of
    the trajectory's goal id, the bounding boxes its object's."""
    for c in ("0", "2"):
        fake_expert(tmp_path / "experts", c)
    meta = D.main(tiny_args(clustered_data, tmp_path))
    data = dataset.load(clustered_data)
    assert meta["goals_reached"] == meta["num_goals"] == data.num_goals == 14
    assert meta["expert_success_rate"] == 1.0 and set(meta["experts"]) == {"c0", "c2"}
    assert meta["counts"] == [2] * 14 and meta["data_root"] == str(clustered_data.resolve())
    demos = D.load(tmp_path / "demos")
    assert demos.obs["student"].shape == (28, E.STUDENT_OBS_DIM) and demos.obs["bbox"].shape == (28, 6)
    assert demos.actions.shape == (28, E.ACTION_DIM) and np.all(demos.traj_len == 1)
    assert np.all(np.isfinite(demos.actions)) and np.all(np.abs(demos.actions) <= 1.0)
    goals = demos.traj_goal
    g = data.goals
    quat = np.asarray(quat_canonical(g["obj_quat"][goals]))  # observed with w >= 0
    expected_goal = np.concatenate([g["obj_pos"][goals], quat, g["finger_joints"][goals]], axis=1)
    np.testing.assert_allclose(demos.obs["student"][:, 44:69], expected_goal, atol=1e-5)  # the paper's 69 end in it
    bbox = np.stack([data.objects[o].bbox.reshape(6) for o in g["object_id"][goals]])
    np.testing.assert_allclose(demos.obs["bbox"], bbox, atol=1e-6)
    # cluster 0's goals came from c0's shards
    labels = dataset.load_clusters(clustered_data)
    for shard in (tmp_path / "demos" / "shards").iterdir():
        assert set(labels[np.load(shard / "traj_goal.npy")].tolist()) == {int(shard.name[1])}


def test_expert_run_collects_on_its_own_goals(tiny_data, tmp_path, fake_expert):
    """--expert-run: one run directory (here an untrained expert said to be trained on goals 1 and 5, as
    ppo_expert.py --goals 1,5 writes it) collects on its goals alone; the collection records its resets' share of
    upright objects, which the students evaluate with by default."""
    run = fake_expert(tmp_path / "experts", "all")
    config = json.loads((run / "config.json").read_text())
    config["args"]["nominal_orientation_prob"] = E.EnvConfig.nominal_orientation_prob  # the fixtures' compiled env
    dataset.write_json(run / "config.json", dict(config, data_root=str(tiny_data.root.resolve()), train_goals=[1, 5]))
    meta = D.main(tiny_args(tiny_data.root, tmp_path, expert_run=str(run), episodes="first"))
    assert meta["goals"] == [1, 5] and meta["counts"] == [2, 2] and set(meta["experts"]) == {"run"}
    assert meta["episodes"] == "first" and len(D.load(tmp_path / "demos").traj_goal) == 4  # 2 slots per goal
    assert meta["experts_kind"] == "run" and meta["nominal_orientation_prob"] == E.EnvConfig.nominal_orientation_prob
    assert sorted(D.load(tmp_path / "demos").traj_goal.tolist()) == [1, 1, 5, 5]
    assert D.default_out_dir("tiny", "moe", str(run)).as_posix() == f"runs/demos/tiny-{run.name}"
    # bad input: not a run directory; a run of another data set
    with pytest.raises(PE.UsageError, match=r"--expert-run .*nowhere: no config.json there; give a run directory"):
        D.main(tiny_args(tiny_data.root, tmp_path, expert_run=str(tmp_path / "nowhere")))
    dataset.write_json(run / "config.json", dict(config, data_root="/elsewhere", train_goals=[1, 5]))
    with pytest.raises(PE.UsageError, match="was trained on the data set /elsewhere, not .*; pass that data set"):
        D.main(tiny_args(tiny_data.root, tmp_path, expert_run=str(run)))
    # a run trained on a copy of this data set at another path (another machine) is recognised: by the content
    # digest its config.json records, or, for a run from before digests, by its training goals' objects' names
    copy = dataset.load(shutil.copytree(tiny_data.root, tmp_path / "copy"))
    moved = dict(config, data_root="/elsewhere", train_goals=[1, 5])
    names = [tiny_data.objects[o].name for o in np.unique(tiny_data.goals["object_id"][[1, 5]])]
    for record in (dict(moved, data_digest=dataset.content_digest(tiny_data)), dict(moved, objects=names)):
        dataset.write_json(run / "config.json", record)
        assert D.expert_run_job(copy, run)[0][1].tolist() == [1, 5]
    for record in (dict(moved, data_digest="0" * 16), dict(moved, objects=["another_object"])):
        dataset.write_json(run / "config.json", record)
        with pytest.raises(PE.UsageError, match=r"not .*copy \(nor a copy of it\); pass that data set with --data"):
            D.expert_run_job(copy, run)


def test_main_bad_input(clustered_data, tiny_data, tmp_path, fake_expert):
    fake_expert(tmp_path / "experts", "0")
    with pytest.raises(PE.UsageError, match=r"no expert for cluster 2 \(.*tiny-c2-mutual-teacher-s0 holds no "
                       r"checkpoint nor record\); train it with `python ppo_expert.py --data tiny --cluster 2"):
        D.main(tiny_args(clustered_data, tmp_path))
    # experts under a variant's name (ppo_expert.py --rest-start-prob 0.5 appends -rest0.5): named, then found
    variant = tmp_path / "variant"
    for c in ("0", "2"):
        run = fake_expert(variant, c)
        run.rename(run.with_name(run.name + "-rest0.5"))
    with pytest.raises(PE.UsageError, match=r"there is tiny-c0-mutual-teacher-s0-rest0.5: pass --expert-suffix "
                                            r"-rest0.5\)"):
        D.main(dataclasses.replace(tiny_args(clustered_data, tmp_path), experts_dir=str(variant)))
    jobs = D.expert_jobs(dataset.load(clustered_data), "tiny", "moe", variant, suffix="-rest0.5")
    assert [run.name for _, _, run in jobs] == [f"tiny-c{c}-mutual-teacher-s0-rest0.5" for c in (0, 2)]
    with pytest.raises(PE.UsageError, match="no clusters.npz: run `python cluster_ae.py` first, or collect from the "
                                            "single expert with --experts single"):
        D.main(tiny_args(tiny_data.root, tmp_path))
    # an expert trained on other goals than its cluster's (the data set was clustered again since)
    stale = fake_expert(tmp_path / "stale", "all")
    dataset.write_json(stale / "config.json", {**json.loads((stale / "config.json").read_text()), "train_goals": [0]})
    with pytest.raises(PE.UsageError, match=r"tiny-call-mutual-teacher-s0 was trained on other goals than the training "
                                            r"goals of the data set in .*; move it away and train it again with"):
        D.main(dataclasses.replace(tiny_args(clustered_data, tmp_path), experts="single",
                                   experts_dir=str(tmp_path / "stale")))
    # experts trained with another --bounded-mean or --finger-action-scale: one compiled policy and env serve all
    for flag, value in (("bounded_mean", True), ("finger_action_scale", 10.0), ("robot_table", "box")):
        mixed = tmp_path / f"mixed-{flag}"
        fake_expert(mixed, "0")
        odd = fake_expert(mixed, "2")
        config = json.loads((odd / "config.json").read_text())
        dataset.write_json(odd / "config.json", {**config, "args": {**config["args"], flag: value}})
        with pytest.raises(PE.UsageError, match=f"the experts differ: .*tiny-c2.* was trained with "
                                                f"--{flag.replace('_', '-')} {value}, .* with"):
            D.main(dataclasses.replace(tiny_args(clustered_data, tmp_path), experts_dir=str(mixed)))
    # collections from before the flags: the authors' hand speed, the plane
    assert D.expert_dynamics({}) == {"finger_action_scale": 20.0, "robot_table": "plane"}
    assert D.expert_dynamics({"finger_action_scale": 10.0, "robot_table": "box"}) == {"finger_action_scale": 10.0,
                                                                                     "robot_table": "box"}
    (tmp_path / "demos").mkdir()
    (tmp_path / "demos" / "collection.json").write_text(json.dumps({"data_root": "/elsewhere"}))
    with pytest.raises(PE.UsageError, match="holds demonstrations of the data set /elsewhere, not"):
        D.main(tiny_args(clustered_data, tmp_path))
    # from the command line: one line on stderr, no traceback
    run = subprocess.run([sys.executable, "demos.py", "--data", str(tiny_data.root), "--out-dir", str(tmp_path / "x")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("demos.py: ") and "no clusters.npz" in run.stderr
