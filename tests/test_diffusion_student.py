"""diffusion_student.py: the noise scheduler against closed forms (q(x_t | x_0), the DDPM posterior, DDIM with
eta = 1 being DDPM) and a perfect noise predictor; the normaliser, EMA and learning-rate schedule; the noise
predictor's attention masks; the student fitting a bimodal action distribution that regression averages away;
the student reaching toy targets closed loop from scripted bimodal demonstrations, and its training resumed from
a checkpoint; the script end to end on the tiny data set (its env step compiled once, shared with
test_demos.py through the persistent compilation cache) and its bad-input messages."""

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
import pytest
from toy_env import ToyEnv

import demos as D
import diffusion_student as S
import env as E
import experts
import ppo_expert as PE
import students
from assets.tasks import tasks_from_dataset

ROOT = pathlib.Path(__file__).resolve().parents[1]
# a small student for CPU tests: Chi's architecture and optimiser, 2 layers of width 64, a larger learning rate
SMALL = S.Args(n_layer=2, n_emb=64, n_head=4, p_drop_attn=0.1, learning_rate=1e-3, warmup_steps=50,
               steps_per_call=100, progress=False, rollout="scan")


def closed_form_alpha_bar(K):
    """alpha_bar_t = f((t + 1) / K) / f(0), f(s) = cos^2((s + 0.008) / 1.008 pi / 2) (Nichol & Dhariwal eq. 17),
    for t = 0 .. K - 1 (the last beta is capped at 0.999, so the last value is taken from the cap)."""
    f = lambda s: np.cos((s + 0.008) / 1.008 * np.pi / 2) ** 2  # noqa: E731
    t = np.arange(K)
    return f((t + 1) / K) / f(0.0)


# ----------------------------------------------------------------------------------------------------------
# scheduler


def test_schedule_and_forward_noising_match_closed_forms():
    K = 100
    sched = S.make_schedule(K)
    ab = closed_form_alpha_bar(K)
    np.testing.assert_allclose(np.asarray(sched.alphas_cumprod[:-1]), ab[:-1], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(sched.betas[:-1]), 1 - ab[:-1] / np.r_[1.0, ab[:-2]], rtol=1e-4, atol=1e-7)
    assert float(sched.betas[-1]) == pytest.approx(0.999)  # capped
    np.testing.assert_allclose(np.asarray(sched.alphas), 1 - np.asarray(sched.betas), rtol=1e-6, atol=1e-7)
    rng = np.random.default_rng(0)
    x0, noise = rng.uniform(-1, 1, (5, 4, 3)), rng.normal(size=(5, 4, 3))
    t = np.array([0, 10, 50, 98, 99])
    a = np.asarray(sched.alphas_cumprod)[t][:, None, None]
    xt = S.add_noise(sched, jnp.asarray(x0, jnp.float32), jnp.asarray(noise, jnp.float32), jnp.asarray(t))
    np.testing.assert_allclose(np.asarray(xt), np.sqrt(a) * x0 + np.sqrt(1 - a) * noise, rtol=1e-5, atol=1e-6)


