"""Bad input across the scripts: each case is refused in one sentence, before anything is written or compiled,
and leaves existing files as they were; an unreadable newest checkpoint falls back to the one before it; a
build's workers end with it. Cheap: nothing here compiles an env."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import jax
import mujoco
import numpy as np
import orbax.checkpoint as ocp
import pytest

import cluster_ae as AE
import common
import diffusion_student as S
import experts
import ppo_expert as PE
from assets import backend, build, dataset, mesh_import
from baselines import bc as BC

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("flag", "value", "message"), [
    ("num_envs", 0, "--num-envs 0: pass at least 1"),
    ("num_envs", -4, "--num-envs -4: pass at least 1"),
    ("episode_length", 0, "--episode-length 0: pass at least 1"),
    ("learning_rate", math.nan, "--learning-rate nan: pass a finite number above 0"),
    ("gamma", 1.5, r"--gamma 1.5: pass a number in \[0, 1\]"),
    ("hidden_sizes", (64, 0), "--hidden-sizes 64 0: pass at least 1"),
    ("rest_start_prob", 2.0, "--rest-start-prob 2.0 is a probability"),
    ("failure_mix", 1.5, r"--failure-mix 1.5: pass a number in \[0, 1\]"),
    ("failure_decay", 1.0, r"--failure-decay 1.0 must be in \[0, 1\)"),
    ("action_rate_coef", -0.1, "--action-rate-coef -0.1: pass a finite number, 0 or more"),
    ("action_rate_coef", math.nan, "--action-rate-coef nan: pass a finite number, 0 or more"),
    ("finger_action_scale", 0.0, "--finger-action-scale 0.0: pass a speed above 0 in rad/s at full action"),
    ("finger_action_scale", math.nan, "--finger-action-scale nan: pass a speed above 0"),
])
def test_ppo_refuses_numbers_out_of_range_before_writing(tmp_path, flag, value, message):
    out = tmp_path / "run"
    with pytest.raises(PE.UsageError, match=message):
        PE.main(PE.Args(data=str(tmp_path / "no-data"), out_dir=str(out), **{flag: value}))
    assert not out.exists()


@pytest.mark.parametrize("module", [S, BC])
@pytest.mark.parametrize(("flag", "value", "message"), [
    ("batch_size", 0, "--batch-size 0: pass at least 1"),
    ("learning_rate", math.nan, "--learning-rate nan: pass a finite number above 0"),
    ("demos", 0, "--demos 0: pass at least 1"),
    ("demos", -1, "--demos -1: pass at least 1"),
])
def test_students_refuse_numbers_out_of_range_before_writing(tmp_path, module, flag, value, message):
    out = tmp_path / "run"
    with pytest.raises(PE.UsageError, match=message):
        module.main(module.Args(data=str(tmp_path / "no-data"), out_dir=str(out), **{flag: value}))
    assert not out.exists()


def test_cluster_ae_refuses_a_non_finite_learning_rate(tmp_path):
    with pytest.raises(AE.UsageError, match="--learning-rate nan: pass a finite number above 0"):
        AE.main(AE.Args(data=str(tmp_path / "no-data"), learning_rate=math.nan))


def test_a_diverged_run_stops_in_one_sentence():
    metrics = {"loss/total": np.array([1.0, np.nan])}
    with pytest.raises(PE.UsageError, match="the PPO loss became non-finite after update 7"):
        experts.check_finite_loss(metrics, 7, [])
    experts.check_finite_loss({"loss/total": np.array([1.0, 2.0])}, 7, [])


def test_an_unreadable_newest_checkpoint_falls_back_to_the_one_before(tmp_path, capsys):
    like = experts.expert_state_like(6, 2, (8,))
    ckpt = tmp_path / "checkpoints"
    mgr = ocp.CheckpointManager(ckpt.resolve(), options=ocp.CheckpointManagerOptions(max_to_keep=3))
    for step in (1, 2):
        state = like.replace(update=jax.numpy.asarray(step, jax.numpy.int32))
        common.save_checkpoint(mgr, state, {"update": step, "env_steps": 10 * step})
    mgr.wait_until_finished()
    mgr.close()
    # truncate every data file of the newest checkpoint (a kill or a full disk mid-write)
    for f in (ckpt / "2").rglob("*"):
        if f.is_file() and f.stat().st_size > 0 and "d" in f.parent.name:
            f.write_bytes(f.read_bytes()[:3])
    state, meta = common.restore_checkpoint(ckpt, 2, like, with_meta=True)
    assert meta["update"] == 1 and int(state.update) == 1
    assert "checkpoint 2 in" in capsys.readouterr().out
    for f in (ckpt / "1").rglob("*"):
        if f.is_file() and f.stat().st_size > 0 and "d" in f.parent.name:
            f.write_bytes(f.read_bytes()[:3])
    with pytest.raises(PE.UsageError, match="no checkpoint in .* can be read"):
        common.restore_checkpoint(ckpt, 2, like)


def test_a_checkpoint_records_its_run_defining_arguments():
    args = PE.Args(cluster="3", reward="mutual")
    meta = {"run": experts.run_defining(args)}
    experts.check_checkpoint_run(meta, "ckpt", args)
    with pytest.raises(PE.UsageError, match="ckpt was trained with --reward 'mutual', not --reward 'sum'"):
        experts.check_checkpoint_run(meta, "ckpt", dataclasses.replace(args, reward="sum"))
    experts.check_checkpoint_run({}, "ckpt", dataclasses.replace(args, reward="sum"))  # older checkpoints: config.json


def test_non_finite_object_arrays_are_refused_on_load(tiny_data, tmp_path):
    root = tmp_path / "tiny"
    shutil.copytree(tiny_data.root, root)
    with np.load(root / "objects.npz") as f:
        arrays = {k: f[k] for k in f.files}
    arrays["points"][1, 5, 0] = np.nan
    dataset.write_npz(root / "objects.npz", arrays)
    with pytest.raises(dataset.DatasetError, match=r"array 'points' holds non-finite values \(1 of its"):
        dataset.load(root)


def test_rebuilding_keeps_or_refuses_but_never_silently_drops_clusters(tiny_data, tmp_path):
    root = tmp_path / "tiny"
    shutil.copytree(tiny_data.root, root)
    dataset.save_clusters(root, np.zeros(tiny_data.num_goals, np.int32), source="test")
    meta = json.loads((root / "meta.json").read_text())
    stamp = {"preset": "tiny", "seed": 0, "sources": build.source_digest(), "mujoco": mujoco.__version__}
    # another build's data set with clusters: refused, nothing touched
    dataset.write_json(root / "meta.json", dict(meta, build_stamp=dict(stamp, seed=1)))
    with pytest.raises(dataset.DatasetError, match="pass --overwrite to rebuild it"):
        build.build("tiny", root, workers=1, progress=False)
    assert (root / "clusters.npz").exists()
    # this very build: kept as it is, clusters too
    dataset.write_json(root / "meta.json", dict(meta, build_stamp=stamp))
    assert build.build("tiny", root, workers=1, progress=False) == root
    assert (root / "clusters.npz").exists() and not (root / ".partial").exists()


_KILLED_BUILD = """
import concurrent.futures, os, sys, time
from assets import build
with concurrent.futures.ProcessPoolExecutor(2, initializer=build._end_with_parent) as pool:
    pid = pool.submit(os.getpid).result()
    print(pid, flush=True)
    pool.submit(time.sleep, 60)
    time.sleep(60)
