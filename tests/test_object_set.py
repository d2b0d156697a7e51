"""The procedural object set (assets/object_set.py): coverage, declarations, slot limits, sizes,
connectivity, determinism. CPU only, no MJX; a few seconds.

Most checks run on the parts that a category's recipe builds (cheap, so many instances per category);
the checks of the finished objects (mass, point clouds, frames) build one instance per category.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from assets import object_set as S
from assets import scene
from assets.dataset import INTENTS
from assets.objects import NUM_POINTS, Part

# The categories the object set must have (OakInk's, as the paper's set), the thin and slender ones among them.
REQUIRED = ("bottle", "mug", "cup", "bowl", "knife", "pen", "scissors", "hammer", "screwdriver", "spray_bottle",
            "camera", "phone", "remote", "game_controller", "flashlight", "teapot", "kettle", "wine_glass",
            "headphones", "mouse", "stapler", "toothbrush", "frying_pan", "power_drill", "lotion_pump",
            "cylinder_bottle", "ball", "banana", "box", "trigger_sprayer", "marker", "wrench")
THIN = ("pen", "knife", "toothbrush", "marker", "screwdriver", "scissors", "wrench")
INSTANCES = 5  # per category, for the checks on parts
CORNERS = 6  # random corners of the dimension ranges per category, besides all-min and all-max
LONGEST = (0.04, 0.35)  # m, the bounds on an object's longest side: graspable by a human-size hand
SEED = 0


def _aabb(part: Part) -> np.ndarray:
    """(2, 3) min and max corner of one primitive, exactly."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(part.quat, float))
    rot = rot.reshape(3, 3)
    pos = np.asarray(part.pos)
    if part.kind == "box":
        reach = np.abs(rot) @ np.asarray(part.size)  # the half-extent of a rotated box along each world axis
    elif part.kind == "capsule":
        reach = np.abs(rot[:, 2]) * part.size[1] + part.size[0]  # the axis is the local z
    else:
        reach = np.full(3, part.size[0])
    return np.stack([pos - reach, pos + reach])


def _aabb_of(parts) -> np.ndarray:
    boxes = np.stack([_aabb(p) for p in parts])
    return np.stack([boxes[:, 0].min(0), boxes[:, 1].max(0)])


def _samples():
    """(category, instance, dims, parts) for INSTANCES instances of every category."""
    for name, cat in S.CATEGORIES.items():
        for instance in range(INSTANCES):
            dims = S.sample_dims(name, instance, SEED)
            yield name, instance, dims, cat.build(dims)


@pytest.fixture(scope="module")
def built():
    """One finished object per category."""
    return S.generate(1, seed=SEED)


# ------------------------------------------------------------------------------------------------------
# Declarations


def test_covers_the_oakink_like_categories():
    assert len(S.CATEGORIES) >= 32
    missing = set(REQUIRED) - set(S.CATEGORIES)
    assert not missing, f"missing categories {sorted(missing)}"
    assert set(THIN) <= set(S.CATEGORIES)


def test_each_category_declares_two_or_more_intents_and_its_ranges():
    for name, cat in S.CATEGORIES.items():
        assert cat.name == name
        assert len(cat.intents) >= 2 and set(cat.intents) <= set(INTENTS), name
        assert all(labels for labels in cat.intents.values()), name
        assert cat.dims and all(0 < lo <= hi < 1.0 for lo, hi in cat.dims.values()), name


def test_a_category_with_bad_declarations_is_refused():
    build = S.CATEGORIES["phone"].build
    with pytest.raises(ValueError, match="intents"):
        S.Category("x", {"use": ("body",)}, {"length": (0.1, 0.2)}, build)  # one intent only
    with pytest.raises(ValueError, match="intents"):
        S.Category("x", {"use": ("body",), "throw": ("body",)}, {"length": (0.1, 0.2)}, build)
    with pytest.raises(ValueError, match="range"):
        S.Category("x", {"use": ("body",), "hold": ("body",)}, {"length": (0.2, 0.1)}, build)


# ------------------------------------------------------------------------------------------------------
# Sampled instances (parts only)


def test_sampled_dims_lie_in_their_ranges():
    for name, instance, dims, _ in _samples():
        declared = S.CATEGORIES[name].dims
        assert dims.keys() == declared.keys(), name
        for dim, value in dims.items():
            lo, hi = declared[dim]
            assert lo <= value <= hi, f"{name}_{instance}: {dim} = {value} outside {lo, hi}"


