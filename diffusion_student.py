"""The diffusion-policy student (Wu et al., RA-L 2024, Sec. IV-C), after Chi et al.'s diffusion policy (RSS 2023):
a transformer predicts the noise in a sequence of T_p actions from the last T_o student observations; sampling
runs the reverse diffusion from Gaussian noise. T_p = 4, T_o = 2, T_a = 1 and "other parameters the same as" Chi
et al. (the paper, Sec. IV-C): their lowdim transformer's defaults, each Args field naming its value.

    python demos.py --per-goal 20                          # first: the experts' demonstrations (runs/demos/...)
    python diffusion_student.py --demos 20                 # train on up to 20 per goal; evaluate train and test goals
    python diffusion_student.py --demos 5 --geometry pose+bbox   # Table IV (pose+pointcloud: demos.py --point-cloud)
    python diffusion_student.py --demos 20 --obs-noise-pos-cm 2 --obs-noise-rot-deg 2 --success-scale 2 \\
        --eval-file eval_noise2_x2.json                    # Table V: reruns only the evaluation of a trained student
    python diffusion_student.py --demos 20 --sampler ddim --inference-steps 10   # DDIM, 10 steps
    python diffusion_student.py --distill-from runs/students/default-moe-d20-pose-s0 --sample-steps 1
                                                           # ours: that student's DDIM-10 distilled into one step

Shapes: B batch, T_o observation steps (2), T_p prediction horizon (4), D_o observation size (89, +6 with the
bounding box), D_a action size (26), P points, K diffusion steps (100). The action executed now is index T_o - 1
of the predicted sequence (T_a = 1: one action executed per prediction).

Pieces, in file order: the noise predictor (Chi et al.'s TransformerForDiffusion, obs as condition, n_cond_layers
= 0: a causal self-attention decoder over the T_p noisy action tokens, cross-attending to one diffusion-timestep
token and T_o observation tokens through an MLP memory encoder); the DDPM / DDIM scheduler as pure functions
(diffusers' formulas: squaredcos_cap_v2 betas, epsilon prediction, clipped x_0); sampling as one lax.scan; the
denoising loss and its AdamW step with Chi's EMA of the weights, which is what is evaluated. students.py holds what
BC and DAgger's learner share with it (the observations and their history, the demonstration windows, the min-max
normaliser, AdamW's schedule, the EMA's decay, the training loop, the closed-loop evaluation, the run's bookkeeping)
and this file's flag checks and what a distilled student takes from its teacher (args, weights).

Distillation (ours, --distill-from; off: the paper samples with DDPM-100): a trained student's deterministic DDIM-N
map from noise to action sequences (--teacher-steps; Chi et al.'s fast 10) distilled into k = --sample-steps calls
of the same NoisePredictor, as Luhman & Luhman (2021) distil DDIM into one step; for k > 1 each step is fitted to
land on the teacher's trajectory N / k of its steps later (Salimans & Ho's 2022 x_0 target). The student starts
from the teacher's EMA weights (--n-layer at most its layers) and predicts x_0, not the noise (Salimans & Ho find
that unstable at the first step's low signal-to-noise ratio). Why this method: docs/pipeline.md, section 6.

Output, in --out-dir (default runs/students/{demos folder}-d{demos}-{geometry}-s{seed}): config.json (every
argument, the demo set and how much of it was used), checkpoints/ (orbax: parameters, EMA parameters, optimizer
state, normaliser, step, RNG; resumed on rerun), metrics.jsonl (one line per --steps-per-call training steps;
TensorBoard events beside it) and eval.json (--eval-file: the EMA policy's success per goal and per category,
training and test goals).

`make_policy(args, action_dim)` gives the pure `policy(params, norm, obs_history, key) -> action` for the
baselines and the video renderer, `make_plan` the next T_a actions (--action-steps) that the evaluation's
`chunk_act` executes one per step; `load_student(run_dir)` restores one.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Callable
from typing import Literal, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
import tyro

import common
import demos as D
import env as E
import students
from assets import dataset
from common import UsageError
from students import Batch, Norms, Student, TrainData, TrainState, draw, normalize, normalize_obs, unnormalize


@dataclasses.dataclass
class Args:
    # DATA
    data: str = "default"
    """Data set the students are evaluated on: a preset name or a data-set directory (that of the demos)."""
    experts: Literal["moe", "single"] = "moe"
    """Whose demonstrations (demos.py --experts): picks the default --demos-dir."""
    demos_dir: str | None = None
    """The demonstration set (default runs/demos/{dataset}-{experts}, as demos.py writes it)."""
    demos: int = 20
    """Demonstrations per goal to train on, the first ones of each goal (Table III: 5, 10, 20)."""
    geometry: Literal["pose", "pose+bbox", "pose+pointcloud"] = "pose"
    """Student observation (Table IV): the 89-D student vector; with the object's bounding box (6); or with its
    observed point cloud through a PointNet (needs demos.py --point-cloud)."""
    vector: Literal["student", "paper", "teacher", "student+velocities", "student+errors"] = "student"
    """The observation vector (issue checks of what the student needs): the 89-D student vector (ours: the paper's
    69-D one and the 20 hand targets); "paper", its first 69 dimensions, without the hand targets (the paper's,
    and a copycat check: a history of commanded targets shows the previous action); "teacher", the expert's
    own 228-D input (needs demos.py --teacher-obs), which separates the observation gap from the imitation gap;
    "student+velocities", with the teacher's joint (30) and object (6) velocities; "student+errors", with its goal
    errors (25: position, orientation, finger joints); both need --teacher-obs."""
    obs_clip: float = 0.0
    """Ours: clip the normalised observations to +-this when the policy acts (the demos' own lie in [-1, 1]);
    0: Chi et al.'s unclipped min-max, whose span floor (1e-4) lets a dimension nearly constant in the demos
    grow without bound on out-of-range observations."""
    pad: bool = True
    """Pad the training windows at the trajectory start as Chi et al. (pad_before = T_o - 1); off: the paper's
    L - T_p + 1 unpadded windows per trajectory."""
    pad_end: bool = False
    """Ours: also pad the windows at the trajectory end by T_p - T_o (the last step repeated), so that every
    executed step of a demonstration, its last (success) step among them, is trained as the executed action
    (index T_o - 1); off: Chi et al.'s pad_after = T_a - 1 = 0, whose windows never execute the last T_p - T_o."""

    # MODEL (Chi et al.'s lowdim transformer defaults, as the paper keeps them: Sec. IV-C)
    obs_steps: int = 2
    """T_o: observation steps the noise predictor is conditioned on (paper: 2)."""
    horizon: int = 4
    """T_p: actions predicted per sample (paper: 4)."""
    n_layer: int = 8
    """Transformer decoder layers (Chi: 8)."""
    n_head: int = 4
    """Attention heads (Chi: 4)."""
    n_emb: int = 256
    """Token width (Chi: 256)."""
    p_drop_emb: float = 0.0
    """Dropout on the input and condition embeddings (Chi's lowdim config: 0.0)."""
    p_drop_attn: float = 0.3
    """Dropout inside the decoder layers: attention weights, residual branches, feed-forward (Chi: 0.3)."""
    causal_attn: bool = True
    """Causal self-attention over the action tokens, and action t sees observations up to t (Chi: True)."""
    point_features: int = 64
    """pose+pointcloud: size of the PointNet feature appended to each observation (ours; the paper gives none)."""

    # DIFFUSION
    num_train_timesteps: int = 100
    """K: DDPM diffusion steps (Chi: 100; the authors' code: 10)."""
    sampler: Literal["ddpm", "ddim"] = "ddpm"
    """Reverse process at inference: DDPM (Chi's) or deterministic DDIM (eta = 0) with fewer steps."""
    inference_steps: int = 0
    """Denoising steps at inference, evenly spaced over the K training steps (0: K, Chi's 100)."""
    clip_sample: bool = True
    """Clip the predicted x_0 to [-1, 1] at every denoising step (Chi: True)."""
    action_samples: int = 1
    """Sequences sampled per control step, their executed actions averaged (1: the paper's). More estimates the
    policy's mean action, what BC regresses: an evaluation-time diagnostic for jittery demonstrations."""
    action_steps: int = 1
    """T_a: actions executed from each sampled sequence, indices T_o - 1 to T_o + T_a - 2, before the next is
    sampled (paper: 1; Chi et al.: 8 of T_p = 16); at most T_p - T_o + 1. An evaluation option: the training
    windows are the same for every T_a (Chi et al. also pad them after by T_a - 1; we do not)."""

    # DISTILLATION (ours, off by default)
    distill_from: str | None = None
    """Ours: a trained student's run directory; this run distils its deterministic DDIM sampler (--teacher-steps)
    into --sample-steps steps, on the demonstrations it trained on and with its data, observation and model flags
    (not --n-layer, at most its), and is evaluated with the distilled sampler. Default: a DDPM student."""
    teacher_steps: int = 10
    """With --distill-from: DDIM steps of the teacher's noise -> actions map to distil (Chi et al.'s fast setting:
    10 of the 100 training steps)."""
    sample_steps: int = 1
    """With --distill-from: denoising steps (network calls per action) of the distilled sampler, a divisor of
    --teacher-steps."""

    # OPTIMISATION (Chi et al.'s lowdim transformer workspace)
    batch_size: int = 256
    """Windows per gradient step (Chi: 256)."""
    learning_rate: float = 1e-4
    """AdamW peak learning rate (Chi: 1e-4)."""
    weight_decay: float = 1e-3
    """AdamW weight decay on the weight matrices; none on biases, norms, position embeddings (Chi: 1e-3)."""
    betas: tuple[float, float] = (0.9, 0.95)
    """AdamW betas (Chi: 0.9, 0.95)."""
    warmup_steps: int = 1000
    """Linear warm-up steps, then cosine decay to 0 at --train-steps (Chi: 1000)."""
    train_steps: int = 100_000
    """Gradient steps (ours: Chi et al. count epochs of small data sets; whole --steps-per-call chunks are run)."""
    ema_power: float = 0.75
    """EMA warm-up power: decay = 1 - (1 + step)^-power (Chi's EMAModel, inv_gamma 1)."""
    ema_max: float = 0.9999
    """EMA decay at most (Chi: 0.9999)."""

    # RUN
    seed: int = 0
    """Seed of parameters, batches, noise and evaluation."""
    out_dir: str | None = None
    """Output directory (default runs/students/{demos folder}-d{demos}-{geometry}-s{seed}; distilled, beside the
    teacher: {teacher}-distill{sample steps}-L{layers}-s{seed}); rerunning resumes it."""
    steps_per_call: int = 100
    """Training steps per jitted call (one lax.scan, batches drawn on the device); logs between calls."""
    checkpoint_every: int = 5000
    """Save a checkpoint every this many steps (checked after each call) and at the end."""
    max_to_keep: int = 3
    """Checkpoints kept on disk."""
    device_data_gb: float = 4.0
    """Copy the training arrays to the device if they take at most this many GiB; else batches come from the host."""
    progress: bool = True
    """Show a tqdm progress bar."""

    # EVALUATION
    eval_episodes: int = 10
    """Episodes per goal after training (0: none)."""
    eval_envs: int = 4096
    """Parallel envs for evaluation; fewer slots than this are padded (as demos.py --num-envs, so that on a CPU the
    evaluation reuses the collection's compiled env step)."""
    eval_splits: tuple[str, ...] = ("train", "test")
    """Goal splits to evaluate on: train (the demos' goals) and test (unseen objects)."""
    eval_file: str = "eval.json"
    """Name of the evaluation report in --out-dir (one per evaluation setting, e.g. for Table V)."""
    eval_teacher: bool = False
    """Also evaluate the demonstrations' experts on the same goals and from the same resets (eval.json's "teacher",
    students.teacher_report): what share of its teacher's success the student keeps."""
    eval_goals: tuple[int, ...] = ()
    """Evaluate on these goal ids only (each under its split of --eval-splits) instead of every goal of the splits."""
    nominal_orientation_prob: float | None = None
    """Share of evaluation resets with the object upright (default: the demonstrations' collection's, recorded in
    their meta.json by demos.py, else the authors' 0.2; 1 for demonstrations from upright resets, such as
    benchmarks/scripted_pregrasp.py --nominal collects)."""
    episode_length: int = 300
    """Maximum control steps per evaluation episode (Sec. V-A: 300)."""
    obs_noise_pos_cm: float = 0.0
    """Std of Gaussian noise on the observed object position at evaluation, in cm (Table V: 2, 5)."""
    obs_noise_rot_deg: float = 0.0
    """Std of Gaussian noise on the observed object orientation at evaluation, in degrees (Table V: 2, 5)."""
    success_scale: float = 1.0
    """Multiplies the success thresholds at evaluation (Table V's looser columns; 1: 1 cm, 0.1 rad, 0.2 rad)."""
    rollout: Literal["auto", "scan", "loop"] = "auto"
    """Evaluation rollouts: one compiled scan, or policy and env step dispatched per step (demos.py --rollout)."""
    impl: Literal["jax", "warp"] = "jax"
    """MJX backend: jax or warp."""


MAX_BETA = 0.999  # diffusers' cap in betas_for_alpha_bar
DENSE_INIT = nn.initializers.normal(0.02)  # Chi's _init_weights: Linear and attention weights N(0, 0.02)
LN_EPS = 1e-5  # PyTorch's LayerNorm


# ----------------------------------------------------------------------------------------------------------
# NETWORKS


def sinusoidal_embedding(t: jax.Array, dim: int) -> jax.Array:
    """Chi's SinusoidalPosEmb: (B,) diffusion steps -> (B, dim) [sin, cos] at geometric frequencies."""
    half = dim // 2
    freq = jnp.exp(-math.log(10000) / (half - 1) * jnp.arange(half))
    arg = t.astype(jnp.float32)[:, None] * freq[None]
    return jnp.concatenate([jnp.sin(arg), jnp.cos(arg)], axis=-1)


def mish(x):
    return x * jnp.tanh(jax.nn.softplus(x))


class DecoderLayer(nn.Module):
    """PyTorch's TransformerDecoderLayer as Chi uses it: norm first, GELU feed-forward of 4 x width, dropout on
    the attention weights (a mask per sample and head, as PyTorch draws it), on each residual branch and inside
    the feed-forward."""

    n_emb: int
    n_head: int
    dropout: float

    @nn.compact
    def __call__(self, x, memory, self_mask, cross_mask, deterministic: bool):
        def attention(q, kv, mask):
            return nn.MultiHeadDotProductAttention(num_heads=self.n_head, qkv_features=self.n_emb,
                                                   dropout_rate=self.dropout, broadcast_dropout=False,
                                                   kernel_init=DENSE_INIT)(
                q, kv, mask=mask, deterministic=deterministic)

        drop = lambda y: nn.Dropout(self.dropout)(y, deterministic=deterministic)  # noqa: E731
        h = nn.LayerNorm(epsilon=LN_EPS)(x)
        x = x + drop(attention(h, h, self_mask))
        h = nn.LayerNorm(epsilon=LN_EPS)(x)
        x = x + drop(attention(h, memory, cross_mask))  # the memory itself is not normalised (PyTorch)
        h = nn.LayerNorm(epsilon=LN_EPS)(x)
        h = drop(nn.gelu(nn.Dense(4 * self.n_emb, kernel_init=DENSE_INIT)(h), approximate=False))
        return x + drop(nn.Dense(self.n_emb, kernel_init=DENSE_INIT)(h))


class PointNet(nn.Module):
    """A shared point MLP and a max-pool: (..., P, 3) -> (..., features) (pose+pointcloud only)."""

    features: int

    @nn.compact
    def __call__(self, points):
        x = nn.relu(nn.Dense(64, kernel_init=DENSE_INIT)(points))
        x = nn.relu(nn.Dense(128, kernel_init=DENSE_INIT)(x))
        return nn.Dense(self.features, kernel_init=DENSE_INIT)(jnp.max(x, axis=-2))


class NoisePredictor(nn.Module):
    """Chi et al.'s TransformerForDiffusion (time_as_cond, obs_as_cond, n_cond_layers = 0)."""

    action_dim: int
    horizon: int  # T_p
    obs_steps: int  # T_o
    n_layer: int
    n_head: int
    n_emb: int
    p_drop_emb: float
    p_drop_attn: float
    causal_attn: bool
    point_features: int = 0  # > 0: observations carry a point cloud, encoded by a PointNet

    @nn.compact
    def __call__(self, sample, timestep, cond, points=None, deterministic: bool = True):
        """sample (B, T_p, D_a) noisy actions, timestep (B,) int, cond (B, T_o, D_o) normalised observations,
        points (B, T_o, P, 3) or None -> (B, T_p, D_a) predicted noise."""
        T, T_cond, E_ = self.horizon, 1 + self.obs_steps, self.n_emb
        drop = lambda y: nn.Dropout(self.p_drop_emb)(y, deterministic=deterministic)  # noqa: E731
        if self.point_features:
            cond = jnp.concatenate([cond, PointNet(self.point_features)(points)], axis=-1)
        # CONDITION TOKENS: the diffusion step, then the T_o observations; an MLP as the memory encoder
        time_token = sinusoidal_embedding(timestep, E_)[:, None]  # (B, 1, E)
        obs_tokens = nn.Dense(E_, kernel_init=DENSE_INIT, name="cond_obs_emb")(cond)  # (B, T_o, E)
        cond_pos = self.param("cond_pos_emb", DENSE_INIT, (1, T_cond, E_))
        memory = drop(jnp.concatenate([time_token, obs_tokens], axis=1) + cond_pos)
        memory = nn.Dense(E_, kernel_init=DENSE_INIT)(mish(nn.Dense(4 * E_, kernel_init=DENSE_INIT)(memory)))
        # ACTION TOKENS
        pos = self.param("pos_emb", DENSE_INIT, (1, T, E_))
        x = drop(nn.Dense(E_, kernel_init=DENSE_INIT, name="input_emb")(sample) + pos)  # (B, T_p, E)
        # MASKS (True: may attend): action t sees actions <= t, the time token and observations <= t
        if self.causal_attn:
            self_mask = jnp.tril(jnp.ones((T, T), bool))[None, None]
            t, s = jnp.meshgrid(jnp.arange(T), jnp.arange(T_cond), indexing="ij")
            cross_mask = (t >= s - 1)[None, None]  # (1, 1, T_p, 1 + T_o)
        else:
            self_mask = cross_mask = None
        for _ in range(self.n_layer):
            x = DecoderLayer(E_, self.n_head, self.p_drop_attn)(x, memory, self_mask, cross_mask, deterministic)
        x = nn.LayerNorm(epsilon=LN_EPS, name="ln_f")(x)
        return nn.Dense(self.action_dim, kernel_init=DENSE_INIT, name="head")(x)


# ----------------------------------------------------------------------------------------------------------
# STATE CONTAINERS


class Schedule(NamedTuple):
    """The DDPM noise schedule, (K,) each."""

    betas: jax.Array
    alphas: jax.Array
    alphas_cumprod: jax.Array


class Trainer(NamedTuple):
    """What make_train returns. With --distill-from, update and the chunks take the teacher's EMA parameters as
    their last argument (the targets' source; None otherwise)."""

    init: Callable[[jax.Array, Norms], TrainState]
    update: Callable[[TrainState, Batch], tuple[TrainState, dict]]  # one gradient step; jitted
    chunk: Callable[[TrainState, TrainData], tuple[TrainState, dict]]  # --steps-per-call steps, on-device batches
    chunk_batches: Callable[[TrainState, Batch], tuple[TrainState, dict]]  # the same over given (K, B, ..) batches
    model: NoisePredictor
    schedule: Schedule


# ----------------------------------------------------------------------------------------------------------
# PURE FUNCTIONS: the noise scheduler (diffusers' DDPMScheduler and DDIMScheduler formulas)


def make_schedule(num_steps: int) -> Schedule:
    """squaredcos_cap_v2 (Nichol & Dhariwal's cosine schedule): alpha_bar(s) = cos^2((s + 0.008) / 1.008 pi / 2),
    beta_i = min(1 - alpha_bar((i + 1) / K) / alpha_bar(i / K), 0.999)."""
    alpha_bar = lambda s: np.cos((s + 0.008) / 1.008 * np.pi / 2) ** 2  # noqa: E731
    i = np.arange(num_steps, dtype=np.float64)
    betas = np.minimum(1 - alpha_bar((i + 1) / num_steps) / alpha_bar(i / num_steps), MAX_BETA)
    alphas = 1.0 - betas
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Schedule(betas=f32(betas), alphas=f32(alphas), alphas_cumprod=f32(np.cumprod(alphas)))


def _bcast(a, x):
    """(B,) or () schedule values against (B, ...) samples."""
    return jnp.reshape(a, jnp.shape(a) + (1,) * (x.ndim - jnp.ndim(a)))


def _alpha_prev(sched: Schedule, prev_t):
    """alpha_bar at the previous step; 1 before the first (diffusers' set_alpha_to_one)."""
    return jnp.where(prev_t >= 0, sched.alphas_cumprod[jnp.maximum(prev_t, 0)], 1.0)


def add_noise(sched: Schedule, x0, noise, t):
    """A sample of q(x_t | x_0) = N(sqrt(alpha_bar_t) x_0, (1 - alpha_bar_t) I); t: (B,) int."""
    a = _bcast(sched.alphas_cumprod[t], x0)
    return jnp.sqrt(a) * x0 + jnp.sqrt(1.0 - a) * noise


def predict_x0(sched: Schedule, eps, x_t, t, clip: bool):
    a = _bcast(sched.alphas_cumprod[t], x_t)
    x0 = (x_t - jnp.sqrt(1.0 - a) * eps) / jnp.sqrt(a)
    return jnp.clip(x0, -1.0, 1.0) if clip else x0


def ddpm_step(sched: Schedule, eps, x_t, t, prev_t, noise, clip: bool = True):
    """x_{prev_t} ~ q(x_prev | x_t, x_0 = the x_0 that eps implies): the DDPM posterior (Ho et al. eq. 7) with
    variance "fixed_small"; prev_t = t - K / n for n inference steps, -1 after the last; no noise at t = 0."""
    a_t, a_prev = sched.alphas_cumprod[t], _alpha_prev(sched, prev_t)
    alpha_t = a_t / a_prev  # the step's alpha (a product of alphas when steps are skipped)
    beta_t = 1.0 - alpha_t
    x0 = predict_x0(sched, eps, x_t, t, clip)
    mean = (_bcast(jnp.sqrt(a_prev) * beta_t / (1.0 - a_t), x_t) * x0
            + _bcast(jnp.sqrt(alpha_t) * (1.0 - a_prev) / (1.0 - a_t), x_t) * x_t)
    var = jnp.maximum((1.0 - a_prev) / (1.0 - a_t) * beta_t, 1e-20)
    return mean + _bcast(jnp.where(t > 0, jnp.sqrt(var), 0.0), x_t) * noise


def ddim_step(sched: Schedule, eps, x_t, t, prev_t, noise, eta: float = 0.0, clip: bool = True):
    """DDIM (Song et al. eq. 12): x_prev = sqrt(a_prev) x_0 + sqrt(1 - a_prev - sigma^2) eps + sigma z, with
    sigma = eta sqrt((1 - a_prev) / (1 - a_t) (1 - a_t / a_prev)); eta = 0 is deterministic, eta = 1 DDPM's."""
    a_t, a_prev = sched.alphas_cumprod[t], _alpha_prev(sched, prev_t)
    x0 = predict_x0(sched, eps, x_t, t, clip)
    sigma = eta * jnp.sqrt((1.0 - a_prev) / (1.0 - a_t) * (1.0 - a_t / a_prev))
    direction = _bcast(jnp.sqrt(jnp.maximum(1.0 - a_prev - sigma**2, 0.0)), x_t) * eps
    return _bcast(jnp.sqrt(a_prev), x_t) * x0 + direction + _bcast(sigma, x_t) * noise


def eps_from_x0(sched: Schedule, x0, x_t, t):
    """The noise that separates x_t from x_0: the inverse of predict_x0 (a distilled network predicts x_0)."""
    a = _bcast(sched.alphas_cumprod[t], x_t)
    return (x_t - jnp.sqrt(a) * x0) / jnp.sqrt(1.0 - a)


def ddim_x0_target(sched: Schedule, x_t, x_prev, t, prev_t):
    """The x_0 whose deterministic DDIM step from x_t at t lands on x_prev at prev_t (Salimans & Ho 2022, Alg. 2:
    (x_prev - r x_t) / (sqrt(a_prev) - r sqrt(a_t)), r = sqrt(1 - a_prev) / sqrt(1 - a_t)); x_prev after the last
    step (prev_t = -1). t, prev_t: scalars or (k,) against (k, ...) samples."""
    a_t, a_prev = sched.alphas_cumprod[t], _alpha_prev(sched, prev_t)
    r = jnp.sqrt(1.0 - a_prev) / jnp.sqrt(1.0 - a_t)
    return (x_prev - _bcast(r, x_t) * x_t) / _bcast(jnp.sqrt(a_prev) - r * jnp.sqrt(a_t), x_t)


def inference_timesteps(num_train: int, num_inference: int) -> tuple[np.ndarray, np.ndarray]:
    """diffusers' "leading" spacing: t = (n - 1, ..., 0) * (K // n), and each step's previous t (-1 at the end)."""
    if not 1 <= num_inference <= num_train:
        raise UsageError(f"--inference-steps {num_inference}: choose 1 to {num_train} (0: {num_train})")
    ratio = num_train // num_inference
    t = (np.arange(num_inference) * ratio)[::-1].astype(np.int32)
    return t, (t - ratio).astype(np.int32)


def distilled_timesteps(num_train: int, teacher_steps: int, sample_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The distilled sampler's (t, prev_t): every (N / k)-th of the teacher's N DDIM timesteps, where the teacher's
    trajectory is matched (N = 10 of K = 100: (90,), (-1,) for one step, (90, 40), (40, -1) for two)."""
    if not 1 <= teacher_steps <= num_train or teacher_steps % sample_steps:
        raise UsageError(f"--sample-steps {sample_steps} of --teacher-steps {teacher_steps}: each distilled step "
                         f"replaces a whole number of the teacher's; choose teacher steps 1 to {num_train} and "
                         "sample steps that divide them")
    t = np.r_[inference_timesteps(num_train, teacher_steps)[0], -1].astype(np.int32)
    idx = np.arange(0, teacher_steps + 1, teacher_steps // sample_steps)
    return t[idx[:-1]], t[idx[1:]]


def sample(sched: Schedule, eps_fn: Callable, x_T, key, num_inference: int, method: str = "ddpm",
           clip: bool = True, eta: float = 0.0, timesteps: tuple | None = None, path: bool = False):
    """Reverse diffusion from x_T ~ N(0, I) to x_0, one lax.scan over the inference timesteps.

    Args:
      eps_fn: (x_t, t) -> predicted noise, t a scalar int.
      timesteps: (t, prev_t) to run instead of num_inference evenly spaced steps (the distilled sampler's).
      path: also return x after every step, (n, *x_T.shape), the last being x_0 (distillation's targets).
    """
    ts, prevs = inference_timesteps(sched.betas.shape[0], num_inference) if timesteps is None else timesteps

    def denoise(x, step):
        t, prev_t, k = step
        # 1. predict the noise in x_t
        eps = eps_fn(x, t)
        # 2. compute x_{prev_t}
        z = jax.random.normal(k, x.shape)
        if method == "ddpm":
            x = ddpm_step(sched, eps, x, t, prev_t, z, clip)
        else:
            x = ddim_step(sched, eps, x, t, prev_t, z, eta, clip)
        return x, x if path else None

    x0, xs = jax.lax.scan(denoise, x_T, (jnp.asarray(ts), jnp.asarray(prevs), jax.random.split(key, len(ts))))
    return (x0, xs) if path else x0


# ----------------------------------------------------------------------------------------------------------
# THE POLICY: action sequences sampled from noise, the actions executed of them


def make_model(args: Args, action_dim: int) -> NoisePredictor:
    return NoisePredictor(action_dim=action_dim, horizon=args.horizon, obs_steps=args.obs_steps, n_layer=args.n_layer,
                          n_head=args.n_head, n_emb=args.n_emb, p_drop_emb=args.p_drop_emb,
                          p_drop_attn=args.p_drop_attn, causal_attn=args.causal_attn,
                          point_features=args.point_features if args.geometry == "pose+pointcloud" else 0)


def make_sampler(args: Args, action_dim: int) -> Callable:
    """sample_actions(params, norm, obs_history, key) -> (B, T_p, D_a) actions, unnormalised.

    obs_history: {"obs": (B, T_o, D_o) raw observations, oldest first[, "points": (B, T_o, P, 3)]}.
    """
    model, sched = make_model(args, action_dim), make_schedule(args.num_train_timesteps)
    steps = args.inference_steps or args.num_train_timesteps
    inference_timesteps(args.num_train_timesteps, steps)  # checks the flag
    distilled = distilled_timesteps(args.num_train_timesteps, args.teacher_steps, args.sample_steps) \
        if args.distill_from else None  # ours: DDIM over these steps, the network predicting x_0

    def sample_actions(params, norm: Norms, obs_history: dict, key):
        cond = normalize_obs(args, norm.obs, obs_history["obs"])
        points = normalize(norm.points, obs_history["points"]) if "points" in obs_history else None
        B = cond.shape[0]
        k_init, k_steps = jax.random.split(key)

        def eps_fn(x, t):
            out = model.apply(params, x, jnp.full((B,), t), cond, points, deterministic=True)
            return out if distilled is None else eps_from_x0(sched, out, x, t)

        x0 = sample(sched, eps_fn, jax.random.normal(k_init, (B, args.horizon, action_dim)), k_steps, steps,
                    args.sampler if distilled is None else "ddim", args.clip_sample, timesteps=distilled)
        return unnormalize(norm.action, x0)

    return sample_actions


def make_plan(args: Args, action_dim: int) -> Callable:
    """plan(params, norm, obs_history, key) -> (B, T_a, D_a): the actions to execute from now on, indices T_o - 1
    to T_o + T_a - 2 of a sampled sequence, averaged over --action-samples sequences (params: the EMA parameters;
    obs_history as make_sampler's)."""
    sample_actions = make_sampler(args, action_dim)
    executed = slice(args.obs_steps - 1, args.obs_steps - 1 + args.action_steps)

    def plan(params, norm, obs_history, key):
        if args.action_samples == 1:  # the key itself, not a split of it: the paper's policy draws as it always has
            return sample_actions(params, norm, obs_history, key)[:, executed]
        keys = jax.random.split(key, args.action_samples)
        return jax.vmap(lambda k: sample_actions(params, norm, obs_history, k)[:, executed])(keys).mean(axis=0)

    return plan


def make_policy(args: Args, action_dim: int) -> Callable:
    """policy(params, norm, obs_history, key) -> (B, D_a): the action to execute now, index T_o - 1 of a sampled
    sequence (make_plan's first action; T_a = 1 whatever --action-steps says)."""
    plan = make_plan(dataclasses.replace(args, action_steps=1), action_dim)
    return lambda params, norm, obs_history, key: plan(params, norm, obs_history, key)[:, 0]


# ----------------------------------------------------------------------------------------------------------
# TRAINING


def make_train(args: Args, obs_dim: int, action_dim: int, num_points: int = 0) -> Trainer:
    """The jitted training functions of the student."""
    model, sched = make_model(args, action_dim), make_schedule(args.num_train_timesteps)
    K = args.num_train_timesteps
    schedule = students.lr_schedule(args.learning_rate, args.warmup_steps, args.train_steps)
    tx = optax.adamw(schedule, b1=args.betas[0], b2=args.betas[1], eps=1e-8, weight_decay=args.weight_decay,
                     mask=students.decay_mask)

    def init(key, norm: Norms) -> TrainState:
        k_params, k_state = jax.random.split(key)
        points = jnp.zeros((1, args.obs_steps, num_points, 3)) if args.geometry == "pose+pointcloud" else None
        params = model.init(k_params, jnp.zeros((1, args.horizon, action_dim)), jnp.zeros((1,), jnp.int32),
                            jnp.zeros((1, args.obs_steps, obs_dim)), points)
        ema = jax.tree.map(jnp.copy, params)  # its own buffers: a chunk donates the state
        return TrainState(params=params, ema_params=ema, opt_state=tx.init(params), norm=norm,
                          step=jnp.zeros((), jnp.int32), key=k_state)

    def loss_fn(params, batch: Batch, key):
        """Chi's DDPM loss: MSE between the noise added to the action sequence at a random step and its prediction."""
        k_noise, k_t, k_drop = jax.random.split(key, 3)
        noise = jax.random.normal(k_noise, batch.action.shape)
        t = jax.random.randint(k_t, (batch.action.shape[0],), 0, K)
        noisy = add_noise(sched, batch.action, noise, t)
        pred = model.apply(params, noisy, t, batch.obs, batch.points, deterministic=False, rngs={"dropout": k_drop})
        return jnp.mean((pred - noise) ** 2)

    def distill_loss(params, batch: Batch, key, teacher: dict):
        """Ours (--distill-from): the student's x_0 at every (N / k)-th point of the teacher's DDIM-N trajectory
        from fresh noise, against the x_0 that lands its DDIM step on the teacher's next point (its sample last)."""
        k_noise, k_path, k_drop = jax.random.split(key, 3)
        B, k, stride = batch.action.shape[0], args.sample_steps, args.teacher_steps // args.sample_steps
        layers = sum(name.startswith("DecoderLayer_") for name in teacher["params"])
        teacher_model = make_model(dataclasses.replace(args, n_layer=layers), action_dim)
        # 1. the teacher's trajectory from x_T: (N + 1, B, T_p, D_a), x_T first, its sample last
        x_T = jax.random.normal(k_noise, batch.action.shape)
        eps_fn = lambda x, t: teacher_model.apply(teacher, x, jnp.full((B,), t), batch.obs, batch.points)  # noqa
        _, xs = sample(sched, eps_fn, x_T, k_path, args.teacher_steps, "ddim", args.clip_sample, path=True)
        path = jax.lax.stop_gradient(jnp.concatenate([x_T[None], xs]))
        # 2. the student's k steps start on it, each target lands on the point N / k teacher steps later
        t, prev_t = distilled_timesteps(K, args.teacher_steps, k)
        x_t = path[:-1:stride]  # (k, B, T_p, D_a)
        target = ddim_x0_target(sched, x_t, path[stride::stride], t, prev_t)
        # 3. the student's x_0 for all k steps as one batch, unclipped (the sampler clips; the loss needs gradients)
        tile = lambda y: None if y is None else jnp.tile(y, (k,) + (1,) * (y.ndim - 1))  # noqa: E731
        pred = model.apply(params, x_t.reshape(k * B, *x_t.shape[2:]), jnp.repeat(t, B), tile(batch.obs),
                           tile(batch.points), deterministic=False, rngs={"dropout": k_drop})
        return jnp.mean((pred - target.reshape(pred.shape)) ** 2)

    def update(state: TrainState, batch: Batch, teacher: dict | None = None) -> tuple[TrainState, dict]:
        key, k_loss = jax.random.split(state.key)
        if args.distill_from:
            loss, grads = jax.value_and_grad(distill_loss)(state.params, batch, k_loss, teacher)
        else:
            loss, grads = jax.value_and_grad(loss_fn)(state.params, batch, k_loss)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        # EMA of the weights after the step (Chi: ema = decay ema + (1 - decay) params)
        decay = students.ema_decay(state.step, args.ema_power, args.ema_max)
        ema = jax.tree.map(lambda e, p: decay * e + (1.0 - decay) * p, state.ema_params, params)
        metrics = {"loss": loss, "lr": schedule(state.step), "ema_decay": decay}
        return state.replace(params=params, ema_params=ema, opt_state=opt_state, step=state.step + 1, key=key), metrics

    def chunk(state: TrainState, data: TrainData, teacher: dict | None = None):
        def body(state, _):
            key, k_batch = jax.random.split(state.key)
            idx = jax.random.randint(k_batch, (args.batch_size,), 0, data.win_obs.shape[0])
            return update(state.replace(key=key), draw(data, idx), teacher)

        return jax.lax.scan(body, state, None, length=args.steps_per_call)

    def chunk_batches(state: TrainState, batches: Batch, teacher: dict | None = None):
        return jax.lax.scan(lambda s, b: update(s, b, teacher), state, batches)

    return Trainer(init=init, update=jax.jit(update), chunk=jax.jit(chunk, donate_argnums=0),
                   chunk_batches=jax.jit(chunk_batches, donate_argnums=0), model=model, schedule=sched)


def fit(args: Args, demos: D.Demos, out_dir, teacher: Student | None = None) -> TrainState:
    """Trains the student on `demos` (already selected), or resumes the run in out_dir; returns the train state
    (students.fit: the windows, the normaliser, checkpoints and logs). With --distill-from, `teacher` is the
    student it distils (students.distill_teacher): its normaliser is kept and its weights start this one
    (students.init_from_teacher)."""
    check = {**{k: getattr(args, k) for k in ("obs_steps", "horizon", "n_layer", "n_head", "n_emb",
                                              "num_train_timesteps", "point_features", "pad")},
             "distill_from": args.distill_from and str(pathlib.Path(args.distill_from).resolve()),
             **({k: getattr(args, k) for k in ("teacher_steps", "sample_steps")} if args.distill_from else {})}
    def start(state: TrainState) -> TrainState:
        params = students.init_from_teacher(state.params, teacher.params)
        return state.replace(params=params, ema_params=jax.tree.map(jnp.copy, params))

    distilled = teacher is not None
    return students.fit(args, demos, out_dir, lambda o, a, p: make_train(args, o, a, p), check,
                        norm=teacher.norm if distilled else None, init=start if distilled else None,
                        extra=(teacher.params if distilled else None,),
                        note=f"; distilling {args.distill_from}'s DDIM-{args.teacher_steps} into {args.sample_steps} "
                             "step(s)" if distilled else "")


# ----------------------------------------------------------------------------------------------------------
# EVALUATION


def evaluate(args: Args, env, state: TrainState, goal_ids, key, action_dim: int | None = None) -> np.ndarray:
    """Success rate of the student (EMA parameters) on each goal, closed loop: students.evaluate with make_plan,
    --action-steps actions executed of each sampled sequence (the paper's 1)."""
    action_dim = getattr(env, "action_dim", E.ACTION_DIM) if action_dim is None else action_dim
    return students.evaluate(args, env, state, goal_ids, key, make_plan(args, action_dim), args.action_steps,
                             action_dim)


def load_student(run_dir) -> Student:
    """The EMA policy of a student run directory, from its latest checkpoint."""
    config, args, step = students.read_run(run_dir, Args, "student", "python diffusion_student.py")
    num_points = D.load(config["demos_dir"]).obs["points"].shape[1] if args.geometry == "pose+pointcloud" else 0
    obs_dim, action_dim = config["obs_dim"], config["action_dim"]
    like = make_train(args, obs_dim, action_dim, num_points).init(jax.random.PRNGKey(0),
                                                                  students.identity_norms(obs_dim, action_dim))
    return students.restore_student(run_dir, step, like, make_policy(args, action_dim), args)


# ----------------------------------------------------------------------------------------------------------
# MAIN


def default_out_dir(args: Args, demos_dir: pathlib.Path) -> pathlib.Path:
    if args.distill_from:  # beside its teacher
        teacher = pathlib.Path(args.distill_from)
        return teacher.parent / f"{teacher.name}-distill{args.sample_steps}-L{args.n_layer}-s{args.seed}"
    vector = "" if args.vector == "student" else f"-{args.vector}"
    return pathlib.Path("runs") / "students" / f"{demos_dir.name}-d{args.demos}-{args.geometry}{vector}-s{args.seed}"


def main(args: Args) -> dict | None:
    """Trains (or resumes) a student and evaluates it; returns the evaluation report (None without one)."""
    students.check_diffusion_args(args)
    teacher = students.distill_teacher(args, load_student, distilled_timesteps) if args.distill_from else None
    if teacher is not None:
        args = students.distill_args(args, teacher)
    data, data_name = common.load_data(args.data)
    demos_dir, demo_set = students.open_demos(args, data, data_name)
    students.check_plan(args)  # --action-samples, --action-steps against the (teacher's) horizon
    run = students.eval_setup(args, data, demos_dir, demo_set, args.geometry == "pose+pointcloud")  # refused now
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else default_out_dir(args, demos_dir)
    state = fit(args, D.select(demo_set, args.demos), out_dir, teacher)

    # EVALUATE the EMA policy on the training goals and the test goals (unseen objects)
    if args.eval_episodes <= 0:
        return None
    settings = {"sampler": f"distilled from DDIM-{args.teacher_steps}" if teacher is not None else args.sampler,
                "inference_steps": args.inference_steps or args.num_train_timesteps,
                "action_samples": args.action_samples, "action_steps": args.action_steps}
    action_dim = int(demo_set.actions.shape[-1])
    return students.evaluate_run(args, data, run, state, make_plan(args, action_dim), args.action_steps, action_dim,
                                 settings, out_dir)


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"diffusion_student.py: {e}") from None
