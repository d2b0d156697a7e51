"""Mesh import (assets/mesh_import.py) on meshes written here with trimesh: a box, a pen (a long thin
cylinder), a mug (a cylinder body and a torus handle, overlapping as in many real files), a drinks can (a
flat-ended cylinder), one box in millimetres and a few broken files.

The single-hull path (what runs without coacd) is tested always; CoACD's only where it is installed.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import trimesh

from assets import mesh_import as mi
from assets import objects, scene
from assets.tasks import make_task_set

BOX_EXTENTS = (0.08, 0.05, 0.03)  # m
PEN_RADIUS, PEN_LENGTH = 0.005, 0.14
MUG_RADIUS, MUG_HEIGHT = 0.04, 0.10
HANDLE_RADIUS, HANDLE_THICKNESS = 0.028, 0.007  # torus major and minor radius
MM = 1e-3  # m

# Fit tolerances: a box is fitted exactly; a capsule's round ends miss a cylinder's flat ones by a fraction
# of the radius (measured: max 2.5 mm at r = 5 mm, where the capsule overshoots the end a little)
BOX_MAX_MM = 1.0
PEN_P95_MM, PEN_MAX_MM = 1.0, 3.0
# A can fitted by a star of two boxes and a capsule (mesh_import.KINDS): measured 3.4 mm at the 95th percentile
# and 4.4 mm at most (one capsule: 11.8 and 16.5 mm); the issue asks for 5 mm at the 95th percentile.
CAN_RADIUS, CAN_HEIGHT = 0.033, 0.115
CAN_P95_MM, CAN_MAX_MM = 4.0, 5.0


def _mug() -> trimesh.Trimesh:
    body = trimesh.creation.cylinder(radius=MUG_RADIUS, height=MUG_HEIGHT, sections=48)
    handle = trimesh.creation.torus(major_radius=HANDLE_RADIUS, minor_radius=HANDLE_THICKNESS,
                                    major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # ring in the xz plane
    handle.apply_translation([MUG_RADIUS + HANDLE_THICKNESS - 0.002, 0, 0])  # overlapping the body's wall
    return trimesh.util.concatenate([body, handle])


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """DIR/mug/mug.obj, DIR/block/box.ply, DIR/pen/pen.stl, all in metres."""
    root = tmp_path_factory.mktemp("meshes")
    for category, name, mesh in [
        ("mug", "mug.obj", _mug()),
        ("block", "box.ply", trimesh.creation.box(extents=BOX_EXTENTS)),
        ("pen", "pen.stl", trimesh.creation.cylinder(radius=PEN_RADIUS, height=PEN_LENGTH, sections=24)),
    ]:
        (root / category).mkdir()
        mesh.export(root / category / name)
    return root


@pytest.fixture(scope="module")
def hull_import(folder):
    """The folder imported without coacd: every mesh as its single convex hull."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(mi, "coacd", None)
        with pytest.warns(UserWarning, match="coacd is not installed"):
            objs, reports = mi.import_folder(folder)
    return {o.name: o for o in objs}, {r.name: r for r in reports}


def _within_slots(obj: objects.ObjectGeometry) -> bool:
    return len(obj.boxes) <= scene.NUM_BOX_SLOTS and len(obj.capsules) <= scene.NUM_CAPSULE_SLOTS


def test_single_hull_fits(hull_import):
    objs, reports = hull_import
    assert sorted(objs) == ["box", "mug", "pen"]
    assert all(_within_slots(o) for o in objs.values())
    assert {r.decomposition for r in reports.values()} == {"convex hull"}

    box = reports["box"]
    assert [p["kind"] for p in box.parts] == ["box"]
    assert box.max_mm < BOX_MAX_MM
    np.testing.assert_allclose(sorted(box.parts[0]["size_mm"]), sorted(np.array(BOX_EXTENTS) / 2 / MM), atol=0.1)
    assert box.volume_ratio == pytest.approx(1.0, abs=0.02)

    pen = reports["pen"]
    assert [p["kind"] for p in pen.parts] == ["capsule"]
    assert pen.p95_mm < PEN_P95_MM and pen.max_mm < PEN_MAX_MM
    radius, half = pen.parts[0]["size_mm"]
    assert radius == pytest.approx(PEN_RADIUS / MM, abs=0.2)
    assert radius + half == pytest.approx(PEN_LENGTH / 2 / MM, abs=PEN_RADIUS / MM)  # rounded ends, about as long

    assert len(reports["mug"].parts) == 1  # one hull, one primitive: the handle is lost


