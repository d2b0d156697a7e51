"""Goal clustering (Wu et al., RA-L 2024): a PointNet++ autoencoder on hand + object point clouds, then K-Means
on its latent codes. One PPO expert is later trained per cluster (ppo_expert.py).

    python cluster_ae.py                              # the default data set, K = 20
    python cluster_ae.py --data tiny --k 3 --epochs 5 # a quick look
    python cluster_ae.py --encoder pointnet           # the plain PointNet encoder (UniDexGrasp++'s)

What is clustered (the paper, Sec. IV-A and IV-C): per goal, the object's 512 surface points placed
by the goal pose (p_palm = R(obj_quat) p_obj + obj_pos) and the hand's 512 points at the grasp, both in the
palm frame, concatenated to a (1024, 3) cloud. An autoencoder (encoder to a 128-D code, MLP decoder back to
1024 points) is trained on the training goals with the Chamfer distance; K-Means (k-means++ seeding, several
restarts, the lowest inertia kept) clusters the training goals' codes and every test goal goes to its nearest
centroid. The cluster ids of all goals are written into the data set (DIR/clusters.npz, atomically, through
assets/dataset.py `save_clusters`), where ppo_expert.py reads them.

Output, in `--out-dir` (default `runs/cluster_ae/{dataset}`: the preset name, or the data directory's name):

    config.json        every argument, the data set, the point normaliser
    checkpoints/       orbax checkpoints of the autoencoder (params, optimizer state, epoch)
    metrics.jsonl      one JSON line per epoch: `loss` (mean Chamfer distance of the epoch's minibatches, in
                       normalised units), `train_chamfer` (the same in m^2), `test_chamfer` (m^2, of the test
                       goals after the epoch; null without test goals), `seconds`; TensorBoard events beside it
    latent_pca.png     the latent codes projected on their first two principal axes, coloured by cluster
    cluster_table.md   cluster sizes (train / test goals) and their category and intent mix; .json beside it
    summary.json       final Chamfer distances, K-Means inertia, cluster sizes

Running again with the same --out-dir resumes training from the last checkpoint (nothing is trained when it
already reached --epochs), then clusters afresh.

Structure. `make_train(args, num_points)` gives the pure jitted pieces (a `Trainer`): `init(key)`, `train_epoch(state,
clouds, key)` (one `lax.scan` over the epoch's minibatches), `evaluate(params, clouds)` (per-cloud Chamfer distance),
`encode(params, clouds)`; `kmeans` is jitted on its own. `main` trains, clusters, writes cluster_reports.py's reports.

Shapes: B clouds in a batch, N points per cloud (1024), M sampled centres of a set-abstraction level, S points
grouped per centre, C channels, D latent dimensions, G goals, K clusters.

Memory. The pairwise-distance matrices are the large intermediates. `chamfer_distance` never holds the full
(B, N, N) matrix: it makes the squared distances in blocks of CHAMFER_CHUNK points (`lax.map`) and recomputes
each block in the backward pass (`jax.checkpoint`), so it holds B x CHAMFER_CHUNK x N floats at a time
(256 x 32 x 1024 x 4 B = 32 MiB at batch 256, against 1 GiB for the full matrix and as much again for its
residuals in the backward pass). The encoder's ball query, run once per cloud before training (`prepare`),
holds EVAL_BATCH x M x N distances for the first level (64 x 256 x 1024 x 4 B = 64 MiB); the grouped
activations are B x M x S x C (256 x 256 x 32 x 64 x 4 B = 512 MiB per layer at batch 256, kept for the
backward pass), so batch 256 fits a GPU; on a CPU the default 32 is quicker per epoch. The sampling and
grouping indices of every cloud are kept for the run: (256 + 256 x 32 + 64 + 64 x 32) x 4 B = 42 KB a goal
(56 MB for the default data set's 1337 goals, about 0.4 GB for the paper's 10k).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import pathlib
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import optax
import orbax.checkpoint as ocp
import tyro
from flax import struct
from jax import lax

import cluster_reports
import common
from assets import dataset
from common import UsageError


@dataclasses.dataclass
class Args:
    # DATA AND CLUSTERS
    data: str = "default"
    """Data set: a preset name (tiny, default, paper; built if missing) or a data-set directory."""
    k: int = 20
    """Number of clusters (the paper's K = 20, Sec. IV-C); at most the number of training
    goals."""
    restarts: int = 10
    """K-Means restarts from fresh k-means++ seeds; the one with the lowest inertia is kept (scikit-learn's
    classic n_init = 10)."""
    kmeans_iters: int = 300
    """Most Lloyd iterations per restart (scikit-learn's max_iter); a restart stops once no label changes."""

    # AUTOENCODER
    encoder: Literal["pointnet2", "pointnet"] = "pointnet2"
    """Encoder: pointnet2 (PointNet++ set abstraction, the paper's) or pointnet (a shared MLP and one max pool,
    UniDexGrasp++'s)."""
    latent_dim: int = 128
    """Size of the latent code that is clustered (UniDexGrasp++: 128)."""
    epochs: int = 100
    """Passes over the training goals (neither paper gives a number). On the default data set an epoch takes
    about 10 s on 2 CPU cores (results/cluster_ae_default.md: 8-17 s over 10 epochs)."""
    batch_size: int = 32
    """Clouds per gradient step (one epoch is ceil(G_train / batch) steps; the last batch is filled up with
    goals drawn again). 256 fits a GPU."""
    learning_rate: float = 5e-4
    """Adam learning rate (UniDexGrasp++: 5e-4)."""

    # RUN
    seed: int = 0
    """Seed of the parameters, the minibatch order and K-Means."""
    out_dir: str | None = None
    """Output directory (default: runs/cluster_ae/{dataset}, {dataset} the preset or the data directory's
    name); rerunning with the same directory resumes from its last checkpoint."""
    checkpoint_every: int = 5
    """Save a checkpoint every this many epochs and after the last."""
    max_to_keep: int = 2
    """Checkpoints kept on disk."""
    progress: bool = True
    """Show a tqdm progress bar over the epochs."""


# Per goal: the object's and the hand's point clouds (the paper, Sec. IV-C: 512 + 512).
NUM_OBJECT_POINTS = 512
NUM_HAND_POINTS = dataset.NUM_HAND_POINTS
NUM_POINTS = NUM_OBJECT_POINTS + NUM_HAND_POINTS

# PointNet++ single-scale-grouping levels (Qi et al., NeurIPS 2017, classification net "SSG": 512 centres in
# radius 0.2 with 32 samples, MLP 64-64-128; 128 centres in radius 0.4 with 64 samples, MLP 128-128-256; a
# global MLP 256-512-1024), with half the centres and widths, 32 samples per ball at both levels and a
# two-layer global MLP, so that a CPU trains it in minutes.
# Radii are in the normalised units of `fit_normalizer`, where a typical cloud fits the unit ball as in Qi et
# al.'s ModelNet40 (our clouds: about 0.14 m from their centroid to their farthest point).
PN2_LEVELS = ((256, 0.2, 32, (32, 32, 64)), (64, 0.4, 32, (64, 64, 128)))  # (M, radius, S, MLP widths)
PN2_GLOBAL_MLP = (128, 256)
POINTNET_MLP = (64, 128, 256)  # UniDexGrasp++'s PointNet: a shared per-point MLP, then a max pool
DECODER_MLP = (256, 512, 1024)  # latent -> ... -> N x 3
CHAMFER_CHUNK = 32  # query points per distance block (module docstring, "Memory"; 32 was fastest on a CPU)
EVAL_BATCH = 64  # clouds per block when encoding or evaluating every goal


# ----------------------------------------------------------------------------------------------------------
# POINT-CLOUD GEOMETRY


def pairwise_sq_dists(a, b):
    """Squared distances (..., P, Q) between a (..., P, 3) and b (..., Q, 3), as |a|^2 - 2 a.b + |b|^2 (one
    matmul instead of a (P, Q, 3) difference); clamped at 0 against rounding. The matmul runs at full float32
    precision: the TF32 that GPUs use by default keeps about 3 digits of |a|^2, too few for a ball's edge."""
    cross = jnp.einsum("...pd,...qd->...pq", a, b, precision=lax.Precision.HIGHEST)
    d2 = jnp.sum(a**2, -1)[..., :, None] - 2.0 * cross + jnp.sum(b**2, -1)[..., None, :]
    return jnp.maximum(d2, 0.0)


def farthest_point_sample(points, num_samples: int):
    """Greedy farthest-point sampling: indices (num_samples,) int32 into points (N, 3), starting at index 0
    (as PointNet++'s CUDA op does), each next point the farthest from those already taken."""

    def body(i, carry):
        idx, dist = carry
        dist = jnp.minimum(dist, jnp.sum((points - points[idx[i - 1]]) ** 2, -1))
        return idx.at[i].set(jnp.argmax(dist).astype(jnp.int32)), dist

    idx = jnp.zeros(num_samples, jnp.int32)
    idx, _ = lax.fori_loop(1, num_samples, body, (idx, jnp.full(points.shape[0], jnp.inf, points.dtype)))
    return idx


def ball_query(points, centers, radius: float, num_samples: int):
    """Indices (M, S) into points (N, 3) of the first S points (in index order) within `radius` of each of
    centers (M, 3); where fewer lie inside, the first one found fills the rest (PointNet++'s convention). Each
    centre must be one of the points, so that its ball holds at least itself."""
    n = points.shape[0]
    inside = pairwise_sq_dists(centers, points) <= radius**2  # (M, N)
    first = jax.vmap(lambda row: jnp.nonzero(row, size=num_samples, fill_value=n)[0])(inside)  # (M, S)
    return jnp.where(first == n, first[:, :1], first).astype(jnp.int32)


class Grouping(NamedTuple):
    """One set-abstraction level's sampling and grouping of its input points (one cloud; batched: leading B)."""

    centers: jax.Array  # (M,) int32: the centres, by farthest-point sampling
    neighbours: jax.Array  # (M, S) int32: each centre's ball (ball_query)


def pointnet2_grouping(points) -> tuple[Grouping, ...]:
    """The Grouping of every PN2_LEVELS level of one cloud (N, 3); level l indexes level l - 1's centres.

    Sampling and grouping depend on the input points only, never on the parameters, so the trainer computes
    them once per cloud (`Trainer.prepare`) rather than in every epoch."""
    xyz, levels = points, []
    for num_centers, radius, num_samples, _ in PN2_LEVELS:
        centers = farthest_point_sample(xyz, min(num_centers, xyz.shape[0]))
        levels.append(Grouping(centers, ball_query(xyz, xyz[centers], radius, num_samples)))
        xyz = xyz[centers]
    return tuple(levels)


def chamfer_distance(a, b, chunk: int = CHAMFER_CHUNK):
    """Chamfer distance (B,) between clouds a (B, P, 3) and b (B, Q, 3): the mean over a's points of the
    squared distance to the nearest point of b, plus the same from b to a (pytorch3d's chamfer_distance with
    mean reductions; UniDexGrasp++'s code sums over the points instead: with 1024 points
    each way, a constant factor).

    The (B, P, Q) squared distances are made in blocks of `chunk` of a's points (`lax.map`); each block gives
    its rows' minima and its share of the column minima, and is recomputed in the backward pass
    (`jax.checkpoint`) instead of stored, so memory stays at one (B, chunk, Q) block (module docstring,
    "Memory"). The gradient of a minimum goes to its nearest neighbour (split evenly between exact ties).
    """
    bsz, p, _ = a.shape
    c = min(chunk, p)
    pad = (-p) % c
    # padding points sit far beyond both clouds: never a point of b's nearest; their own rows are dropped below
    far = 4.0 * lax.stop_gradient(jnp.max(jnp.abs(a)) + jnp.max(jnp.abs(b)) + 1.0)
    blocks = jnp.concatenate([a, jnp.broadcast_to(far, (bsz, pad, 3))], 1)
    blocks = blocks.reshape(bsz, -1, c, 3).swapaxes(0, 1)  # (P / c, B, c, 3)

    @jax.checkpoint
    def block(q):
        d2 = jnp.sum((q[:, :, None, :] - b[:, None, :, :]) ** 2, -1)  # (B, c, Q)
        return jnp.min(d2, -1), jnp.min(d2, 1)  # (B, c) to b, (B, Q) from b to this block

    rows, cols = lax.map(block, blocks)  # (P / c, B, c), (P / c, B, Q)
    rows = rows.swapaxes(0, 1).reshape(bsz, -1)[:, :p]
    return jnp.mean(rows, -1) + jnp.mean(jnp.min(cols, 0), -1)


# ----------------------------------------------------------------------------------------------------------
# NETWORKS


class SharedMLP(nn.Module):
    """Dense + ReLU layers applied to every row of x (..., C): the leading axes are flattened first (XLA's CPU
    dot is several times slower in the backward pass on 4-D operands)."""

    widths: Sequence[int]

    @nn.compact
    def __call__(self, x):
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        for width in self.widths:
            x = nn.relu(nn.Dense(width)(x))
        return x.reshape(*lead, x.shape[-1])


class SetAbstraction(nn.Module):
    """One PointNet++ level on a given Grouping: for each centre, a shared MLP on (neighbour - centre) / radius
    and the neighbour's features, max-pooled over the ball."""

    radius: float
    widths: Sequence[int]

    @nn.compact
    def __call__(self, xyz, feats, grouping: Grouping):
        # xyz: (B, N, 3); feats: (B, N, C) or None -> centres (B, M, 3), features (B, M, widths[-1])
        gather = jax.vmap(lambda x, i: x[i])  # per cloud: (N, C) rows at (M,) or (M, S) indices
        centers = gather(xyz, grouping.centers)  # (B, M, 3)
        x = (gather(xyz, grouping.neighbours) - centers[:, :, None]) / self.radius  # (B, M, S, 3)
        if feats is not None:
            x = jnp.concatenate([x, gather(feats, grouping.neighbours)], -1)
        return centers, jnp.max(SharedMLP(self.widths)(x), axis=2)


class PointNet2Encoder(nn.Module):
    """PointNet++ (SSG) encoder: the PN2_LEVELS set-abstraction levels, then a global level (a shared MLP on
    the remaining centres' positions and features, max-pooled) and a linear map to the latent code (B, D).
    `grouping` (from `pointnet2_grouping`, batched) is computed here when not given."""

    latent_dim: int

    @nn.compact
    def __call__(self, points, grouping: tuple[Grouping, ...] | None = None):
        if grouping is None:
            grouping = jax.vmap(pointnet2_grouping)(lax.stop_gradient(points))
        xyz, feats = points, None
        for (_, radius, _, widths), level in zip(PN2_LEVELS, grouping, strict=True):
            xyz, feats = SetAbstraction(radius, widths)(xyz, feats, level)
        x = SharedMLP(PN2_GLOBAL_MLP)(jnp.concatenate([xyz, feats], -1))  # (B, M, C)
        return nn.Dense(self.latent_dim)(jnp.max(x, axis=1))


class PointNetEncoder(nn.Module):
    """Plain PointNet encoder: a shared MLP on every point, a max pool, a linear map to the code (B, D)."""

    latent_dim: int

    @nn.compact
    def __call__(self, points, grouping=None):
        del grouping  # PointNet groups nothing
        return nn.Dense(self.latent_dim)(jnp.max(SharedMLP(POINTNET_MLP)(points), axis=1))


class Decoder(nn.Module):
    """MLP from the latent code (B, D) to a cloud (B, N, 3)."""

    num_points: int

    @nn.compact
    def __call__(self, z):
        z = SharedMLP(DECODER_MLP)(z)
        return nn.Dense(self.num_points * 3)(z).reshape(z.shape[0], self.num_points, 3)


class AutoEncoder(nn.Module):
    encoder: Literal["pointnet2", "pointnet"]
    latent_dim: int
    num_points: int

    def setup(self):
        self.enc = {"pointnet2": PointNet2Encoder, "pointnet": PointNetEncoder}[self.encoder](self.latent_dim)
        self.dec = Decoder(self.num_points)

    def encode(self, points, grouping=None):
        return self.enc(points, grouping)

    def __call__(self, points, grouping=None):
        return self.dec(self.enc(points, grouping))


# ----------------------------------------------------------------------------------------------------------
# STATE CONTAINERS


@struct.dataclass
class TrainState:
    params: Any
    opt_state: Any
    epoch: jax.Array  # () int32, epochs completed


class EpochMetrics(NamedTuple):
    loss: jax.Array  # () mean Chamfer distance of the epoch's minibatches (normalised units)


class Normalizer(NamedTuple):
    """One affine map for every cloud (so relative positions and sizes between goals are kept): points
    become (p - center) / scale."""

    center: np.ndarray  # (3,) the mean training point (m)
    scale: float  # the mean distance from a training cloud's centroid to its farthest point (m)


class Clouds(NamedTuple):
    """Clouds ready for the autoencoder: points and, for PointNet++, their sampling and grouping."""

    points: jax.Array  # (G, N, 3) normalised units
    grouping: tuple[Grouping, ...] | None  # per level, arrays with a leading G; None for PointNet


class Trainer(NamedTuple):
    model: AutoEncoder
    init: Callable  # key -> TrainState
    prepare: Callable  # points (G, N, 3) -> Clouds
    train_epoch: Callable  # (TrainState, Clouds, key) -> (TrainState, EpochMetrics)
    evaluate: Callable  # (params, Clouds) -> (G,) Chamfer distances
    encode: Callable  # (params, Clouds) -> (G, D) latent codes


class KMeansResult(NamedTuple):
    centroids: jax.Array  # (K, D)
    labels: jax.Array  # (n,) int32 in [0, K), every cluster non-empty
    inertia: jax.Array  # () sum of squared distances of the points to their centroids


# ----------------------------------------------------------------------------------------------------------
# THE GOALS' POINT CLOUDS


def goal_point_clouds(data: dataset.Dataset) -> np.ndarray:
    """(G, 1024, 3) float32: per goal, the object's points placed by the goal pose, then the hand's points,
    all in the palm frame. Raises UsageError when the data set lacks point clouds or has them in other shapes."""
    goals = data.goals
    num_goals = len(goals["object_id"])
    hand = goals.get("hand_points")
    if hand is None or any(getattr(o, "points", None) is None for o in data.objects):
        raise UsageError(f"{data.root} has no point clouds (goals.npz 'hand_points' and objects.npz 'points' are "
                         "needed); rebuild it with python -m assets")
    if hand.shape != (num_goals, NUM_HAND_POINTS, 3):
        raise UsageError(f"{data.root}: goal hand point clouds have shape {hand.shape}, expected "
                         f"{(num_goals, NUM_HAND_POINTS, 3)}; rebuild the data set with python -m assets")
    bad = [o.name for o in data.objects if np.shape(o.points) != (NUM_OBJECT_POINTS, 3)]
    if bad:
        shape = np.shape(next(o.points for o in data.objects if o.name == bad[0]))
        raise UsageError(f"{data.root}: object {bad[0]!r} has a point cloud of shape {shape}, expected "
                         f"{(NUM_OBJECT_POINTS, 3)}; rebuild the data set with python -m assets")
    rot = np.zeros((num_goals, 9))
    for g, quat in enumerate(goals["obj_quat"]):
        mujoco.mju_quat2Mat(rot[g], quat.astype(np.float64))
    obj = np.stack([o.points for o in data.objects])[goals["object_id"]]  # (G, 512, 3) object frame
    obj = np.einsum("gij,gnj->gni", rot.reshape(-1, 3, 3), obj) + goals["obj_pos"][:, None]  # palm frame
    return np.concatenate([obj, hand], axis=1).astype(np.float32)


def fit_normalizer(clouds: np.ndarray) -> Normalizer:
    """The Normalizer of the training clouds (G, N, 3)."""
    center = clouds.reshape(-1, 3).mean(0)
    radius = np.linalg.norm(clouds - clouds.mean(1, keepdims=True), axis=-1).max(1)
    return Normalizer(center=center.astype(np.float32), scale=float(radius.mean()))


def normalize(clouds: np.ndarray, norm: Normalizer) -> np.ndarray:
    return ((clouds - norm.center) / norm.scale).astype(np.float32)


# ----------------------------------------------------------------------------------------------------------
# K-MEANS


def kmeans_plusplus(key, x, k: int):
    """k-means++ seeding (Arthur & Vassilvitskii 2007): centroids (K, D), each next one a point of x (n, D)
    drawn with probability proportional to its squared distance to the nearest centroid so far."""
    n = x.shape[0]
    key, sub = jax.random.split(key)
    first = jax.random.randint(sub, (), 0, n)
    centroids = jnp.zeros((k, x.shape[1]), x.dtype).at[0].set(x[first])
    d2 = jnp.sum((x - x[first]) ** 2, -1)

    def body(i, carry):
        centroids, d2, key = carry
        key, sub = jax.random.split(key)
        total = jnp.sum(d2)
        p = jnp.where(total > 0, d2 / jnp.where(total > 0, total, 1.0), 1.0 / n)  # all points equal: uniform
        pick = jax.random.choice(sub, n, p=p)
        return centroids.at[i].set(x[pick]), jnp.minimum(d2, jnp.sum((x - x[pick]) ** 2, -1)), key

    centroids, _, _ = lax.fori_loop(1, k, body, (centroids, d2, key))
    return centroids


def _assign(x, centroids):
    """Nearest centroid (n,) int32 of each point and the squared distance (n,) to it."""
    d2 = pairwise_sq_dists(x, centroids)  # (n, K)
    return jnp.argmin(d2, -1).astype(jnp.int32), jnp.min(d2, -1)


def _fill_empty(labels, d2, k: int):
    """Labels with no empty cluster: each empty cluster, in turn, takes the point farthest from its centroid
    among the points of clusters with two or more (so no other cluster empties). Needs n >= K."""

    def body(j, carry):
        labels, d2 = carry
        counts = jnp.bincount(labels, length=k)
        far = jnp.argmax(jnp.where(counts[labels] > 1, d2, -1.0))
        empty = counts[j] == 0
        return jnp.where(empty, labels.at[far].set(j), labels), jnp.where(empty, d2.at[far].set(0.0), d2)

    labels, _ = lax.fori_loop(0, k, body, (labels, d2))
    return labels


def _means(x, labels, k: int):
    sums = jnp.zeros((k, x.shape[1]), x.dtype).at[labels].add(x)
    return sums / jnp.maximum(jnp.bincount(labels, length=k), 1)[:, None].astype(x.dtype)


def lloyd(x, centroids, max_iters: int = 300) -> KMeansResult:
    """Lloyd's iterations from `centroids` (K, D) on x (n, D) until no label changes (or max_iters): assign
    each point to its nearest centroid, re-seed empty clusters from the farthest points, move each centroid to
    its points' mean. The result's centroids are the means of its labels."""
    k = centroids.shape[0]

    def assign(c):
        labels, d2 = _assign(x, c)
        return _fill_empty(labels, d2, k)

    def cond(carry):
        i, _, _, changed = carry
        return (i < max_iters) & changed

    def body(carry):
        i, c, labels, _ = carry
        new = assign(c)
        return i + 1, _means(x, new, k), new, jnp.any(new != labels)

    labels = assign(centroids)
    _, _, labels, _ = lax.while_loop(cond, body, (0, _means(x, labels, k), labels, jnp.array(True)))
    centroids = _means(x, labels, k)
    inertia = jnp.sum((x - centroids[labels]) ** 2)
    return KMeansResult(centroids=centroids, labels=labels, inertia=inertia)


@functools.partial(jax.jit, static_argnames=("k", "restarts", "max_iters"))
def kmeans(key, x, k: int, restarts: int = 10, max_iters: int = 300) -> KMeansResult:
    """K-Means on x (n, D): `restarts` runs of Lloyd's iterations from k-means++ seeds (vmapped), the one of
    lowest inertia returned. Needs n >= k."""
    runs = jax.vmap(lambda kk: lloyd(x, kmeans_plusplus(kk, x, k), max_iters))(jax.random.split(key, restarts))
    best = jnp.argmin(runs.inertia)
    return jax.tree.map(lambda a: a[best], runs)


def assign_clusters(x, centroids):
    """Nearest centroid (n,) of each point of x (n, D): how test goals join the training goals' clusters."""
    return _assign(jnp.asarray(x), jnp.asarray(centroids))[0]


def cluster_goals(key, latents: np.ndarray, train: np.ndarray, args: Args) -> tuple[KMeansResult, np.ndarray]:
    """K-Means (--k, --restarts, --kmeans-iters) on the training goals' codes; every goal's cluster id (G,), the
    test goals' by their nearest centroid."""
    km = kmeans(key, jnp.asarray(latents[train]), args.k, args.restarts, args.kmeans_iters)
    ids = np.zeros(len(latents), np.int32)
    ids[train] = np.asarray(km.labels)
    if np.any(~train):
        ids[~train] = np.asarray(assign_clusters(latents[~train], km.centroids))
    return km, ids


# ----------------------------------------------------------------------------------------------------------
# TRAINING


def _blocks(fn, tree, block: int):
    """fn applied to the arrays of `tree` (leading axis G) in blocks of `block` rows (`lax.map`; the last block
    padded with copies of row 0); the outputs' leading axis is G again."""
    g = jax.tree.leaves(tree)[0].shape[0]
    b = min(block, g)
    pad = (-g) % b
    blocks = jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[:1], pad, 0)]).reshape(-1, b, *a.shape[1:]),
                          tree)
    return jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:])[:g], lax.map(fn, blocks))


