"""Behaviour cloning (Table III's BC, Wu et al., RA-L 2024): an MLP regressor trained on exactly the diffusion
student's demonstration windows, so that model and loss are the only difference to it.

    python demos.py --per-goal 20                    # first: the experts' demonstrations (runs/demos/...)
    python -m baselines.bc --demos 5                 # Table III: BC with 5 (also 10, 20) demos per goal
    python -m baselines.bc --demos 20 --geometry pose+bbox

Shapes: B batch, T_o observation steps (2), T_p prediction horizon (4), D_o observation size (89, +6 with the
bounding box), D_a action size (26).

What is shared with diffusion_student.py (and why), all of it students.py's: the windows (demos.windows: every
length-T_p slice of every trajectory, padded at the start with pad_before = T_o - 1 as Chi et al.'s SequenceSampler),
the min-max normaliser to [-1, 1] fitted on the selected demos, the optimiser and its schedule (AdamW 1e-4, weight
decay 1e-3 on weight matrices, betas (0.9, 0.95), 1000 warm-up steps then cosine), the EMA of the weights that is
evaluated, the training loop (students.fit) and the closed-loop evaluation (students.evaluate with this policy: the
last T_o observations, the first repeated at an episode's start, and the executed action is index T_o - 1 of the
predicted T_p sequence). What differs: the network is an MLP on the flattened observation window
that outputs the whole normalised action sequence at once (3 x 512, Mish: our choice, the paper gives no BC
architecture), and the loss is the mean squared error to the demonstrated actions (a regressor averages the modes
of a multimodal expert; that is the comparison Table III makes).

Output, in --out-dir (default runs/baselines/bc-{demos folder}-d{demos}-s{seed}, -{geometry} appended when not
pose):

    config.json     every argument, the demo set and how much of it was used
    checkpoints/    orbax: parameters, EMA parameters, optimizer state, normaliser, step, RNG (resumed on rerun)
    metrics.jsonl   one line per --steps-per-call training steps; TensorBoard events beside it
    eval.json       success of the EMA policy per goal and per category, training and test goals (--eval-file)

`make_policy(args, action_dim)` gives `policy(params, norm, obs_history, key) -> action`, the diffusion student's
signature (baselines/dagger.py and the video renderer use either); `load_policy(run_dir)` restores one as a
students.Student.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable, Sequence
from typing import Literal, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
import tyro

import common
import demos as D
import students
from assets import dataset
from common import UsageError
from students import Batch, Norms, TrainData, TrainState


@dataclasses.dataclass
class Args:
    # DATA (diffusion_student.py's, so that both learn from the same windows)
    data: str = "default"
    """Data set the policy is evaluated on: a preset name or a data-set directory (that of the demos)."""
    experts: Literal["moe", "single"] = "moe"
    """Whose demonstrations (demos.py --experts): picks the default --demos-dir."""
    demos_dir: str | None = None
    """The demonstration set (default runs/demos/{dataset}-{experts}, as demos.py writes it)."""
    demos: int = 20
    """Demonstrations per goal to train on, the first ones of each goal (Table III: 5, 10, 20)."""
    geometry: Literal["pose", "pose+bbox"] = "pose"
    """Observation: the 89-D student vector, or with the object's bounding box (6) (Table IV's first two rows)."""
    vector: Literal["student", "paper", "teacher", "student+velocities", "student+errors"] = "student"
    """The observation vector, as the diffusion student's --vector: "student" (89-D), "paper" (its first 69, without
    the hand targets: the paper's, and a copycat check), "teacher" (the expert's 228-D; demos.py --teacher-obs),
    "student+velocities" and "student+errors" (parts of the teacher's vector beside the student's)."""
    obs_clip: float = 0.0
    """Ours, as the diffusion student's --obs-clip: the normalised observations clipped to +-this when acting."""
    pad: bool = True
    """Pad the training windows at the trajectory start as the diffusion student does (pad_before = T_o - 1);
    off: the paper's L - T_p + 1 unpadded windows per trajectory."""
    pad_end: bool = False
    """Ours: also pad the windows at the trajectory end by T_p - T_o (the last step repeated), so that every
    executed step of a demonstration, its last (success) step among them, is trained as the executed action
    (index T_o - 1); off: Chi et al.'s pad_after = T_a - 1 = 0, whose windows never execute the last T_p - T_o."""

    # MODEL (ours: the paper gives no BC architecture)
    obs_steps: int = 2
    """T_o: observation steps the regressor sees (the student's: 2)."""
    horizon: int = 4
    """T_p: actions predicted at once; index T_o - 1 is executed (the student's: 4)."""
    hidden_sizes: tuple[int, ...] = (512, 512, 512)
    """Hidden layers of the MLP (ours: 3 x 512)."""
    activation: Literal["mish", "relu"] = "mish"
    """Hidden activation (ours: Mish, as the MLPs inside Chi et al.'s diffusion policy)."""

    # OPTIMISATION (the diffusion student's, Chi et al.'s recipe: only model and loss differ)
    batch_size: int = 256
    """Windows per gradient step (the student's: 256)."""
    learning_rate: float = 1e-4
    """AdamW peak learning rate (the student's: 1e-4)."""
    weight_decay: float = 1e-3
    """AdamW weight decay on the weight matrices, none on biases (the student's: 1e-3)."""
    betas: tuple[float, float] = (0.9, 0.95)
    """AdamW betas (the student's: 0.9, 0.95)."""
    warmup_steps: int = 1000
    """Linear warm-up steps, then cosine decay to 0 at --train-steps (the student's: 1000)."""
    train_steps: int = 100_000
    """Gradient steps (the student's default; whole --steps-per-call chunks are run)."""
    ema_power: float = 0.75
    """EMA warm-up power: decay = 1 - (1 + step)^-power (the student's, Chi's EMAModel)."""
    ema_max: float = 0.9999
    """EMA decay at most (the student's: 0.9999; 0 evaluates the raw weights)."""

    # RUN
    seed: int = 0
    """Seed of parameters, batches and evaluation."""
    out_dir: str | None = None
    """Output directory (default runs/baselines/bc-{demos folder}-d{demos}-s{seed}); rerunning resumes it."""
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

    # EVALUATION (diffusion_student.py's)
    eval_episodes: int = 10
    """Episodes per goal after training (0: none)."""
    eval_envs: int = 4096
    """Parallel envs for evaluation; fewer slots are padded (diffusion_student.py --eval-envs)."""
    eval_splits: tuple[str, ...] = ("train", "test")
    """Goal splits to evaluate on: train (the demos' goals) and test (unseen objects)."""
    eval_file: str = "eval.json"
    """Name of the evaluation report in --out-dir (one per evaluation setting)."""
    eval_teacher: bool = False
    """Also evaluate the demonstrations' experts on the same goals and resets (diffusion_student.py --eval-teacher)."""
    eval_goals: tuple[int, ...] = ()
    """Evaluate on these goal ids only (diffusion_student.py --eval-goals)."""
    nominal_orientation_prob: float | None = None
    """Share of evaluation resets with the object upright (diffusion_student.py --nominal-orientation-prob; default:
    the demonstrations')."""
    episode_length: int = 300
    """Maximum control steps per evaluation episode (Sec. V-A: 300)."""
    obs_noise_pos_cm: float = 0.0
    """Std of Gaussian noise on the observed object position at evaluation, in cm (Table V: 2, 5)."""
    obs_noise_rot_deg: float = 0.0
    """Std of Gaussian noise on the observed object orientation at evaluation, in degrees (Table V: 2, 5)."""
    success_scale: float = 1.0
    """Multiplies the success thresholds at evaluation (1: 1 cm, 0.1 rad, 0.2 rad)."""
    rollout: Literal["auto", "scan", "loop"] = "auto"
    """Evaluation rollouts: one compiled scan, or policy and env step dispatched per step (demos.py --rollout)."""
    impl: Literal["jax", "warp"] = "jax"
    """MJX backend: jax or warp."""


