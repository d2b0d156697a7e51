"""Real meshes (OakInk, YCB, scans) as objects of the same kind as the procedural ones.

The batched simulator holds every object in one fixed template of geom slots (assets/scene.py:
`NUM_BOX_SLOTS` boxes and `NUM_CAPSULE_SLOTS` capsules, a sphere being a capsule of zero half-length),
so a mesh has to become a compound of at most that many primitives. The method, per file:

1. Load with trimesh (.obj, .stl, .ply, .glb, .gltf), apply `scale` (the file's unit to metres) and check
   that the longest side is between `MIN_SIDE` and `MAX_SIDE`; otherwise the error names the file and a
   scale that would fit (a mesh in millimetres read as metres is 1000 times too large). Recentre on the
   bounding-box centre. A .glb/.gltf scene's nodes and an .obj's objects and groups are kept by name.
   Part labels (`label_groups`): a labels file's entry for the mesh (one label, or sub-mesh -> label),
   else the sub-meshes whose names name a part ("Handle.001" -> handle), else none yet (see 4b).
2. Split into convex parts with CoACD (`coacd` on PyPI), at most `DecompositionConfig.max_hulls`
   of them, each labelled part apart, so that no part spans two labels. Without coacd each labelled
   part's convex hull is one part (with a warning).
3. Fit every part with the best box, capsule and sphere: candidates from the part's minimum-volume
   oriented bounding box and its principal axis, with radii at quantiles of the surface points' distance
   to the axis or centre. MJX has no cylinder slot, so for a flat-ended round part (a can) each axis also
   gets stars (KINDS): two square boxes of the part's length 45 degrees apart about the axis, their ends
   flush with the part's, with or without a capsule on the axis (a 66 x 115 mm can: 3.4 mm at the 95th
   percentile with the capsule, 3.9 mm without; one capsule alone 11.8 mm). A candidate's score is the
   symmetric mean surface distance between it and the part: part surface samples to the primitives (their
   exact signed distance functions) and the primitives' surface samples to the part (the distance to the
   part's face planes). The first term alone, which is cheaper, picks the few candidates of each kind that
   are scored both ways.
4. Meet the slot budget: merge the pair of parts whose joint convex hull adds the least volume (the
   most adjacent / smallest pair) until the parts are no more than the slots, and on down to one part.
   Every level with few enough parts gets the kinds that fit the budget with the least area-weighted
   fit error (an exhaustive search over 5 kinds per part, at most 3125 assignments; a star takes both box
   slots and, with its capsule, a round one, so a part gets one only where the other parts can spare them,
   else a single primitive); the level whose compound is closest to the original mesh wins. Parts of one
   label merge first, and no level that loses a label competes while the slots allow one primitive per label.
4b. A mesh without labels gets them from its shape (`guess_labels`), for the labels its category's
   intents name: the largest primitive is the body, a thin one beside it a handle, one on top a cap or neck.
5. `make_object` builds the object from the primitives (frame at their centre of mass, mass at 1000
   kg/m^3; MuJoCo adds up the primitives' masses, so an overlap counts twice) with its point cloud
   sampled from the original mesh. A `FitReport` gives each primitive's kind and size and the
   compound's error: mean, 95th-percentile and max surface distance to the original mesh (both
   directions pooled; point-triangle distances, computed without rtree), the volume ratio, and the
   ratio of the volume that the mass is made of.

`import_folder` does this for a directory tree, the category being the subfolder name or taken from a
mapping. The CLI prints the fit table:

    python -m assets.mesh_import DIR --scale 1.0

and `python -m assets --meshes DIR --out data/mine` (assets/build.py, build_meshes) makes a data set of them.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import itertools
import math
import pathlib
import re
import time
import warnings
from collections.abc import Callable, Collection, Mapping
from typing import Literal

import mujoco
import numpy as np
import trimesh
import tyro
from scipy.spatial import cKDTree

from assets import object_set, objects, scene

try:
    import coacd
except ImportError:  # optional (the `mesh` extra); without it every mesh is one convex hull
    coacd = None

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf")
MIN_SIDE, MAX_SIDE = 0.02, 0.50  # m, the longest side of a graspable object (2 cm to 50 cm)
TYPICAL_SIDE = math.sqrt(MIN_SIDE * MAX_SIDE)  # m, what a suggested scale aims at
UNIT_NAMES = {1e-3: "millimetres", 1e-2: "centimetres", 1e-1: "decimetres", 1.0: "metres"}
UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}  # python -m assets --units: the files' unit in metres
NEAR_RANGE = math.sqrt(10.0)  # a side within this factor of the range is more likely an odd object than a wrong unit

# A part's kinds: one primitive, or a compound for a part round about an axis (a can, a bottle's body; MJX has
# no cylinder slot): two square boxes 45 degrees apart about the axis, each the part's full length, so that
# their union is an 8-pointed star in section with the part's flat ends ("star"), and with a capsule on the axis
# filling the star's notches ("star_capsule"). The primitives each kind takes from the slots:
KINDS = {"box": ("box",), "capsule": ("capsule",), "sphere": ("sphere",), "star": ("box", "box"),
         "star_capsule": ("box", "box", "capsule")}
SLOT_BUDGET = {"box": scene.NUM_BOX_SLOTS, "round": scene.NUM_CAPSULE_SLOTS}  # capsules and spheres share
MAX_PARTS = scene.NUM_BOX_SLOTS + scene.NUM_CAPSULE_SLOTS

# Fitting candidates (step 3).
RADIUS_QUANTILES = (0.5, 0.75, 0.9, 1.0)  # of the surface points' distance to a capsule axis / sphere centre
CAP_SHRINK = (0.0, 0.5, 1.0)  # capsule half-length = axial half-extent - CAP_SHRINK * radius
BOX_SCALES = (1.0, 0.95, 0.9)  # of the oriented bounding box: a box a little inside can fit a round part better
NUM_RESCORED = 4  # best candidates per kind by the one-way distance that are scored both ways
# A star's box half-side, relative to the part's radius about the axis: 1/sqrt(2) has the corners on the round,
# 0.8 has them out about as far as the notches between them are in (0.13 of the radius each).
STAR_SIDES = (0.75, 0.8, 0.85)
STAR_CAPSULE_RADII = (0.95, 1.0, 1.05)  # a star's capsule radius, relative to the part's; its ends meet the part's

# Sample counts. Fitting compares many candidates on few samples, with the same random stream for all
# (common random numbers, so that scores differ by the shapes, not by the draws); the report uses more.
NUM_FIT_SAMPLES = 1000
NUM_LEVEL_SAMPLES = 2000  # per surface, when choosing among merge levels
NUM_REPORT_SAMPLES = 8192  # per surface, for the report
NUM_VOLUME_SAMPLES = 100_000  # Monte Carlo points for the volume of the union of primitives
NUM_CANDIDATE_TRIANGLES = 8  # nearest dense samples whose triangles are searched for the exact distance
DENSE_SPACING = 0.5e-3  # m between dense samples of a mesh, for that search (so a miss costs at most about this)
MAX_DENSE_SAMPLES = 200_000  # ... but no more samples than this (a 50 cm object's surface is far larger)
MIN_PART_VOLUME = 1e-9  # m^3 (1 mm^3): a decomposition part below this is a sliver, dropped
INSIDE_TOL = 1e-6  # m: a sample deeper than this inside another primitive is not on the compound's surface
M_TO_MM = 1000.0

# Part labels (step 1b). A sub-mesh's name is a label where it names a part that some category's intents go on.
PART_LABELS = frozenset({"body"} | {label for c in object_set.CATEGORIES.values() for labels in c.intents.values()
                                    for label in labels})
THIN_LABELS = ("handle", "grip", "stem")  # the geometric fallback's thin part off the body (guess_labels) ...
TOP_LABELS = ("cap", "neck", "lid", "top", "pump")  # ... and its top part
THIN_RATIO = 0.5  # a thin part is at most this thick, relative to the body (a mug's handle: about 0.2)
TOP_RATIO = 0.85  # a top part is at most this thick (a bottle's neck: about 0.4, a pill bottle's cap 0.6)


class MeshImportError(ValueError):
    """A mesh file that cannot become an object; the message names the file and what to do."""


@dataclasses.dataclass(frozen=True)
class DecompositionConfig:
    """CoACD's settings (its defaults, https://github.com/SarahWeiii/CoACD) and the cap on the hulls."""

    threshold: float = 0.05
    """CoACD's concavity threshold (0.01-1): lower gives more, tighter hulls."""
    max_hulls: int = 8
    """At most this many hulls (CoACD merges down to it); step 4 merges further, to the slot budget."""
    preprocess_resolution: int = 50
    """Voxel resolution of CoACD's manifold remeshing."""
    resolution: int = 2000
    """Samples per hull for CoACD's concavity."""
    mcts_nodes: int = 20
    mcts_iterations: int = 150
    mcts_max_depth: int = 3
    seed: int = 0