def test_objects_keep_make_objects_contract(hull_import):
    objs, _ = hull_import
    for obj in objs.values():
        assert obj.points.shape == (objects.NUM_POINTS, 3)
        # the frame is the primitives' centre of mass: building the object again moves nothing
        again = objects.make_object(obj.name, obj.category, list(obj.parts))
        for part, same in zip(obj.parts, again.parts, strict=True):
            np.testing.assert_allclose(part.pos, same.pos, atol=1e-9)
        assert again.mass == pytest.approx(obj.mass)
    box = objs["box"]
    assert box.mass == pytest.approx(objects.DENSITY * np.prod(BOX_EXTENTS), rel=1e-6)
    # the cloud is sampled from the original mesh, in the same frame: every point on a face of the box
    part = box.parts[0]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(part.quat, float))
    local = (box.points - np.asarray(part.pos)) @ rot.reshape(3, 3)
    assert np.isclose(np.abs(local), part.size, atol=1e-5).any(axis=1).all()


def test_categories_from_subfolders_or_a_mapping(hull_import, folder):
    objs, _ = hull_import
    assert {n: o.category for n, o in objs.items()} == {"box": "block", "mug": "mug", "pen": "pen"}
    with pytest.MonkeyPatch.context() as patch, pytest.warns(UserWarning):
        patch.setattr(mi, "coacd", None)
        mapped, _ = mi.import_folder(folder / "pen", category_from={"pen": "writing"})
        with pytest.raises(mi.MeshImportError, match="not in the category mapping"):
            mi.import_folder(folder / "pen", category_from={"box": "block"})
    assert [(o.name, o.category) for o in mapped] == [("pen", "writing")]


def test_wrong_scale_names_the_file_and_the_scale(tmp_path):
    path = tmp_path / "box_mm.stl"
    trimesh.creation.box(extents=np.array(BOX_EXTENTS) / MM).export(path)
    with pytest.raises(mi.MeshImportError, match=r"box_mm\.stl.*80000\.0 mm.*in millimetres, pass --scale 0\.001$"):
        mi.load_mesh(path)
    np.testing.assert_allclose(sorted(mi.load_mesh(path, scale=MM).extents), sorted(BOX_EXTENTS), atol=1e-9)


def test_unreadable_files_are_named(tmp_path):
    (tmp_path / "text.obj").write_text("this is not a mesh\n")
    (tmp_path / "noise.ply").write_bytes(np.random.default_rng(0).bytes(300))
    trimesh.PointCloud(np.random.default_rng(0).random((50, 3)) * 0.1).export(tmp_path / "cloud.ply")
    for name in ("text.obj", "noise.ply", "cloud.ply", "missing.stl"):
        with pytest.raises(mi.MeshImportError, match=name.replace(".", r"\.")):
            mi.load_mesh(tmp_path / name)
    with pytest.raises(mi.MeshImportError, match=r"cloud\.ply"):  # the first file, in sorted order
        mi.import_folder(tmp_path)
    with pytest.warns(UserWarning, match="skipped"):
        objs, reports = mi.import_folder(tmp_path, on_error="skip")
    assert objs == [] and reports == []


def test_budget_takes_the_cheapest_kinds():
    fit = {"box": mi._Fit(0.0, None), "capsule": mi._Fit(1.0, None), "sphere": mi._Fit(2.0, None)}
    # three box-like parts, two box slots: the part of least weight (area) becomes a capsule
    kinds = mi.assign_kinds([fit] * (scene.NUM_BOX_SLOTS + 1), weights=np.arange(scene.NUM_BOX_SLOTS + 1) + 1.0)
    assert kinds == ("capsule",) + ("box",) * scene.NUM_BOX_SLOTS
    assert mi.assign_kinds([fit] * (mi.MAX_PARTS + 1), weights=np.ones(mi.MAX_PARTS + 1)) is None


def test_a_can_is_a_star_of_two_boxes_and_a_capsule(tmp_path):
    """A flat-ended can: two full-height square boxes 45 degrees apart about its axis and a capsule flush with its
    ends, within the issue's 5 mm at the 95th percentile."""
    trimesh.creation.cylinder(radius=CAN_RADIUS, height=CAN_HEIGHT).export(tmp_path / "can.stl")
    with pytest.MonkeyPatch.context() as patch, pytest.warns(UserWarning, match="coacd is not installed"):
        patch.setattr(mi, "coacd", None)
        obj, report = mi.import_mesh(tmp_path / "can.stl", "can")
    assert sorted(p["kind"] for p in report.parts) == ["box", "box", "capsule"] and _within_slots(obj)
    assert report.p95_mm < CAN_P95_MM and report.max_mm < CAN_MAX_MM
    boxes = [p for p in obj.parts if p.kind == "box"]
    [(radius, half)] = [p.size for p in obj.parts if p.kind == "capsule"]
    for box in boxes:  # square in section, the can's full height
        assert box.size[0] == pytest.approx(box.size[1]) and box.size[2] == pytest.approx(CAN_HEIGHT / 2, rel=0.01)
        assert CAN_RADIUS / np.sqrt(2) < box.size[0] < CAN_RADIUS
    assert abs(np.dot(boxes[0].quat, boxes[1].quat)) == pytest.approx(np.cos(np.pi / 8))  # 45 degrees apart
    assert radius + half == pytest.approx(CAN_HEIGHT / 2, rel=0.01)  # the capsule's ends meet the can's


