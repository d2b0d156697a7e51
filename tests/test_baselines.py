"""baselines/: BC's loss falls and it reaches toy targets closed loop from a unimodal scripted expert, resumes and
restores; DAgger's mixture policy against its definition, its data set growing each iteration with the expert's
labels (and the student's own states from iteration 1 on), an interrupted run resumed to the same data, and the
student improving over iterations on the toy env; ppo_variants' ppo_expert.Args, out dirs and printed commands, and
Table I's sub-cluster rule on hand-made evaluations. One end-to-end run each of bc and dagger on the tiny data set
(their env step is the one test_demos.py and test_diffusion_student.py compile: 4 envs, 3-step episodes, relaxed
success thresholds, found in the persistent compilation cache)."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shlex
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tyro
from toy_env import ToyEnv

import demos as D
import env as E
import experts
import ppo_expert as PE
import students
from assets import dataset
from assets.tasks import tasks_from_dataset
from baselines import bc as BC
from baselines import dagger as DG
from baselines import ppo_variants as PV

ROOT = pathlib.Path(__file__).resolve().parents[1]

TOY_CONFIG = E.EnvConfig(episode_length=25, resample_goal=False)
RELAXED = 1e4  # success_scale of the end-to-end runs: every first step succeeds (as in test_demos.py)
TOY_SETTINGS = {"data_root": "toy", "obs_keys": ["student"], "expert_obs": "teacher"}


def straight(params, obs, key):
    """Scripted unimodal toy expert: straight at the target, landing on it once within a step (the env clips)."""
    del params, key
    return obs["teacher"][..., 4:6] / ToyEnv.step_size


def toy_teacher(student_obs):
    """The toy env's teacher observation (position, target, offset) from its student observation (position,
    target): what the expert saw at a stored step."""
    pos, target = student_obs[..., :2], student_obs[..., 2:4]
    return np.concatenate([pos, target, target - pos], axis=-1)


@pytest.fixture(scope="module")
def clustered_data(tiny_data, tmp_path_factory):
    """A copy of the tiny data set with clusters: 0 holds the goals on objects 0 and 1, 2 the others."""
    root = tmp_path_factory.mktemp("data") / "tiny"
    shutil.copytree(tiny_data.root, root)
    dataset.save_clusters(root, np.where(tiny_data.goals["object_id"] < 2, 0, 2), source="test")
    return root


def metrics(path):
    return [json.loads(ln) for ln in path.read_text().splitlines() if ln]


# ----------------------------------------------------------------------------------------------------------
# BC

TOY_BC = BC.Args(hidden_sizes=(64, 64), learning_rate=3e-3, warmup_steps=20, train_steps=600, steps_per_call=100,
                 checkpoint_every=200, max_to_keep=5, batch_size=128, ema_max=0.99, eval_episodes=16, eval_envs=64,
                 rollout="scan", progress=False)


def test_bc_learns_toy_targets_resumes_and_restores(tmp_path):
    """20 demos per goal of the straight-line expert; 600 steps: the loss falls tenfold and the EMA policy reaches
    its target in at least 90% of the episodes, through students.evaluate (untrained: few). A run cut after
    its step-400 checkpoint resumes to the same parameters; load_policy restores the policy."""
    env = ToyEnv(config=TOY_CONFIG)
    rollout = D.make_rollout(env, D.stateless(straight), 25, ("student",), "scan")
    D.collect(tmp_path / "demos", rollout, [D.Job("all", None, np.arange(4), "scripted")], num_goals=4, per_goal=20,
              num_envs=64, max_rounds=3, settings={"data_root": "toy", "obs_keys": ["student"]}, progress=False)
    demos = D.load(tmp_path / "demos")
    state = BC.fit(TOY_BC, demos, tmp_path / "bc")
    rows = metrics(tmp_path / "bc" / "metrics.jsonl")
    assert [r["step"] for r in rows] == [100, 200, 300, 400, 500, 600]
    assert rows[-1]["loss"] < rows[0]["loss"] / 10, [r["loss"] for r in rows]
    policy = BC.make_policy(TOY_BC, 2)
    plan, goals = students.one_action_plan(policy), np.arange(4)
    trained = students.evaluate(TOY_BC, env, state, goals, jax.random.PRNGKey(3), plan, 1, 2)
    untrained = students.evaluate(TOY_BC, env, BC.make_train(TOY_BC, 4, 2).init(jax.random.PRNGKey(0), state.norm),
                                  goals, jax.random.PRNGKey(3), plan, 1, 2)
    print("toy BC success per goal, untrained:", untrained, "trained:", trained)
    assert trained.mean() >= 0.9 and untrained.mean() < 0.3

    # the executed action is index T_o - 1 of the predicted sequence, unnormalised
    history = {"obs": jnp.asarray(np.asarray(demos.obs["student"][:6]).reshape(3, 2, 4))}
    seq = BC.make_model(TOY_BC, 2).apply(state.ema_params, students.normalize(state.norm.obs, history["obs"]))
    np.testing.assert_allclose(np.asarray(policy(state.ema_params, state.norm, history, None)),
                               np.asarray(students.unnormalize(state.norm.action, seq[:, 1])), rtol=1e-6)

    # RESUME from the step-400 checkpoint; RESTORE
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "bc", cut)
    shutil.rmtree(cut / "checkpoints" / "600")
    resumed = BC.fit(TOY_BC, demos, cut)
    for a, b in zip(jax.tree.leaves(resumed.ema_params), jax.tree.leaves(state.ema_params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    assert [r["step"] for r in metrics(cut / "metrics.jsonl")] == [100, 200, 300, 400, 500, 600]
    student = BC.load_policy(cut)
    np.testing.assert_allclose(np.asarray(student.policy(student.params, student.norm, history, None)),
                               np.asarray(policy(state.ema_params, state.norm, history, None)), rtol=1e-5, atol=1e-6)
    with pytest.raises(PE.UsageError, match="was trained with hidden_sizes = \\[64, 64\\], this run has \\[32\\]"):
        BC.fit(dataclasses.replace(TOY_BC, hidden_sizes=(32,)), demos, cut)
    with pytest.raises(PE.UsageError, match="holds no trained BC policy"):
        BC.load_policy(tmp_path / "demos")


def toy_expert(gain: float) -> experts.Expert:
    """A linear expert on the ToyEnv's teacher vector (position, target, offset): its action is gain x offset."""
    state = experts.expert_state_like(6, 2, (), 0.5)
    kernel = np.zeros((6, 2), np.float32)
    kernel[4, 0] = kernel[5, 1] = gain
    dense = {"kernel": jnp.asarray(kernel), "bias": jnp.zeros(2)}
    actor = {"params": {**state.params["actor"]["params"], "MLP_0": {"Dense_0": dense}}}
    return experts.Expert(actor_params=actor, obs_norm=state.obs_norm, args={"hidden_sizes": [], "init_std": 0.5},
                          obs="teacher", step=0)