def make_train(args: Args, num_points: int = NUM_POINTS) -> Trainer:
    """The autoencoder's pure functions, jitted, for clouds of `num_points` points (normalised units)."""
    model = AutoEncoder(args.encoder, args.latent_dim, num_points)
    tx = optax.adam(args.learning_rate)

    def init(key) -> TrainState:
        params = model.init(key, jnp.zeros((1, num_points, 3)))
        return TrainState(params=params, opt_state=tx.init(params), epoch=jnp.zeros((), jnp.int32))

    def prepare(points) -> Clouds:
        if args.encoder == "pointnet":
            return Clouds(points, None)
        return Clouds(points, _blocks(jax.vmap(pointnet2_grouping), points, EVAL_BATCH))

    def reconstruction_error(params, batch: Clouds):
        return chamfer_distance(model.apply(params, batch.points, batch.grouping), batch.points)  # (B,)

    def train_epoch(state: TrainState, clouds: Clouds, key):
        # SHUFFLE: a permutation of the goals, filled up to whole batches with its own beginning
        g = clouds.points.shape[0]
        b = min(args.batch_size, g)
        steps = -(-g // b)
        perm = jax.random.permutation(key, g)
        batches = jnp.concatenate([perm, perm[: steps * b - g]]).reshape(steps, b)

        # ADAM STEPS over the batches, one lax.scan
        def step(carry, idx):
            params, opt_state = carry
            batch = jax.tree.map(lambda a: a[idx], clouds)
            loss, grads = jax.value_and_grad(lambda p: jnp.mean(reconstruction_error(p, batch)))(params)
            updates, opt_state = tx.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, opt_state), losses = lax.scan(step, (state.params, state.opt_state), batches)
        return TrainState(params, opt_state, state.epoch + 1), EpochMetrics(loss=jnp.mean(losses))

    def evaluate(params, clouds: Clouds):
        return _blocks(lambda c: reconstruction_error(params, c), clouds, EVAL_BATCH)

    def encode(params, clouds: Clouds):
        return _blocks(lambda c: model.apply(params, c.points, c.grouping, method=AutoEncoder.encode), clouds,
                       EVAL_BATCH)

    return Trainer(model=model, init=jax.jit(init), prepare=jax.jit(prepare), train_epoch=jax.jit(train_epoch),
                   evaluate=jax.jit(evaluate), encode=jax.jit(encode))