ACTIVATIONS = {"mish": jax.nn.mish, "relu": nn.relu}  # mish: x tanh(softplus(x))


# ----------------------------------------------------------------------------------------------------------
# NETWORKS


class Regressor(nn.Module):
    """An MLP from the flattened observation window to the whole action sequence: (B, T_o, D_o) -> (B, T_p, D_a),
    both normalised."""

    action_dim: int
    horizon: int  # T_p
    hidden_sizes: Sequence[int]
    activation: str

    @nn.compact
    def __call__(self, obs):
        x = obs.reshape(obs.shape[0], -1)  # (B, T_o D_o)
        for h in self.hidden_sizes:
            x = ACTIVATIONS[self.activation](nn.Dense(h)(x))
        return nn.Dense(self.horizon * self.action_dim)(x).reshape(obs.shape[0], self.horizon, self.action_dim)


# ----------------------------------------------------------------------------------------------------------
# STATE CONTAINERS (students.TrainState: params, ema_params, opt_state, norm, step, key)


class Trainer(NamedTuple):
    """What make_train returns."""

    init: Callable[[jax.Array, Norms], TrainState]
    update: Callable[[TrainState, Batch], tuple[TrainState, dict]]  # one gradient step; jitted
    chunk: Callable[[TrainState, TrainData], tuple[TrainState, dict]]  # --steps-per-call, on-device batches
    chunk_batches: Callable[[TrainState, Batch], tuple[TrainState, dict]]  # over given (K, B, ..) batches
    model: Regressor


