"""Metaballs in Blender: our Blender-field mode against Blender's own metaball mesh, the
``advgfx.polygonize`` operator and the ``metaballs`` CLI subcommand."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy

CLI = Path(__file__).resolve().parents[2] / "scripts" / "advgfx.py"


def _scene(resolution=0.1):
    """One metaball object with every element type, a negative ball and an object transform."""
    import bpy

    mb = bpy.data.metaballs.new("Meta")
    mb.resolution, mb.threshold = resolution, 0.6
    for kind, co in (("BALL", (0, 0, 0)), ("CAPSULE", (2.5, 0, 0)), ("PLANE", (0, 2.5, 0)),
                     ("ELLIPSOID", (2.5, 2.5, 0)), ("CUBE", (0, 0, 2.5))):
        el = mb.elements.new(type=kind)
        el.co, el.radius = co, 1.0
        el.size_x, el.size_y, el.size_z = 0.5, 0.7, 0.3
        el.rotation = (0.9, 0.1, 0.3, 0.2)
    neg = mb.elements.new()
    neg.co, neg.radius, neg.use_negative = (0.5, 0, 0), 0.5, True
    obj = bpy.data.objects.new("Meta", mb)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.scale, obj.rotation_euler = (1, 2, 3), (1.5, 1, 0.8), (0.3, 0.2, 0.1)
    bpy.context.view_layer.update()
    return obj


def _blender_mesh(obj):
    import bpy
    from advanced_graphics_toolkit.addon import bridge

    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    try:
        return bridge.read_mesh(mesh)
    finally:
        ev.to_mesh_clear()


def _field(obj):
    from advanced_graphics_toolkit.addon import bridge_meta
    from advanced_graphics_toolkit.addon.geometry.implicit.metaballs import metaball_field

    src = bridge_meta.read_metaball(obj)
    src.pop("resolution"), src.pop("render_resolution")
    return metaball_field(**src)


def test_blender_field_mode_reproduces_blenders_field(blender):
    from advanced_graphics_toolkit.addon.geometry.implicit.error import surface_error

    obj = _scene()
    theirs = _blender_mesh(obj)
    # Blender's vertices sit on its own field's surface to within its bisection accuracy
    e = surface_error(_field(obj), theirs.positions)
    assert e["max_abs"] < 0.1 * obj.data.resolution ** 2 * 10
    # a field that is off by a little (threshold 5 % higher) is detected as such
    wrong = _field(obj)
    wrong.threshold *= 1.05
    assert surface_error(wrong, theirs.positions)["max_abs"] > 10 * e["max_abs"]


def _triangles(mesh):
    """Fan triangles (t, 3) of a polygon mesh."""
    counts = np.diff(mesh.offsets)
    first = np.repeat(mesh.offsets[:-1], counts - 2)
    k = np.arange(len(first)) - np.repeat(np.cumsum(counts - 2) - (counts - 2), counts - 2)
    return np.column_stack([mesh.corners[first], mesh.corners[first + k + 1],
                            mesh.corners[first + k + 2]])


def test_polygonize_matches_blenders_mesh_at_the_same_cell(blender):
    import bpy
    from advanced_graphics_toolkit.addon.geometry.implicit.distance import mesh_distance
    from advanced_graphics_toolkit.addon.geometry.implicit.error import surface_error
    from advanced_graphics_toolkit.addon.geometry.mesh.invariants import invariants
    from advanced_graphics_toolkit.addon import reports

    obj = _scene(resolution=0.1)
    theirs = _blender_mesh(obj)
    field = _field(obj)
    their_vertex = surface_error(field, theirs.positions)["max"]
    their = mesh_distance(field, theirs.positions, _triangles(theirs), 0.1)
    their_inv = invariants(theirs.positions, theirs.offsets, theirs.corners)
    for o in bpy.context.scene.objects:
        o.select_set(o is obj)
    assert bpy.ops.advgfx.polygonize(resolution=0.1) == {"FINISHED"}
    report = reports.get(obj, "polygonize")
    out = bpy.data.objects[report["output_object"]]
    assert out.type == "MESH"
    np.testing.assert_allclose(np.array(out.matrix_world), np.array(obj.matrix_world), atol=1e-6)
    # marching cubes: one vertex per crossed cube edge, as Blender's
    assert report["V"] <= 1.1 * len(theirs.positions)
    assert report["vertex_error_max"] < their_vertex / 10
    # the distance of the faces, between vertices: the cell sets it, for both
    assert report["surface_error_mean_abs"] < 1.5 * their["mean_abs"]
    assert report["surface_error_max_abs"] < 1.5 * their["max_abs"]
    assert report["manifold"] and report["oriented"] and report["closed"]
    assert report["components"] == their_inv.components == 5
    assert report["euler"] == their_inv.euler == 10  # five separate blobs
    ours = invariants(*(lambda a: (a.positions, a.offsets, a.corners))(_read(out)))
    assert ours.manifold and ours.boundary_loops == 0
    print(f"Blender: V {len(theirs.positions)} distance mean {their['mean_abs']:.2e} max "
          f"{their['max_abs']:.2e}; ours: V {report['V']} mean {report['surface_error_mean_abs']:.2e}"
          f" max {report['surface_error_max_abs']:.2e}")


def test_target_error_operator_refines_until_met_and_the_mesh_written_agrees(blender):
    """The operator's target error: the figure it reports is the distance of the mesh it wrote
    (measured again on the mesh read back from Blender, float32 and all), at most the target,
    closed and with Blender's own components; fewer vertices than the uniform grid's."""
    import bpy
    from advanced_graphics_toolkit.addon import reports
    from advanced_graphics_toolkit.addon.geometry.implicit.distance import mesh_distance
    from advanced_graphics_toolkit.addon.geometry.implicit.polygonize import polygonize
    from advanced_graphics_toolkit.addon.geometry.mesh.invariants import invariants

    obj = _scene(resolution=0.2)
    for o in bpy.context.scene.objects:
        o.select_set(o is obj)
    assert bpy.ops.advgfx.polygonize(target_error=2e-4) == {"FINISHED"}
    report = reports.get(obj, "polygonize")
    assert report["surface_error_max"] <= 2e-4 and report["refine_capped"] is None
    assert report["splits"] > 0 and report["V"] == report["base_vertices"] + report["splits"]
    assert report["target_error"] == pytest.approx(2e-4) and report["cells"] > 0
    assert report["closed"] and report["manifold"] and report["oriented"]
    assert report["components"] == 5
    out = _read(bpy.data.objects[report["output_object"]])
    inv = invariants(out.positions, out.offsets, out.corners)
    assert inv.boundary_loops == 0 and inv.components == 5 and inv.euler == report["euler"]
    # out is in object space of the source, as the field
    again = mesh_distance(_field(obj), out.positions, _triangles(out), report["cell_size"])
    assert again["max_abs"] <= 1.25 * report["surface_error_max_abs"]
    uniform = polygonize(_field(obj), target_error=2e-4, refine=False)
    assert report["V"] < len(uniform.positions)


def _read(obj):
    from advanced_graphics_toolkit.addon import bridge

    return bridge.read_object(obj)


def test_empty_and_nan_inputs_create_nothing(blender):
    import bpy

    mb = bpy.data.metaballs.new("Cancel")
    for radius, negative in ((1.0, False), (1.5, True)):
        el = mb.elements.new()
        el.radius, el.use_negative = radius, negative
    obj = bpy.data.objects.new("Cancel", mb)
    bpy.context.scene.collection.objects.link(obj)
    obj.select_set(True)
    before = set(bpy.data.objects.keys()), len(bpy.data.meshes)
    with pytest.raises(RuntimeError, match="empty"):
        bpy.ops.advgfx.polygonize(resolution=0.1)
    obj.data.elements[1].use_negative = False
    obj.matrix_world[0][3] = float("nan")
    with pytest.raises(RuntimeError, match="NaN"):
        bpy.ops.advgfx.polygonize(resolution=0.1)
    assert (set(bpy.data.objects.keys()), len(bpy.data.meshes)) == before


def test_point_cloud_sources(blender):
    import bpy
    from advanced_graphics_toolkit.operators.metaballs import polygonize_report

    mesh = bpy.data.meshes.new("pts")
    mesh.vertices.add(2)
    mesh.vertices.foreach_set("co", np.array([0, 0, 0, 10, 0, 0], np.float32))
    attr = mesh.attributes.new("radius", "FLOAT", "POINT")
    attr.data.foreach_set("value", np.array([2.0, 1.0], np.float32))
    obj = bpy.data.objects.new("pts", mesh)
    bpy.context.scene.collection.objects.link(obj)
    report = polygonize_report(obj, resolution=0.1)
    assert report["components"] == 2 and report["euler"] == 4


def test_poll_says_why(blender):
    import bpy

    assert not bpy.ops.advgfx.polygonize.poll()


def test_cli_metaballs_subcommand(blender, tmp_path):
    import bpy

    _scene(resolution=0.2)
    path = tmp_path / "meta.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    out = tmp_path / "out.blend"
    proc = subprocess.run([sys.executable, str(CLI), "metaballs", str(path), "--resolution", "0.2",
                           "--force", "blender", "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    assert len(lines) == 1
    r = lines[0]
    assert {"surface_error_max", "surface_error_mean", "cells", "components", "V", "E", "F",
            "euler", "time_s"} <= set(r)
    assert r["components"] == 5 and r["op"] == "polygonize" and out.is_file()
    assert "splits" not in r  # the resolution path does not refine
    proc = subprocess.run([sys.executable, str(CLI), "metaballs", str(path), "--target-error",
                           "2e-4", "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout.splitlines()[-1])
    assert r["surface_error_max"] <= 2e-4 and r["splits"] > 0 and r["refine_capped"] is None
    bad = subprocess.run([sys.executable, str(CLI), "metaballs", str(path), "--target-error", "1e-4",
                          "--resolution", "0.1"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2


@pytest.mark.parametrize("damage", ["dropped", "flipped"])
def test_a_broken_face_is_reported(blender, monkeypatch, damage):
    """The closed/oriented/manifold figures check the mesh written, not the polygonizer's
    promise: a polygonization with one face removed (open) or turned over (misoriented) is
    reported so, and the mesh read back from Blender agrees (its boundary loops, orientation)."""
    import bpy
    from dataclasses import replace

    from advanced_graphics_toolkit.addon.geometry.mesh.invariants import invariants
    from advanced_graphics_toolkit.operators import metaballs as ops

    real = ops.polygonize

    def broken(*args, **kwargs):
        p = real(*args, **kwargs)
        tri = p.corners.reshape(-1, 3).copy()
        if damage == "dropped":
            tri = tri[1:]
        else:
            tri[0] = tri[0, ::-1]
        return replace(p, corners=tri.ravel(), offsets=np.arange(0, tri.size + 1, 3))

    monkeypatch.setattr(ops, "polygonize", broken)
    mb = bpy.data.metaballs.new("One")
    mb.elements.new().radius = 1.0
    obj = bpy.data.objects.new("One", mb)
    bpy.context.scene.collection.objects.link(obj)
    report = ops.polygonize_report(obj, resolution=0.2)
    out = bpy.data.objects[report["output_object"]]
    written = invariants(*(lambda a: (a.positions, a.offsets, a.corners))(_read(out)))
    if damage == "dropped":
        assert not report["closed"] and written.boundary_loops == 1
        assert report["F"] == len(out.data.polygons)
    else:
        assert report["closed"] and not report["oriented"] and not written.oriented
