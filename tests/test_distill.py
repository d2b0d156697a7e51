"""diffusion_student.py --distill-from (ours): the distilled sampler's timesteps and x_0 target against closed
forms, the teacher's layers it starts from, the one-step sampler keeping both modes of a bimodal toy where the
teacher's own one-step DDIM does not, and a distilled run directory on the tiny data set: written, evaluated,
restored, timed, and refused where it cannot be made or resumed."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_diffusion_student import SMALL, bimodal_demos, synthetic_demos, tiny_args

import diffusion_student as S
import env as E
import students
from common import UsageError

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))  # its `record` import
import student_latency as SL  # noqa: E402


def test_distilled_timesteps_and_the_x0_target():
    """The k distilled steps sit on every (N / k)-th teacher timestep; the x_0 target is the one whose DDIM step
    from x_t lands on the teacher's next point (Salimans & Ho's formula, in float64 numpy)."""
    for k, t, prev in [(1, [90], [-1]), (2, [90, 40], [40, -1]), (5, [90, 70, 50, 30, 10], [70, 50, 30, 10, -1])]:
        got = S.distilled_timesteps(100, 10, k)
        assert got[0].tolist() == t and got[1].tolist() == prev
    (t, prev), (t_ddim, prev_ddim) = S.distilled_timesteps(100, 10, 10), S.inference_timesteps(100, 10)
    assert np.array_equal(t, t_ddim) and np.array_equal(prev, np.maximum(prev_ddim, -1))  # k = N: DDIM-N itself
    with pytest.raises(UsageError, match="--sample-steps 3 of --teacher-steps 10: each distilled step replaces"):
        S.distilled_timesteps(100, 10, 3)
    sched = S.make_schedule(100)
    ab = np.asarray(sched.alphas_cumprod, np.float64)
    rng = np.random.default_rng(0)
    for t, prev in [(90, 40), (40, -1), (99, 0), (5, 4)]:
        x_t, x_prev, z = rng.normal(size=(3, 6, 4, 2))
        a_prev = 1.0 if prev < 0 else ab[prev]
        r = np.sqrt(1 - a_prev) / np.sqrt(1 - ab[t])
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        x0 = S.ddim_x0_target(sched, f32(x_t), f32(x_prev), t, prev)
        np.testing.assert_allclose(np.asarray(x0), (x_prev - r * x_t) / (np.sqrt(a_prev) - r * np.sqrt(ab[t])),
                                   rtol=1e-4, atol=1e-4)
        eps = S.eps_from_x0(sched, x0, f32(x_t), t)
        np.testing.assert_allclose(np.asarray(S.predict_x0(sched, eps, f32(x_t), t, clip=False)), np.asarray(x0),
                                   rtol=1e-3, atol=1e-3)
        landed = S.ddim_step(sched, eps, f32(x_t), t, prev, f32(z), eta=0.0, clip=False)
        np.testing.assert_allclose(np.asarray(landed), x_prev, rtol=1e-3, atol=1e-3)
    # the sampler's path ends on its sample
    oracle = lambda x, t: 0.5 * x  # noqa: E731
    xT, key = jax.random.normal(jax.random.PRNGKey(0), (3, 4, 2)), jax.random.PRNGKey(1)
    x0, path = S.sample(sched, oracle, xT, key, 10, "ddim", path=True)
    assert path.shape == (10, 3, 4, 2) and np.array_equal(np.asarray(path[-1]), np.asarray(x0))
    np.testing.assert_array_equal(np.asarray(S.sample(sched, oracle, xT, key, 10, "ddim")), np.asarray(x0))


def test_a_distilled_student_starts_from_evenly_spaced_teacher_layers():
    args = dataclasses.replace(SMALL, n_layer=3, n_emb=16)
    init = lambda a: S.make_train(a, 5, 2).init(  # noqa: E731
        jax.random.PRNGKey(a.n_layer), students.identity_norms(5, 2)).ema_params
    teacher, student = init(args), init(dataclasses.replace(args, n_layer=2))
    got = students.init_from_teacher(student, teacher)["params"]
    assert sorted(got) == sorted(student["params"])
    for mine, theirs in [("DecoderLayer_0", "DecoderLayer_0"), ("DecoderLayer_1", "DecoderLayer_2"), ("head", "head"),
                         ("cond_obs_emb", "cond_obs_emb"), ("pos_emb", "pos_emb")]:
        for a, b in zip(jax.tree.leaves(got[mine]), jax.tree.leaves(teacher["params"][theirs]), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def mode_fractions(a: np.ndarray) -> tuple[float, float, float]:
    """Shares of 1-D actions in the upper mode (> 0.2), the lower one (< -0.2) and between them."""
    return float(np.mean(a > 0.2)), float(np.mean(a < -0.2)), float(np.mean(np.abs(a) <= 0.2))


def test_the_one_step_sampler_keeps_both_modes_of_a_bimodal_toy(tmp_path):
    """1-D actions at +0.8 or -0.8 with equal probability whatever the observation. The DDPM student's DDIM-4
    samples and those of its one-step distillation (one layer, 200 steps) each put >= 25% of 256 samples in either
    mode and < 10% between them, and the distilled sampler sends >= 90% of the noises to the mode the teacher's
    DDIM-4 sends them to; the teacher's own one-step DDIM (from t = 0, the leading spacing) puts > 10% between."""
    rng = np.random.default_rng(0)
    demos, _, _ = bimodal_demos(tmp_path / "demos", rng)
    args = dataclasses.replace(SMALL, train_steps=500, batch_size=128)
    state = S.fit(args, demos, tmp_path / "teacher")
    history = {"obs": jnp.asarray(rng.normal(size=(256, 2, 3)) * 0.1, jnp.float32)}
    key = jax.random.PRNGKey(1)

    def draw(a, params, norm):
        return np.asarray(jax.jit(S.make_policy(a, action_dim=1))(params, norm, history, key))[:, 0]

    ddim = {k: draw(dataclasses.replace(args, sampler="ddim", inference_steps=k), state.ema_params, state.norm)
            for k in (1, 4)}
    teacher = students.Student(S.make_policy(args, 1), state.ema_params, state.norm, args)
    distill = students.distill_args(dataclasses.replace(SMALL, distill_from=str(tmp_path / "teacher"), n_layer=1,
                                                        teacher_steps=4, sample_steps=1, train_steps=200,
                                                        batch_size=128), teacher)
    distilled_state = S.fit(distill, demos, tmp_path / "distilled", teacher)
    one_step = draw(distill, distilled_state.ema_params, distilled_state.norm)
    agree = float(np.mean(np.sign(one_step) == np.sign(ddim[4])))
    print(f"bimodal toy (up, down, between): teacher DDIM-4 {mode_fractions(ddim[4])}, DDIM-1 "
          f"{mode_fractions(ddim[1])}; distilled 1 step {mode_fractions(one_step)}, same mode as DDIM-4: {agree:.3f}")
    for a in (ddim[4], one_step):
        up, down, between = mode_fractions(a)
        assert up >= 0.25 and down >= 0.25 and between < 0.1
    assert agree >= 0.9
    assert mode_fractions(ddim[1])[2] > 0.1
    # the teacher's parameters and normaliser are intact (a chunk donates the distilled state, not them)
    assert np.isfinite(np.asarray(teacher.norm.action.scale)).all()
    assert json.loads((tmp_path / "distilled" / "config.json").read_text())["args"]["distill_from"]