def test_parts_fit_the_scene_slots_and_carry_the_intent_labels():
    for name, instance, _, parts in _samples():
        kinds = [p.kind for p in parts]
        assert set(kinds) <= {"box", "capsule", "sphere"}, name
        assert kinds.count("box") <= scene.NUM_BOX_SLOTS, f"{name}_{instance}: {kinds}"
        assert len(kinds) - kinds.count("box") <= scene.NUM_CAPSULE_SLOTS, f"{name}_{instance}: {kinds}"
        assert all(len(p.size) == {"box": 3, "capsule": 2, "sphere": 1}[p.kind] for p in parts), name
        assert all(np.isclose(np.linalg.norm(p.quat), 1.0) for p in parts), name
        intent_labels = {label for labels in S.CATEGORIES[name].intents.values() for label in labels}
        missing = intent_labels - {p.label for p in parts}
        assert not missing, f"{name}: its intents name labels {missing} that no part has"


def test_parts_have_graspable_sizes_and_rest_on_the_table():
    for name, instance, _, parts in _samples():
        lo, hi = _aabb_of(parts)
        longest = float(np.max(hi - lo))
        assert LONGEST[0] <= longest <= LONGEST[1], f"{name}_{instance}: longest side {longest:.3f} m"
        thinnest = min(S.thinnest(p) for p in parts)
        assert thinnest >= S.MIN_THICKNESS - 1e-9, f"{name}_{instance}: a part {thinnest * 1e3:.2f} mm thin"
        # recipes build the resting pose, on z = 0 (env.py drops objects at the identity orientation)
        assert abs(lo[2]) < 1e-3, f"{name}_{instance}: lowest point at z = {lo[2]:.4f}"


def test_parts_form_one_rigid_body():
    for name, instance, _, parts in _samples():
        components = S.connected_components(parts)
        assert len(components) == 1, f"{name}_{instance}: {[[parts[i].label for i in c] for c in components]}"


def test_extreme_dims_still_build_valid_objects():
    """Range corners are where recipes break (a cap taller than its bottle, a capsule of zero length):
    every category's all-min and all-max corners and a few mixed ones must pass the generator's checks."""
    rng = np.random.default_rng(0)
    for name, cat in S.CATEGORIES.items():
        corners = [np.zeros(len(cat.dims), int), np.ones(len(cat.dims), int)]
        corners += list(rng.integers(0, 2, (CORNERS, len(cat.dims))))
        for corner in corners:
            dims = {dim: bounds[k] for (dim, bounds), k in zip(cat.dims.items(), corner, strict=True)}
            parts = cat.build(dims)
            S.check_parts(f"{name} at {dims}", parts)
            lo, hi = _aabb_of(parts)
            assert LONGEST[0] <= np.max(hi - lo) <= LONGEST[1] and abs(lo[2]) < 1e-3, f"{name} at {dims}"


def test_connected_components_measures_true_gaps():
    """The connectivity test itself: exact gaps between primitives, either side of the tolerance."""
    tol = S.CONTACT_TOLERANCE

    def spheres(gap):  # two 1 cm spheres whose surfaces are `gap` apart
        return [Part("sphere", (0.01,)), Part("sphere", (0.01,), pos=(0.02 + gap, 0, 0))]

    assert len(S.connected_components(spheres(0.5 * tol))) == 1
    assert len(S.connected_components(spheres(2 * tol))) == 2
    # a box corner: a cube rotated 45 degrees about z reaches sqrt(2) of its half side towards the other cube
    turned = (np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8))
    corner_gap = 0.025 - 0.01 * np.sqrt(2) - 0.01  # 0.86 mm
    cubes = [Part("box", (0.01, 0.01, 0.01)), Part("box", (0.01, 0.01, 0.01), pos=(0.025, 0, 0), quat=turned)]
    assert len(S.connected_components(cubes)) == 1
    assert len(S.connected_components(cubes, tolerance=0.8 * corner_gap)) == 2
    # transitively: a chain of three capsules whose ends overlap
    chain = [Part("capsule", (0.005, 0.02), pos=(0, 0, 0.03 * k)) for k in range(3)]
    assert len(S.connected_components(chain)) == 1


def test_check_parts_rejects_what_the_simulator_cannot_hold():
    ok = [Part("box", (0.02, 0.02, 0.02))]
    S.check_parts("ok", ok)
    with pytest.raises(ValueError, match="slots"):
        S.check_parts("boxes", [Part("box", (0.02, 0.02, 0.02), pos=(0.03 * k, 0, 0)) for k in range(3)])
    with pytest.raises(ValueError, match="slots"):
        S.check_parts("balls", [Part("sphere", (0.02,), pos=(0.03 * k, 0, 0)) for k in range(4)])
    with pytest.raises(ValueError, match="cylinder"):
        S.check_parts("can", [Part("cylinder", (0.02, 0.02))])
    with pytest.raises(ValueError, match="thin"):
        S.check_parts("foil", [Part("box", (0.05, 0.05, 0.001))])
    with pytest.raises(ValueError, match="separate"):
        S.check_parts("apart", ok + [Part("sphere", (0.01,), pos=(0.1, 0, 0))])