# ----------------------------------------------------------------------------------------------------------
# MAIN


def check_args(args: Args) -> None:
    """The flags main refuses before anything loads."""
    common.check_numbers(args, counts=("k", "restarts", "kmeans_iters", "latent_dim", "epochs", "batch_size",
                                       "checkpoint_every", "max_to_keep"), positive=("learning_rate",))


def restore(mgr: ocp.CheckpointManager, state: TrainState, meta: dict, where: pathlib.Path,
            data_root: pathlib.Path) -> TrainState:
    """The newest checkpoint's train state, refused in one sentence when it was trained on other goals (a rebuilt
    data set) or with another --encoder / --latent-dim; `state` itself when there is none."""
    latest = mgr.latest_step()
    if latest is None:
        return state
    saved = dict(mgr.restore(latest, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta)
    if saved.get("data_sha256") != meta["data_sha256"]:
        raise UsageError(f"{where} holds an autoencoder trained on other goals or objects than those of {data_root} "
                         f"(the data set was rebuilt); remove {where.parent} or pass another --out-dir")
    if {k: saved.get(k) for k in meta} != meta:
        raise UsageError(f"{where} holds an autoencoder with {saved}, this run asks for {meta}; pass the same "
                         "--encoder and --latent-dim or another --out-dir")
    target = jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=a.sharding), state)
    state = mgr.restore(latest, args=ocp.args.Composite(state=ocp.args.StandardRestore(target))).state
    print(f"resuming from epoch {int(state.epoch)} ({where})")
    return state