"""


def test_build_workers_end_with_a_killed_build():
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_BUILD], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    worker = int(proc.stdout.readline())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    for _ in range(50):
        if not pathlib.Path(f"/proc/{worker}").exists():
            break
        time.sleep(0.1)
    status = pathlib.Path(f"/proc/{worker}/status")
    assert not status.exists() or "zombie" in status.read_text()


def test_mesh_import_refuses_missing_folders_bad_scales_and_all_skipped(tmp_path):
    with pytest.raises(mesh_import.MeshImportError, match="no such file or folder"):
        mesh_import.import_folder(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(mesh_import.MeshImportError, match="no .* files under it"):
        mesh_import.import_folder(tmp_path / "empty")
    with pytest.raises(mesh_import.MeshImportError, match="--scale -1: the files' unit in metres"):
        mesh_import.load_mesh(tmp_path / "x.obj", scale=-1.0)
    bad = tmp_path / "bad" / "mugs"
    bad.mkdir(parents=True)
    (bad / "text.obj").write_text("this is not a mesh\n")
    run = subprocess.run([sys.executable, "-m", "assets.mesh_import", str(tmp_path / "bad")], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert "none of its 1 mesh files could be imported" in run.stderr.strip().splitlines()[-1]


@pytest.mark.skipif(backend.WARP_INSTALLED, reason="warp-lang is installed here")
def test_impl_warp_without_warp_lang_is_one_sentence_and_the_import_is_quiet(tmp_path):
    with pytest.raises(PE.UsageError, match=r"--impl warp needs warp-lang, which is not installed: pip install"):
        PE.main(PE.Args(data=str(tmp_path / "no-data"), impl="warp", out_dir=str(tmp_path / "run")))
    with pytest.raises(PE.UsageError, match="--impl warp needs warp-lang"):
        S.main(S.Args(data=str(tmp_path / "no-data"), impl="warp"))
    run = subprocess.run([sys.executable, "-c", "import env"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and "Failed to import" not in run.stdout + run.stderr


def test_stacked_experts_refuse_distributed(tmp_path):
    with pytest.raises(PE.UsageError, match="--cluster each runs in one process: leave out --distributed"):
        PE.main(PE.Args(data=str(tmp_path / "no-data"), cluster="each", distributed=True))


def test_distillation_refuses_a_step_count_below_one_and_a_directory_that_is_no_student(tmp_path):
    out, no_data = tmp_path / "run", str(tmp_path / "no-data")
    with pytest.raises(PE.UsageError, match="--sample-steps 0: pass at least 1"):
        S.main(S.Args(data=no_data, out_dir=str(out), distill_from=str(tmp_path), sample_steps=0))
    bc, untrained = tmp_path / "bc", tmp_path / "untrained"
    for d, args in ((bc, {"demos": 20}), (untrained, {"num_train_timesteps": 100})):  # BC's; a student's, no checkpoint
        d.mkdir()
        (d / "config.json").write_text(json.dumps({"args": args}))
    for d in (tmp_path / "nowhere", bc, untrained):
        with pytest.raises(PE.UsageError, match=f"--distill-from {d} is not a trained diffusion student .*; pass one"):
            S.main(S.Args(data=no_data, out_dir=str(out), distill_from=str(d)))
    assert not out.exists()
    run = subprocess.run([sys.executable, "diffusion_student.py", "--distill-from", str(bc), "--sample-steps", "0"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines()[-1] == "diffusion_student.py: --sample-steps 0: pass at least 1"


def test_a_data_set_from_meshes_refuses_bad_input_in_one_sentence_and_writes_nothing(tmp_path):
    """python -m assets --meshes: each bad input is refused, naming the problem and the fix, before any mesh is
    decomposed; what lies in --out is left as it was."""
    import trimesh  # noqa: PLC0415

    out = tmp_path / "out"
    out.mkdir()
    (out / "meta.json").write_text('{"kept": true}')
    good = tmp_path / "good" / "box"
    good.mkdir(parents=True)
    trimesh.creation.box(extents=[0.08, 0.05, 0.03]).export(good / "block.stl")  # metres
    (tmp_path / "empty").mkdir()
    (tmp_path / "text" / "mug").mkdir(parents=True)
    (tmp_path / "text" / "mug" / "text.obj").write_text("this is not a mesh\n")
    (tmp_path / "mm" / "box").mkdir(parents=True)
    trimesh.creation.box(extents=[80.0, 50.0, 30.0]).export(tmp_path / "mm" / "box" / "block.stl")
    labels = tmp_path / "labels.json"

    def refused(meshes, match, labels_text=None, **kw):
        if labels_text is not None:
            labels.write_text(labels_text)
        with pytest.raises(mesh_import.MeshImportError, match=match):
            build.build_meshes(meshes, kw.pop("out", out), labels=labels if labels_text is not None else None,
                               workers=1, progress=False, **kw)
        assert [p.name for p in out.iterdir()] == ["meta.json"] and (out / "meta.json").read_text() == '{"kept": true}'

    refused(tmp_path / "missing", "missing: no such file or folder")
    refused(tmp_path / "empty", r"empty: no \.obj/\.stl/\.ply/\.glb/\.gltf files under it; put each category's")
    refused(tmp_path / "text", r"text\.obj: .*; or pass --skip-bad-meshes to leave it out$")
    with pytest.warns(UserWarning, match=r"skipped: .*text\.obj"):
        refused(tmp_path / "text", "none of the 1 mesh files could be imported", skip_bad_meshes=True)
    refused(tmp_path / "mm", r"block\.stl: the longest side is 80000\.0 mm .* if the file is in millimetres, pass "
                             "--units mm")
    refused(good.parent, r"block\.stl: the longest side is 0\.1 mm .* if the file is in metres, pass --units m",
            units="mm")
    refused(good.parent, "--units inch: pass one of m, cm, mm", units="inch")
    refused(good.parent, r"--labels .*labels\.json names meshes that are not under .*: 'mug'; name each by its",
            labels_text='{"mug": "body"}')
    refused(good.parent, r"labels\.json: its entry 'block' labels sub-meshes 'lid' that block does not have; it has "
                         "no named sub-meshes: give one label for the whole mesh as a string",
            labels_text='{"block": {"lid": "cap"}}')
    refused(good.parent, r"labels\.json: not a JSON file", labels_text="block: body")
    refused(good.parent, r"labels\.json: each entry must map a mesh's name to a label", labels_text='{"block": 3}')
    (tmp_path / "cats.json").write_text('{"tin": "cylinder_bottle"}')
    refused(good.parent, r"--categories .*cats\.json names meshes that are not under .*: 'tin'",
            categories=tmp_path / "cats.json")
    refused(good.parent, "is the meshes folder; pass another directory", out=good.parent)
    # the command line: one line, no traceback
    run = subprocess.run([sys.executable, "-m", "assets", "--meshes", str(tmp_path / "empty"), "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("python -m assets: ") and "files under it" in run.stderr