def test_ddpm_step_is_the_posterior_of_ho_et_al():
    """q(x_{t-1} | x_t, x_0) = N(mu, var): mu = sqrt(ab_{t-1}) beta_t / (1 - ab_t) x_0 + sqrt(alpha_t) (1 - ab_{t-1})
    / (1 - ab_t) x_t, var = (1 - ab_{t-1}) / (1 - ab_t) beta_t (Ho et al. eq. 7), x_0 the one eps implies."""
    sched = S.make_schedule(100)
    ab, alpha, beta = (np.asarray(x, np.float64) for x in (sched.alphas_cumprod, sched.alphas, sched.betas))
    rng = np.random.default_rng(1)
    for t in (1, 7, 40, 99):
        xt, eps, z = rng.normal(size=(3, 6, 4, 2))
        x0 = (xt - np.sqrt(1 - ab[t]) * eps) / np.sqrt(ab[t])  # unclipped
        mu = np.sqrt(ab[t - 1]) * beta[t] / (1 - ab[t]) * x0 + np.sqrt(alpha[t]) * (1 - ab[t - 1]) / (1 - ab[t]) * xt
        var = (1 - ab[t - 1]) / (1 - ab[t]) * beta[t]
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        got = S.ddpm_step(sched, f32(eps), f32(xt), t, t - 1, f32(z), clip=False)
        np.testing.assert_allclose(np.asarray(got), mu + np.sqrt(var) * z, rtol=2e-3, atol=2e-4)
    # at t = 0 the step returns x_0 without noise
    xt, eps, z = (jnp.asarray(a, jnp.float32) for a in rng.normal(size=(3, 4, 2)))
    x0 = (xt - np.sqrt(1 - ab[0]) * eps) / np.sqrt(ab[0])
    np.testing.assert_allclose(np.asarray(S.ddpm_step(sched, eps, xt, 0, -1, z, clip=False)), x0, rtol=1e-4, atol=1e-5)


def test_ddim_with_eta_one_is_ddpm():
    """Every step of DDIM with eta = 1 over all K steps is DDPM's step (same mean, same variance): unclipped,
    with the same noise."""
    sched = S.make_schedule(100)
    rng = np.random.default_rng(2)
    for t in (99, 50, 3, 1, 0):
        xt, eps, z = (jnp.asarray(a, jnp.float32) for a in rng.normal(size=(3, 5, 4, 2)))
        ddpm = S.ddpm_step(sched, eps, xt, t, t - 1, z, clip=False)
        ddim = S.ddim_step(sched, eps, xt, t, t - 1, z, eta=1.0, clip=False)
        np.testing.assert_allclose(np.asarray(ddim), np.asarray(ddpm), rtol=1e-3, atol=1e-4)
        # and DDIM's deterministic path (eta 0) differs from it for t > 0
        if t > 0:
            assert not np.allclose(np.asarray(S.ddim_step(sched, eps, xt, t, t - 1, z, eta=0.0, clip=False)),
                                   np.asarray(ddpm), atol=1e-3)


@pytest.mark.parametrize("method,steps", [("ddpm", 100), ("ddpm", 10), ("ddim", 100), ("ddim", 10)])
def test_perfect_noise_predictor_recovers_x0(method, steps):
    """The predictor that returns the noise separating x_t from a known x_0 makes the sampler end on x_0."""
    sched = S.make_schedule(100)
    x0 = jax.random.uniform(jax.random.PRNGKey(0), (8, 4, 3), minval=-0.9, maxval=0.9)
    oracle = lambda x, t: (x - jnp.sqrt(sched.alphas_cumprod[t]) * x0) / jnp.sqrt(1 - sched.alphas_cumprod[t])  # noqa
    xT = jax.random.normal(jax.random.PRNGKey(1), x0.shape)
    out = jax.jit(lambda x, k: S.sample(sched, oracle, x, k, steps, method))(xT, jax.random.PRNGKey(2))
    np.testing.assert_allclose(np.asarray(out), np.asarray(x0), atol=1e-4)
    t, prev = S.inference_timesteps(100, steps)
    assert t[0] == 100 - 100 // steps and t[-1] == 0 and np.array_equal(prev, t - 100 // steps) and len(t) == steps


# ----------------------------------------------------------------------------------------------------------
# normaliser, EMA, learning rate, history


