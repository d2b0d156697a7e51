"""cluster_ae.py: Chamfer distance, farthest-point sampling and ball query against plain numpy; K-Means on
blobs; the autoencoder on simple shapes; the goal clouds; the script end to end on the tiny data set; and the
errors a user gets for bad input."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import cluster_ae as C
from assets import dataset

ROOT = pathlib.Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------------------------------------
# numpy references


def chamfer_numpy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(B,) brute force: mean squared distance to the nearest neighbour, both ways."""
    d2 = ((a[:, :, None, :].astype(np.float64) - b[:, None, :, :]) ** 2).sum(-1)  # (B, P, Q)
    return d2.min(2).mean(1) + d2.min(1).mean(1)


def fps_numpy(points: np.ndarray, m: int) -> np.ndarray:
    chosen, dist = [0], np.full(len(points), np.inf)
    for _ in range(m - 1):
        dist = np.minimum(dist, ((points - points[chosen[-1]]) ** 2).sum(-1))
        chosen.append(int(np.argmax(dist)))
    return np.array(chosen)


def min_pairwise(points: np.ndarray) -> float:
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return float(d[np.triu_indices(len(points), 1)].min())


def adjusted_rand_index(a: np.ndarray, b: np.ndarray) -> float:
    """Hubert & Arabie's adjusted Rand index of two labelings (1: identical up to renaming)."""
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = np.zeros((ai.max() + 1, bi.max() + 1))
    np.add.at(table, (ai, bi), 1)
    pairs = lambda x: (x * (x - 1) / 2).sum()
    index, rows, cols = pairs(table), pairs(table.sum(1)), pairs(table.sum(0))
    expected = rows * cols / pairs(np.array([len(a)], float))
    return float((index - expected) / ((rows + cols) / 2 - expected))


# ----------------------------------------------------------------------------------------------------------
# CHAMFER DISTANCE, SAMPLING, GROUPING


def test_chamfer_matches_brute_force():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 50, 3)).astype(np.float32)
    b = rng.normal(size=(3, 70, 3)).astype(np.float32)
    want = chamfer_numpy(a, b)
    for chunk in (16, 32, 1000):  # 50 = 3 x 16 + 2: a padded last block; 1000: one block
        np.testing.assert_allclose(C.chamfer_distance(jnp.asarray(a), jnp.asarray(b), chunk), want, rtol=1e-5)


def test_chamfer_zero_for_identical_and_symmetric():
    rng = np.random.default_rng(1)
    a = jnp.asarray(rng.normal(size=(2, 64, 3)), jnp.float32)
    b = jnp.asarray(rng.normal(size=(2, 40, 3)), jnp.float32)
    np.testing.assert_array_equal(C.chamfer_distance(a, a[:, ::-1]), 0.0)  # same cloud, other order
    np.testing.assert_allclose(C.chamfer_distance(a, b, 16), C.chamfer_distance(b, a, 16), rtol=1e-6)
    assert np.all(C.chamfer_distance(a, b) > 0.1)


def test_chamfer_gradient_matches_full_matrix():
    """The blocked, rematerialised Chamfer distance has the gradient of the plain full-matrix one."""
    rng = np.random.default_rng(2)
    a = jnp.asarray(rng.normal(size=(2, 37, 3)), jnp.float32)
    b = jnp.asarray(rng.normal(size=(2, 29, 3)), jnp.float32)

    def full(a, b):
        d2 = jnp.sum((a[:, :, None] - b[:, None]) ** 2, -1)
        return jnp.sum(jnp.mean(d2.min(2), 1) + jnp.mean(d2.min(1), 1))

    got = jax.grad(lambda a, b: jnp.sum(C.chamfer_distance(a, b, 8)), argnums=(0, 1))(a, b)
    want = jax.grad(full, argnums=(0, 1))(a, b)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-7)