def test_a_star_takes_slots_only_where_the_other_parts_spare_them():
    """A round part gets a star only within the budget: beside parts that need the two boxes, a capsule."""
    can = {"box": mi._Fit(3.0, None), "capsule": mi._Fit(2.0, None), "sphere": mi._Fit(10.0, None),
           "star": mi._Fit(1.5, None), "star_capsule": mi._Fit(1.0, None)}
    block = {"box": mi._Fit(0.0, None), "capsule": mi._Fit(4.0, None), "sphere": mi._Fit(6.0, None)}
    pen = {"box": mi._Fit(4.0, None), "capsule": mi._Fit(0.0, None), "sphere": mi._Fit(6.0, None)}
    assert mi.assign_kinds([can], np.ones(1)) == ("star_capsule",)
    assert mi.assign_kinds([can, block], np.ones(2)) == ("capsule", "box")  # 3 boxes do not fit
    assert mi.assign_kinds([can] + [pen] * 3, np.ones(4)) == ("star",) + ("capsule",) * 3  # 4 round ones do not
    assert mi.assign_kinds([can, block, block, pen, pen], np.ones(5)) == ("capsule", "box", "box", "capsule", "capsule")

    # the same from meshes: a can between two blocks keeps the single capsule it got before stars
    cylinder = trimesh.creation.cylinder(radius=CAN_RADIUS, height=CAN_HEIGHT)
    blocks = [trimesh.creation.box(extents=[0.06, 0.04, 0.03]).apply_translation([x, 0, 0]) for x in (-0.08, 0.08)]
    prims, _ = mi.fit_compound(trimesh.util.concatenate([cylinder] + blocks),
                               [m.convex_hull for m in [cylinder] + blocks])
    assert [(p.kind, round(float(p.pos[0]), 3)) for p in prims] == [("capsule", 0.0), ("box", -0.08), ("box", 0.08)]


def test_more_hulls_than_slots_are_merged():
    """A bar of seven touching cubes, split into seven hulls: merged into at most two boxes, exactly."""
    side, count = 0.02, 7
    cubes = [trimesh.creation.box(extents=[side] * 3).apply_translation([i * side, 0, 0]) for i in range(count)]
    mesh = trimesh.util.concatenate(cubes)
    prims, errors = mi.fit_compound(mesh, [c.convex_hull for c in cubes])
    kinds = [p.kind for p in prims]
    assert kinds.count("box") <= scene.NUM_BOX_SLOTS and len(kinds) - kinds.count("box") <= scene.NUM_CAPSULE_SLOTS
    assert set(kinds) == {"box"} and max(errors) < 1e-4


def test_coacd_keeps_the_mug_handle(folder, hull_import):
    pytest.importorskip("coacd")
    obj, report = mi.import_mesh(folder / "mug" / "mug.obj", "mug", config=mi.FAST_DECOMPOSITION)
    assert report.decomposition.startswith("coacd ")
    assert report.num_hulls >= 2 and len(obj.parts) >= 2 and _within_slots(obj)
    # the handle's primitives are out beside the body (+x), and the fit beats the single hull's
    assert max(p.pos[0] for p in obj.parts) > MUG_RADIUS
    assert report.mean_mm < hull_import[1]["mug"].mean_mm
    assert obj.points.shape == (objects.NUM_POINTS, 3)

    _, box = mi.import_mesh(folder / "block" / "box.ply", "block", config=mi.FAST_DECOMPOSITION)
    assert [p["kind"] for p in box.parts] == ["box"] and box.max_mm < BOX_MAX_MM


def test_cli_prints_the_table(folder, capsys, monkeypatch):
    monkeypatch.setattr(mi, "coacd", None)
    with pytest.warns(UserWarning):
        mi.main(mi.Args(directory=folder / "pen"))
    out = capsys.readouterr().out
    assert "pen" in out and "capsule" in out and "mean mm" in out