def test_teachers_are_evaluated_on_their_students_goals_and_resets():
    """students.evaluate_experts runs each goal's expert under students.evaluate's protocol: with one key, a
    mixture's per-goal results are its experts' alone, goal by goal, and the expert run as a student's plan gives
    exactly the expert's results (the same slots and resets)."""
    env = ToyEnv(config=TOY_CONFIG)
    args = dataclasses.replace(TOY_BC, vector="teacher", eval_episodes=8, eval_envs=16)  # two batches of 16 slots
    good, idle = toy_expert(2.5), toy_expert(0.0)
    goals, key = np.arange(4), jax.random.PRNGKey(5)
    first = students.evaluate_experts(args, env, [good, idle], np.zeros(4, int), goals, key)
    second = students.evaluate_experts(args, env, [good, idle], np.ones(4, int), goals, key)
    which = np.array([0, 1, 1, 0])
    mixed = students.evaluate_experts(args, env, [good, idle], which, goals, key)
    print("toy experts' success per goal, the good one:", first, "the idle one:", second, "mixed:", mixed)
    assert first.mean() > 0.9 and second.mean() < 0.3
    np.testing.assert_array_equal(mixed, np.where(which == 0, first, second))
    state = students.TrainState(params=None, ema_params=None, opt_state=None, norm=None, step=jnp.zeros((), int),
                                key=key)
    plan = lambda params, norm, history, k: experts.expert_action(good, history["obs"][:, -1])[:, None]  # noqa: E731
    np.testing.assert_array_equal(students.evaluate(args, env, state, goals, key, plan, 1, 2), first)


def synthetic_demos(root, data, length=5):
    """One 5-step trajectory per training goal, random observations and actions (test_diffusion_student.py's)."""
    goals = np.flatnonzero(data.goal_split() == "train")
    rng = np.random.default_rng(0)
    n = len(goals) * length
    obs = {"student": rng.normal(size=(n, E.STUDENT_OBS_DIM)), "bbox": rng.normal(size=(n, 6))}
    return D.write(root, obs, rng.uniform(-1, 1, (n, E.ACTION_DIM)), np.full(len(goals), length), goals,
                   {"data_root": str(data.root.resolve())})