def test_farthest_point_sample_is_greedy_and_spread():
    rng = np.random.default_rng(3)
    points = rng.uniform(size=(1000, 3)).astype(np.float32)
    idx = np.asarray(jax.jit(C.farthest_point_sample, static_argnums=1)(jnp.asarray(points), 64))
    np.testing.assert_array_equal(idx, fps_numpy(points, 64))
    assert len(np.unique(idx)) == 64
    random_best = max(min_pairwise(points[rng.choice(1000, 64, replace=False)]) for _ in range(20))
    assert min_pairwise(points[idx]) > 2 * random_best  # here 0.23 against at best 0.08


def test_ball_query_takes_first_points_inside():
    rng = np.random.default_rng(4)
    points = rng.uniform(size=(300, 3)).astype(np.float32)
    centers_idx = np.array([0, 5, 17, 123])
    radius, s = 0.15, 16
    got = np.asarray(C.ball_query(jnp.asarray(points), jnp.asarray(points[centers_idx]), radius, s))
    for row, c in zip(got, centers_idx, strict=True):
        inside = np.flatnonzero(((points - points[c]) ** 2).sum(-1) <= radius**2)
        want = np.full(s, inside[0])
        want[: min(s, len(inside))] = inside[:s]
        np.testing.assert_array_equal(row, want)


# ----------------------------------------------------------------------------------------------------------
# K-MEANS


def test_kmeans_recovers_separated_blobs():
    rng = np.random.default_rng(5)
    k, per, dim = 5, 30, 8
    centers = rng.normal(size=(k, dim)) * 10
    truth = np.repeat(np.arange(k), per)
    x = (centers[truth] + 0.3 * rng.normal(size=(k * per, dim))).astype(np.float32)
    res = C.kmeans(jax.random.PRNGKey(0), jnp.asarray(x), k, restarts=4)
    labels = np.asarray(res.labels)
    assert adjusted_rand_index(labels, truth) == pytest.approx(1.0)
    assert np.all(np.bincount(labels, minlength=k) == per)
    np.testing.assert_allclose(float(res.inertia), sum(((x[truth == c] - x[truth == c].mean(0)) ** 2).sum()
                                                       for c in range(k)), rtol=1e-4)
    # new points join the blob they were drawn from
    fresh = (centers[truth] + 0.3 * rng.normal(size=(k * per, dim))).astype(np.float32)
    assert adjusted_rand_index(np.asarray(C.assign_clusters(fresh, res.centroids)), truth) == pytest.approx(1.0)


def test_kmeans_leaves_no_cluster_empty():
    rng = np.random.default_rng(6)
    x = jnp.asarray(rng.normal(size=(40, 3)), jnp.float32)
    # two centroids far from every point: Lloyd alone would leave them empty for good
    start = jnp.asarray(np.concatenate([np.asarray(x[:3]), np.full((2, 3), 100.0)]), jnp.float32)
    res = C.lloyd(x, start)
    assert np.all(np.bincount(np.asarray(res.labels), minlength=5) > 0)
    assert np.all(np.abs(np.asarray(res.centroids)) < 10)
    # K = n from a single far-away seed: every point ends up alone
    res = C.lloyd(x[:6], jnp.full((6, 3), 100.0))
    np.testing.assert_array_equal(np.sort(np.asarray(res.labels)), np.arange(6))
    assert float(res.inertia) == pytest.approx(0.0, abs=1e-9)
    # and through k-means++ with restarts
    labels = np.asarray(C.kmeans(jax.random.PRNGKey(1), x, 20, restarts=3).labels)
    assert np.all(np.bincount(labels, minlength=20) > 0)


# ----------------------------------------------------------------------------------------------------------
# AUTOENCODER