def test_normalizer_ema_and_learning_rate():
    x = np.array([[0.0, 5.0, 2.0], [2.0, 7.0, 2.0], [1.0, 6.0, 2.0]])
    norm = students.fit_normalizer(x)
    y = np.asarray(students.normalize(norm, jnp.asarray(x)))
    np.testing.assert_allclose(y, [[-1, -1, 0], [1, 1, 0], [0, 0, 0]], atol=1e-6)  # a constant dimension goes to 0
    np.testing.assert_allclose(np.asarray(students.unnormalize(norm, jnp.asarray(y))), x, atol=1e-5)
    # Chi's EMAModel.get_decay: 0 for the first two updates, then 1 - (1 + step - 1)^-0.75, at most 0.9999
    decay = [float(students.ema_decay(jnp.int32(s), 0.75, 0.9999)) for s in (0, 1, 2, 10, 10**7)]
    np.testing.assert_allclose(decay, [0.0, 0.0, 1 - 2**-0.75, 1 - 10**-0.75, 0.9999], rtol=1e-5)
    lr = students.lr_schedule(1e-4, 1000, 11000)
    values = [float(lr(s)) for s in (0, 500, 1000, 6000, 11000)]
    np.testing.assert_allclose(values, [0.0, 5e-5, 1e-4, 5e-5, 0.0], rtol=1e-5, atol=1e-12)


def test_observation_vectors_and_the_observation_clip():
    """--vector: the student's 89-D vector, the paper's first 69 dimensions (no hand targets), or the teacher's
    228; --obs-clip bounds what a dimension the demos barely moved becomes out of their range (0: unbounded)."""
    obs = {"student": np.arange(E.STUDENT_OBS_DIM, dtype=np.float32)[None],
           "teacher": np.arange(E.TEACHER_OBS_DIM, dtype=np.float32)[None], "bbox": np.ones((1, 6), np.float32)}
    assert students.observe(obs, "pose")["obs"].shape == (1, E.STUDENT_OBS_DIM)
    paper = students.observe(obs, "pose", "paper")["obs"]
    assert paper.shape == (1, 69) and np.array_equal(paper[0], np.arange(69))
    assert students.observe(obs, "pose+bbox", "teacher")["obs"].shape == (1, E.TEACHER_OBS_DIM + 6)
    assert students.input_keys("pose+bbox", "teacher") == ("teacher", "bbox")
    assert students.input_keys("pose", "paper") == ("student",)
    assert students.observe(obs, "pose", "student+velocities")["obs"].shape == (1, E.STUDENT_OBS_DIM + 36)
    assert students.observe(obs, "pose", "student+errors")["obs"].shape == (1, E.STUDENT_OBS_DIM + 25)
    assert students.input_keys("pose+bbox", "student+errors") == ("student", "teacher", "bbox")
    norm = students.fit_normalizer(np.array([[0.0, 1.0], [1.0, 1.0002]]))  # a span of 2e-4: scaled by 1e4
    x = jnp.asarray([[0.5, 2.0]])
    assert float(students.normalize_obs(SMALL, norm, x)[0, 1]) > 1e3
    np.testing.assert_allclose(np.asarray(students.normalize_obs(dataclasses.replace(SMALL, obs_clip=1.5), norm, x)),
                               [[0.0, 1.5]], atol=1e-5)


def test_push_history():
    hist = {"obs": jnp.arange(2 * 2 * 1, dtype=jnp.float32).reshape(2, 2, 1)}  # (B = 2, T_o = 2, 1): [0, 1], [2, 3]
    new = {"obs": jnp.array([[10.0], [20.0]])}
    out = students.push_history(hist, new, jnp.array([False, True]))
    assert out["obs"][..., 0].tolist() == [[1.0, 10.0], [20.0, 20.0]]