# ----------------------------------------------------------------------------------------------------------
# PURE FUNCTIONS


def make_model(args: Args, action_dim: int) -> Regressor:
    return Regressor(action_dim=action_dim, horizon=args.horizon, hidden_sizes=tuple(args.hidden_sizes),
                     activation=args.activation)


def bc_loss(model: Regressor, params, batch: Batch):
    """Mean squared error between the predicted and the demonstrated (normalised) action sequences."""
    return jnp.mean((model.apply(params, batch.obs) - batch.action) ** 2)


def make_policy(args: Args, action_dim: int) -> Callable:
    """policy(params, norm, obs_history, key) -> (B, D_a): the action to execute now, index T_o - 1 of the
    predicted sequence. obs_history: {"obs": (B, T_o, D_o) raw observations, oldest first}; key unused."""
    model = make_model(args, action_dim)

    def policy(params, norm: Norms, obs_history: dict, key):
        del key  # deterministic
        actions = model.apply(params, students.normalize_obs(args, norm.obs, obs_history["obs"]))  # (B, T_p, D_a)
        return students.unnormalize(norm.action, actions[:, args.obs_steps - 1])

    return policy


# ----------------------------------------------------------------------------------------------------------
# TRAINING


def make_train(args: Args, obs_dim: int, action_dim: int) -> Trainer:
    """The jitted training functions of the regressor (diffusion_student.make_train's, with the MSE loss)."""
    model = make_model(args, action_dim)
    schedule = students.lr_schedule(args.learning_rate, args.warmup_steps, args.train_steps)
    tx = optax.adamw(schedule, b1=args.betas[0], b2=args.betas[1], eps=1e-8, weight_decay=args.weight_decay,
                     mask=students.decay_mask)

    def init(key, norm: Norms) -> TrainState:
        k_params, k_state = jax.random.split(key)
        params = model.init(k_params, jnp.zeros((1, args.obs_steps, obs_dim)))
        ema = jax.tree.map(jnp.copy, params)  # its own buffers: a chunk donates the state
        return TrainState(params=params, ema_params=ema, opt_state=tx.init(params), norm=norm,
                            step=jnp.zeros((), jnp.int32), key=k_state)

    def update(state: TrainState, batch: Batch) -> tuple[TrainState, dict]:
        loss, grads = jax.value_and_grad(lambda p: bc_loss(model, p, batch))(state.params)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        decay = students.ema_decay(state.step, args.ema_power, args.ema_max)
        ema = jax.tree.map(lambda e, p: decay * e + (1.0 - decay) * p, state.ema_params, params)
        metrics = {"loss": loss, "lr": schedule(state.step), "ema_decay": decay}
        return state.replace(params=params, ema_params=ema, opt_state=opt_state, step=state.step + 1), metrics

    def chunk(state: TrainState, data: TrainData):
        def body(state, _):
            key, k_batch = jax.random.split(state.key)
            idx = jax.random.randint(k_batch, (args.batch_size,), 0, data.win_obs.shape[0])
            return update(state.replace(key=key), students.draw(data, idx))

        return jax.lax.scan(body, state, None, length=args.steps_per_call)

    return Trainer(init=init, update=jax.jit(update), chunk=jax.jit(chunk, donate_argnums=0),
                   chunk_batches=jax.jit(lambda s, b: jax.lax.scan(update, s, b), donate_argnums=0), model=model)