def test_a_distilled_run_directory_round_trip(tiny_data, tmp_path):
    """A distilled run of the tiny data set's student has a student's layout beside its teacher, its evaluation
    reports the distilled sampler, load_student and the latency benchmark restore it; what cannot be distilled or
    resumed is refused in one sentence."""
    synthetic_demos(tmp_path / "demos", tiny_data)
    teacher_dir = tmp_path / "student"
    S.main(tiny_args(tiny_data, tmp_path, n_layer=2, eval_episodes=0))
    distill = dict(distill_from=str(teacher_dir), teacher_steps=4, sample_steps=2, n_layer=1, out_dir=None)
    with pytest.raises(UsageError, match=rf"--n-layer 3: the distilled student starts from .* {teacher_dir} has 2; "
                                         "pass at most 2"):
        S.main(tiny_args(tiny_data, tmp_path, **{**distill, "n_layer": 3}))
    with pytest.raises(UsageError, match="--sample-steps 3 of --teacher-steps 4"):
        S.main(tiny_args(tiny_data, tmp_path, **{**distill, "sample_steps": 3}))
    report = S.main(tiny_args(tiny_data, tmp_path, **distill))
    out = tmp_path / "student-distill2-L1-s0"
    assert report["sampler"] == "distilled from DDIM-4" and report["inference_steps"] == 2
    assert json.loads((out / "eval.json").read_text())["train"]["success"] == 1.0
    config = json.loads((out / "config.json").read_text())
    assert config["args"]["distill_from"] == str(teacher_dir) and config["args"]["geometry"] == "pose+bbox"
    assert config["n_layer"] == 1 and config["obs_dim"] == E.STUDENT_OBS_DIM + 6
    assert [json.loads(ln)["step"] for ln in (out / "metrics.jsonl").read_text().splitlines()] == [2, 4]
    student = S.load_student(out)
    assert sorted(k for k in student.params["params"] if k.startswith("DecoderLayer")) == ["DecoderLayer_0"]
    history = {"obs": jnp.zeros((3, 2, E.STUDENT_OBS_DIM + 6))}
    action = jax.jit(student.policy)(student.params, student.norm, history, jax.random.PRNGKey(0))
    assert action.shape == (3, E.ACTION_DIM) and np.all(np.isfinite(np.asarray(action)))
    rows = SL.main(SL.Args(batch=(2,), runs=(str(out),), repeats=1, bc=False, out=""))
    assert [r["model"] for r in rows] == [out.name] and rows[0]["ms_per_call"] > 0
    # a rerun into it as a DDPM student, or a distillation of it, is refused
    with pytest.raises(UsageError, match="was trained with distill_from = .*, this run has None"):
        S.main(tiny_args(tiny_data, tmp_path, n_layer=1, out_dir=str(out)))
    with pytest.raises(UsageError, match=f"--distill-from {out} is itself distilled"):
        S.main(tiny_args(tiny_data, tmp_path, **{**distill, "distill_from": str(out)}))
