"""ppo_expert.py: GAE, the PPO loss and its pieces against plain references; PPO solving a toy task through
make_train; data parallel over two forced CPU devices; the script end to end on the tiny data set, resumed;
bad input. Only the end-to-end test compiles the MJX scene (the update chunk and the evaluation)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from toy_env import ToyEnv

import common
import env as E
import experts
import ppo_expert as PE
from assets import dataset
from assets.rotations import quat_to_mat
from assets.tasks import GoalPool, draw_goal, make_goal_pool, tasks_from_dataset

ROOT = pathlib.Path(__file__).resolve().parents[1]

# A small PPO for the toy env: the paper's hyperparameters but 8 steps x 5 epochs, smaller networks, few envs.
TOY = PE.Args(num_envs=64, num_steps=8, num_epochs=5, total_timesteps=64 * 8 * 40, hidden_sizes=(64, 64),
              eval_episodes=8)


# ----------------------------------------------------------------------------------------------------------
# pure functions


def test_gae_matches_python_loop():
    rng = np.random.default_rng(0)
    T, N, gamma, lam = 16, 8, 0.99, 0.95
    reward, value, bootstrap = rng.normal(size=(T, N)), rng.normal(size=(T, N)), rng.normal(size=(T, N))
    last_value = rng.normal(size=N)
    done = (rng.uniform(size=(T, N)) < 0.3).astype(np.float32)
    truncation = done * (rng.uniform(size=(T, N)) < 0.5)  # a truncation is a done
    assert truncation.sum() >= 3 and (done - truncation).sum() >= 3

    expected = np.zeros((T, N))
    for n in range(N):
        adv = 0.0
        for t in reversed(range(T)):
            if truncation[t, n]:  # cut by the time limit: the episode's future is worth V(final_obs)
                future, adv = bootstrap[t, n], 0.0
            elif done[t, n]:  # success or fall: no future
                future, adv = 0.0, 0.0
            else:
                future = last_value[n] if t == T - 1 else value[t + 1, n]
            adv = reward[t, n] + gamma * future - value[t, n] + gamma * lam * adv
            expected[t, n] = adv

    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    advantage, target = PE.compute_gae(f32(reward), f32(value), f32(done), f32(truncation), f32(bootstrap),
                                       f32(last_value), gamma, lam)
    np.testing.assert_allclose(np.asarray(advantage), expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(target), expected + value, rtol=1e-5, atol=1e-5)


def test_ppo_loss_terms_by_hand():
    # ratios 1.5, 0.5, 1.1, 0.5 with advantages 1, 1, -2, -1 and clip 0.2:
    #   min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; min(-2.2, -2.2) = -2.2; min(-0.5, -0.8) = -0.8
    #   policy loss = -(1.2 + 0.5 - 2.2 - 0.8) / 4 = 0.325; clipped ratios (|r - 1| > 0.2): 3 of 4
    old_log_prob = jnp.array([-1.0, -2.0, 0.5, 0.0])
    log_prob = old_log_prob + jnp.log(jnp.array([1.5, 0.5, 1.1, 0.5]))
    advantage = jnp.array([1.0, 1.0, -2.0, -1.0])
    # values: moved by +0.1 (inside the clip), +0.5 and -0.5 (outside), 0 from the rollout's
    #   unclipped errors (v - R)^2: (1 - 2)^2 = 1, (2 - 3)^2 = 1, (-0.5 - 0)^2 = 0.25, (0 - 1)^2 = 1
    #   clipped v: 1.0, 1.7, -0.2, 0.0 -> errors 1, 1.69, 0.04, 1; elementwise max: 1, 1.69, 0.25, 1
    old_value = jnp.array([0.9, 1.5, 0.0, 0.0])
    value = jnp.array([1.0, 2.0, -0.5, 0.0])
    target = jnp.array([2.0, 3.0, 0.0, 1.0])
    terms = PE.ppo_loss_terms(log_prob, old_log_prob, advantage, value, old_value, target, clip_eps=0.2)
    np.testing.assert_allclose(float(terms.policy), 0.325, rtol=1e-6)
    np.testing.assert_allclose(float(terms.value), (1 + 1.69 + 0.25 + 1) / 4, rtol=1e-6)
    np.testing.assert_allclose(float(terms.clip_frac), 0.75)
    plain = PE.ppo_loss_terms(log_prob, old_log_prob, advantage, value, old_value, target, 0.2, clip_value=False)
    np.testing.assert_allclose(float(plain.value), (1 + 1 + 0.25 + 1) / 4, rtol=1e-6)


def test_gaussian_log_prob_entropy_and_kl_match_closed_forms():
    rng = np.random.default_rng(1)
    x, mu, mu2 = rng.normal(size=(3, 5, 4))
    log_std, log_std2 = rng.normal(size=(2, 4)) * 0.3
    std, std2 = np.exp(log_std), np.exp(log_std2)
    ref = np.sum(-0.5 * ((x - mu) / std) ** 2 - np.log(std * np.sqrt(2 * np.pi)), -1)
    np.testing.assert_allclose(np.asarray(PE.gaussian_log_prob(x, mu, log_std)), ref, rtol=1e-5)
    np.testing.assert_allclose(float(PE.gaussian_entropy(jnp.asarray(log_std))),
                               np.sum(0.5 * np.log(2 * np.pi * np.e * std**2)), rtol=1e-5)
    kl = np.sum(np.log(std2 / std) + (std**2 + (mu - mu2) ** 2) / (2 * std2**2) - 0.5, -1)
    np.testing.assert_allclose(np.asarray(PE.gaussian_kl(mu, log_std, mu2, log_std2)), kl, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(PE.gaussian_kl(mu, log_std, mu, log_std)), 0.0, atol=1e-6)


def test_adaptive_learning_rate():
    lr = lambda lr, kl: float(PE.adapt_learning_rate(jnp.float32(lr), jnp.float32(kl), 0.016))  # noqa: E731
    assert math.isclose(lr(3e-4, 0.05), 2e-4, rel_tol=1e-5)  # kl > 2 target: / 1.5
    assert math.isclose(lr(3e-4, 0.001), 4.5e-4, rel_tol=1e-5)  # kl < target / 2: * 1.5
    assert math.isclose(lr(3e-4, 0.016), 3e-4, rel_tol=1e-5)  # in between: kept
    assert math.isclose(lr(1.2e-5, 1.0), 1e-5, rel_tol=1e-5)  # clamped below
    assert math.isclose(lr(9e-3, 0.001), 1e-2, rel_tol=1e-5)  # and above
    assert math.isclose(lr(3e-4, 0.0), 3e-4, rel_tol=1e-5)  # no KL measured yet: kept


def test_normalizer_matches_numpy_over_batches():
    rng = np.random.default_rng(2)
    chunks = [rng.normal(3.0, 2.0, size=(n, 5)) * np.arange(1, 6) for n in (7, 64, 33)]
    norm = experts.RunningMeanStd.create(5)
    for c in chunks:
        norm = PE.update_normalizer(norm, jnp.asarray(c, jnp.float32))
    every = np.concatenate(chunks)
    np.testing.assert_allclose(np.asarray(norm.mean), every.mean(0), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(norm.var), every.var(0), rtol=1e-3)
    z = np.asarray(experts.normalize(norm, jnp.asarray(every, jnp.float32)))
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-3)
    np.testing.assert_allclose(z.std(0), 1.0, atol=1e-3)


# ----------------------------------------------------------------------------------------------------------
# PPO on the toy env, one and two devices


def test_ppo_learns_toy_task():
    """make_train's code path, on the 2-D reaching env: the deterministic policy reaches its target in at
    least 80% of episodes after 40 updates; untrained (mean action about zero) in almost none."""
    trainer = PE.make_train(TOY, ToyEnv())
    runner, metrics = trainer.train(jax.random.PRNGKey(0))
    assert metrics["update"].shape == (trainer.num_updates,) == (40,)
    assert int(metrics["update"][-1]) == 40 and int(runner.train.update) == 40
    assert np.all(np.isfinite(np.asarray(metrics["loss/total"])))
    lr = np.asarray(metrics["lr"])
    assert np.all((lr >= PE.LR_MIN * 0.999) & (lr <= PE.LR_MAX * 1.001)) and len(np.unique(lr)) > 1  # adapted
    # the episodes and successes split by goal add up to the totals
    by_goal, won = np.asarray(metrics["goal/episodes"]), np.asarray(metrics["goal/successes"])
    assert by_goal.shape == won.shape == (40, 4) and np.all(won <= by_goal)
    np.testing.assert_array_equal(by_goal.sum(1), np.asarray(metrics["episodes"]))
    rate, episodes = np.asarray(metrics["success_rate"]), np.asarray(metrics["episodes"])
    np.testing.assert_allclose(won.sum(1), np.where(episodes > 0, rate, 0) * episodes, atol=1e-3)
    assert won[-10:].sum() > 0 and np.all(by_goal[-10:].sum(0) > 0)  # every goal drawn, some succeed
    row = experts.scalars(metrics, 39, pool_goals=[0, 1, 2, 3])
    assert "goal/episodes" not in row and row["goal/2/episodes"] == by_goal[39, 2]
    assert "goal/0/episodes" not in experts.scalars(metrics, 39, pool_goals=np.arange(experts.GOAL_SLOTS + 1))
    eval_env = ToyEnv(config=E.EnvConfig(episode_length=25, resample_goal=False))
    goals = np.arange(4)
    untrained = PE.evaluate(TOY, eval_env, trainer.init(jax.random.PRNGKey(0)).train, goals, jax.random.PRNGKey(1))
    trained = PE.evaluate(TOY, eval_env, runner.train, goals, jax.random.PRNGKey(1))
    print("toy success per goal, untrained:", untrained, "trained:", trained)
    assert untrained.mean() < 0.2
    assert trained.mean() >= 0.8 and trained.shape == (4,)


def test_staggered_starts_spread_the_first_time_outs():
    """--stagger-starts (default): the envs' first episodes start at random steps of the time limit;
    without it every env starts at step 0."""
    steps = np.asarray(PE.make_train(TOY, ToyEnv()).init(jax.random.PRNGKey(0)).env_state.info["step"])
    assert steps.min() >= 0 and steps.max() < 25 and len(np.unique(steps)) > 10
    flat = PE.make_train(dataclasses.replace(TOY, stagger_starts=False), ToyEnv()).init(jax.random.PRNGKey(0))
    assert not np.any(np.asarray(flat.env_state.info["step"]))


_TWO_DEVICES = """
import json, os
os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
import jax, numpy as np
import common
import ppo_expert as PE
common.enable_compilation_cache(os.environ.get("JAX_COMPILATION_CACHE_DIR", ".jax_cache"))
from test_ppo_expert import TOY
from toy_env import ToyEnv
assert jax.device_count() == 2, jax.devices()
args = PE.dataclasses.replace(TOY, total_timesteps=TOY.num_envs * TOY.num_steps * 5)
runner, metrics = PE.make_train(args, ToyEnv()).train(jax.random.PRNGKey(0))
obs = runner.env_state.obs["teacher"]
kernel = runner.train.params["actor"]["params"]["MLP_0"]["Dense_0"]["kernel"]
# --goal-sampling failure: the counts summed over both devices' envs, the same on both
failing, fail_metrics = PE.make_train(PE.dataclasses.replace(args, goal_sampling="failure"), ToyEnv()).train(
    jax.random.PRNGKey(0))