def fit(args: Args, demos: D.Demos, out_dir) -> TrainState:
    """Trains the regressor on `demos` (already selected), or resumes the run in out_dir; returns the train state
    (students.fit: the diffusion student's windows, normaliser, checkpoints and logs)."""
    check = {"model": "bc", "hidden_sizes": list(args.hidden_sizes),
             **{k: getattr(args, k) for k in ("obs_steps", "horizon", "activation", "pad")}}
    return students.fit(args, demos, out_dir, lambda o, a, p: make_train(args, o, a), check, what="BC")


def load_policy(run_dir) -> students.Student:
    """The EMA policy of a BC run directory, from its latest checkpoint (as diffusion_student.load_student)."""
    config, args, step = students.read_run(run_dir, Args, "BC policy", "python -m baselines.bc",
                                           is_run=lambda meta: meta.get("model") == "bc")
    obs_dim, action_dim = config["obs_dim"], config["action_dim"]
    norm = students.identity_norms(obs_dim, action_dim)
    like = make_train(args, obs_dim, action_dim).init(jax.random.PRNGKey(0), norm)
    return students.restore_student(run_dir, step, like, make_policy(args, action_dim), args)


# ----------------------------------------------------------------------------------------------------------
# MAIN


def default_out_dir(args: Args, demos_dir: pathlib.Path) -> pathlib.Path:
    name = f"bc-{demos_dir.name}-d{args.demos}-s{args.seed}" + ("" if args.geometry == "pose" else f"-{args.geometry}")
    name += "" if args.vector == "student" else f"-{args.vector}"
    return pathlib.Path("runs") / "baselines" / name


def main(args: Args) -> dict | None:
    """Trains (or resumes) a BC policy and evaluates it; returns the evaluation report (None without one)."""
    common.check_impl(args.impl)
    common.check_numbers(args, counts=("demos", "obs_steps", "horizon", "hidden_sizes", "batch_size", "train_steps",
                                       "steps_per_call", "checkpoint_every", "max_to_keep", "episode_length"),
                         nonnegative=("warmup_steps", "eval_episodes", "eval_envs"),
                         positive=("learning_rate", "device_data_gb", "success_scale"),
                         finite=("weight_decay", "obs_noise_pos_cm", "obs_noise_rot_deg"),
                         fractions=("ema_power", "ema_max", "betas"))
    data, data_name = common.load_data(args.data)
    demos_dir, demo_set = students.open_demos(args, data, data_name)
    run = students.eval_setup(args, data, demos_dir, demo_set, point_cloud=False)  # refused now
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else default_out_dir(args, demos_dir)
    state = fit(args, D.select(demo_set, args.demos), out_dir)

    # EVALUATE the EMA policy on the training goals and the test goals (unseen objects), as the student is
    if args.eval_episodes <= 0:
        return None
    action_dim = int(demo_set.actions.shape[-1])
    plan = students.one_action_plan(make_policy(args, action_dim))
    return students.evaluate_run(args, data, run, state, plan, 1, action_dim, {"model": "bc"}, out_dir)


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"baselines/bc.py: {e}") from None