def test_chunk_act_executes_a_plan_then_plans_again():
    """T_a = 3: a slot executes its plan's three actions in order, then plans afresh; a slot whose episode starts
    plans at once. The plan here reads the newest observation o: [10 o, 10 o + 1, 10 o + 2]."""

    def plan(params, norm, history, key):
        return history["obs"][:, -1, :1, None] * 10 + jnp.arange(3.0)[None, :, None]

    act = jax.jit(students.chunk_act(plan, "pose"))
    carry = students.init_chunk_carry({"obs": jnp.zeros((2, 2, 1))}, 3, 1)
    executed = []
    for t in range(5):
        first = jnp.array([t == 0, t in (0, 2)])
        action, carry = act((None, None), {"student": jnp.full((2, 1), t + 1.0)}, carry, first, jax.random.PRNGKey(t))
        executed.append(action[:, 0].tolist())
    # slot 0 plans at t = 0 and t = 3; slot 1 at t = 0 and at its new episode at t = 2
    assert executed == [[10, 10], [11, 11], [12, 30], [40, 31], [41, 32]]


def test_noise_predictor_shapes_and_masks():
    """(B, T_p, D_a) out; action token t depends on noisy actions <= t and on observations <= t only (Chi's
    causal masks: action 0 sees the first observation, action 1 both)."""
    args = dataclasses.replace(SMALL, n_layer=2, p_drop_attn=0.0)
    model = S.make_model(args, action_dim=3)
    rng = np.random.default_rng(3)
    sample, cond = (jnp.asarray(rng.normal(size=s), jnp.float32) for s in ((2, 4, 3), (2, 2, 5)))
    t = jnp.array([3, 70])
    params = model.init(jax.random.PRNGKey(0), sample, t, cond)
    out = model.apply(params, sample, t, cond)
    assert out.shape == (2, 4, 3) and np.all(np.isfinite(np.asarray(out)))
    changed = np.asarray(model.apply(params, sample.at[:, 2].add(1.0), t, cond)) != np.asarray(out)
    assert not changed[:, :2].any() and changed[:, 2:].all()  # a later action does not leak into earlier ones
    changed = np.asarray(model.apply(params, sample, t, cond.at[:, 1].add(1.0))) != np.asarray(out)
    assert not changed[:, 0].any() and changed[:, 1:].all()  # observation 1 reaches actions 1.. only
    assert not np.allclose(np.asarray(model.apply(params, sample, t + 5, cond)), np.asarray(out))  # the step counts


def test_point_cloud_geometry_trains_and_acts(tmp_path):
    """pose+pointcloud: the demos' point clouds pass through the PointNet; the sampled action depends on them."""
    rng = np.random.default_rng(4)
    obs = {"student": rng.normal(size=(12, 5)), "points": rng.normal(size=(12, 16, 3))}
    demos = D.write(tmp_path / "demos", obs, rng.uniform(-1, 1, (12, 2)), [6, 6], [0, 1], {"data_root": "x"})
    args = dataclasses.replace(SMALL, geometry="pose+pointcloud", n_layer=1, n_emb=32, train_steps=4,
                               steps_per_call=2, sampler="ddim", inference_steps=2)
    state = S.fit(args, demos, tmp_path / "student")
    assert int(state.step) == 4 and "PointNet_0" in state.ema_params["params"]
    policy = jax.jit(S.make_policy(args, action_dim=2))
    history = {"obs": jnp.zeros((3, 2, 5)), "points": jnp.asarray(rng.normal(size=(3, 2, 16, 3)), jnp.float32)}
    a = policy(state.ema_params, state.norm, history, jax.random.PRNGKey(0))
    b = policy(state.ema_params, state.norm, dict(history, points=history["points"] * 2), jax.random.PRNGKey(0))
    # (after 4 steps from Chi's N(0, 0.02) initialisation the points weigh little, but they count)
    assert a.shape == (3, 2) and np.all(np.isfinite(np.asarray(a))) and not np.array_equal(np.asarray(a), np.asarray(b))


# ----------------------------------------------------------------------------------------------------------
# learning