# A coarser search, about 4x faster than the defaults on a mug (tests, quick looks at a folder).
FAST_DECOMPOSITION = DecompositionConfig(preprocess_resolution=30, resolution=1000, mcts_nodes=10,
                                         mcts_iterations=60, mcts_max_depth=2)


@dataclasses.dataclass(frozen=True)
class FitReport:
    """How well one imported object's primitives match its mesh. Lengths in mm, positions in the object's
    (centre-of-mass) frame."""

    name: str
    category: str
    file: str
    scale: float
    decomposition: str  # "coacd X.Y.Z" or "convex hull"
    num_hulls: int  # convex parts before merging
    parts: tuple  # of dict(kind, size_mm, pos_mm, fit_mm: that part's symmetric mean distance to its hull)
    mean_mm: float  # surface distance compound <-> mesh, both directions pooled
    p95_mm: float
    max_mm: float
    # union of primitives / mesh volume; None when the mesh does not enclose a volume (not watertight).
    # The mesh volume is trimesh's, by the divergence theorem: overlapping closed components count twice.
    volume_ratio: float | None
    mass_volume_ratio: float | None  # sum of primitive volumes (what MuJoCo's mass is made of) / mesh volume
    seconds: float
    labels_from: str = "geometry"  # where the parts' labels come from: "file", "sidecar" or "geometry" (label_groups)
    sub_meshes: tuple = ()  # of (name, label), the file's named sub-meshes


# ---------------------------------------------------------------------------------------------
# Primitives: exact signed distance, uniform surface samples, volume, area.