def test_imported_objects_pack_into_the_batched_env(hull_import):
    objs = list(hull_import[0].values())
    g = len(objs)
    tasks = make_task_set(objs, np.arange(g), np.zeros((g, 3)), np.tile([1.0, 0, 0, 0], (g, 1)),
                            np.zeros((g, len(scene.FINGER_JOINTS))))
    assert tasks.box_size.shape == (g, scene.NUM_BOX_SLOTS, 3)


def test_part_labels_from_sub_mesh_names():
    assert [mi.label_from_name(n) for n in ("Handle.001", "mug_handle", "HandleMesh", "Body", "ear_cup_L", "Cap 2")] \
        == ["handle", "handle", "handle", "body", "ear_cup", "cap"]
    assert mi.label_from_name("Cylinder.002") is None and mi.label_from_name("geometry_0") is None


def test_named_sub_meshes_are_read_from_glb_and_obj(folder, tmp_path):
    """A .glb's nodes and an .obj's groups come back by name, in the frame of the whole (recentred) mesh."""
    body = trimesh.creation.cylinder(radius=MUG_RADIUS, height=MUG_HEIGHT)
    lid = trimesh.creation.box(extents=[0.05, 0.05, 0.01]).apply_translation([0, 0, MUG_HEIGHT / 2 + 0.005])
    scene_ = trimesh.Scene()
    scene_.add_geometry(body, node_name="Body", geom_name="Body")
    scene_.add_geometry(lid, node_name="Lid.001", geom_name="Lid.001")
    scene_.export(tmp_path / "jar.glb")
    (tmp_path / "jar.obj").write_text(scene_.export(file_type="obj").replace("\no ", "\ng "))
    for name in ("jar.glb", "jar.obj"):
        mesh, named = mi.load_parts(tmp_path / name)
        assert sorted(named) == ["Body", "Lid.001"], name
        np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-9)  # recentred, the parts with it
        assert named["Lid.001"].bounds[1, 2] == pytest.approx(mesh.bounds[1, 2])
        groups, subs, source = mi.label_groups(mesh, named)
        assert source == "file" and dict(subs) == {"Body": "body", "Lid.001": "body"} and list(groups) == ["body"]
        groups, subs, source = mi.label_groups(mesh, named, {"Lid.001": "cap"})
        assert source == "sidecar" and dict(subs) == {"Body": "body", "Lid.001": "cap"}
        assert groups["cap"].bounds[0, 2] == pytest.approx(named["Lid.001"].bounds[0, 2])
    assert mi.load_parts(folder / "pen" / "pen.stl")[1] == {}  # a file of one mesh has no sub-meshes
    with pytest.raises(mi.MeshImportError, match="labels sub-meshes 'Spout' that jar does not have; its sub-meshes"):
        mi.label_groups(mesh, named, {"Spout": "handle"}, "jar")


def test_merging_keeps_a_labelled_part():
    """Seven touching cubes, the last one labelled `head`: within the slot budget the head keeps a primitive of its
    own (merging goes within a label first), where unlabelled the bar would be merged into fewer, mixed boxes."""
    side, count = 0.02, 7
    cubes = [trimesh.creation.box(extents=[side] * 3).apply_translation([i * side, 0, 0]) for i in range(count)]
    hulls = [c.convex_hull for c in cubes]
    for i, hull in enumerate(hulls):
        hull.metadata["label"] = "head" if i == count - 1 else "body"
    prims, _ = mi.fit_compound(trimesh.util.concatenate(cubes), hulls)
    head = [p for p in prims if p.label == "head"]
    assert {p.label for p in prims} == {"body", "head"} and len(head) == 1
    np.testing.assert_allclose(head[0].pos, [(count - 1) * side, 0, 0], atol=1e-6)
    np.testing.assert_allclose(sorted(head[0].size), [side / 2] * 3, atol=1e-6)


def test_geometric_guess_finds_a_handle_and_a_top_part():
    eye, x_to_z = np.eye(3), np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # columns: a capsule's axis along x
    body = mi._Primitive("capsule", (0.04, 0.03), np.zeros(3), eye)
    handle = mi._Primitive("capsule", (0.006, 0.02), np.array([0.06, 0.0, 0.0]), eye)
    inner = mi._Primitive("capsule", (0.006, 0.02), np.array([0.0, 0.0, 0.01]), x_to_z)  # thin but inside the body
    neck = mi._Primitive("capsule", (0.012, 0.02), np.array([0.0, 0.0, 0.08]), eye)
    labels = [p.label for p in mi.guess_labels([body, handle, inner, neck], {"handle", "body", "neck"})]
    assert labels == ["body", "handle", "body", "neck"]
    assert [p.label for p in mi.guess_labels([body, handle, neck], {"body"})] == ["body"] * 3  # nothing asked for