episodes = np.asarray(fail_metrics["episodes"])
try:
    PE.make_train(PE.dataclasses.replace(TOY, num_envs=5), ToyEnv())
    error = None
except PE.UsageError as e:
    error = str(e)
print(json.dumps({
    "shapes": {k: list(np.shape(v)) for k, v in metrics.items()},
    "finite": bool(np.all(np.isfinite(np.asarray(metrics["loss/total"])))),
    "env_shards": [list(s.data.shape) for s in obs.addressable_shards],
    "param_copies_equal": bool(np.array_equal(*[np.asarray(s.data) for s in kernel.addressable_shards])),
    "counts": [float(np.asarray(failing.goal_stats[0]).sum()),
               float(sum(0.98 ** (4 - u) * episodes[u] for u in range(5)))],
    "counts_equal": bool(np.array_equal(*[np.asarray(s.data) for s in failing.goal_stats.addressable_shards])),
    "error": error}))
"""


def test_data_parallel_on_two_cpu_devices():
    """The same toy run on two forced host devices (a subprocess: the device count is fixed when jax starts):
    envs split 32 + 32, parameters identical on both, metrics shaped as on one device, --goal-sampling failure's
    counts over both devices' episodes and the same on both; --num-envs 5 is refused with one sentence."""
    run = subprocess.run([sys.executable, "-c", _TWO_DEVICES], cwd=ROOT, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{ROOT / 'tests'}"), timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["env_shards"] == [[32, 6], [32, 6]]
    assert out["param_copies_equal"] and out["finite"]
    assert out["counts_equal"] and out["counts"][0] > 0
    assert out["counts"][0] == pytest.approx(out["counts"][1], rel=1e-5)
    args = dataclasses.replace(TOY, total_timesteps=TOY.num_envs * TOY.num_steps * 5)
    _, metrics = PE.make_train(args, ToyEnv()).train(jax.random.PRNGKey(0))
    assert out["shapes"] == {k: list(np.shape(v)) for k, v in metrics.items()}
    assert out["shapes"]["success_rate"] == [5]
    assert out["error"].startswith("--num-envs 5 does not split evenly over 2 devices")


# ----------------------------------------------------------------------------------------------------------
# the script on the tiny data set


@pytest.fixture(scope="module")
def clustered_data(tiny_data, tmp_path_factory) -> pathlib.Path:
    """A copy of the tiny data set with a clusters.npz: cluster 0 holds the goals on objects 0 and 1,
    cluster 2 the rest; cluster 1 is empty."""
    root = tmp_path_factory.mktemp("data") / "tiny"
    shutil.copytree(tiny_data.root, root)
    labels = np.where(tiny_data.goals["object_id"] < 2, 0, 2)
    assert (labels == 0).sum() >= 2 and (labels == 2).sum() >= 1
    dataset.save_clusters(root, labels, source="test")
    return root


def _tiny_args(data, out_dir, **kw) -> PE.Args:
    """4 envs, 8-step rollouts and 5 epochs (not the authors' 12 and 2: shorter to compile), 8-step episodes,
    small networks: one update is 32 env steps, and every env times out once in every rollout (so the
    truncation bootstrap is on the path): the first episodes, staggered, after a random 1-8 steps, the later
    ones at the last step of each rollout."""
    return PE.Args(data=str(data), cluster="0", num_envs=4, updates_per_call=1, episode_length=8, num_steps=8,
                   num_epochs=5,
                   hidden_sizes=(32, 32), out_dir=str(out_dir), progress=False, checkpoint_every=1, **kw)


def _raw_checkpoint(run_dir: pathlib.Path, step: int) -> dict:
    """A checkpoint's train state as nested dicts of arrays (no target tree needed)."""
    import orbax.checkpoint as ocp

    with ocp.CheckpointManager((run_dir / "checkpoints").resolve()) as mgr:
        return mgr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore())).state