@dataclasses.dataclass(frozen=True)
class _Primitive:
    kind: str  # "box" | "capsule" | "sphere"
    size: tuple  # box: half-extents; capsule: (radius, half-length); sphere: (radius,)
    pos: np.ndarray  # (3,)
    rot: np.ndarray  # (3, 3), columns are the local axes (a capsule's axis is local z)
    label: str = "body"  # the functional part it belongs to (objects.Part.label)

    def local(self, points: np.ndarray) -> np.ndarray:
        return (points - self.pos) @ self.rot

    def sdf(self, points: np.ndarray) -> np.ndarray:
        x = self.local(points)
        if self.kind == "box":
            q = np.abs(x) - np.asarray(self.size)
            return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
        if self.kind == "capsule":
            radius, half = self.size
            x = x.copy()
            x[:, 2] -= np.clip(x[:, 2], -half, half)  # offset from the nearest point of the segment
            return np.linalg.norm(x, axis=1) - radius
        return np.linalg.norm(x, axis=1) - self.size[0]

    def area(self) -> float:
        if self.kind == "box":
            a, b, c = self.size
            return 8.0 * (a * b + b * c + c * a)
        radius = self.size[0]
        half = self.size[1] if self.kind == "capsule" else 0.0
        return 4.0 * np.pi * radius * (radius + half)

    def volume(self) -> float:
        if self.kind == "box":
            return 8.0 * float(np.prod(self.size))
        radius = self.size[0]
        half = self.size[1] if self.kind == "capsule" else 0.0
        return np.pi * radius**2 * (2.0 * half + 4.0 / 3.0 * radius)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points uniform (by area) on the surface, in the parent frame."""
        if self.kind == "box":
            e = np.asarray(self.size)
            face_area = np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]])  # the faces normal to x, y, z
            axis = rng.choice(3, size=n, p=face_area / face_area.sum())
            x = rng.uniform(-1.0, 1.0, (n, 3)) * e
            x[np.arange(n), axis] = np.where(rng.random(n) < 0.5, -1.0, 1.0) * e[axis]
        else:
            radius = self.size[0]
            half = self.size[1] if self.kind == "capsule" else 0.0
            direction = rng.normal(size=(n, 3))
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            x = radius * direction
            on_side = rng.random(n) < half / (half + radius)  # side 4 pi r h of the total 4 pi r (r + h)
            angle = rng.uniform(0.0, 2.0 * np.pi, n)
            x[on_side] = np.stack([radius * np.cos(angle), radius * np.sin(angle),
                                   rng.uniform(-half, half, n)], axis=1)[on_side]
            x[~on_side, 2] += np.sign(x[~on_side, 2]) * half  # the hemispheres sit at the segment's ends
        return x @ self.rot.T + self.pos

    def part(self) -> objects.Part:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(self.rot, float).ravel())
        return objects.Part(self.kind, tuple(float(s) for s in self.size), pos=tuple(float(p) for p in self.pos),
                            quat=tuple(float(q) for q in quat), label=self.label)

    def thickness(self) -> float:
        """Its middle full dimension: a box's middle side, a capsule's or a sphere's diameter."""
        return float(2 * np.sort(self.size)[1]) if self.kind == "box" else 2.0 * self.size[0]

    def top(self) -> float:
        """The height of its highest point (parent frame z)."""
        if self.kind == "box":
            return float(self.pos[2] + np.abs(self.rot[2]) @ np.asarray(self.size))
        half = self.size[1] if self.kind == "capsule" else 0.0
        return float(self.pos[2] + abs(self.rot[2, 2]) * half + self.size[0])


