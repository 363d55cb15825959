"""``advgfx.chaikin`` on curve objects, Curves and loose mesh edges, in background Blender."""

import numpy as np
import pytest

from addon.geometry.subdivision.chaikin import chaikin
from test_cli import COMMON, run

pytestmark = pytest.mark.bpy


def add_curve(bpy, kind, points, cyclic=False):
    curve = bpy.data.curves.new(kind, "CURVE")
    curve.dimensions = "3D"
    spline = curve.splines.new(kind)
    if kind == "BEZIER":
        spline.bezier_points.add(len(points) - 1)
        spline.bezier_points.foreach_set("co", points[:, :3].astype(np.float32).ravel())
    else:
        spline.points.add(len(points) - 1)
        spline.points.foreach_set("co", points.astype(np.float32).ravel())
    spline.use_cyclic_u = cyclic
    obj = bpy.data.objects.new(kind, curve)
    bpy.context.scene.collection.objects.link(obj)
    for o in bpy.context.scene.objects:
        o.select_set(o is obj)
    return obj


def zigzag(n=6):
    x = np.arange(n, dtype=float)
    return np.stack([x, np.zeros(n), (np.arange(n) % 2).astype(float), np.ones(n)], 1)


@pytest.mark.parametrize("kind,cyclic", [("POLY", False), ("POLY", True), ("NURBS", False), ("BEZIER", True)])
def test_splines_match_kernel(blender, kind, cyclic):
    import bpy

    P = zigzag()
    obj = add_curve(bpy, kind, P, cyclic)
    assert bpy.ops.advgfx.chaikin(iterations=2) == {"FINISHED"}
    (spline,) = obj.data.splines
    points = spline.bezier_points if kind == "BEZIER" else spline.points
    width = 3 if kind == "BEZIER" else 4
    co = np.zeros(len(points) * width, np.float32)
    points.foreach_get("co", co)
    co = co.reshape(-1, width)[:, :3]
    ref = chaikin(P[:, :3], 2, cyclic)
    assert len(co) == len(ref) and np.abs(co - ref).max() < 1e-6
    assert spline.use_cyclic_u == cyclic
    if kind == "BEZIER":
        assert all(p.handle_left_type == "AUTO" for p in points)


def test_curves_object_with_radius(blender):
    import bpy

    curves = bpy.data.hair_curves.new("Hair")
    curves.add_curves([4, 5])
    P = np.random.default_rng(2).normal(size=(9, 3))
    curves.position_data.foreach_set("vector", P.astype(np.float32).ravel())
    radius = curves.attributes.new("radius", "FLOAT", "POINT")
    radius.data.foreach_set("value", np.linspace(0.1, 0.9, 9).astype(np.float32))
    obj = bpy.data.objects.new("Hair", curves)
    bpy.context.scene.collection.objects.link(obj)
    obj.select_set(True)
    bpy.ops.advgfx.chaikin(iterations=1)
    curves = obj.data  # Blender 4.2 cannot resize Curves data: there the object gets new data
    assert len(curves.points) == 18 and [len(c.points) for c in curves.curves] == [8, 10]
    out = np.zeros(18 * 3, np.float32)
    curves.position_data.foreach_get("vector", out)
    ref = np.concatenate([chaikin(P[:4], 1), chaikin(P[4:], 1)])
    assert np.abs(out.reshape(-1, 3) - ref).max() < 1e-6
    r = np.zeros(18, np.float32)
    curves.attributes["radius"].data.foreach_get("value", r)
    assert np.abs(r[:8] - chaikin(np.linspace(0.1, 0.9, 9)[:4], 1)).max() < 1e-6


def test_mesh_loose_edges_refined_faces_kept(blender):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.object
    m = obj.data
    before = np.zeros(24, np.float32)
    m.vertices.foreach_get("co", before)
    n = 5
    m.vertices.add(n)
    ring = np.stack([np.cos(np.arange(n) * 2 * np.pi / n) * 3, np.sin(np.arange(n) * 2 * np.pi / n) * 3, np.zeros(n)], 1)
    m.vertices.foreach_set("co", np.concatenate([before.reshape(-1, 3), ring]).astype(np.float32).ravel())
    old_edges = np.zeros(24, np.int32)
    m.edges.foreach_get("vertices", old_edges)
    m.edges.add(n)
    new_edges = np.array([[8 + i, 8 + (i + 1) % n] for i in range(n)], np.int32).ravel()
    m.edges.foreach_set("vertices", np.concatenate([old_edges, new_edges]))
    m.update()
    bpy.ops.advgfx.chaikin(iterations=2)
    m = obj.data
    after = np.zeros(len(m.vertices) * 3, np.float32)
    m.vertices.foreach_get("co", after)
    assert np.array_equal(after[:24], before) and len(m.polygons) == 6
    assert len(m.vertices) == 8 + 4 * n and len(m.edges) == 12 + 4 * n
    r = reports.get(obj, "chaikin")
    assert r["closed_curves"] == 1 and r["euler"] == 2 and r["limit_error"] < 0.05


def test_attributes_it_cannot_carry_are_refused_or_dropped_when_asked(blender):
    """An integer point attribute of Curves can't be interpolated: refused with its name, the
    curves untouched; with Drop Attributes it goes and the report names it (issue #20)."""
    import artist_scene as scene
    import bpy
    from advanced_graphics_toolkit.addon import reports

    obj, P = scene.hair(bpy)
    obj.data.attributes.new("strand_id", "INT", "POINT")
    scene.only(bpy, obj)
    with pytest.raises(RuntimeError, match=r"strand_id \(point int\) cannot be carried.*Drop Attributes"):
        bpy.ops.advgfx.chaikin(iterations=1)
    assert len(obj.data.points) == 4 and "strand_id" in obj.data.attributes
    np.testing.assert_array_equal(scene.read(obj.data.position_data, "vector", 3), P.astype(np.float32))
    assert bpy.ops.advgfx.chaikin(iterations=1, drop_attributes=True) == {"FINISHED"}
    assert len(obj.data.points) == 8 and "strand_id" not in obj.data.attributes
    assert reports.get(obj, "chaikin")["dropped_attributes"] == ["strand_id"]


def test_no_loose_edges_is_a_clear_error(blender):
    import bpy

    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(RuntimeError, match="no loose edges"):
        bpy.ops.advgfx.chaikin()
    assert len(bpy.context.object.data.vertices) == 8


def test_cli_chaikin_on_blend_curves(tmp_path):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    add_curve(bpy, "POLY", zigzag(), False)
    src = tmp_path / "curve.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    code, lines, err = run("chaikin", "--iterations", "3", src, "-o", tmp_path / "out.blend")
    assert code == 0, err
    (line,) = lines
    assert COMMON | {"iterations", "limit_error"} <= set(line) and line["V"] == 6 * 8
    code, _, err = run("chaikin", src, "-o", tmp_path / "out.obj")
    assert code == 2 and "not meshes" in err and not (tmp_path / "out.obj").exists()
