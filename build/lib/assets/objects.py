"""Objects as compounds of primitives that the batched environment can hold in its geom slots.

An object is a list of parts, each a box (half-extents) or a capsule (radius, half-length; a capsule
of zero half-length is a sphere) with a pose in the object's frame. `make_object` moves the frame to
the centre of mass (the goal is the centre of mass's pose w.r.t. the palm, as in the authors' code),
computes mass and inertia with MuJoCo's own compiler at the authors' density of 1000 kg/m^3, and
samples the surface point cloud with trimesh.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import trimesh

DENSITY = 1000.0  # kg/m^3, the authors' object density before mass randomisation
NUM_POINTS = 512  # points per object cloud (the paper, Sec. IV-C)
UNUSED_SIZE = 1e-4  # an unused slot: a speck at the centre of mass, inside the object


@dataclasses.dataclass(frozen=True)
class Part:
    """One primitive of an object. A capsule's axis is its local z; `label` names the functional part it
    belongs to ("body", "handle", "blade", ...); several primitives may share a label."""

    kind: str  # "box" | "capsule" | "sphere"
    size: tuple  # box: 3 half-extents; capsule: (radius, half-length); sphere: (radius,)
    pos: tuple = (0.0, 0.0, 0.0)
    quat: tuple = (1.0, 0.0, 0.0, 0.0)  # w, x, y, z (MuJoCo's order)
    label: str = "body"


@dataclasses.dataclass(frozen=True)
class ObjectGeometry:
    """One object, with its frame at the centre of mass. Arrays are numpy, float32 where large."""

    name: str
    category: str
    parts: tuple  # of Part, in the object (centre-of-mass) frame
    boxes: tuple  # of (size(3), pos(3), quat(4))
    capsules: tuple  # of (size(2), pos(3), quat(4))
    mass: float  # at DENSITY
    inertia: np.ndarray  # (3,) principal moments
    iquat: np.ndarray  # (4,) principal axes in the object frame
    bbox: np.ndarray  # (2, 3) min and max corner in the object frame
    points: np.ndarray  # (NUM_POINTS, 3) surface samples in the object frame


def _mesh(part: Part) -> trimesh.Trimesh:
    if part.kind == "box":
        mesh = trimesh.creation.box(extents=2 * np.asarray(part.size))
    elif part.kind == "capsule":
        mesh = trimesh.creation.capsule(height=2 * part.size[1], radius=part.size[0], count=[16, 16])
    else:
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=part.size[0])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(part.quat, float))
    transform = np.eye(4)
    transform[:3, :3] = rot.reshape(3, 3)
    transform[:3, 3] = part.pos
    mesh.apply_transform(transform)
    return mesh


def farthest_point_sample(points: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """k of `points` (N, 3), each the farthest from those chosen before (greedy FPS)."""
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(len(points)))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(k - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return points[chosen]


def make_object(name: str, category: str, parts: list[Part], seed: int = 0,
                surface: trimesh.Trimesh | None = None) -> ObjectGeometry:
    """Builds an object from parts; its frame is moved to the centre of mass (of the parts).

    The point cloud and bounding box come from the parts' surface, or from `surface` (a mesh in the same
    frame as the parts, e.g. the original of an imported object) when it is given.
    """
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="o")
    body.add_freejoint()
    for part in parts:
        if part.kind not in ("box", "capsule", "sphere"):
            raise ValueError(f"part kind {part.kind!r} of {name} is not box, capsule or sphere")
        gtype = {"box": mujoco.mjtGeom.mjGEOM_BOX, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
                 "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}[part.kind]
        size = list(part.size) + [0.0] * (3 - len(part.size))
        body.add_geom(type=gtype, size=size, pos=part.pos, quat=part.quat, density=DENSITY)
    model = spec.compile()
    com = model.body_ipos[1].copy()  # the compiler's centre of mass of the compound
    shifted = [dataclasses.replace(p, pos=tuple(float(x) for x in np.asarray(p.pos) - com)) for p in parts]
    if surface is None:
        mesh = trimesh.util.concatenate([_mesh(p) for p in shifted])
    else:
        mesh = surface.copy()
        mesh.apply_translation(-com)
    dense, _ = trimesh.sample.sample_surface(mesh, 8 * NUM_POINTS, seed=seed)
    return from_parts(name, category, shifted, points=farthest_point_sample(np.asarray(dense), NUM_POINTS, seed),
                      mass=float(model.body_mass[1]), inertia=model.body_inertia[1], iquat=model.body_iquat[1],
                      bbox=np.stack([mesh.bounds[0], mesh.bounds[1]]))


def from_parts(name: str, category: str, parts, *, points, mass, inertia, iquat, bbox) -> ObjectGeometry:
    """An ObjectGeometry from parts already in the centre-of-mass frame and precomputed mass data
    (what a data set stores; `make_object` computes them)."""
    boxes, capsules = [], []
    for part in parts:
        pos, quat = np.asarray(part.pos, float), np.asarray(part.quat, float)
        if part.kind == "box":
            boxes.append((np.asarray(part.size, float), pos, quat))
        else:
            half = part.size[1] if part.kind == "capsule" else 0.0
            capsules.append((np.array([part.size[0], half]), pos, quat))
    return ObjectGeometry(name=name, category=category, parts=tuple(parts), boxes=tuple(boxes),
                          capsules=tuple(capsules), mass=float(mass), inertia=np.array(inertia, float),
                          iquat=np.array(iquat, float), bbox=np.array(bbox, float),
                          points=np.asarray(points, np.float32))


def primitive_objects() -> list[ObjectGeometry]:
    """A handful of plain shapes (a block, a can, a ball, a mug, a knife); the full object set of
    30+ categories is assets/object_set.py's."""
    rot_x = (np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0)  # capsule axis z -> -y
    return [
        make_object("block", "box", [Part("box", (0.03, 0.03, 0.03))]),
        make_object("can", "cylinder_bottle", [Part("capsule", (0.03, 0.04))]),
        make_object("ball", "ball", [Part("sphere", (0.035,))]),
        make_object("mug", "mug", [Part("capsule", (0.035, 0.03)),
                                   Part("capsule", (0.008, 0.025), pos=(0.048, 0.0, 0.0))]),
        make_object("knife", "knife", [Part("box", (0.05, 0.012, 0.002), pos=(0.05, 0, 0)),
                                       Part("capsule", (0.009, 0.045), pos=(-0.045, 0, 0),
                                            quat=(np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0))]),
        make_object("bar", "box", [Part("capsule", (0.015, 0.06), quat=rot_x)]),
    ]