def _frame(axis: np.ndarray) -> np.ndarray:
    """A right-handed rotation whose third column is `axis`."""
    z = axis / np.linalg.norm(axis)
    helper = np.eye(3)[np.argmin(np.abs(z))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _union_sdf(prims: list[_Primitive], points: np.ndarray) -> np.ndarray:
    """The union's signed distance: exact outside; inside, the depth in the deepest primitive."""
    return np.min([p.sdf(points) for p in prims], axis=0)


def _compound_surface(prims: list[_Primitive], n: int, rng: np.random.Generator) -> np.ndarray:
    """About n points uniform on the union's surface: each primitive's samples that no other one covers."""
    areas = np.array([p.area() for p in prims])
    counts = rng.multinomial(n, areas / areas.sum())
    kept = []
    for i, (prim, count) in enumerate(zip(prims, counts, strict=True)):
        x = prim.sample(int(count), rng)
        for j, other in enumerate(prims):
            if j != i:
                x = x[other.sdf(x) >= -INSIDE_TOL]
        kept.append(x)
    return np.concatenate(kept)


def _union_volume(prims: list[_Primitive], rng: np.random.Generator) -> float:
    """Monte Carlo volume of the union of primitives, in the box around them."""
    corners = np.concatenate([p.sample(NUM_FIT_SAMPLES, rng) for p in prims])  # covers each surface
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    x = rng.uniform(lo, hi, (NUM_VOLUME_SAMPLES, 3))
    return float(np.prod(hi - lo) * np.mean(_union_sdf(prims, x) <= 0.0))


# ---------------------------------------------------------------------------------------------
# Distance to a triangle mesh, without rtree (which trimesh's proximity queries need).


class _MeshDistance:
    """Unsigned distance from points to a mesh's surface: the exact point-triangle distance to the
    triangles of the nearest dense surface samples (the true nearest triangle is among them unless the
    mesh has long slivers; otherwise this is an upper bound, still far tighter than sample distance)."""

    def __init__(self, mesh: trimesh.Trimesh, seed: int = 0):
        count = int(np.clip(mesh.area / DENSE_SPACING**2, NUM_FIT_SAMPLES, MAX_DENSE_SAMPLES))
        samples, self._face = trimesh.sample.sample_surface(mesh, count, seed=seed)
        self._tree = cKDTree(samples)
        self._triangles = mesh.triangles

    def __call__(self, points: np.ndarray) -> np.ndarray:
        k = min(NUM_CANDIDATE_TRIANGLES, self._tree.n)
        _, nearest = self._tree.query(points, k=k)
        faces = self._face[nearest.reshape(len(points), k)]
        closest = trimesh.triangles.closest_point(self._triangles[faces.ravel()], np.repeat(points, k, axis=0))
        return np.linalg.norm(closest - np.repeat(points, k, axis=0), axis=1).reshape(len(points), k).min(axis=1)


# ---------------------------------------------------------------------------------------------
# 1. Loading.


def load_mesh(path: str | pathlib.Path, scale: float = 1.0, hint_flag: Literal["scale", "units"] = "scale"
              ) -> trimesh.Trimesh:
    """The mesh in `path` in metres (`scale` is the file's unit in metres), recentred on its bounding box."""
    return load_parts(path, scale, hint_flag)[0]


def load_parts(path: str | pathlib.Path, scale: float = 1.0, hint_flag: Literal["scale", "units"] = "scale"
               ) -> tuple[trimesh.Trimesh, dict[str, trimesh.Trimesh]]:
    """The mesh in `path` in metres, recentred on its bounding box, and its named sub-meshes in the same frame: a
    .glb/.gltf scene's nodes, an .obj's objects (`o`) and groups (`g`); none for a file of one mesh. A size out of
    range is refused with the scale (hint_flag "scale": python -m assets.mesh_import's --scale) or the unit
    (hint_flag "units": python -m assets --units) that would fit."""
    path = pathlib.Path(path)
    if not (math.isfinite(scale) and scale > 0):
        raise MeshImportError(f"--scale {scale:g}: the files' unit in metres must be a finite number above 0 "
                              "(a negative one mirrors the object); pass e.g. --scale 0.001 for millimetres")
    if not path.is_file():
        raise MeshImportError(f"{path}: no such file")
    try:
        split = {"split_objects": True, "split_groups": True} if path.suffix.lower() == ".obj" else {}
        loaded = trimesh.load(path, **split)
    except Exception as e:  # trimesh raises many kinds; all mean the same to the caller
        raise MeshImportError(f"{path}: cannot be read as a mesh ({type(e).__name__}: {e})") from e
    named = {}
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            transform, geometry = loaded.graph[node]
            piece = loaded.geometry[geometry]
            if isinstance(piece, trimesh.Trimesh) and len(piece.faces):
                piece = piece.copy()
                piece.apply_transform(transform)
                named[str(node)] = trimesh.util.concatenate([named[str(node)], piece]) if node in named else piece
        loaded = trimesh.util.concatenate(list(named.values())) if named else None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshImportError(f"{path}: holds no triangles (is it a point cloud, or not a mesh file?)")
    if not np.all(np.isfinite(loaded.vertices)):
        raise MeshImportError(f"{path}: has non-finite vertex coordinates")
    mesh = loaded.copy()
    mesh.apply_scale(scale)
    side = float(mesh.extents.max())
    if not MIN_SIDE <= side <= MAX_SIDE:
        raise MeshImportError(f"{path}: the longest side is {side * M_TO_MM:.1f} mm at scale {scale:g}, outside "
                              f"{MIN_SIDE * M_TO_MM:g}-{MAX_SIDE * M_TO_MM:g} mm; "
                              f"{_scale_hint(side, scale, hint_flag)}")
    centre = mesh.bounds.mean(axis=0)
    mesh.apply_translation(-centre)
    for piece in named.values():
        piece.apply_scale(scale)
        piece.apply_translation(-centre)
    return mesh, (named if len(named) > 1 else {})


def _scale_hint(side: float, scale: float, flag: Literal["scale", "units"] = "scale") -> str:
    """What to do about a longest side out of range: the power-of-ten scale that brings it nearest the
    typical object size (named by its unit), and whether the object may just be too small or large."""
    if not side > 0:
        return "check that the file holds one object"
    suggested = scale * 10.0 ** round(math.log10(TYPICAL_SIDE / side))
    unit = next((name for s, name in UNIT_NAMES.items() if math.isclose(suggested, s)), None)
    if flag == "units":
        short = next((u for u, s in UNITS.items() if math.isclose(suggested, s)), None)
        hint = (f"if the file is in {unit}, pass --units {short}" if short else
                f"its unit is none of {', '.join(UNITS)} (a scale of {suggested:g} to metres would fit): convert it")
    else:
        hint = f"if the file is in {unit}, pass --scale {suggested:g}" if unit else f"try --scale {suggested:g}"
    if MIN_SIDE / NEAR_RANGE < side < MAX_SIDE * NEAR_RANGE:  # the unit may be right, the object odd
        hint += f" (or the object is too {'small' if side < MIN_SIDE else 'large'} to grasp)"
    return hint


# ---------------------------------------------------------------------------------------------
# 1b. Part labels.


def label_from_name(name: str) -> str | None:
    """The part label a sub-mesh's name gives (PART_LABELS), case, numbering and separators aside: "Handle.001",
    "mug_handle" and "HandleMesh" give "handle"; "Cylinder.002" none."""
    words = [w for w in re.split(r"[^a-z0-9]+", re.sub(r"(?<=[a-z])(?=[A-Z])", "_", name).lower())
             if w and not w.isdigit()]
    for n in (len(words), 2, 1):  # the whole name, then two-word labels (ear_cup), then single words, last first
        for k in range(len(words) - n, -1, -1):
            if "_".join(words[k:k + n]) in PART_LABELS:
                return "_".join(words[k:k + n])
    return None


def label_groups(mesh: trimesh.Trimesh, named: Mapping[str, trimesh.Trimesh], entry: str | Mapping | None = None,
                 name: str = "the mesh", where: str = "the labels") -> tuple[dict, tuple, str]:
    """The mesh split by part label, (label -> mesh, ((sub-mesh, label), ...), where the labels come from).

    `entry` is the labels file's entry for mesh `name` (`where` names that file in errors): one label for the whole
    mesh, or sub-mesh name -> label (sub-meshes it leaves out are labelled by their names, else "body"); that is
    "sidecar". Without one, sub-mesh names that name a part (label_from_name) label their sub-meshes and the rest
    are "body" ("file"); where none does, the whole mesh is "body" and guess_labels labels the fitted
    primitives ("geometry")."""
    if isinstance(entry, str):
        return {entry: mesh}, (), "sidecar"
    if entry is not None:
        unknown = sorted(set(entry) - set(named))
        if unknown:
            has = f"its sub-meshes are {', '.join(map(repr, named))}" if named else (
                "it has no named sub-meshes: give one label for the whole mesh as a string")
            raise MeshImportError(f"{where}: its entry {name!r} labels sub-meshes {', '.join(map(repr, unknown))} "
                                  f"that {name} does not have; {has}")
    labels = {sub: (entry or {}).get(sub) or label_from_name(sub) for sub in named}
    if entry is None and not any(labels.values()):
        return {"body": mesh}, tuple((sub, "body") for sub in named), "geometry"
    labels = {sub: label or "body" for sub, label in labels.items()}
    groups = {label: trimesh.util.concatenate([named[s] for s in named if labels[s] == label])
              for label in dict.fromkeys(labels.values())}
    return groups, tuple(labels.items()), "sidecar" if entry is not None else "file"


def guess_labels(prims: list[_Primitive], wanted: Collection[str]) -> list[_Primitive]:
    """The geometric fallback for a mesh without part names: the primitive of most volume is the body, and so is
    every other one unless `wanted` (the labels its category's intents go on) names a top part (TOP_LABELS: the
    primitives at most TOP_RATIO as thick centred above the middle of the body's upper half: a bottle's neck or
    cap, which the body's primitive may reach over, as a capsule on a flat-topped can does) or a thin part
    (THIN_LABELS: the others at most THIN_RATIO as thick whose centre lies outside the body: a mug's handle).
    Shapes these rules miss (a hammer's handle is as thick as its head) need their parts named."""
    body = prims[int(np.argmax([p.volume() for p in prims]))]
    thin = next((label for label in THIN_LABELS if label in wanted), None)
    top = next((label for label in TOP_LABELS if label in wanted), None)
    out = []
    for p in prims:
        ratio, label = p.thickness() / body.thickness(), "body"
        if p is body:
            pass
        elif top and ratio <= TOP_RATIO and p.pos[2] > (body.pos[2] + body.top()) / 2:
            label = top
        elif thin and ratio <= THIN_RATIO and body.sdf(p.pos[None])[0] > 0:
            label = thin
        out.append(dataclasses.replace(p, label=label))
    return out


# ---------------------------------------------------------------------------------------------
# 2. Convex decomposition.


def decompose(mesh: trimesh.Trimesh, config: DecompositionConfig = DecompositionConfig()) -> tuple[list, str]:
    """Convex parts of the mesh (closed trimesh hulls) and the method's name."""
    if coacd is None:
        warnings.warn("coacd is not installed (pip install coacd, or the project's `mesh` extra): every mesh is "
                      "fitted as its single convex hull, so concave objects (mugs, handles) lose their shape",
                      stacklevel=2)
        return [mesh.convex_hull], "convex hull"
    coacd.set_log_level("error")
    result = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=config.threshold,
                             max_convex_hull=config.max_hulls, preprocess_resolution=config.preprocess_resolution,
                             resolution=config.resolution, mcts_nodes=config.mcts_nodes,
                             mcts_iterations=config.mcts_iterations, mcts_max_depth=config.mcts_max_depth,
                             seed=config.seed)
    # CoACD's parts are hulls already; hulling again makes them closed and consistently wound for trimesh.
    hulls = [trimesh.Trimesh(v, f).convex_hull for v, f in result if len(v) >= 4]
    hulls = [h for h in hulls if h.volume > MIN_PART_VOLUME]
    if not hulls:  # CoACD found nothing usable (a flat or broken input): the hull is still an answer
        return [mesh.convex_hull], "convex hull"
    return hulls, f"coacd {importlib.metadata.version('coacd')}"