def train_epochs(args: Args, trainer: Trainer, state: TrainState, x_train: Clouds, to_m2: float,
                 test_m2: Callable, key: jax.Array, mgr: ocp.CheckpointManager, meta: dict,
                 out_dir: pathlib.Path) -> TrainState:
    """The epochs from state.epoch to --epochs: one jitted call each, then the test goals' Chamfer distance
    (test_m2(params), m^2), a line of metrics.jsonl and TensorBoard, and every --checkpoint-every epochs (and
    after the last) a checkpoint. to_m2: normalised squared units -> m^2."""
    from tensorboardX import SummaryWriter  # noqa: PLC0415 (heavy imports only for the CLI)
    from tqdm import tqdm  # noqa: PLC0415

    start = int(state.epoch)
    metrics_path = out_dir / "metrics.jsonl"
    dataset.trim_jsonl(metrics_path, "epoch", start)
    if start >= args.epochs:
        return state
    writer = SummaryWriter(str(out_dir))
    bar = tqdm(total=args.epochs, initial=start, unit="epoch", dynamic_ncols=True, disable=not args.progress)
    for epoch in range(start, args.epochs):
        t0 = time.time()
        state, metrics = trainer.train_epoch(state, x_train, jax.random.fold_in(key, epoch))
        row = {"epoch": epoch + 1, "loss": float(metrics.loss), "train_chamfer": float(metrics.loss) * to_m2,
               "test_chamfer": test_m2(state.params), "seconds": time.time() - t0}
        with open(metrics_path, "a") as f:
            f.write(json.dumps(row) + "\n")
        for name in ("loss", "train_chamfer", "test_chamfer"):
            if row[name] is not None:
                writer.add_scalar(name, row[name], epoch + 1)
        bar.update(1)
        bar.set_postfix(train=f"{row['train_chamfer']:.2e}",
                        test=f"{row['test_chamfer']:.2e}" if row["test_chamfer"] is not None else "-")
        if (epoch + 1) % args.checkpoint_every == 0 or epoch + 1 == args.epochs:
            mgr.save(epoch + 1, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                                        meta=ocp.args.JsonSave(meta)))
    bar.close()
    writer.close()
    return state