def test_main_end_to_end_and_resume(clustered_data, tmp_path, capsys):
    """Two updates (two calls of the compiled chunk) on cluster 0 of the tiny data set write config,
    checkpoints, metrics, TensorBoard events and eval.json; the same run with the sum reward reuses its
    programs; rerun with a larger budget, the script resumes from the last checkpoint and continues the step
    count; a new run fine-tunes from it; a student-observation run refuses to. Two MJX programs are compiled (the
    update chunk and the evaluation step); the other runs, whatever their step budgets, reuse them."""
    data = dataset.load(clustered_data)
    cluster0 = np.flatnonzero(data.goals["object_id"] < 2)
    out = tmp_path / "run"
    # asked for chunks of two updates, which XLA:CPU miscompiles (objects launched off the table, episodes ending
    # after 2-3 steps: docs/known_problems.md), the script runs one update per call on the CPU
    capsys.readouterr()
    report = PE.main(dataclasses.replace(_tiny_args(clustered_data, out, total_timesteps=64, eval_episodes=2),
                                         updates_per_call=2))
    assert "--updates-per-call 2 -> 1" in capsys.readouterr().out

    config = json.loads((out / "config.json").read_text())
    assert config["args"]["cluster"] == "0" and config["args"]["num_envs"] == 4
    assert config["args"]["updates_per_call"] == 1
    assert config["train_goals"] == cluster0.tolist() and config["test_goals"] == []
    assert sorted(p.name for p in (out / "checkpoints").iterdir() if p.name.isdigit()) == ["1", "2"]
    assert list(out.glob("events.out.tfevents.*"))
    rows = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
    assert [(r["update"], r["global_step"]) for r in rows] == [(1, 32), (2, 64)]
    for key in ("success_rate", "episode_return", "episode_length", "env/reward/total", "env/reward/action",
                "env/reward/psi_pos", "env/reward/psi_ori", "env/reward/psi_joint", "env/reward/psi_min",
                "env/reward/distance", "env/reward/action_penalty", "env/reward/bonus", "env/reward/action_rate",
                "env/action/change", "env/dist/pos", "sps", "lr", "kl", "loss/policy", "loss/value", "policy_std",
                "grad_norm/actor", "grad_norm/critic", "grad_clip_scale"):
        assert key in rows[0], key
    for r in rows:  # the scale optax's global-norm clip applied, from the two networks' gradient norms
        assert r["grad_norm/actor"] > 0 and r["grad_norm/critic"] > 0 and 0 < r["grad_clip_scale"] <= 1
    assert all(r["episodes"] == 4 for r in rows)  # every env timed out once per rollout
    assert all(sum(r[f"goal/{g}/episodes"] for g in cluster0) == 4 for r in rows)  # split by goal
    for r in rows:  # each goal's mean distances at its episodes' ends, where it had any
        for g in cluster0:
            final = [r[f"goal/{g}/final/{d}"] for d in ("pos", "ori", "joint")]
            assert all(v is None for v in final) if not r[f"goal/{g}/episodes"] else all(v >= 0 for v in final)
    assert rows[0]["episode_length"] < 8.0 and rows[1]["episode_length"] == 8.0  # staggered first episodes
    assert rows[-1]["sps"] > 0 and all(math.isfinite(r["loss/value"]) for r in rows)

    ev = json.loads((out / "eval.json").read_text())
    assert ev == json.loads(json.dumps(report))
    assert ev["test"] is None and ev["episodes_per_goal"] == 2 and ev["update"] == 2
    assert [g["goal"] for g in ev["train"]["per_goal"]] == cluster0.tolist()
    categories = {data.objects[o].category for o in data.goals["object_id"][cluster0]}
    assert set(ev["train"]["per_category"]) == categories
    assert 0.0 <= ev["train"]["success"] <= 1.0
    final = ev["train"]["final_distance_median"]  # at the end of the deterministic episodes
    assert set(final) == {"pos", "ori", "joint"} and all(0 <= v < 10 for v in final.values())
    assert all(set(g["final_distance_median"]) == set(final) for g in ev["train"]["per_goal"])

    # PPO-SUM beside it: the reward kind is data of the programs (env.Settings), so this run traces nothing anew
    # (common.shared) and plays the same first rollout (same seed and goals), rewarded by the sum reward
    capsys.readouterr()
    PE.main(_tiny_args(clustered_data, tmp_path / "sum", total_timesteps=64, eval_episodes=2, reward="sum"))
    assert "the update chunk is an earlier run's" in capsys.readouterr().out
    mutual, summed = rows[0], json.loads((tmp_path / "sum" / "metrics.jsonl").read_text().splitlines()[0])
    assert summed["env/dist/pos"] == mutual["env/dist/pos"]
    assert summed["env/reward/total"] > mutual["env/reward/total"]  # the min factor of the mutual reward is < 1
    assert summed["env/reward/psi_min"] == mutual["env/reward/psi_min"]  # the same distances, another reward
    # the terms average to the total (the action rate's weight is 0 by default)
    terms = sum(mutual[f"env/reward/{t}"] for t in ("distance", "action_penalty", "bonus", "action_rate"))
    assert mutual["env/reward/action_rate"] == 0.0 and terms == pytest.approx(mutual["env/reward/total"], rel=1e-4)
    # the action-rate penalty (ours) is data too: the same program, the same first rollout, its weight in the reward
    capsys.readouterr()
    PE.main(_tiny_args(clustered_data, tmp_path / "rate", total_timesteps=32, eval_episodes=0, action_rate_coef=0.5))
    assert "the update chunk is an earlier run's" in capsys.readouterr().out
    rate = json.loads((tmp_path / "rate" / "metrics.jsonl").read_text().splitlines()[0])
    assert rate["env/dist/pos"] == mutual["env/dist/pos"] and rate["env/action/change"] == mutual["env/action/change"]
    assert rate["env/reward/action_rate"] == pytest.approx(-0.5 * mutual["env/action/change"], rel=1e-4)
    assert rate["env/reward/total"] == pytest.approx(mutual["env/reward/total"] + rate["env/reward/action_rate"],
                                                     rel=1e-4)

    # RESUME: same directory, budget for four updates but a time limit that one chunk exceeds: the third
    # continues from checkpoint 2, is checkpointed, and the run stops there without evaluating
    capsys.readouterr()
    assert PE.main(_tiny_args(clustered_data, out, total_timesteps=128, eval_episodes=2, time_limit=1e-6)) is None
    assert "the update chunk is an earlier run's" in capsys.readouterr().out  # another budget, same program
    rows = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
    assert [(r["update"], r["global_step"]) for r in rows] == [(1, 32), (2, 64), (3, 96)]
    assert (out / "checkpoints" / "3").is_dir()

    # a rerun into the same directory with arguments that make it another run is refused, before any compile
    with pytest.raises(PE.UsageError, match="is a run with --reward 'mutual', not --reward 'sum'"):
        PE.main(_tiny_args(clustered_data, out, total_timesteps=128, eval_episodes=0, reward="sum"))

    # a run kept from before --normalize-value became the default (its config lacks the key) ran without it
    config = json.loads((out / "config.json").read_text())
    kept = dict(config["args"])
    del config["args"]["normalize_value"]
    dataset.write_json(out / "config.json", config)
    with pytest.raises(PE.UsageError, match="is a run with --no-normalize-value, not --normalize-value"):
        PE.main(_tiny_args(clustered_data, out, total_timesteps=128, eval_episodes=0))
    dataset.write_json(out / "config.json", {**config, "args": kept})

    # FINE-TUNE from it (MoEF): the counts start afresh, the parameters are the expert's
    ft = tmp_path / "ft"
    PE.main(_tiny_args(clustered_data, ft, total_timesteps=32, eval_episodes=0, init_from=str(out)))
    rows = [json.loads(ln) for ln in (ft / "metrics.jsonl").read_text().splitlines()]
    assert [(r["update"], r["global_step"]) for r in rows] == [(1, 32)]
    source, tuned = _raw_checkpoint(out, 3), _raw_checkpoint(ft, 1)
    assert float(tuned["obs_norm"]["count"]) == pytest.approx(float(source["obs_norm"]["count"]) + 32)
    kernel = lambda state: np.asarray(state["params"]["actor"]["params"]["MLP_0"]["Dense_0"]["kernel"])  # noqa: E731
    # one update away from the expert's weights; a fresh initialisation would be about sqrt(2) of their norm away
    assert np.linalg.norm(kernel(tuned) - kernel(source)) < 0.5 * np.linalg.norm(kernel(source))
    # the fine-tuned run's compact record continues it on a machine that lacks the run it was fine-tuned from
    # (how the first run's shipped expert travels: README)
    moved = tmp_path / "ft-moved"
    moved.mkdir()
    for name in ("config.json", experts.RECORD_FILE):
        shutil.copy(ft / name, moved / name)
    out.rename(tmp_path / "run-gone")
    capsys.readouterr()
    PE.main(_tiny_args(clustered_data, moved, total_timesteps=64, eval_episodes=0, init_from=str(out)))
    assert "continuing from the compact record" in capsys.readouterr().out
    PE.main(_tiny_args(clustered_data, moved, total_timesteps=96, eval_episodes=0))  # no --init-from needed
    with pytest.raises(PE.UsageError, match="is a run with --init-from"):  # another one is refused
        PE.main(_tiny_args(clustered_data, moved, total_timesteps=128, eval_episodes=0, init_from=str(ft)))
    rows = [json.loads(ln) for ln in (moved / "metrics.jsonl").read_text().splitlines()]
    assert [(r["update"], r["global_step"]) for r in rows] == [(2, 64), (3, 96)]
    (tmp_path / "run-gone").rename(out)
    # demos, DAgger and videos read an expert from its record where it has no checkpoint (float16 weights)
    only = tmp_path / "record-only"
    only.mkdir()
    for name in ("config.json", experts.RECORD_FILE):
        shutil.copy(ft / name, only / name)
    assert experts.has_weights(only) and not experts.has_weights(tmp_path / "st")
    expert = experts.load_expert(only)
    assert expert.step == 1 and expert.obs == "teacher"
    np.testing.assert_allclose(np.asarray(expert.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"]),
                               kernel(tuned), rtol=1e-2, atol=1e-3)
    # nor a run whose critic regresses raw returns from one that regressed standardised ones
    with pytest.raises(PE.UsageError, match="trained with --normalize-value and this run has --no-normalize-value"):
        PE.main(_tiny_args(clustered_data, tmp_path / "raw", total_timesteps=32, normalize_value=False,
                           init_from=str(out)))
    # a student-observation run cannot fine-tune from this expert (checked before anything compiles)
    with pytest.raises(PE.UsageError, match=f"228-D observations .* {E.STUDENT_OBS_DIM}-D"):
        PE.main(_tiny_args(clustered_data, tmp_path / "st", total_timesteps=32, obs="student", init_from=str(out)))


def test_eval_report_leaves_non_finite_episodes_out_of_the_distance_medians(tiny_data):
    # goal 0: an episode whose physics went non-finite (NaN distances, unsuccessful) beside two measured ones;
    # goal 1: none measured
    distance = np.array([[[0.01, 0.1, 0.2], [np.nan] * 3, [0.03, 0.3, 0.4]], [[np.nan] * 3] * 3])
    report = common.eval_report(tiny_data, [0, 1], np.array([2 / 3, 0.0]), distance)
    first, second = report["per_goal"]
    assert first["final_distance_median"] == {"pos": 0.02, "ori": 0.2, "joint": 0.3}
    assert first["final_distance_episodes"] == 2 and second["final_distance_episodes"] == 0
    assert all(math.isnan(v) for v in second["final_distance_median"].values())
    assert report["final_distance_median"] == first["final_distance_median"]
    assert report["final_distance_episodes"] == 2 and report["success"] == pytest.approx(1 / 3)


def test_experts_of_different_clusters_share_one_compiled_chunk(clustered_data):
    """The goal pool is data of the update chunk, not a constant: envs on different goal subsets of one data set
    lower to the same program (one compilation serves every cluster's expert), and each draws only its goals."""
    data = dataset.load(clustered_data)
    tasks = tasks_from_dataset(data)
    config = E.EnvConfig(episode_length=8)
    first = E.PregraspEnv(tasks, config, goal_ids=[0])
    other = E.PregraspEnv(tasks, config, goal_ids=np.arange(1, data.num_goals), mj_model=first.mj_model)
    args = _tiny_args(clustered_data, "unused")
    texts = []
    for e in (first, other):
        trainer = PE.make_train(args, e)
        runner = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
        texts.append(trainer.update_chunk.lower(runner).as_text())
    assert texts[0] == texts[1]
    keys = jax.random.split(jax.random.PRNGKey(0), 512)
    drawn = jax.vmap(lambda k: draw_goal(k, other.goal_pool))(keys)
    assert set(np.asarray(drawn).tolist()) == set(range(1, data.num_goals))


def test_program_keys_name_what_the_programs_depend_on(clustered_data):
    """Runs share traced programs (common.shared) exactly when their program keys are equal: settings, goal
    pool, seed and cluster are data; episode length, task set and network sizes are not."""
    data = dataset.load(clustered_data)
    tasks = tasks_from_dataset(data)
    base = E.PregraspEnv(tasks, E.EnvConfig(episode_length=8), goal_ids=[0])
    settings = E.EnvConfig(episode_length=8, reward="sum", pos_threshold=0.5, obs_noise_pos_cm=2.0,
                           action_rate_coef=0.3)
    other = E.PregraspEnv(tasks, settings, goal_ids=[1, 2], mj_model=base.mj_model)
    assert other.program_key(pool_as_data=True) == base.program_key(pool_as_data=True)
    assert other.program_key() != base.program_key()  # for programs that close over the env's own pool
    longer = E.PregraspEnv(tasks, E.EnvConfig(episode_length=9), mj_model=base.mj_model)
    fewer = E.PregraspEnv(tasks_from_dataset(data, np.arange(data.num_goals) > 0), E.EnvConfig(episode_length=8))
    for env in (longer, fewer):
        assert env.program_key(pool_as_data=True) != base.program_key(pool_as_data=True)
    mesh = common.data_mesh()
    args = _tiny_args(clustered_data, "unused")
    key = experts.program_key(args, base, mesh)
    assert experts.program_key(dataclasses.replace(args, seed=3, cluster="1", reward="sum", total_timesteps=999,
                                              action_rate_coef=0.3), other, mesh) == key
    assert experts.program_key(dataclasses.replace(args, hidden_sizes=(16,)), base, mesh) != key
    assert experts.program_key(dataclasses.replace(args, bounded_mean=True), base, mesh) != key  # another network
    # the smoothing flags reach the env's config (ours; off: the paper's)
    _, config = experts.training_tasks(dataclasses.replace(args, action_rate_coef=0.3, finger_action_scale=10.0,
                                                      robot_table="box"), data)
    assert (config.action_rate_coef, config.finger_action_scale, config.robot_table) == (0.3, 10.0, "box")
    _, paper = experts.training_tasks(args, data)
    assert (paper.action_rate_coef, paper.finger_action_scale) == (0.0, E.HAND_SPEED) == (0.0, 20.0)


def test_bad_input_gets_one_sentence(clustered_data, tiny_data, tmp_path):
    data = dataset.load(clustered_data)
    with pytest.raises(PE.UsageError, match="cluster 7 does not exist: .* has clusters 0 to 2"):
        common.select_goals(data, "0,7")
    with pytest.raises(PE.UsageError, match="cluster 1 has no training goals"):
        common.select_goals(data, "1")
    with pytest.raises(PE.UsageError, match="not a cluster id"):
        common.select_goals(data, "three")
    with pytest.raises(PE.UsageError, match="run `python cluster_ae.py` first"):
        common.select_goals(tiny_data, "3")  # the original tiny set has no clusters.npz
    with pytest.raises(PE.UsageError, match="--objects 9: the cluster"):
        common.select_goals(data, "all", num_objects=9)
    # the selections themselves
    assert common.select_goals(data, "0,2").train.tolist() == common.select_goals(data, "all").train.tolist()
    one = common.select_goals(data, "all", num_objects=1, objects_seed=3)
    assert len(one.objects) == 1
    assert one.train.tolist() == np.flatnonzero(data.goals["object_id"] == one.objects[0]).tolist()
    assert experts.default_out_dir(PE.Args(cluster="1,4,7"), "default") == \
        pathlib.Path("runs/experts/default-c1-4-7-mutual-teacher-s0")
    assert experts.default_out_dir(PE.Args(cluster="3"), "default") == \
        pathlib.Path("runs/experts/default-c3-mutual-teacher-s0")
    # explicit goals
    assert common.select_goals(data, "all", goals="2,1,2").train.tolist() == [1, 2]
    assert common.select_goals(data, "all", goals="1").objects.tolist() == [data.goals["object_id"][1]]
    assert experts.default_out_dir(PE.Args(goals="1,2"), "default") == \
        pathlib.Path("runs/experts/default-g1-2-mutual-teacher-s0")
    assert experts.default_out_dir(PE.Args(goals="640", nominal_orientation_prob=1.0), "default") == \
        pathlib.Path("runs/experts/default-g640-mutual-teacher-s0-nom1")
    with pytest.raises(PE.UsageError, match="leave out --cluster"):
        common.select_goals(data, "0", goals="1")
    with pytest.raises(PE.UsageError, match="has goals 0 to"):
        common.select_goals(data, "all", goals="99999")
    with pytest.raises(PE.UsageError, match=r"--nominal-orientation-prob 1.5 is a probability; pass one in \[0, 1\]"):
        PE.main(PE.Args(data=str(clustered_data), nominal_orientation_prob=1.5, out_dir=str(tmp_path / "p")))

    # from the command line: one line on stderr, no traceback
    run = subprocess.run([sys.executable, "ppo_expert.py", "--data", str(clustered_data), "--cluster", "5",
                          "--out-dir", str(tmp_path / "x")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    assert "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("ppo_expert.py: cluster 5 does not exist")


# ----------------------------------------------------------------------------------------------------------
# several experts in one program (--cluster each), compact records, the start curriculum


def test_stacked_experts_learn_their_own_goals():
    """make_train(num_experts=2) on the toy env: each expert's envs draw only its pool's goals (one shared ids
    array, its own start and count), metrics get an experts axis, both experts learn; one expert of the
    stacked form is the single-expert trainer (same key, same pool: the same metrics)."""
    env = ToyEnv()
    pool = GoalPool(ids=jnp.asarray([0, 1, 2, 3], jnp.int32), count=jnp.asarray([2, 2], jnp.int32),
                      start=jnp.asarray([0, 2], jnp.int32))
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    runner, metrics = PE.make_train(TOY, env, num_experts=2).train(keys, pool)
    assert metrics["success_rate"].shape == (40, 2) and metrics["goal/episodes"].shape == (40, 2, 4)
    goals = np.asarray(runner.env_state.info["goal"]).reshape(2, -1)
    assert set(goals[0].tolist()) <= {0, 1} and set(goals[1].tolist()) <= {2, 3}
    episodes = np.asarray(metrics["goal/episodes"]).sum(0)  # each expert's slots are its own pool's goals
    assert np.all(episodes[:, :2] > 0) and np.all(episodes[:, 2:] == 0)
    assert np.all(np.asarray(metrics["success_rate"])[-5:] > 0.8)
    assert runner.train.params["actor"]["params"]["log_std"].shape == (2, 2)
    # one expert, stacked vs single
    one = GoalPool(ids=pool.ids, count=pool.count[:1], start=pool.start[:1])
    _, stacked = PE.make_train(TOY, env, num_experts=1).train(keys[:1], one)
    _, single = PE.make_train(TOY, env).train(keys[0], make_goal_pool([0, 1], 4))
    np.testing.assert_allclose(np.asarray(stacked["loss/total"])[:, 0], np.asarray(single["loss/total"]), rtol=1e-5)
    # the stacked evaluation: each goal with its own expert's policy
    eval_env = ToyEnv(config=E.EnvConfig(episode_length=25, resample_goal=False))
    rates = PE.evaluate(TOY, eval_env, runner.train, np.arange(4), jax.random.PRNGKey(1), experts=[0, 0, 1, 1])
    wrong = PE.evaluate(TOY, eval_env, runner.train, np.arange(4), jax.random.PRNGKey(1), experts=[1, 1, 0, 0])
    assert rates.mean() >= 0.8 and wrong.mean() < rates.mean()


def test_clip_separately_clips_each_network_alone():
    """--clip-separately: each network's gradient is clipped alone (the joint scale is the same for both);
    with it the curriculum's schedule (--rest-start-prob, annealed over --rest-start-updates) is logged."""
    args = dataclasses.replace(TOY, total_timesteps=64 * 8 * 3, max_grad_norm=1e-3)
    _, joint = PE.make_train(args, ToyEnv()).train(jax.random.PRNGKey(0))
    schedule = dataclasses.replace(args, clip_separately=True, rest_start_prob=0.6, rest_start_updates=2)
    _, annealed = PE.make_train(schedule, ToyEnv()).train(jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(annealed["rest_start_prob"]), [0.6, 0.3, 0.0], atol=1e-6)
    _, apart = PE.make_train(dataclasses.replace(args, clip_separately=True), ToyEnv()).train(jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(joint["grad_clip_scale"]), np.asarray(joint["grad_clip_scale/critic"]))
    # alone, the actor's (smaller) gradient is scaled less than by the joint norm
    assert np.all(np.asarray(apart["grad_clip_scale"])[:1] > np.asarray(joint["grad_clip_scale"])[:1])


def test_failure_goal_sampling_draws_the_failing_goals_more():
    """--goal-sampling failure (ours): each env's next goal is drawn from its own expert's pool, a share
    --failure-mix by the goals' failure rates and the rest uniformly; in training the decayed counts add up to the
    episodes the metrics count, the preference is logged, and uniform sampling (the paper's) is untouched."""
    env = ToyEnv()
    pool = GoalPool(ids=jnp.asarray([0, 1, 2, 3], jnp.int32), count=jnp.asarray([3, 1], jnp.int32),
                    start=jnp.asarray([0, 3], jnp.int32))
    n = 20000
    state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2 * n))
    # goal 0 always solved, goal 1 never, goal 2 without episodes (counts as failing), goal 3 half
    stats = jnp.asarray([[50.0, 50.0, 0.0, 10.0], [50.0, 0.0, 0.0, 5.0]])
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    for mix, expected in ((1.0, [0.0, 0.5, 0.5]), (0.5, [1 / 6, 5 / 12, 5 / 12]), (0.0, [1 / 3, 1 / 3, 1 / 3])):
        args = dataclasses.replace(TOY, goal_sampling="failure", failure_mix=mix)
        drawn, preference = jax.vmap(  # the mesh axis of one device
            lambda s, a=args: experts.failure_goals(a, s, pool, stats, keys, n, "data"),
            axis_name="data", in_axes=None, out_axes=None, axis_size=1)(state)
        p = drawn.info["params"].pool
        assert np.all(np.asarray(p.count) == 1)
        goals = np.asarray(pool.ids[p.start]).reshape(2, n)
        np.testing.assert_allclose(np.bincount(goals[0], minlength=4)[:3] / n, expected, atol=0.012)
        assert np.all(goals[1] == 3)  # the second expert's pool is goal 3 alone
        # the drawn goals' mean failure rate over the pools' (expert 0: 2/3, expert 1: 1/2)
        np.testing.assert_allclose(float(preference), (np.dot(expected, [0, 1, 1]) + 0.5) / 2 / (7 / 12), atol=0.02)
    # the env's own reset then takes the drawn goal
    reset = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), 2 * n), drawn.info["params"])
    np.testing.assert_array_equal(np.asarray(reset.info["goal"]), np.asarray(pool.ids[p.start]))
    # in training: the counts are the decayed sums of the episodes each update's metrics count
    args = dataclasses.replace(TOY, total_timesteps=64 * 8 * 4, goal_sampling="failure", failure_decay=0.5)
    runner, metrics = PE.make_train(args, env).train(jax.random.PRNGKey(0))
    episodes = np.asarray(metrics["goal/episodes"])  # (4 updates, 4 goals)
    decayed = sum(0.5 ** (3 - u) * episodes[u] for u in range(4))
    np.testing.assert_allclose(np.asarray(runner.goal_stats[0]), decayed, rtol=1e-5)
    assert np.all(np.asarray(runner.goal_stats[1]) <= np.asarray(runner.goal_stats[0]))
    assert metrics["goal_draw/failure_preference"].shape == (4,)
    _, uniform = PE.make_train(dataclasses.replace(TOY, total_timesteps=64 * 8 * 4), env).train(jax.random.PRNGKey(0))
    assert "goal_draw/failure_preference" not in uniform