def test_bc_main_end_to_end_on_the_tiny_data_set(tiny_data, tmp_path, fake_expert):
    synthetic_demos(tmp_path / "demos", tiny_data)
    args = BC.Args(data=str(tiny_data.root), demos_dir=str(tmp_path / "demos"), demos=1, geometry="pose+bbox",
                   hidden_sizes=(32, 32), train_steps=4, steps_per_call=2, warmup_steps=1, checkpoint_every=2,
                   eval_episodes=1, eval_envs=4, episode_length=3, success_scale=RELAXED, eval_splits=("train",),
                   rollout="loop", out_dir=str(tmp_path / "bc"), progress=False)
    report = BC.main(args)
    out = tmp_path / "bc"
    ev = json.loads((out / "eval.json").read_text())
    assert ev == json.loads(json.dumps(report)) and ev["step"] == 4 and ev["test"] is None and ev["model"] == "bc"
    assert ev["nominal_orientation_prob"] == E.EnvConfig.nominal_orientation_prob  # the demos record none
    train = np.flatnonzero(tiny_data.goal_split() == "train")
    assert [g["goal"] for g in ev["train"]["per_goal"]] == train.tolist()
    assert ev["train"]["success"] == 1.0  # every first step succeeds at these thresholds: the plumbing counts it
    assert [r["step"] for r in metrics(out / "metrics.jsonl")] == [2, 4]
    config = json.loads((out / "config.json").read_text())
    assert config["obs_dim"] == E.STUDENT_OBS_DIM + 6 and config["num_trajectories"] == len(train)
    assert config["num_windows"] == len(train) * (5 - 4 + 2)  # the student's padded windows, L - T_p + T_o
    rows = students.result_rows(out, student="bc", teacher="t", demos_per_goal=1)
    assert [(r["split"], r["success"], r["device"]) for r in rows] == [("train", 1.0, jax.devices()[0].device_kind)]
    student = BC.load_policy(out)
    action = student.policy(student.params, student.norm, {"obs": jnp.zeros((3, 2, E.STUDENT_OBS_DIM + 6))}, None)
    assert action.shape == (3, E.ACTION_DIM) and np.all(np.isfinite(np.asarray(action)))
    assert BC.default_out_dir(BC.Args(demos=5), tmp_path / "default-moe").as_posix() == \
        "runs/baselines/bc-default-moe-d5-s0"
    # --eval-teacher: the demonstrations' experts (meta.json's expert_dirs) on the student's goals and resets;
    # demonstrations that name none are refused before anything runs
    teacher_args = dataclasses.replace(args, eval_teacher=True, eval_file="eval_teacher.json")
    with pytest.raises(PE.UsageError, match="name no experts .* leave out --eval-teacher"):
        BC.main(teacher_args)
    expert = fake_expert(tmp_path / "experts", "all")
    meta = json.loads((tmp_path / "demos" / "meta.json").read_text())
    dataset.write_json(tmp_path / "demos" / "meta.json", {**meta, "expert_dirs": {"call": str(expert)}})
    ev = BC.main(teacher_args)
    assert ev["teacher"]["train"]["success"] == 1.0 and ev["teacher"]["test"] is None  # relaxed: every first step
    assert ev["teacher"]["experts"] == {"call": str(expert)} and ev["teacher"]["goals_without_expert"] == {"train": 0}
    with pytest.raises(PE.UsageError, match="--demos 3: .* holds at most 1 per goal"):
        BC.main(dataclasses.replace(args, demos=3))
    run = subprocess.run([sys.executable, "-m", "baselines.bc", "--data", str(tiny_data.root), "--demos-dir",
                          str(tmp_path / "nowhere")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("baselines/bc.py: no demonstrations at")


# ----------------------------------------------------------------------------------------------------------
# DAgger


def test_mixture_act_follows_its_definition():
    """beta 1: the expert's action; beta 0: the student's; per step about half and half at 0.5; per episode one
    coin per episode, kept until the next episode starts. The student's history is kept whoever acts."""
    expert = lambda params, obs, key: jnp.ones(obs["student"].shape[:-1] + (1,))  # noqa: E731
    student = lambda params, norm, hist, key: -jnp.ones(hist["obs"].shape[:1] + (1,))  # noqa: E731
    B = 4000
    obs = {"student": jnp.arange(B, dtype=jnp.float32)[:, None]}
    carry = DG.MixCarry({"obs": jnp.zeros((B, 2, 1))}, jnp.zeros(B, bool))
    yes, no = jnp.ones(B, bool), jnp.zeros(B, bool)
    step = DG.mixture_act(expert, student, "pose", "step")
    for p, want in ((1.0, 1.0), (0.0, -1.0)):
        a, c = step((None, None, None, p), obs, carry, yes, jax.random.PRNGKey(0))
        assert np.all(np.asarray(a) == want)
    a, c = step((None, None, None, 0.5), obs, carry, yes, jax.random.PRNGKey(1))
    assert 0.45 < np.mean(np.asarray(a) > 0) < 0.55
    np.testing.assert_array_equal(np.asarray(c.history["obs"][:, :, 0]), np.repeat(np.arange(B)[:, None], 2, 1))
    a2, _ = step((None, None, None, 0.5), obs, c, no, jax.random.PRNGKey(2))
    assert 0.4 < np.mean((np.asarray(a2) > 0) == (np.asarray(a) > 0)) < 0.6  # a fresh coin every step

    episode = DG.mixture_act(expert, student, "pose", "episode")
    a, c = episode((None, None, None, 0.5), obs, carry, yes, jax.random.PRNGKey(1))
    a2, c2 = episode((None, None, None, 0.5), obs, c, no, jax.random.PRNGKey(2))
    np.testing.assert_array_equal(np.asarray(a2), np.asarray(a))  # the episode's coin
    first = jnp.arange(B) % 2 == 0  # half the slots start a new episode
    a3, _ = episode((None, None, None, 0.5), obs, c2, first, jax.random.PRNGKey(3))
    a3, a = np.asarray(a3)[:, 0], np.asarray(a)[:, 0]
    assert np.array_equal(a3[1::2], a[1::2]) and 0.4 < np.mean(a3[::2] == a[::2]) < 0.6
    assert DG.beta(0.5, 0) == 1.0 and DG.beta(0.5, 3) == 0.125 and DG.beta(0.0, 0) == 1.0


def label_explained(data: D.Demos, trajectories) -> float:
    """The share of a toy data set's steps whose successor is where the stored label leads (1: the expert acted at
    every step of these trajectories)."""
    obs, labels = np.asarray(data.obs["student"]), np.asarray(data.actions)
    moves = []
    for start, n in zip(data.traj_start[trajectories], data.traj_len[trajectories], strict=True):
        pos, target = obs[start:start + n, :2], obs[start:start + n, 2:]
        after = np.clip(pos + ToyEnv.step_size * labels[start:start + n], -1.5, 1.5)
        moves.append(np.all(np.abs(after[:-1] - pos[1:]) < 1e-5, axis=-1))
        assert np.all(np.abs(target - target[0]) < 1e-6)  # one goal per trajectory
    return float(np.mean(np.concatenate(moves)))


TOY_DAGGER = DG.Args(iterations=5, episodes_per_goal=2, num_envs=4, hidden_sizes=(64, 64), train_steps=600,
                     learning_rate=3e-3, warmup_steps=20, steps_per_call=100, checkpoint_every=300, batch_size=128,
                     rollout="scan", iteration_eval_episodes=16, progress=False)


def toy_dagger(out_dir, args=TOY_DAGGER, **kw):
    env = ToyEnv(config=TOY_CONFIG)
    jobs = [D.Job("c0", None, np.array([0, 1]), "scripted"), D.Job("c1", None, np.array([2, 3]), "scripted")]
    return DG.run(args, env, jobs, straight, out_dir, 4, TOY_SETTINGS, **kw)


def test_dagger_aggregates_expert_labels_improves_and_resumes(tmp_path):
    """Five iterations on the toy env, two episodes per goal each, two experts (c0 labels goals 0 and 1, c1 goals 2
    and 3). The data set grows by 8 episodes per iteration; every stored action is the expert's at the stored
    observation; iteration 0's states follow the labels (the expert acted), later ones often do not (the student
    did); the student's success grows from iteration 0 (BC on 8 expert episodes) to the last. A run killed in the
    middle of iteration 2's rollouts resumes to the same data set and the same students."""
    result = toy_dagger(tmp_path / "full")
    s = result.summaries
    print("toy DAgger:", [(r["iteration"], r["beta"], r["num_trajectories"], r["student_success"]) for r in s])
    assert [r["beta"] for r in s] == [1.0, 0.5, 0.25, 0.125, 0.0625]
    assert [r["num_trajectories"] for r in s] == [8, 16, 24, 32, 40] and all(r["episodes"] == 8 for r in s)
    assert np.all(np.diff([r["num_steps"] for r in s]) > 0)
    assert metrics(tmp_path / "full" / "metrics.jsonl") == json.loads(json.dumps(s))
    assert s[0]["mixture_success"] == 1.0  # the expert alone
    assert s[-1]["student_success"] >= 0.85 and s[0]["student_success"] <= 0.5
    assert s[-1]["student_success"] >= s[0]["student_success"] + 0.4

    data = D.load(tmp_path / "full" / "data")
    assert data.num_trajectories == 40 and np.bincount(data.traj_goal).tolist() == [10] * 4
    obs, labels = np.asarray(data.obs["student"]), np.asarray(data.actions)
    expected = np.clip(np.asarray(straight(None, {"teacher": jnp.asarray(toy_teacher(obs))}, None)), -1, 1)
    np.testing.assert_allclose(labels, expected, atol=1e-6)  # the expert's action at every stored state
    followed = [label_explained(data, range(8 * it, 8 * it + 8)) for it in range(5)]
    print("share of steps the expert's label explains, per iteration:", followed)
    assert followed[0] == 1.0 and followed[1] < 0.8
    for shard in (tmp_path / "full" / "data" / "shards").iterdir():  # each expert labelled its own goals
        goals = set(np.load(shard / "traj_goal.npy").tolist())
        assert goals == ({0, 1} if "-c0-" in shard.name else {2, 3})
    ev = json.loads((tmp_path / "full" / "iter_04" / "eval.json").read_text())
    assert ev["dagger"] == s[-1] and len(ev["train"]["per_goal"]) == 4

    # RESUME: killed after iteration 2's first rollout shard
    def crash(shard):
        if shard.name == "i002-c0-b0000":
            raise KeyboardInterrupt("killed")

    with pytest.raises(KeyboardInterrupt):
        toy_dagger(tmp_path / "cut", on_shard=crash)
    assert not (tmp_path / "cut" / "iter_02").exists()
    resumed = toy_dagger(tmp_path / "cut")
    cut = D.load(tmp_path / "cut" / "data")
    for name in ("traj_start", "traj_len", "traj_goal", "actions"):
        np.testing.assert_array_equal(getattr(cut, name), getattr(data, name))
    np.testing.assert_array_equal(cut.obs["student"], data.obs["student"])
    assert [r["student_success"] for r in resumed.summaries] == [r["student_success"] for r in s]
    # a finished run returns its summaries; a longer one continues; other settings are refused
    again = toy_dagger(tmp_path / "cut", args=dataclasses.replace(TOY_DAGGER, iteration_eval_episodes=0))
    assert again.summaries == resumed.summaries
    with pytest.raises(PE.UsageError, match="was run with beta_decay = 0.5, this run has 0.7"):
        toy_dagger(tmp_path / "cut", args=dataclasses.replace(TOY_DAGGER, beta_decay=0.7))


def test_dagger_with_a_diffusion_student(tmp_path):
    """--student diffusion: diffusion_student's fit retrains it, its sampler acts in the mixture, and a rerun with
    more iterations restores the last one (diffusion_student.load_student) to roll out."""
    args = dataclasses.replace(TOY_DAGGER, iterations=2, episodes_per_goal=1, student="diffusion", n_layer=1, n_emb=32,
                               sampler="ddim", inference_steps=2, train_steps=4, steps_per_call=2, warmup_steps=1,
                               iteration_eval_episodes=1)
    first = toy_dagger(tmp_path / "run", args=args)
    assert [r["num_trajectories"] for r in first.summaries] == [4, 8]
    assert json.loads((tmp_path / "run" / "iter_01" / "config.json").read_text())["args"]["n_layer"] == 1
    more = toy_dagger(tmp_path / "run", args=dataclasses.replace(args, iterations=3))
    assert more.summaries[:2] == first.summaries and more.summaries[2]["num_trajectories"] == 12
    data = D.load(tmp_path / "run" / "data")
    assert label_explained(data, range(4)) == 1.0 and label_explained(data, range(4, 12)) < 0.9  # the student acted


def test_dagger_main_end_to_end_on_the_tiny_data_set(clustered_data, tmp_path, fake_expert):
    """DAgger-MoE with untrained experts on clusters 0 and 2 for two iterations: 3-step episodes at relaxed success
    thresholds (every first step succeeds: one-step trajectories, hence T_p = 2), one episode per goal."""
    for c in ("0", "2"):
        fake_expert(tmp_path / "experts", c)
    args = DG.Args(data=str(clustered_data), experts_dir=str(tmp_path / "experts"), iterations=2, episodes_per_goal=1,
                   num_envs=4, episode_length=3, success_scale=RELAXED, geometry="pose+bbox", obs_steps=2, horizon=2,
                   hidden_sizes=(32,), train_steps=4, steps_per_call=2, warmup_steps=1, checkpoint_every=2,
                   rollout="loop", iteration_eval_episodes=1, eval_episodes=1, eval_splits=("train",),
                   out_dir=str(tmp_path / "dagger"), progress=False)
    report = DG.main(args)
    out = tmp_path / "dagger"
    assert report["train"]["success"] == 1.0 and report["test"] is None and report["iterations"] == 2
    assert json.loads((out / "eval.json").read_text()) == json.loads(json.dumps(report))
    rows = metrics(out / "metrics.jsonl")
    assert [r["num_trajectories"] for r in rows] == [14, 28] and [r["beta"] for r in rows] == [1.0, 0.5]
    demo_set = D.load(out / "data")
    assert demo_set.obs["student"].shape == (28, E.STUDENT_OBS_DIM) and demo_set.obs["bbox"].shape == (28, 6)
    assert np.all(np.abs(demo_set.actions) <= 1.0) and np.bincount(demo_set.traj_goal).tolist() == [2] * 14
    labels = dataset.load_clusters(clustered_data)
    for shard in (out / "data" / "shards").iterdir():
        assert set(labels[np.load(shard / "traj_goal.npy")].tolist()) == {int(shard.name.split("-")[1][1:])}
    assert set(json.loads((out / "config.json").read_text())["settings"]["expert_dirs"]) == {"c0", "c2"}
    assert (out / "iter_01" / "checkpoints").is_dir() and list(out.glob("events.out.tfevents.*"))
    rows = students.result_rows(out, student="dagger", teacher="t", demos_per_goal=None)  # its last student's card
    assert [(r["split"], r["device"], r["sampler"]) for r in rows] == [("train", jax.devices()[0].device_kind,
                                                                         "bc student")]
    assert DG.default_out_dir(DG.Args(experts="single"), "default").as_posix() == \
        "runs/baselines/dagger-default-single-bc-s0"
    run = subprocess.run([sys.executable, "-m", "baselines.dagger", "--data", str(clustered_data), "--experts-dir",
                          str(tmp_path / "nowhere"), "--eval-splits", "train"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("baselines/dagger.py: no expert for cluster 0")


def test_dagger_expert_run_labels_its_own_goals(tiny_data, tmp_path, fake_expert):
    """--expert-run: one run directory (an untrained expert said to be trained on goals 1 and 5) labels those goals
    alone, and the last student is evaluated on them, or on those of them --eval-goals names."""
    run = fake_expert(tmp_path / "experts", "all")
    config = json.loads((run / "config.json").read_text())
    config["args"]["nominal_orientation_prob"] = E.EnvConfig.nominal_orientation_prob  # the fixtures' compiled env
    dataset.write_json(run / "config.json", dict(config, data_root=str(tiny_data.root.resolve()), train_goals=[1, 5]))
    args = DG.Args(data=str(tiny_data.root), expert_run=str(run), iterations=1, episodes_per_goal=1, num_envs=4,
                   episode_length=3, success_scale=RELAXED, obs_steps=2, horizon=2, hidden_sizes=(32,),
                   train_steps=2, steps_per_call=2, warmup_steps=1, checkpoint_every=2, rollout="loop",
                   iteration_eval_episodes=0, eval_episodes=1, eval_splits=("train",),
                   out_dir=str(tmp_path / "dagger"), progress=False)
    report = DG.main(args)
    assert [g["goal"] for g in report["train"]["per_goal"]] == [1, 5] and report["experts"] == "run"
    report = DG.main(dataclasses.replace(args, eval_goals=(5,)))  # the finished run, evaluated again
    assert [g["goal"] for g in report["train"]["per_goal"]] == [5]
    assert sorted(D.load(tmp_path / "dagger" / "data").traj_goal.tolist()) == [1, 5]
    settings = json.loads((tmp_path / "dagger" / "config.json").read_text())["settings"]
    assert settings["expert_dirs"] == {"run": str(run)}
    nominal = E.EnvConfig.nominal_orientation_prob  # the run's, recorded
    assert settings["nominal_orientation_prob"] == report["nominal_orientation_prob"] == nominal
    assert DG.default_out_dir(DG.Args(expert_run=str(run)), "tiny").as_posix() == \
        f"runs/baselines/dagger-tiny-{run.name}-bc-s0"


def test_dagger_scan_rollout_traces_on_the_real_env(tiny_data):
    """The accelerators' rollout, one lax.scan over the episode (too slow to compile on a CPU), traces on the real
    env with the mixture of an expert and a BC student: the records and the labels have their (T, B, ...) shapes."""
    env = D.make_env(tasks_from_dataset(tiny_data), 300)
    expert = experts.Expert(experts.expert_state_like(E.TEACHER_OBS_DIM, E.ACTION_DIM, (32, 32)).params["actor"],
                       experts.RunningMeanStd.create(E.TEACHER_OBS_DIM), {"hidden_sizes": [32, 32], "init_std": 0.8},
                       "teacher", 0)
    args = DG.Args(num_envs=8, rollout="scan", geometry="pose+bbox", hidden_sizes=(32,), mixing="episode")
    col = DG.make_collector(args, env, D.expert_policy(expert), ["student", "bbox"], "teacher")
    dim = E.STUDENT_OBS_DIM + 6
    norm = students.identity_norms(dim, E.ACTION_DIM)
    student = BC.make_train(DG.student_args(args), dim, E.ACTION_DIM).init(jax.random.PRNGKey(0), norm)
    params = ((expert.actor_params, expert.obs_norm), student.ema_params, student.norm, np.float32(0.5))
    recs = jax.eval_shape(col.rollout, params, col.carry, jnp.arange(8, dtype=jnp.int32), jax.random.PRNGKey(1))
    assert recs.obs["teacher"].shape == (300, 8, E.TEACHER_OBS_DIM) and recs.obs["bbox"].shape == (300, 8, 6)
    assert recs.action.shape == (300, 8, E.ACTION_DIM) and recs.done.dtype == bool
    labels = jax.eval_shape(col.label, params[0], recs.obs["teacher"])
    assert labels.shape == (300, 8, E.ACTION_DIM)


# ----------------------------------------------------------------------------------------------------------
# PPO variants


def parse_command(command: str) -> PE.Args:
    words = shlex.split(command)
    assert words[:2] == ["python", "ppo_expert.py"]
    return tyro.cli(PE.Args, args=words[2:])


def one(variant, **kw) -> PE.Args:
    (a,) = PV.plan(PV.Args(variant=variant, **kw))
    assert parse_command(PV.command_line(a)) == a  # the printed command is exactly this run
    return a


def test_ppo_variants_build_ppo_expert_args():
    out = lambda a: experts.default_out_dir(a, "default").as_posix()  # noqa: E731
    a = one("sum")
    assert (a.reward, a.cluster, a.obs) == ("sum", "all", "teacher")
    assert out(a) == "runs/experts/default-call-sum-teacher-s0"
    assert out(one("sum", cluster="3")) == "runs/experts/default-c3-sum-teacher-s0"
    a = one("os", objects=9, seed=1)
    assert (a.obs, a.objects, a.reward, a.total_timesteps) == ("student", 9, "mutual", 5_760_000_000)
    assert out(a) == "runs/experts/default-call-mutual-student-s1-o9"
    assert out(one("os")) == "runs/experts/default-call-mutual-student-s0"  # all objects
    assert out(one("se")) == "runs/experts/default-call-mutual-teacher-s0"
    a = one("moef", cluster="3")
    assert a.init_from == "runs/experts/default-call-mutual-teacher-s0" and out(a) == \
        "runs/experts/default-c3-mutual-teacher-s0-ft"
    assert PV.command_line(a) == ("python ppo_expert.py --cluster 3 --init-from "
                                  "runs/experts/default-call-mutual-teacher-s0")
    assert out(one("moe", cluster="7")) == "runs/experts/default-c7-mutual-teacher-s0"
    # other ppo_expert flags pass through and are printed
    a = one("sum", data="tiny", ppo=PE.Args(num_envs=64, hidden_sizes=(32, 32), progress=False))
    assert (a.data, a.num_envs, a.hidden_sizes, a.progress) == ("tiny", 64, (32, 32), False)
    assert PV.command_line(a) == "python ppo_expert.py --data tiny --reward sum --num-envs 64 --no-progress " \
        "--hidden-sizes 32 32"
    runs = PV.plan(PV.Args(variant="moe", cluster="each"), clusters=[0, 2, 5])
    assert [r.cluster for r in runs] == ["0", "2", "5"]
    # the sub variants
    sub = [4, 1, 9, 0, 12]
    (se_sub,) = PV.plan(PV.Args(variant="se-sub"), clusters=sub)
    assert se_sub.cluster == "0,1,4,9,12" and out(se_sub) == "runs/experts/default-c0-1-4-9-12-mutual-teacher-s0"
    assert [r.cluster for r in PV.plan(PV.Args(variant="moe-sub"), clusters=sub)] == ["4", "1", "9", "0", "12"]
    moef = PV.plan(PV.Args(variant="moef-sub"), clusters=sub)
    assert all(r.init_from == "runs/experts/default-c0-1-4-9-12-mutual-teacher-s0" for r in moef)
    assert moef[0].out_dir == "runs/experts/default-c4-mutual-teacher-s0-ft-sub"  # apart from moef's
    for r in moef:
        assert parse_command(PV.command_line(r)) == r
    with pytest.raises(PE.UsageError, match="--ppo.reward is set by the variant; leave it out"):
        PV.plan(PV.Args(variant="se", ppo=PE.Args(reward="sum")))
    with pytest.raises(PE.UsageError, match="--ppo.cluster is set by the variant; pass --cluster instead"):
        PV.plan(PV.Args(variant="sum", ppo=PE.Args(cluster="3")))
    with pytest.raises(PE.UsageError, match="trains one expert per cluster: pass --cluster"):
        PV.plan(PV.Args(variant="moe"))
    with pytest.raises(PE.UsageError, match="--cluster each trains one expert per cluster: use it with --variant moe"):
        PV.plan(PV.Args(variant="sum", cluster="each"))
    with pytest.raises(PE.UsageError, match="--variant se-sub chooses its clusters itself"):
        PV.plan(PV.Args(variant="se-sub", cluster="3"), clusters=sub)
    with pytest.raises(PE.UsageError, match="--objects is PPO-OS's"):
        PV.plan(PV.Args(variant="se", objects=9))


def test_sub_cluster_rule_on_a_hand_made_evaluation():
    """20 clusters of 3 goals; cluster c's goals succeed at (c * 7 % 20) / 20 on average, so the ranking by success
    is a known permutation; the rule picks ranks 2, 6, 10, 13, 17 (round half up of q * 19)."""
    labels = np.repeat(np.arange(20), 3)
    level = (np.arange(20) * 7 % 20) / 20  # a permutation of 0, 0.05, ..., 0.95
    per_goal = [{"goal": g, "success": float(level[labels[g]] + (g % 3 - 1) * 0.01)} for g in range(60)]
    picked, success = PV.sub_clusters(per_goal, labels)
    by_rank = np.argsort(level)
    assert picked == [int(by_rank[r]) for r in (2, 6, 10, 13, 17)]
    assert [success[c] for c in picked] == pytest.approx([0.1, 0.3, 0.5, 0.65, 0.85])
    # ties are broken by cluster id; clusters without evaluated goals are not ranked
    flat = [{"goal": g, "success": 0.5} for g in range(0, 30)]  # clusters 0..9, all equal
    assert PV.sub_clusters(flat, labels)[0] == [1, 3, 5, 6, 8]  # ranks round(q * 9): 1, 3, 5 (4.5 up), 6, 8
    with pytest.raises(PE.UsageError, match="covers 3 clusters, the sub rule picks 5"):
        PV.sub_clusters(flat[:9], labels)
    with pytest.raises(PE.UsageError, match="names goal 99"):
        PV.sub_clusters([{"goal": 99, "success": 1.0}], labels)


def test_ppo_variants_main_reads_the_se_evaluation_and_runs_ppo_expert(tiny_data, tmp_path, monkeypatch, capsys):
    """On a copy of the tiny data set with 7 clusters (goal id mod 7): the SE run's eval.json ranks them; --variant
    sub prints the five, moe-sub runs ppo_expert.main on each (recorded, not trained), --dry-run runs nothing."""
    root = tmp_path / "data"
    shutil.copytree(tiny_data.root, root)
    G = tiny_data.num_goals
    dataset.save_clusters(root, np.arange(G) % 7, source="test")
    se = tmp_path / "se"
    se.mkdir()
    level = [0.9, 0.1, 0.5, 0.3, 0.7, 0.0, 0.6]  # per cluster; ascending: 5, 1, 3, 2, 6, 4, 0
    dataset.write_json(se / "eval.json", {"train": {"per_goal": [{"goal": g, "success": level[g % 7]}
                                                                 for g in range(G)]}})
    calls = []
    monkeypatch.setattr(PE, "main", lambda a: calls.append(a) or {"train": {"success": 0.5}})
    out = PV.main(PV.Args(variant="sub", data=str(root), se_run=str(se)))
    assert out["clusters"] == [1, 3, 2, 6, 4] and calls == []  # ranks 1..5 of 7 (round(q * 6))
    assert "c1 (0.100), c3 (0.300), c2 (0.500), c6 (0.600), c4 (0.700)" in capsys.readouterr().out
    out = PV.main(PV.Args(variant="moe-sub", data=str(root), se_run=str(se), dry_run=True))
    assert calls == [] and out["commands"][0] == f"python ppo_expert.py --data {root} --cluster 1"
    out = PV.main(PV.Args(variant="moe-sub", data=str(root), se_run=str(se)))
    assert [a.cluster for a in calls] == ["1", "3", "2", "6", "4"] and len(out["reports"]) == 5
    assert all(a.data == str(root) and a.reward == "mutual" for a in calls)
    with pytest.raises(PE.UsageError, match="no .*eval.json: train and evaluate Ours-SE first"):
        PV.main(PV.Args(variant="se-sub", data=str(root), se_run=str(tmp_path / "nothing")))
    # MoEF fine-tunes from the finished SE only, unless --init-from names a checkpoint to take as it is
    with pytest.raises(PE.UsageError, match=r"nothing has not finished \(no eval.json\): train and evaluate it first "
                                            r"\(--variant se\), or pass --init-from"):
        PV.main(PV.Args(variant="moef", cluster="1", data=str(root), se_run=str(tmp_path / "nothing")))
    calls.clear()
    PV.main(PV.Args(variant="moef", cluster="1", data=str(root), init_from=str(tmp_path / "nothing")))
    assert [(a.cluster, a.init_from) for a in calls] == [("1", str(tmp_path / "nothing"))]