# ------------------------------------------------------------------------------------------------------
# Finished objects


def test_objects_have_mass_frames_and_point_clouds(built):
    assert [obj.category for obj, _, _ in built] == list(S.CATEGORIES)
    for obj, instance, dims in built:
        assert obj.name == f"{obj.category}_{instance:03d}" and instance == 0
        assert dims == S.sample_dims(obj.category, 0, SEED)
        assert np.isfinite(obj.mass) and obj.mass > 0, obj.name
        assert np.all(np.isfinite(obj.inertia)) and np.all(obj.inertia > 0), obj.name
        assert np.isclose(np.linalg.norm(obj.iquat), 1.0), obj.name
        assert all(np.isclose(np.linalg.norm(p.quat), 1.0) for p in obj.parts), obj.name
        assert len(obj.boxes) <= scene.NUM_BOX_SLOTS and len(obj.capsules) <= scene.NUM_CAPSULE_SLOTS, obj.name
        assert obj.points.shape == (NUM_POINTS, 3) and np.all(np.isfinite(obj.points)), obj.name
        extent = obj.bbox[1] - obj.bbox[0]
        assert LONGEST[0] <= extent.max() <= LONGEST[1], f"{obj.name}: extent {extent}"
        # the frame is at the centre of mass, so it lies inside the bounding box
        assert np.all(obj.bbox[0] < 0) and np.all(obj.bbox[1] > 0), obj.name
        # the frame moved by the same vector for every part: the object's shape is its recipe's
        recipe = S.CATEGORIES[obj.category].build(dims)
        shift = np.asarray(obj.parts[0].pos) - recipe[0].pos
        for part, original in zip(obj.parts, recipe, strict=True):
            np.testing.assert_allclose(np.asarray(part.pos) - original.pos, shift, atol=1e-12)


def test_objects_rest_in_their_nominal_pose(built):
    """Dropped on a plane at the identity orientation (as env.py does in part of its resets), every object
    comes to rest near that orientation: the recipes build resting poses. Round-ended things settle a little
    onto their thicker end (a banana, a bulb), hence the tolerance."""
    kinds = {"box": mujoco.mjtGeom.mjGEOM_BOX, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
             "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}
    for obj, _, _ in built:
        spec = mujoco.MjSpec()
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
        body = spec.worldbody.add_body(pos=[0, 0, 0.002 - obj.bbox[0, 2]])
        body.add_freejoint()
        for p in obj.parts:
            body.add_geom(type=kinds[p.kind], size=list(p.size) + [0.0] * (3 - len(p.size)), pos=p.pos, quat=p.quat)
        model = spec.compile()
        data = mujoco.MjData(model)
        mujoco.mj_step(model, data, nstep=int(1.0 / model.opt.timestep))  # 1 s
        tilt = np.degrees(2 * np.arccos(min(1.0, abs(data.qpos[3]))))
        assert tilt < 20.0 and np.linalg.norm(data.qvel) < 0.05, f"{obj.name}: tilted {tilt:.1f} deg"


def test_same_seed_same_objects_other_seed_other_dims(built):
    mug, dims = S.sample_object("mug", 0, SEED)
    first = next(obj for obj, _, _ in built if obj.category == "mug")
    assert mug.parts == first.parts
    np.testing.assert_array_equal(mug.points, first.points)
    other, other_dims = S.sample_object("mug", 0, SEED + 1)
    assert other_dims != dims and other.parts != mug.parts
    assert S.sample_dims("mug", 1, SEED) != dims  # instances differ too


def test_an_instance_does_not_depend_on_which_categories_are_built(built):
    pens = S.generate({"pen": 2}, seed=SEED)
    assert [(obj.name, instance) for obj, instance, _ in pens] == [("pen_000", 0), ("pen_001", 1)]
    pen_in_full_set = next(obj for obj, _, _ in built if obj.category == "pen")
    assert pens[0][0].parts == pen_in_full_set.parts
    assert [obj.name for obj, _, _ in S.generate(1, SEED, categories=["ball", "box"])] == ["ball_000", "box_000"]


def test_an_unknown_category_is_named():
    with pytest.raises(ValueError, match="unknown object category 'teacup'"):
        S.sample_object("teacup", 0, SEED)