def test_normalize_value_standardises_the_critic_targets(tmp_path):
    """--normalize-value: each stacked expert keeps its own statistics of the value targets (off: the identity,
    never updated), both experts still learn the toy task, and a compact record carries the statistics."""
    env = ToyEnv()
    pool = GoalPool(ids=jnp.asarray([0, 1, 2, 3], jnp.int32), count=jnp.asarray([2, 2], jnp.int32),
                      start=jnp.asarray([0, 2], jnp.int32))
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    args = TOY  # on by default
    runner, metrics = PE.make_train(args, env, num_experts=2).train(keys, pool)
    std, mean = np.asarray(metrics["value_norm/std"]), np.asarray(metrics["value_norm/mean"])
    assert std.shape == (40, 2) and np.all(np.isfinite(std)) and np.all(std > 0)
    assert not np.allclose(std[-1], 1.0) and not np.allclose(std[-1, 0], std[-1, 1])  # moved, each its own
    assert np.all(np.asarray(metrics["success_rate"])[-5:] > 0.8)
    first = jax.tree.map(lambda x: x[0], runner.train.value_norm)
    z = experts.standardize(first, jnp.asarray([mean[-1, 0], 2.0 * mean[-1, 0]]))
    np.testing.assert_allclose(float(z[0]), 0.0, atol=1e-4)  # the mean the statistics logged
    np.testing.assert_allclose(np.asarray(experts.destandardize(first, z)), [mean[-1, 0], 2.0 * mean[-1, 0]], rtol=1e-5)
    _, off = PE.make_train(dataclasses.replace(TOY, normalize_value=False), env, num_experts=2).train(keys, pool)
    np.testing.assert_array_equal(np.asarray(off["value_norm/std"]), 1.0)
    one = jax.tree.map(lambda x: x[1], runner.train)
    experts.save_record(tmp_path, one, {"update": 40, "obs": "teacher", "obs_dim": 4, "action_dim": 2,
                                   "hidden_sizes": [64, 64]}, "d" * 40)
    like = PE.make_train(TOY, env).init(jax.random.PRNGKey(3)).train
    back, _ = experts.load_record(tmp_path / experts.RECORD_FILE, like, "d" * 40)
    np.testing.assert_allclose(float(back.value_norm.mean), float(one.value_norm.mean), rtol=1e-6)
    np.testing.assert_allclose(float(back.value_norm.var), float(one.value_norm.var), rtol=1e-6)