def decompose_labelled(groups: Mapping[str, trimesh.Trimesh], config: DecompositionConfig = DecompositionConfig()
                       ) -> tuple[list, str]:
    """Convex parts of each labelled group of sub-meshes (label -> mesh), decomposed apart so that no part spans
    two labels; each hull's label is in its metadata["label"]."""
    hulls, method = [], "convex hull"
    for label, group in groups.items():
        parts, method = decompose(group, config)
        for hull in parts:
            hull.metadata["label"] = label
        hulls += parts
    return hulls, method


def _label(hull: trimesh.Trimesh) -> str:
    return hull.metadata.get("label", "body")


# ---------------------------------------------------------------------------------------------
# 3. Fitting one convex part.


@dataclasses.dataclass(frozen=True)
class _Fit:
    error: float  # symmetric mean surface distance to the part (m), face-plane distance one way
    prims: tuple  # of _Primitive: one, or a star's (KINDS)


def _candidates(hull: trimesh.Trimesh, points: np.ndarray) -> list[tuple[str, tuple]]:
    """(kind, primitives) that could fit the convex part `hull` (surface samples `points`): boxes, capsules,
    spheres, and the stars (KINDS) on each capsule's axis."""
    obb = hull.bounding_box_oriented.primitive
    rot, centre = obb.transform[:3, :3].copy(), obb.transform[:3, 3].copy()
    if np.linalg.det(rot) < 0:  # a reflection; a box is symmetric, so flipping one axis changes nothing
        rot[:, 0] *= -1.0
    half_extents = np.asarray(obb.extents) / 2.0
    cands = [("box", (_Primitive("box", tuple(half_extents * s), centre, rot),)) for s in BOX_SCALES]

    mean = points.mean(axis=0)
    _, _, principal = np.linalg.svd(points - mean, full_matrices=False)
    lines = [(centre, rot[:, i]) for i in range(3)] + [(mean, principal[0])]  # box axes, then the principal one
    for origin, axis in lines:
        frame = _frame(axis)
        x = (points - origin) @ frame
        lo, hi = x[:, 2].min(), x[:, 2].max()
        mid = origin + frame[:, 2] * (lo + hi) / 2.0  # centred on the extent along the axis
        radial = np.linalg.norm(x[:, :2], axis=1)
        for radius in np.quantile(radial, RADIUS_QUANTILES):
            for shrink in CAP_SHRINK:
                half = (hi - lo) / 2.0 - shrink * radius
                if radius > 0 and half > 0:
                    cands.append(("capsule", (_Primitive("capsule", (float(radius), float(half)), mid, frame),)))
        cands += _stars(mid, frame, float(radial.max()), float(hi - lo) / 2.0)

    for origin in (centre, mean):
        dist = np.linalg.norm(points - origin, axis=1)
        cands += [("sphere", (_Primitive("sphere", (float(r),), origin, np.eye(3)),))
                  for r in np.quantile(dist, RADIUS_QUANTILES)]
    return cands