def _shapes(num_points: int, rng) -> np.ndarray:
    """Spheres, boxes and rods of four sizes each, as surface samples (12, num_points, 3)."""
    clouds = []
    for size in (0.5, 0.75, 1.0, 1.25):
        u = rng.normal(size=(num_points, 3))
        clouds.append(size * u / np.linalg.norm(u, axis=1, keepdims=True))  # sphere
        half = size * np.array([1.0, 0.6, 0.3])  # box: a uniform point on a face chosen by area
        areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
        axis = rng.choice(3, num_points, p=areas / areas.sum())
        p = rng.uniform(-1, 1, size=(num_points, 3)) * half
        p[np.arange(num_points), axis] = rng.choice([-1, 1], num_points) * half[axis]
        clouds.append(p)
        angle, z = rng.uniform(0, 2 * np.pi, num_points), rng.uniform(-size, size, num_points)  # rod along z
        clouds.append(np.stack([0.15 * np.cos(angle), 0.15 * np.sin(angle), 1.5 * z], -1))
    return np.stack(clouds).astype(np.float32)


@pytest.mark.parametrize("encoder", ["pointnet2", "pointnet"])
def test_autoencoder_beats_the_mean_shape(encoder):
    """Trained on 12 distinct shapes, the reconstructions are at most half as far (Chamfer) as the best single
    cloud predicted for all of them (any of the shapes, or their point-wise mean)."""
    rng = np.random.default_rng(7)
    shapes = _shapes(128, rng)
    args = C.Args(encoder=encoder, batch_size=len(shapes), learning_rate=2e-3)
    trainer = C.make_train(args, num_points=shapes.shape[1])
    clouds = trainer.prepare(jnp.asarray(shapes))
    state = trainer.init(jax.random.PRNGKey(0))
    epoch = jax.jit(lambda s, k: jax.lax.scan(lambda s, kk: trainer.train_epoch(s, clouds, kk), s,
                                              jax.random.split(k, 60)))
    state, _ = epoch(state, jax.random.PRNGKey(1))
    ae = float(np.mean(trainer.evaluate(state.params, clouds)))
    candidates = np.concatenate([shapes, shapes.mean(0, keepdims=True)])
    constant = min(float(chamfer_numpy(np.broadcast_to(c, shapes.shape), shapes).mean()) for c in candidates)
    assert ae <= 0.5 * constant, (ae, constant)


# ----------------------------------------------------------------------------------------------------------
# THE GOALS' CLOUDS AND BAD INPUT


def test_goal_point_clouds_are_in_the_palm_frame(tiny_data):
    clouds = C.goal_point_clouds(tiny_data)
    g = tiny_data.goals
    assert clouds.shape == (tiny_data.num_goals, 1024, 3) and clouds.dtype == np.float32
    np.testing.assert_array_equal(clouds[:, 512:], g["hand_points"])
    k = tiny_data.num_goals - 1
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, g["obj_quat"][k].astype(float))
    want = tiny_data.objects[g["object_id"][k]].points @ rot.reshape(3, 3).T + g["obj_pos"][k]
    np.testing.assert_allclose(clouds[k, :512], want, atol=1e-6)


def test_bad_point_clouds_are_named(tiny_data):
    no_hand = dataclasses.replace(tiny_data, goals={k: v for k, v in tiny_data.goals.items() if k != "hand_points"})
    with pytest.raises(C.UsageError, match="has no point clouds"):
        C.goal_point_clouds(no_hand)
    objs = [dataclasses.replace(o, points=None) for o in tiny_data.objects]
    with pytest.raises(C.UsageError, match="has no point clouds"):
        C.goal_point_clouds(dataclasses.replace(tiny_data, objects=objs))
    short = dict(tiny_data.goals, hand_points=tiny_data.goals["hand_points"][:, :100])
    with pytest.raises(C.UsageError, match=r"hand point clouds have shape \(14, 100, 3\), expected"):
        C.goal_point_clouds(dataclasses.replace(tiny_data, goals=short))
    objs = list(tiny_data.objects)
    objs[1] = dataclasses.replace(objs[1], points=objs[1].points[:256])
    with pytest.raises(C.UsageError, match=r"point cloud of shape \(256, 3\), expected \(512, 3\)"):
        C.goal_point_clouds(dataclasses.replace(tiny_data, objects=objs))