def test_rest_starts_drop_the_object_in_a_reachable_resting_pose(clustered_data):
    """With rest_start_prob 1 every reset of a goal with reachable resting poses starts in one of them at a
    random yaw (the object's world-up axis, seen in its own frame, is a pose's); with 0, the paper's draw."""
    from assets import reachability

    data = dataset.load(clustered_data)
    quat, prob = reachability.reachable_rest_poses(data)
    goal = int(np.flatnonzero(prob.sum(1) > 0)[0])
    tasks = tasks_from_dataset(data, rest_poses=True)
    env = E.PregraspEnv(tasks, E.EnvConfig(episode_length=8, rest_start_prob=1.0))
    reset = jax.jit(jax.vmap(lambda k, s: env.reset(k, env.params._replace(settings=s), goal=jnp.int32(goal)),
                             in_axes=(0, None)))
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    up = lambda q: np.asarray(jax.vmap(lambda q: quat_to_mat(q).T @ jnp.array([0.0, 0, 1]))(q))  # noqa: E731
    obj = slice(env._obj_qpos + 3, env._obj_qpos + 7)
    seen = up(reset(keys, env.settings).data.qpos[:, obj])
    allowed = up(jnp.asarray(quat[goal][prob[goal] > 0]))
    assert np.all(np.min(np.linalg.norm(seen[:, None] - allowed[None], axis=-1), axis=1) < 1e-4)
    paper = up(reset(keys, env.settings._replace(rest_start_prob=jnp.float32(0.0))).data.qpos[:, obj])
    assert np.mean(np.min(np.linalg.norm(paper[:, None] - allowed[None], axis=-1), axis=1) < 1e-4) < 0.5