def main(args: Args) -> dict:
    """Trains (or resumes) the autoencoder, clusters the goals, writes clusters.npz and the reports; returns
    the summary (also summary.json)."""
    # DATA: clouds, split, checks before any training
    check_args(args)
    data, data_name = common.load_data(args.data)
    clouds = goal_point_clouds(data)  # (G, 1024, 3) palm frame (m)
    train = data.goal_split() == "train"
    num_train = int(train.sum())
    if args.k > num_train:
        raise UsageError(f"--k {args.k} is more than the {num_train} training goals of {data.root}; pass --k "
                         f"{num_train} or less")
    norm = fit_normalizer(clouds[train])
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else pathlib.Path("runs") / "cluster_ae" / data_name
    out_dir.mkdir(parents=True, exist_ok=True)
    cluster_reports.write_config(out_dir, args, data, num_train, norm.center, norm.scale)
    print(f"autoencoder ({args.encoder}, {args.latent_dim}-D) on {num_train} training goals, "
          f"{data.num_goals - num_train} test goals of {data.root}; writing {out_dir}")

    # RESUME OR START, THEN TRAIN
    trainer = make_train(args, clouds.shape[1])
    t0 = time.time()
    prepared = trainer.prepare(jnp.asarray(normalize(clouds, norm)))  # sampling and grouping, once
    x_train, x_test = (jax.tree.map(lambda a, m=mask: a[np.flatnonzero(m)], prepared) for mask in (train, ~train))
    print(f"sampled and grouped the clouds in {time.time() - t0:.0f} s")
    k_init, k_train, k_kmeans = jax.random.split(jax.random.PRNGKey(args.seed), 3)
    # the goals, object points and split the autoencoder is trained on: a rebuilt data set must not resume an old run
    fingerprint = dataset.files_digest(data.root / name for name in ("goals.npz", "objects.npz", "objects.json"))
    meta = {"encoder": args.encoder, "latent_dim": args.latent_dim, "num_points": int(clouds.shape[1]),
            "data_sha256": fingerprint}

    to_m2 = norm.scale**2  # Chamfer distances are squared lengths: normalised units -> m^2

    def chamfer_m2(params, clouds: Clouds) -> float | None:
        return float(jnp.mean(trainer.evaluate(params, clouds))) * to_m2 if len(clouds.points) else None
    with ocp.CheckpointManager((out_dir / "checkpoints").resolve(), options=ocp.CheckpointManagerOptions(
            max_to_keep=args.max_to_keep, create=True)) as mgr:
        state = restore(mgr, trainer.init(k_init), meta, out_dir / "checkpoints", data.root)
        state = train_epochs(args, trainer, state, x_train, to_m2, lambda params: chamfer_m2(params, x_test),
                             k_train, mgr, meta, out_dir)
        mgr.wait_until_finished()

    # CLUSTER: K-Means on the training goals' codes, test goals to the nearest centroid
    latents = np.asarray(trainer.encode(state.params, prepared))  # (G, D)
    if not np.all(np.isfinite(latents)):  # a diverged autoencoder: the data set's clusters are left as they are
        raise UsageError(f"the autoencoder's codes are non-finite after {args.epochs} epochs (it diverged); "
                         f"{data.root / 'clusters.npz'} is left as it was: lower --learning-rate")
    km, ids = cluster_goals(k_kmeans, latents, train, args)
    if common.clusters_source(data) == "authors":
        print(f"replacing the authors' clusters in {data.root / 'clusters.npz'} with cluster_ae's")
    path = dataset.save_clusters(data.root, ids, "cluster_ae", centroids=np.asarray(km.centroids, np.float32),
                                 k=np.int32(args.k))
    print(f"wrote {args.k} clusters of {data.num_goals} goals to {path}")
    summary = {"epochs": int(state.epoch), "train_chamfer_m2": chamfer_m2(state.params, x_train),
               "test_chamfer_m2": chamfer_m2(state.params, x_test), "kmeans_inertia": float(km.inertia),
               "cluster_sizes": np.bincount(ids, minlength=args.k).tolist(), "clusters_path": str(path)}
    cluster_reports.write_reports(out_dir, data, args.k, f"cluster_ae: {args.encoder} codes of {data_name}, K = "
                                  f"{args.k}", latents, ids, train, np.asarray(km.centroids), summary)
    return summary


if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    common.enable_compilation_cache()
    try:
        main(cli_args)
    except (UsageError, dataset.DatasetError) as e:
        raise SystemExit(f"cluster_ae.py: {e}") from None