def _stars(mid: np.ndarray, frame: np.ndarray, radius: float, half: float) -> list[tuple[str, tuple]]:
    """Stars (KINDS) for a part of `radius` about the axis frame[:, 2], `half` its half-length along it, centred on
    `mid`: the box half-sides STAR_SIDES, with no capsule or one of STAR_CAPSULE_RADII whose ends meet the part's."""
    turn = np.cos(np.pi / 4) * np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, np.sqrt(2.0)]])  # 45 deg about z
    cands = []
    for side in STAR_SIDES:
        boxes = tuple(_Primitive("box", (side * radius, side * radius, half), mid, r) for r in (frame, frame @ turn))
        cands.append(("star", boxes))
        cands += [("star_capsule", boxes + (_Primitive("capsule", (r * radius, half - r * radius), mid, frame),))
                  for r in STAR_CAPSULE_RADII if half > r * radius]
    return cands


def _convex_distance(hull: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Unsigned distance from points to a convex hull's surface by its face planes: exact inside and
    where the nearest point lies inside a face, a slight underestimate near edges and corners. It ranks
    candidates as well as the exact distance does, at a fraction of the cost."""
    normals = hull.face_normals
    offsets = np.einsum("ij,ij->i", normals, hull.triangles[:, 0])
    return np.abs((points @ normals.T - offsets).max(axis=1))


def fit_part(hull: trimesh.Trimesh, seed: int = 0) -> dict[str, _Fit]:
    """The best primitive (or star) of each kind for a convex part, by symmetric mean surface distance.

    Candidates are ranked first by the cheap one-way distance (part samples to the primitives' exact
    signed distance); the best few of each kind are then scored both ways (a star's surface being the
    samples of each primitive that the others do not cover)."""
    points, _ = trimesh.sample.sample_surface(hull, NUM_FIT_SAMPLES, seed=seed)
    by_kind = {}
    for kind, prims in _candidates(hull, points):
        by_kind.setdefault(kind, []).append((np.abs(_union_sdf(prims, points)).mean(), prims))
    best = {}
    for kind, ranked in by_kind.items():
        ranked.sort(key=lambda pair: pair[0])
        for one_way, prims in ranked[:NUM_RESCORED]:
            rng = np.random.default_rng(seed)  # the same stream for every candidate
            surface = (prims[0].sample(NUM_FIT_SAMPLES, rng) if len(prims) == 1 else
                       _compound_surface(list(prims), NUM_FIT_SAMPLES, rng))
            error = 0.5 * (one_way + _convex_distance(hull, surface).mean())
            if kind not in best or error < best[kind].error:
                best[kind] = _Fit(float(error), prims)
    return best


# ---------------------------------------------------------------------------------------------
# 4. The slot budget.


def _fits_budget(kinds: tuple) -> bool:
    """Whether parts of these kinds (KINDS: a star takes several slots) fit the slots."""
    used = [prim for kind in kinds for prim in KINDS[kind]]
    boxes = used.count("box")
    return boxes <= SLOT_BUDGET["box"] and len(used) - boxes <= SLOT_BUDGET["round"]


def assign_kinds(fits: list[dict[str, _Fit]], weights: np.ndarray) -> tuple | None:
    """The kinds, one per part, within the slot budget, with the least weighted fit error (None if the
    parts outnumber the slots). A star takes slots from the other parts: it is chosen only where that costs
    them less than it gains."""
    options = [kinds for kinds in itertools.product(KINDS, repeat=len(fits))
               if _fits_budget(kinds) and all(k in f for f, k in zip(fits, kinds, strict=True))]
    if not options:
        return None
    return min(options, key=lambda kinds: sum(w * f[k].error for w, f, k in zip(weights, fits, kinds, strict=True)))


def _merge_cheapest(hulls: list[trimesh.Trimesh]) -> list[trimesh.Trimesh]:
    """The hulls with the pair whose joint hull adds the least volume replaced by that joint hull. Pairs of one
    label (metadata["label"]) go first; only when every label is down to one hull do two labels merge, into the
    label of the larger."""
    pairs = list(itertools.combinations(range(len(hulls)), 2))
    best = None
    for i, j in [(i, j) for i, j in pairs if _label(hulls[i]) == _label(hulls[j])] or pairs:
        joint = trimesh.convex.convex_hull(np.concatenate([hulls[i].vertices, hulls[j].vertices]))
        added = joint.volume - hulls[i].volume - hulls[j].volume
        if best is None or added < best[0]:
            best = (added, i, j, joint)
    _, i, j, joint = best
    joint.metadata["label"] = _label(max(hulls[i], hulls[j], key=lambda h: h.volume))
    return [h for k, h in enumerate(hulls) if k not in (i, j)] + [joint]


def _surface_errors(prims: list[_Primitive], mesh_points: np.ndarray, to_mesh: _MeshDistance, n: int,
                    rng: np.random.Generator) -> np.ndarray:
    """Distances (m) from the mesh's samples to the compound and from the compound's samples to the mesh."""
    return np.concatenate([np.abs(_union_sdf(prims, mesh_points)), to_mesh(_compound_surface(prims, n, rng))])


def fit_compound(mesh: trimesh.Trimesh, hulls: list[trimesh.Trimesh], seed: int = 0) -> tuple[list, list]:
    """Primitives (within the slot budget) for a mesh split into convex `hulls`, and each one's fit error. Each
    primitive takes its hull's label (metadata["label"], default "body"); among the merge levels, only those that
    keep as many labels as the first level within the budget are candidates, so a labelled part keeps a
    primitive of its own while the slots allow."""
    mesh_points, _ = trimesh.sample.sample_surface(mesh, NUM_LEVEL_SAMPLES, seed=seed)
    to_mesh = _MeshDistance(mesh, seed)
    cache = {}  # id(hull) -> its fits; every merge level shares all but one hull with the one before

    def fits_of(hull):
        if id(hull) not in cache:
            cache[id(hull)] = (hull, fit_part(hull, seed))
        return cache[id(hull)][1]

    best, num_labels = None, None
    while True:
        if len(hulls) <= MAX_PARTS:
            num_labels = num_labels or len({_label(h) for h in hulls})
            if len({_label(h) for h in hulls}) < num_labels:  # merging on would lose a labelled part
                return best[1], best[2]
            fits = [fits_of(h) for h in hulls]
            kinds = assign_kinds(fits, np.array([h.area for h in hulls]))
            chosen = [f[k] for f, k in zip(fits, kinds, strict=True)]
            prims = [dataclasses.replace(p, label=_label(h))
                     for c, h in zip(chosen, hulls, strict=True) for p in c.prims]
            error = _surface_errors(prims, mesh_points, to_mesh, NUM_LEVEL_SAMPLES, np.random.default_rng(seed)).mean()
            if best is None or error < best[0]:
                best = (error, prims, [c.error for c in chosen for _ in c.prims])
        if len(hulls) == 1:
            return best[1], best[2]
        hulls = _merge_cheapest(hulls)


# ---------------------------------------------------------------------------------------------
# 5. Objects and reports.


def import_mesh(path: str | pathlib.Path, category: str, *, name: str | None = None, scale: float = 1.0,
                config: DecompositionConfig = DecompositionConfig(), seed: int = 0,
                labels: str | Mapping[str, str] | None = None, wanted: Collection[str] = (),
                where: str = "the labels") -> tuple[objects.ObjectGeometry, FitReport]:
    """One mesh file as an object (primitives within the slot budget, point cloud from the mesh), its parts
    labelled by `labels` (the labels file's entry for it; `where` names that file), else by its sub-meshes'
    names, else by guess_labels for the labels in `wanted` (label_groups)."""
    start = time.perf_counter()
    path = pathlib.Path(path)
    name = name or path.stem
    mesh, named = load_parts(path, scale)
    groups, sub_meshes, labels_from = label_groups(mesh, named, labels, name, where)
    hulls, method = decompose_labelled(groups, config)
    prims, part_errors = fit_compound(mesh, hulls, seed)
    if labels_from == "geometry":
        prims = guess_labels(prims, wanted)
    obj = objects.make_object(name, category, [p.part() for p in prims], seed=seed, surface=mesh)

    # The report, in the object's frame (make_object moved it to the primitives' centre of mass).
    com = np.asarray(prims[0].pos) - np.asarray(obj.parts[0].pos)
    prims = [dataclasses.replace(p, pos=p.pos - com) for p in prims]
    mesh = mesh.copy()
    mesh.apply_translation(-com)
    rng = np.random.default_rng(seed)
    mesh_points, _ = trimesh.sample.sample_surface(mesh, NUM_REPORT_SAMPLES, seed=seed)
    errors = _surface_errors(prims, mesh_points, _MeshDistance(mesh, seed), NUM_REPORT_SAMPLES, rng) * M_TO_MM
    # The divergence-theorem volume is right only for a closed, consistently wound surface.
    mesh_volume = float(mesh.volume) if mesh.is_volume else None
    union, total = _union_volume(prims, rng), sum(p.volume() for p in prims)
    report = FitReport(
        name=name, category=category, file=str(path), scale=scale, decomposition=method, num_hulls=len(hulls),
        parts=tuple(dict(kind=p.kind, label=p.label, size_mm=tuple(round(s * M_TO_MM, 2) for s in p.size),
                         pos_mm=tuple(round(float(x) * M_TO_MM, 2) for x in p.pos), fit_mm=round(e * M_TO_MM, 3))
                    for p, e in zip(prims, part_errors, strict=True)),
        mean_mm=float(errors.mean()), p95_mm=float(np.quantile(errors, 0.95)), max_mm=float(errors.max()),
        volume_ratio=None if mesh_volume is None else union / mesh_volume,
        mass_volume_ratio=None if mesh_volume is None else total / mesh_volume,
        seconds=time.perf_counter() - start, labels_from=labels_from, sub_meshes=sub_meshes)
    return obj, report


def mesh_files(root: str | pathlib.Path) -> list[pathlib.Path]:
    """The mesh files under `root` (or `root` itself, if it is one), sorted."""
    root = pathlib.Path(root)
    candidates = [root] if root.is_file() else root.rglob("*")
    return sorted(p for p in candidates if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)


@dataclasses.dataclass(frozen=True)
class MeshFile:
    """One mesh file of a folder to import: its object's name and category, and its entry in a labels file."""

    path: pathlib.Path
    name: str
    category: str
    labels: str | Mapping[str, str] | None = None


def mesh_keys(file: pathlib.Path, root: pathlib.Path) -> set[str]:
    """The names a labels or categories file may give a mesh by: its stem, or its path under the folder with or
    without the suffix ("mug", "mugs/mug", "mugs/mug.glb")."""
    rel = file.relative_to(root) if file != root else pathlib.Path(file.name)
    return {file.stem, rel.with_suffix("").as_posix(), rel.as_posix()}


def plan_folder(path: str | pathlib.Path,
                category_from: Literal["subfolder"] | Mapping[str, str] | Callable[[pathlib.Path], str] = "subfolder",
                labels: Mapping[str, str | Mapping[str, str]] | None = None,
                where: str = "the labels") -> list[MeshFile]:
    """The mesh files under `path`, each with its object's name, category and labels entry (import_folder's
    rules); refuses a missing or empty folder, and a labels mapping (read from `where`) that names no mesh."""
    root = pathlib.Path(path)
    if not root.exists():
        raise MeshImportError(f"{root}: no such file or folder; give a folder of {'/'.join(MESH_SUFFIXES)} files")
    files = mesh_files(root)
    if not files:
        raise MeshImportError(f"{root}: no {'/'.join(MESH_SUFFIXES)} files under it; put each category's meshes "
                              "in a subfolder named after it")
    keys = [mesh_keys(f, root) for f in files]
    if labels is not None and (unknown := sorted(set(labels) - set().union(*keys))):
        raise MeshImportError(f"{where} names meshes that are not under {root}: {', '.join(map(repr, unknown))}; "
                              f"name each by its file stem or its path in the folder (e.g. {files[0].stem!r})")
    stems = [f.stem for f in files]
    planned, names = [], set()
    for file, key in zip(files, keys, strict=True):
        if category_from == "subfolder":
            category = file.parent.name
        elif isinstance(category_from, Mapping):
            if file.stem not in category_from:
                raise MeshImportError(f"{file}: its stem {file.stem!r} is not in the category mapping")
            category = category_from[file.stem]
        else:
            category = category_from(file)
        name = file.stem if stems.count(file.stem) == 1 else f"{category}_{file.stem}"
        while name in names:  # two files of one stem in one category (in different folders)
            name += "_"
        names.add(name)
        entry = next((labels[k] for k in sorted(key) if labels is not None and k in labels), None)
        planned.append(MeshFile(file, name, category, entry))
    return planned


def import_folder(path: str | pathlib.Path,
                  category_from: Literal["subfolder"] | Mapping[str, str] | Callable[[pathlib.Path], str] = "subfolder",
                  scale: float = 1.0, config: DecompositionConfig = DecompositionConfig(), seed: int = 0,
                  on_error: Literal["raise", "skip"] = "raise",
                  labels: Mapping[str, str | Mapping[str, str]] | None = None) -> tuple[list, list]:
    """Every mesh file under `path` as an object, with its fit report.

    The category is the name of the file's folder ("subfolder"; a file directly in `path` takes the name
    of `path`), or `category_from[file stem]`, or `category_from(file)`. Names are the file stems, prefixed
    with the category where two files share a stem. `labels` maps a mesh (mesh_keys) to its part labels
    (label_groups); without an entry, its sub-meshes' names label it. With on_error="skip", a file that cannot
    be imported is left out with a warning instead of stopping the import.
    """
    objs, reports = [], []
    for job in plan_folder(path, category_from, labels):
        try:
            obj, report = import_mesh(job.path, job.category, name=job.name, scale=scale, config=config, seed=seed,
                                      labels=job.labels)
        except MeshImportError as e:
            if on_error == "raise":
                raise
            warnings.warn(f"skipped: {e}", stacklevel=2)
            continue
        objs.append(obj)
        reports.append(report)
    return objs, reports


def format_table(reports: list[FitReport]) -> str:
    """One line per object (error figures) and one per primitive (kind, label, size)."""
    def ratio(r):
        return "-" if r is None else f"{r:.2f}"

    lines = [f"{'object':<24} {'category':<16} {'hulls':>5} {'mean mm':>8} {'p95 mm':>7} {'max mm':>7} "
             f"{'vol':>5} {'mass vol':>8} {'s':>6}"]
    for r in reports:
        lines.append(f"{r.name:<24} {r.category:<16} {r.num_hulls:>5} {r.mean_mm:>8.2f} {r.p95_mm:>7.2f} "
                     f"{r.max_mm:>7.2f} {ratio(r.volume_ratio):>5} {ratio(r.mass_volume_ratio):>8} {r.seconds:>6.1f}")
        for part in r.parts:
            size = " x ".join(f"{s:g}" for s in part["size_mm"])
            lines.append(f"    {part['kind']:<8} {part.get('label', 'body'):<10} size {size} mm "
                         f"at {part['pos_mm']} mm, fit {part['fit_mm']:.2f} mm")
    return "\n".join(lines)


@dataclasses.dataclass
class Args:
    directory: tyro.conf.Positional[pathlib.Path]
    """Folder of .obj/.stl/.ply/.glb/.gltf files; the category is each file's subfolder."""
    scale: float = 1.0
    """The files' unit in metres (0.001 for millimetres)."""
    threshold: float = DecompositionConfig.threshold
    """CoACD's concavity threshold."""
    max_hulls: int = DecompositionConfig.max_hulls
    """At most this many convex hulls from CoACD."""
    fast: bool = False
    """CoACD's coarser search (FAST_DECOMPOSITION)."""


def main(args: Args) -> None:
    base = FAST_DECOMPOSITION if args.fast else DecompositionConfig()
    config = dataclasses.replace(base, threshold=args.threshold, max_hulls=args.max_hulls)
    _, reports = import_folder(args.directory, scale=args.scale, config=config, on_error="skip")
    if not reports:  # every file skipped, each with its warning
        raise MeshImportError(f"{args.directory}: none of its {len(mesh_files(args.directory))} mesh files could be "
                              "imported (each reason above)")
    print(format_table(reports))


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except MeshImportError as e:
        raise SystemExit(f"python -m assets.mesh_import: {e}") from None
