"""Renders goal grasps of a data set offscreen with MuJoCo, as one image of tiles.

    MUJOCO_GL=egl python -m assets.render --data data/default --out docs/goals.png --count 12

Each tile is a goal: the hand at the goal's joints and the object at the goal's pose w.r.t. the palm (the
hand alone, palm frame at the origin, as assets/grasps.py validates it), seen from the palm's side.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib

import numpy as np
import tyro


@dataclasses.dataclass
class Args:
    data: str = "data/default"
    """Data set directory."""
    out: str = "docs/goals.png"
    """Image to write."""
    count: int = 12
    """Goals to show (spread over categories)."""
    columns: int = 4
    size: int = 320
    """Tile size in pixels."""
    seed: int = 0


def pick_goals(data, count: int, seed: int) -> list[int]:
    """Up to `count` goals, one per category first, then more."""
    rng = np.random.default_rng(seed)
    cats = np.array([data.objects[o].category for o in data.goals["object_id"]])
    order = rng.permutation(len(cats))
    first = [int(i) for c in np.unique(cats) for i in order[cats[order] == c][:1]]
    rng.shuffle(first)
    rest = [int(i) for i in order if int(i) not in set(first)]
    return (first + rest)[:count]


def render_goal(data, k: int, size: int) -> np.ndarray:
    import mujoco

    from assets import scene

    g = data.goals
    obj = data.objects[g["object_id"][k]]
    model = scene.build_grasp_model(obj)
    d = mujoco.MjData(model)
    hand = [model.jnt_qposadr[model.joint(scene.HAND_PREFIX + j).id] for j in scene.HAND_JOINTS]
    d.qpos[hand] = g["hand_joints"][k]
    adr = model.jnt_qposadr[model.joint("object_joint").id]
    d.qpos[adr:adr + 3], d.qpos[adr + 3:adr + 7] = g["obj_pos"][k], g["obj_quat"][k]
    mujoco.mj_forward(model, d)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [0.0, -0.03, 0.09]
    cam.distance, cam.azimuth, cam.elevation = 0.42, 115.0, -20.0
    with mujoco.Renderer(model, size, size) as renderer:
        renderer.update_scene(d, cam)
        return renderer.render().copy()


def main(args: Args) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from assets import dataset

    data = dataset.load(args.data)
    ids = pick_goals(data, args.count, args.seed)
    rows = -(-len(ids) // args.columns)
    fig, axes = plt.subplots(rows, args.columns, figsize=(3 * args.columns, 3.2 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, k in zip(axes.ravel(), ids, strict=False):
        ax.imshow(render_goal(data, k, args.size))
        obj = data.objects[data.goals["object_id"][k]]
        ax.set_title(f"{obj.name}: {dataset.INTENTS[data.goals['intent'][k]]} ({data.goals['part'][k]})", fontsize=9)
    fig.tight_layout()
    pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out} ({len(ids)} goals)")


if __name__ == "__main__":
    main(tyro.cli(Args))