def bimodal_demos(path: pathlib.Path, rng: np.random.Generator) -> tuple[D.Demos, np.ndarray, np.ndarray]:
    """64 demonstrations of 8 steps whose 1-D actions sit at +0.8 or -0.8 (half each, small noise), whatever the
    3-D observation (small noise): the bimodal toy; the demos, observations and actions."""
    K, L = 64, 8
    sign = np.where(np.arange(K) % 2 == 0, 1.0, -1.0)
    obs = rng.normal(size=(K * L, 3)) * 0.1
    actions = np.repeat(sign, L)[:, None] * 0.8 + rng.normal(size=(K * L, 1)) * 0.05
    demos = D.write(path, {"student": obs}, actions, np.full(K, L), np.arange(K) % 4, {"data_root": "x"})
    return demos, obs, actions


def test_student_fits_a_bimodal_action_distribution(tmp_path):
    """1-D actions at +0.8 or -0.8 (half the trajectories each, whatever the observation): the student's samples
    fall into both modes, 30-70% each, and fewer than 5% near the mean 0 (within 0.2), where least squares lands;
    the mean of 128 samples per step (--action-samples) lands there too."""
    rng = np.random.default_rng(0)
    demos, obs, actions = bimodal_demos(tmp_path / "demos", rng)
    args = dataclasses.replace(SMALL, train_steps=1000, batch_size=128)
    state = S.fit(args, demos, tmp_path / "student")
    policy = jax.jit(S.make_policy(args, action_dim=1))
    history = {"obs": jnp.asarray(rng.normal(size=(1000, 2, 3)) * 0.1, jnp.float32)}
    a = np.asarray(policy(state.ema_params, state.norm, history, jax.random.PRNGKey(1)))[:, 0]
    up, down, middle = np.mean(a > 0.2), np.mean(a < -0.2), np.mean(np.abs(a) <= 0.2)
    print(f"bimodal: {up:.3f} up, {down:.3f} down, {middle:.3f} in the middle")
    assert 0.3 <= up <= 0.7 and 0.3 <= down <= 0.7 and middle < 0.05
    # least squares on the same observations predicts (about) the mean for every one
    X = np.c_[obs, np.ones(len(obs))]
    coef = np.linalg.lstsq(X, actions, rcond=None)[0]
    regressed = np.c_[np.asarray(history["obs"][:, -1]), np.ones(1000)] @ coef
    assert np.mean(np.abs(regressed) <= 0.2) > 0.95
    # --action-samples averages the sampled actions into (about) that mean too
    mean_args = dataclasses.replace(args, action_samples=128, sampler="ddim", inference_steps=10)
    m = np.asarray(jax.jit(S.make_policy(mean_args, action_dim=1))(
        state.ema_params, state.norm, {"obs": history["obs"][:100]}, jax.random.PRNGKey(2)))[:, 0]
    assert np.mean(np.abs(m) <= 0.2) > 0.9
    # --action-steps: a plan's first action is the one-step policy's, drawn with the same key
    plan_args = dataclasses.replace(args, action_steps=3, sampler="ddim", inference_steps=10)
    one = jax.jit(S.make_policy(plan_args, action_dim=1))(state.ema_params, state.norm, history, jax.random.PRNGKey(3))
    plan = jax.jit(S.make_plan(plan_args, action_dim=1))(state.ema_params, state.norm, history, jax.random.PRNGKey(3))
    assert plan.shape == (1000, 3, 1)
    np.testing.assert_allclose(np.asarray(plan[:, 0]), np.asarray(one), atol=1e-6)


def bimodal_reach(params, obs, key):
    """Scripted toy expert: towards the target turned 45 degrees left or right at random each step (two modes whose
    mean is the straight line), straight onto it from within 0.3."""
    del params
    offset = obs["teacher"][..., 4:6]
    dist = jnp.linalg.norm(offset, axis=-1, keepdims=True)
    u = offset / jnp.maximum(dist, 1e-6)
    s = jnp.where(jax.random.bernoulli(key, 0.5, dist.shape), 1.0, -1.0) * np.sin(np.pi / 4)
    c = np.cos(np.pi / 4)
    turned = jnp.concatenate([c * u[..., :1] - s * u[..., 1:], s * u[..., :1] + c * u[..., 1:]], axis=-1)
    return jnp.where(dist < 0.3, offset / ToyEnv.step_size, turned)