def test_each_cluster_in_one_program_end_to_end(clustered_data, tmp_path, capsys):
    """--cluster each on the tiny data set: clusters 0 and 2 (1 has no goals) train side by side, each into its
    own run directory as a single-expert run writes it; a single-expert run resumes
    from one of those checkpoints; a run directory with only config.json and record.npz continues from the
    compact record; a record of another data set and unknown clusters get one sentence."""
    out = tmp_path / "each"
    # the paper's resets and test_main_end_to_end_and_resume's sizes, so that the single-expert runs below and
    # the evaluation's env step reuse that test's compiled programs (the curriculum: the two tests above)
    args = dataclasses.replace(_tiny_args(clustered_data, out, total_timesteps=64, eval_episodes=2), cluster="each")
    reports = PE.main(args)
    runs = sorted(p.name for p in out.iterdir())
    assert runs == ["tiny-c0-mutual-teacher-s0", "tiny-c2-mutual-teacher-s0"]
    data = dataset.load(clustered_data)
    for run, report, cluster in zip(runs, reports, ("0", "2"), strict=True):
        config = json.loads((out / run / "config.json").read_text())
        assert config["args"]["cluster"] == cluster
        assert config["train_goals"] == common.select_goals(data, cluster).train.tolist()
        rows = [json.loads(ln) for ln in (out / run / "metrics.jsonl").read_text().splitlines()]
        assert [(r["update"], r["global_step"], r["rest_start_prob"]) for r in rows] == [(1, 32, 0.0), (2, 64, 0.0)]
        assert all(sum(r[f"goal/{g}/episodes"] for g in config["train_goals"]) == r["episodes"] for r in rows)
        assert json.loads((out / run / "eval.json").read_text()) == json.loads(json.dumps(report))
        assert [g["goal"] for g in report["train"]["per_goal"]] == config["train_goals"]
        assert (out / run / experts.RECORD_FILE).stat().st_size < 3e6

    # a single-expert run of cluster 2 resumes from the stacked run's checkpoint
    capsys.readouterr()
    one = dataclasses.replace(args, cluster="2", out_dir=str(out / runs[1]), total_timesteps=96, eval_episodes=0)
    PE.main(one)
    assert "resuming from update 2 (64 env steps)" in capsys.readouterr().out

    # continuing from the compact record alone (another machine): counts and parameters carried on
    moved = tmp_path / "moved"
    moved.mkdir()
    for name in ("config.json", experts.RECORD_FILE):
        shutil.copy(out / runs[0] / name, moved / name)
    PE.main(dataclasses.replace(one, cluster="0", out_dir=str(moved)))
    assert "continuing from the compact record" in capsys.readouterr().out
    rows = [json.loads(ln) for ln in (moved / "metrics.jsonl").read_text().splitlines()]
    assert [r["update"] for r in rows] == [3]
    with np.load(out / runs[0] / experts.RECORD_FILE) as before, np.load(moved / experts.RECORD_FILE) as after:
        name = next(k for k in before.files if k.startswith("params") and "kernel" in k)
        assert before[name].dtype == np.float16 and before[name].shape == after[name].shape
        assert 0 < np.linalg.norm(after[name] - before[name]) < 0.5 * np.linalg.norm(before[name])
    like = experts.expert_state_like(E.TEACHER_OBS_DIM, E.ACTION_DIM, (32, 32))
    with pytest.raises(PE.UsageError, match="was trained on another data set"):
        experts.load_record(moved / experts.RECORD_FILE, like, "0" * 40)
    with pytest.raises(PE.UsageError, match="cluster 7 does not exist"):
        PE.main(dataclasses.replace(args, cluster="each:0,7"))
    with pytest.raises(PE.UsageError, match="write each, or each: and comma-separated cluster ids"):
        PE.main(dataclasses.replace(args, cluster="eachx"))
    # the experts of one stacked run move in lockstep: cluster 2's is one update ahead now (the resume above)
    with pytest.raises(PE.UsageError, match="train in lockstep, but .* at update 2, .* at update 3"):
        PE.main(dataclasses.replace(args, total_timesteps=128))
    # --eval-at-stop: a run stopped by --time-limit is still evaluated, at the update it reached
    stopped = PE.main(dataclasses.replace(args, out_dir=str(tmp_path / "stopped"), time_limit=1e-6, eval_at_stop=True))
    assert [r["update"] for r in stopped] == [1, 1]

    # MoEF for every cluster at once: --cluster each --init-from a run that has only its compact record (a
    # generalist brought from another machine); every expert starts from its parameters and normaliser
    capsys.readouterr()
    ft = tmp_path / "each-ft"
    PE.main(dataclasses.replace(args, out_dir=str(ft), total_timesteps=32, eval_episodes=0, init_from=str(moved)))
    assert "every one of the 2 experts" in capsys.readouterr().out
    with np.load(moved / experts.RECORD_FILE) as source:
        for run in ("tiny-c0-mutual-teacher-s0-ft", "tiny-c2-mutual-teacher-s0-ft"):
            with np.load(ft / run / experts.RECORD_FILE) as tuned:
                assert float(tuned["obs_count"]) == pytest.approx(float(source["obs_count"]) + 32)
                # one update away from the generalist's weights, not a fresh initialisation's sqrt(2) of their norm
                assert np.linalg.norm(tuned[name] - source[name]) < 0.5 * np.linalg.norm(source[name])