def test_too_many_clusters_is_one_sentence(tiny_data, tmp_path):
    with pytest.raises(C.UsageError, match=r"--k 15 is more than the 14 training goals.*pass --k 14 or less"):
        C.main(C.Args(data=str(tiny_data.root), k=15, out_dir=str(tmp_path / "out")))
    assert not (tmp_path / "out").exists()
    # the command line prints one line, no traceback
    out = subprocess.run([sys.executable, "cluster_ae.py", "--data", str(tiny_data.root), "--k", "100",
                          "--out-dir", str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode != 0
    assert out.stderr.strip().splitlines() == [f"cluster_ae.py: --k 100 is more than the 14 training goals of "
                                               f"{tiny_data.root}; pass --k 14 or less"]


# ----------------------------------------------------------------------------------------------------------
# END TO END


def test_end_to_end_on_tiny(tiny_data, tmp_path, capsys):
    shared = tiny_data.root / "clusters.npz"
    shared_before = shared.stat().st_mtime_ns if shared.exists() else None
    root = tmp_path / "tiny"
    shutil.copytree(tiny_data.root, root)
    (root / "clusters.npz").unlink(missing_ok=True)
    records = json.loads((root / "objects.json").read_text())
    records[-1]["split"] = "test"  # one held-out object, so that test goals go to their nearest centroid
    (root / "objects.json").write_text(json.dumps(records))
    data = dataset.load(root)
    test = data.goal_split() == "test"
    assert 0 < test.sum() < data.num_goals - 3
    dataset.save_clusters(root, np.zeros(data.num_goals, np.int32), "authors")
    out = tmp_path / "out"
    args = C.Args(data=str(root), k=3, epochs=2, batch_size=4, restarts=3, out_dir=str(out), progress=False)

    summary = C.main(args)
    printed = capsys.readouterr().out
    assert "replacing the authors' clusters" in printed
    ids = dataset.load_clusters(root)
    assert ids.shape == (data.num_goals,) and ids.min() >= 0 and ids.max() < 3
    assert set(ids[~test]) == {0, 1, 2}  # no empty cluster among the training goals
    with np.load(root / "clusters.npz") as f:
        assert str(f["source"]) == "cluster_ae" and f["centroids"].shape == (3, 128) and int(f["k"]) == 3
    for name in ("latent_pca.png", "cluster_table.md", "cluster_table.json", "summary.json", "config.json"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "latent_pca.png").read_bytes()[:4] == b"\x89PNG"
    table = json.loads((out / "cluster_table.json").read_text())
    assert [r["train"] + r["test"] for r in table] == np.bincount(ids, minlength=3).tolist()
    assert "| cluster | train | test |" in printed
    rows = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    assert all(r["train_chamfer"] > 0 and r["test_chamfer"] > 0 for r in rows)
    assert list(out.glob("events.out.tfevents.*"))
    assert summary["train_chamfer_m2"] > 0 and summary["test_chamfer_m2"] > 0

    # rerunning with more epochs resumes from the last checkpoint
    C.main(dataclasses.replace(args, epochs=3))
    assert "resuming from epoch 2" in capsys.readouterr().out
    rows = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2, 3]
    assert len(dataset.load_clusters(root)) == data.num_goals
    assert (shared.stat().st_mtime_ns if shared.exists() else None) == shared_before  # the fixture is untouched

    # a rebuilt data set (other goals, or other objects or split) does not resume the old autoencoder
    original = (root / "goals.npz").read_bytes()
    goals = dict(data.goals)
    goals["obj_pos"] = goals["obj_pos"] + np.float32(0.001)
    dataset.write_npz(root / "goals.npz", goals)
    with pytest.raises(C.UsageError, match="other goals or objects"):
        C.main(dataclasses.replace(args, epochs=4))
    (root / "goals.npz").write_bytes(original)
    (root / "objects.json").write_text((root / "objects.json").read_text() + "\n")
    with pytest.raises(C.UsageError, match="other goals or objects"):
        C.main(dataclasses.replace(args, epochs=4))
