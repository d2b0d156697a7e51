"""How closely a trained student (diffusion or BC) reproduces its demonstrations' actions on their own
observations, open loop: the error a closed-loop rollout starts from.

    python benchmarks/student_openloop.py --demos-dir runs/demos/default-scripted640c \
        --runs runs/students/scripted640c-bc runs/students/scripted640c-small

Every demonstration step, with its observation history as the student sees it in the env (the first step
repeated before a trajectory's start), gets one action from each student; the report gives the RMS error
against the recorded action, for the hand base (6) and the hand targets (20), over all steps and over the
fine steps (translation action below --fine), beside the RMS of the recorded actions there. A student whose
error is near the size of the fine actions cannot place the hand closer than those actions move it.
"""

from __future__ import annotations

import dataclasses
import types

import jax
import jax.numpy as jnp
import numpy as np
import tyro
from record import stamp, write_report  # benchmarks/record.py, beside this script

import common
import demos as D
import diffusion_student as S
import students
from baselines import bc as BC


@dataclasses.dataclass
class Args:
    demos_dir: str
    """The demonstration set (demos.py's format)."""
    runs: tuple[str, ...]
    """Student run directories (diffusion_student.py or baselines/bc.py)."""
    fine: float = 0.2
    """Steps whose translation action (L2 of the first 3 dims) is below this are the fine ones."""
    batch: int = 1024
    """Steps per call."""
    seed: int = 0
    out: str = ""
    """Where the report is written as JSON ('' to skip)."""


def load(run: str) -> students.Student:
    """A BC policy or a diffusion student, whichever the run directory holds."""
    try:
        return BC.load_policy(run)
    except common.UsageError:
        return S.load_student(run)


def histories(feats: dict, start: np.ndarray, length: np.ndarray, obs_steps: int) -> dict:
    """Each step's observation history (S, T_o, ...), oldest first, clamped to its trajectory's first step: the
    observation windows of demos.windows padded by T_o - 1 in front, one per step."""
    table = types.SimpleNamespace(traj_start=start, traj_len=length)
    idx = D.windows(table, obs_steps, obs_steps, pad_before=obs_steps - 1).obs
    return {k: v[idx] for k, v in feats.items()}


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def main(args: Args) -> dict:
    demos = D.load(args.demos_dir)
    report = {"demos_dir": args.demos_dir, "fine": args.fine, "students": {}, **stamp()}
    for run in args.runs:
        student = load(run)
        feats, actions, start, length = students.demo_arrays(demos, student.args.geometry)
        hist = histories(feats, start, length, student.args.obs_steps)
        policy = jax.jit(student.policy)
        key = jax.random.PRNGKey(args.seed)
        pred = []
        for lo in range(0, len(actions), args.batch):
            key, k = jax.random.split(key)
            chunk = {k_: jnp.asarray(v[lo:lo + args.batch]) for k_, v in hist.items()}
            pred.append(np.asarray(policy(student.params, student.norm, chunk, k)))
        err = np.concatenate(pred) - actions
        fine = np.linalg.norm(actions[:, :3], axis=1) < args.fine
        row = {"steps": len(actions), "fine_steps": int(fine.sum())}
        for part, cols in (("base", slice(0, 6)), ("hand", slice(6, None))):
            row[part] = {"rms_error": rms(err[:, cols]), "rms_error_fine": rms(err[fine, cols]),
                         "rms_action_fine": rms(actions[fine, cols])}
        report["students"][run] = row
        print(f"{run}: base error {row['base']['rms_error']:.3f} (fine steps {row['base']['rms_error_fine']:.3f}, "
              f"their actions {row['base']['rms_action_fine']:.3f}); hand error {row['hand']['rms_error']:.3f} "
              f"(fine {row['hand']['rms_error_fine']:.3f}, actions {row['hand']['rms_action_fine']:.3f})")
    write_report(args.out, report)
    return report


if __name__ == "__main__":
    main(tyro.cli(Args))