def test_bounded_mean_stays_in_the_action_box_and_a_record_keeps_it(tmp_path):
    """--bounded-mean (ours): the Gaussian's mean is tanh of the unbounded one, inside [-1, 1] however large the
    network's output, with the same parameters; a compact record and its config.json rebuild the expert bounded
    (load_expert, expert_action: demonstrations, DAgger, videos), its meta refuses a resume without the flag, and an
    expert from before the flag acts unbounded."""
    obs_dim, action_dim, hidden = 6, 4, (16, 16)
    like = experts.expert_state_like(obs_dim, action_dim, hidden, key=jax.random.PRNGKey(3))
    params = jax.tree_util.tree_map_with_path(  # a last layer large enough to push the unbounded mean past the clip
        lambda p, x: x * 300.0 if "Dense_2" in jax.tree_util.keystr(p) else x, like.params)
    state = like.replace(params=params)
    obs = 10.0 * jax.random.normal(jax.random.PRNGKey(4), (64, obs_dim))
    free, _ = experts.Actor(action_dim, hidden, 0.8).apply(params["actor"], obs)
    bounded, _ = experts.Actor(action_dim, hidden, 0.8, bounded_mean=True).apply(params["actor"], obs)
    assert float(jnp.max(jnp.abs(free))) > 2.0
    assert float(jnp.max(jnp.abs(bounded))) <= 1.0
    np.testing.assert_allclose(np.asarray(bounded), np.tanh(np.asarray(free)), rtol=1e-5, atol=1e-6)

    args = PE.Args(hidden_sizes=hidden, bounded_mean=True)
    trainer = PE.Trainer(None, None, None, num_updates=1, steps_per_update=1, obs_dim=obs_dim, action_dim=action_dim)
    meta = experts.checkpoint_meta(args, trainer, 3, 96)
    dataset.write_json(tmp_path / "config.json", {"args": dataclasses.asdict(args)})
    experts.save_record(tmp_path, state, meta, "digest")
    assert experts.read_record(tmp_path / experts.RECORD_FILE)[1]["run"]["bounded_mean"] is True
    expert = experts.load_expert(tmp_path)  # from the record: no checkpoints
    act = np.asarray(experts.expert_action(expert, obs))
    assert expert.step == 3 and np.abs(act).max() <= 1.0 and np.abs(act).max() > 0.9
    # float16 weights: the record's mean is the bounded one of its own rounded parameters
    actor = experts.Actor(action_dim, hidden, 0.8, True)
    again, _ = actor.apply(expert.actor_params, experts.normalize(expert.obs_norm, obs))
    np.testing.assert_array_equal(act, np.asarray(again))
    with pytest.raises(PE.UsageError, match="was trained with --bounded-mean, not --no-bounded-mean"):
        experts.check_checkpoint_run(meta, "record", dataclasses.replace(args, bounded_mean=False))
    old = dataclasses.asdict(args)
    del old["bounded_mean"]  # a run from before the flag
    dataset.write_json(tmp_path / "config.json", {"args": old})
    assert np.abs(np.asarray(experts.expert_action(experts.load_expert(tmp_path), obs))).max() > 2.0