def test_student_reaches_toy_targets_closed_loop_and_resumes(tmp_path):
    """20 demos per goal of the scripted expert; 600 steps: the EMA student reaches its target in at least 80% of
    episodes (untrained: few). A run cut after its step-400 checkpoint resumes to the same parameters."""
    env = ToyEnv(config=E.EnvConfig(episode_length=25, resample_goal=False))
    rollout = D.make_rollout(env, D.stateless(bimodal_reach), 25, ("student",), "scan")
    D.collect(tmp_path / "demos", rollout, [D.Job("all", None, np.arange(4), "scripted")], num_goals=4, per_goal=20,
              num_envs=64, max_rounds=3, settings={"data_root": "toy", "obs_keys": ["student"]}, progress=False)
    demos = D.load(tmp_path / "demos")
    assert demos.num_trajectories == 80
    args = dataclasses.replace(SMALL, learning_rate=3e-3, train_steps=600, checkpoint_every=200, max_to_keep=5,
                               sampler="ddim", inference_steps=10, eval_episodes=16, eval_envs=64)
    state = S.fit(args, demos, tmp_path / "student")
    assert int(state.step) == 600
    goals = np.arange(4)
    trained = S.evaluate(args, env, state, goals, jax.random.PRNGKey(3))
    untrained = S.evaluate(args, env, S.make_train(args, 4, 2).init(jax.random.PRNGKey(0), state.norm), goals,
                           jax.random.PRNGKey(3))
    chunked = S.evaluate(dataclasses.replace(args, action_steps=3), env, state, goals, jax.random.PRNGKey(3))
    print("toy success per goal, untrained:", untrained, "trained:", trained, "three actions per plan:", chunked)
    assert trained.mean() >= 0.8 and untrained.mean() < 0.3 and chunked.mean() >= 0.8

    # RESUME: a copy of the run without its last checkpoint (killed between steps 400 and 600) catches up
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "student", cut)
    shutil.rmtree(cut / "checkpoints" / "600")
    resumed = S.fit(args, demos, cut)
    for a, b in zip(jax.tree.leaves(resumed.ema_params), jax.tree.leaves(state.ema_params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    rows = [json.loads(ln) for ln in (cut / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [100, 200, 300, 400, 500, 600]
    assert sorted(p.name for p in (cut / "checkpoints").iterdir() if p.name.isdigit()) == ["200", "400", "600"]
    # a finished run returns at once; a different architecture is refused
    assert int(S.fit(args, demos, cut).step) == 600
    with pytest.raises(PE.UsageError, match="was trained with n_layer = 2, this run has 3"):
        S.fit(dataclasses.replace(args, n_layer=3), demos, cut)


# ----------------------------------------------------------------------------------------------------------
# the script on the tiny data set


def synthetic_demos(root, data, obs_dim=E.STUDENT_OBS_DIM, length=5):
    """One 5-step trajectory per training goal, random observations and actions (the script's plumbing, not
    learning: test_demos.py collects real ones)."""
    goals = np.flatnonzero(data.goal_split() == "train")
    rng = np.random.default_rng(0)
    n = len(goals) * length
    obs = {"student": rng.normal(size=(n, obs_dim)), "bbox": rng.normal(size=(n, 6))}
    return D.write(root, obs, rng.uniform(-1, 1, (n, E.ACTION_DIM)), np.full(len(goals), length), goals,
                   {"data_root": str(data.root.resolve())})


def tiny_args(data, tmp_path, **kw) -> S.Args:
    """A tiny student; evaluation with 4 envs and 3-step episodes at the relaxed thresholds of test_demos.py's
    collection, so the two share one compiled env step."""
    base = dict(data=str(data.root), demos_dir=str(tmp_path / "demos"), demos=1, geometry="pose+bbox", n_layer=1,
                n_emb=32, n_head=2, train_steps=4, steps_per_call=2, warmup_steps=1, checkpoint_every=2,
                sampler="ddim", inference_steps=2, eval_episodes=1, eval_envs=4, episode_length=3,
                success_scale=1e4, eval_splits=("train",), rollout="loop", out_dir=str(tmp_path / "student"),
                progress=False)
    return S.Args(**{**base, **kw})


def test_main_end_to_end_on_the_tiny_data_set(tiny_data, tmp_path):
    synthetic_demos(tmp_path / "demos", tiny_data)
    report = S.main(tiny_args(tiny_data, tmp_path))
    out = tmp_path / "student"
    ev = json.loads((out / "eval.json").read_text())
    assert ev == json.loads(json.dumps(report)) and ev["step"] == 4 and ev["test"] is None
    assert ev["nominal_orientation_prob"] == E.EnvConfig.nominal_orientation_prob  # the demos record none
    train = np.flatnonzero(tiny_data.goal_split() == "train")
    assert [g["goal"] for g in ev["train"]["per_goal"]] == train.tolist()
    assert set(ev["train"]["per_category"]) == {o.category for o in tiny_data.objects}
    assert ev["train"]["success"] == 1.0  # every first step succeeds at these thresholds: the plumbing counts it
    rows = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [2, 4] and all(np.isfinite(r["loss"]) for r in rows)
    config = json.loads((out / "config.json").read_text())
    assert config["obs_dim"] == E.STUDENT_OBS_DIM + 6 and config["num_trajectories"] == len(train)
    assert list(out.glob("events.out.tfevents.*"))
    # the restored student acts like the trained one
    student = S.load_student(out)
    history = {"obs": jnp.zeros((3, 2, E.STUDENT_OBS_DIM + 6))}
    action = jax.jit(student.policy)(student.params, student.norm, history, jax.random.PRNGKey(0))
    assert action.shape == (3, E.ACTION_DIM) and np.all(np.isfinite(np.asarray(action)))
    # an evaluation-only rerun with another sampler writes its own report and keeps the training's config.json
    S.main(tiny_args(tiny_data, tmp_path, sampler="ddpm", inference_steps=0,
                     eval_file="eval_ddpm.json"))
    assert json.loads((out / "config.json").read_text()) == config
    assert json.loads((out / "eval_ddpm.json").read_text())["sampler"] == "ddpm"


def test_scan_rollouts_trace_on_the_real_env(tiny_data):
    """The default rollout on accelerators, one lax.scan over the episode (too slow to compile on a CPU: minutes),
    traces on the real env for an expert and for a point-cloud student: carries keep their types, buffers their
    (T, B, ...) shapes."""
    env = D.make_env(tasks_from_dataset(tiny_data), 300, point_cloud=True)
    expert = experts.Expert(experts.expert_state_like(E.TEACHER_OBS_DIM, E.ACTION_DIM, (32, 32)).params["actor"],
                       experts.RunningMeanStd.create(E.TEACHER_OBS_DIM), {"hidden_sizes": [32, 32], "init_std": 0.8},
                       "teacher", 0)
    goals, key = jnp.arange(8, dtype=jnp.int32), jax.random.PRNGKey(0)
    rollout = D.make_rollout(env, D.stateless(D.expert_policy(expert)), 300, ("student", "bbox", "points"), "scan")
    recs = jax.eval_shape(rollout, (expert.actor_params, expert.obs_norm), None, goals, key)
    assert recs.obs["points"].shape == (300, 8, 512, 3) and recs.obs["student"].shape == (300, 8, E.STUDENT_OBS_DIM)
    assert recs.action.shape == (300, 8, 26) and recs.done.shape == recs.success.shape == (300, 8)
    args = S.Args(n_layer=1, n_emb=32, geometry="pose+pointcloud", sampler="ddim", inference_steps=2)
    dim = E.STUDENT_OBS_DIM
    norm = students.identity_norms(dim, 26)
    state = S.make_train(args, dim, 26, 512).init(key, norm)
    history = {"obs": jnp.zeros((8, 2, dim)), "points": jnp.zeros((8, 2, 512, 3))}
    act = students.history_act(S.make_policy(args, 26), args.geometry)
    rollout = D.make_rollout(env, act, 300, (), "scan")
    recs = jax.eval_shape(rollout, (state.ema_params, state.norm), history, goals, key)
    assert recs.action.shape == (300, 8, 26) and recs.done.dtype == bool


def test_eval_goals_pick_goal_ids_under_their_split(tiny_data):
    train = np.flatnonzero(tiny_data.goal_split() == "train")
    picked = students.eval_goal_ids(tiny_data, ("train", "test"), 1, only=train[[-1, 0]])
    assert list(picked) == ["train"] and picked["train"].tolist() == [train[0], train[-1]]
    with pytest.raises(PE.UsageError, match=r"--eval-goals must lie in \[0, "):
        students.eval_goal_ids(tiny_data, ("train",), 1, only=[tiny_data.num_goals])
    with pytest.raises(PE.UsageError, match="none of --eval-goals is a goal of --eval-splits test"):
        students.eval_goal_ids(tiny_data, ("test",), 1, only=train[:1])
    # the train split of a student of one expert's demonstrations is that expert's goals
    picked = students.eval_goal_ids(tiny_data, ("train",), 1, demo_goals=train[1:3].tolist())
    assert picked["train"].tolist() == train[1:3].tolist()


def test_main_bad_input(tiny_data, tmp_path):
    with pytest.raises(PE.UsageError, match="no demonstrations at .*; collect them with python demos.py"):
        S.main(tiny_args(tiny_data, tmp_path))
    synthetic_demos(tmp_path / "demos", tiny_data)
    with pytest.raises(PE.UsageError, match="--demos 3: .* holds at most 1 per goal; choose 1 to 1 or collect more"):
        S.main(tiny_args(tiny_data, tmp_path, demos=3))
    with pytest.raises(PE.UsageError, match="has no test goals to evaluate on; pass --eval-splits without test"):
        S.main(tiny_args(tiny_data, tmp_path, eval_splits=("train", "test")))
    with pytest.raises(PE.UsageError, match="--action-samples 0: at least one sequence must be sampled per step"):
        S.main(tiny_args(tiny_data, tmp_path, action_samples=0))
    with pytest.raises(PE.UsageError, match=r"--action-steps 4: .* choose 1 \(the paper's\) to 3, or raise --horizon"):
        S.main(tiny_args(tiny_data, tmp_path, action_steps=4))
    dim = E.STUDENT_OBS_DIM
    synthetic_demos(tmp_path / "wide", tiny_data, obs_dim=dim + 1)
    with pytest.raises(PE.UsageError, match=rf"holds \({dim + 1},\) student observations, this env gives \({dim},\)"):
        S.main(tiny_args(tiny_data, tmp_path, demos_dir=str(tmp_path / "wide")))
    D.write(tmp_path / "other", {"student": np.zeros((5, dim))}, np.zeros((5, 26)), [5], [0], {"data_root": "/x"})
    with pytest.raises(PE.UsageError, match="holds demonstrations of the data set /x, not"):
        S.main(tiny_args(tiny_data, tmp_path, demos_dir=str(tmp_path / "other")))
    with pytest.raises(PE.UsageError, match="has no point clouds; collect it with python demos.py --point-cloud"):
        S.main(tiny_args(tiny_data, tmp_path, geometry="pose+pointcloud"))
    # from the command line: one line on stderr, no traceback
    run = subprocess.run([sys.executable, "diffusion_student.py", "--data", str(tiny_data.root), "--demos-dir",
                          str(tmp_path / "nowhere")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("diffusion_student.py: no demonstrations at")
