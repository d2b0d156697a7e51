"""The reports of cluster_ae.py's goal clusters, written into its run directory (nothing of the algorithm: the
autoencoder and K-Means are cluster_ae.py's):

    cluster_table.md   cluster sizes (train / test goals) and their category and intent mix; .json beside it
    latent_pca.png     the latent codes projected on their first two principal axes, coloured by cluster
    summary.json       final Chamfer distances, K-Means inertia, cluster sizes
    config.json        every argument, the data set, the point normaliser
"""

from __future__ import annotations

import dataclasses
import pathlib

import jax
import numpy as np

from assets import dataset


def write_config(out_dir: pathlib.Path, args, data: dataset.Dataset, num_train: int, center: np.ndarray,
                 scale: float) -> None:
    """config.json: every argument (cluster_ae.Args), the data set, the point normaliser (center (3,), scale m)."""
    dataset.write_json(out_dir / "config.json", {
        "args": dataclasses.asdict(args), "data_root": str(data.root.resolve()), "num_goals": data.num_goals,
        "num_train_goals": num_train, "normalizer": {"center": center.tolist(), "scale_m": scale},
        "devices": [str(d) for d in jax.devices()]})


def cluster_table(data: dataset.Dataset, ids: np.ndarray, k: int, top: int = 4) -> tuple[str, list[dict]]:
    """A markdown table of the clusters (goals in train / test, the `top` most common categories and intents
    of their goals) and the same as JSON rows with the full counts."""
    split = data.goal_split()
    category = np.array([o.category for o in data.objects])[data.goals["object_id"]]
    intent = np.array(dataset.INTENTS)[data.goals["intent"]]

    def mix(values):
        names, counts = np.unique(values, return_counts=True)
        order = np.argsort(-counts, kind="stable")
        return {str(names[i]): int(counts[i]) for i in order}

    def short(counts: dict) -> str:
        items = list(counts.items())
        text = ", ".join(f"{name} {n}" for name, n in items[:top])
        return text + (f", +{len(items) - top} more" if len(items) > top else "")

    rows, lines = [], ["| cluster | train | test | categories | intents |", "|---:|---:|---:|---|---|"]
    for c in range(k):
        members = ids == c
        row = {"cluster": c, "train": int(np.sum(members & (split == "train"))),
               "test": int(np.sum(members & (split == "test"))), "categories": mix(category[members]),
               "intents": mix(intent[members])}
        rows.append(row)
        lines.append(f"| {c} | {row['train']} | {row['test']} | {short(row['categories'])} | "
                     f"{short(row['intents'])} |")
    lines.append(f"| all | {int(np.sum(split == 'train'))} | {int(np.sum(split == 'test'))} | "
                 f"{len(np.unique(category))} categories | |")
    return "\n".join(lines) + "\n", rows


def plot_latents(path: pathlib.Path, latents: np.ndarray, ids: np.ndarray, train: np.ndarray,
                 centroids: np.ndarray, title: str) -> None:
    """latent_pca.png: codes (G, D) on the first two principal axes of the training codes; training goals as
    dots, test goals as crosses, centroids as numbered black stars."""
    import matplotlib  # noqa: PLC0415 (only main draws)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    mean = latents[train].mean(0)
    _, s, vt = np.linalg.svd(latents[train] - mean, full_matrices=False)
    axes = vt[:2].T  # (D, 2)
    explained = (s[:2] ** 2).sum() / max((s**2).sum(), 1e-12)
    xy, cxy = (latents - mean) @ axes, (centroids - mean) @ axes
    k = len(centroids)
    cmap = plt.get_cmap("tab20" if k <= 20 else "hsv", k)
    fig, ax = plt.subplots(figsize=(7, 6), dpi=120)
    ax.scatter(xy[train, 0], xy[train, 1], c=ids[train], cmap=cmap, vmin=-0.5, vmax=k - 0.5, s=10,
               label="train goals")
    if np.any(~train):
        ax.scatter(xy[~train, 0], xy[~train, 1], c=ids[~train], cmap=cmap, vmin=-0.5, vmax=k - 0.5, s=14,
                   marker="x", linewidths=0.8, label="test goals")
    ax.scatter(cxy[:, 0], cxy[:, 1], c="black", marker="*", s=90, label="centroids")
    for c in range(k):
        ax.annotate(str(c), cxy[c], textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel("PC 1")
    ax.set_ylabel("PC 2")
    ax.set_title(f"{title}\n(first two principal axes: {100 * explained:.0f}% of the training codes' variance)",
                 fontsize=10)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_reports(out_dir: pathlib.Path, data: dataset.Dataset, k: int, title: str, latents: np.ndarray,
                  ids: np.ndarray, train: np.ndarray, centroids: np.ndarray, summary: dict) -> None:
    """cluster_table.md / .json, latent_pca.png (titled `title`) and summary.json in out_dir, for `k` clusters of
    the codes latents (G, D) with ids (G,), the training goals `train` (G,) bool and the centroids (K, D); the
    table and distances printed."""
    table_md, table_rows = cluster_table(data, ids, k)
    print(table_md, end="")
    (out_dir / "cluster_table.md").write_text(table_md)
    dataset.write_json(out_dir / "cluster_table.json", table_rows)
    plot_latents(out_dir / "latent_pca.png", latents, ids, train, centroids, title)
    dataset.write_json(out_dir / "summary.json", summary)
    test_text = f"{summary['test_chamfer_m2']:.3e}" if summary["test_chamfer_m2"] is not None else "-"
    print(f"Chamfer distance (m^2): train {summary['train_chamfer_m2']:.3e}, test {test_text}; "
          f"wrote {out_dir / 'latent_pca.png'} and {out_dir / 'cluster_table.md'}")
