"""``advgfx.check_invariants`` and registration, in background Blender."""

import pytest

pytestmark = pytest.mark.bpy


def test_check_invariants_operator_reports_and_leaves_mesh_alone(blender):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    bpy.ops.mesh.primitive_torus_add()
    torus = bpy.context.object
    bpy.ops.mesh.primitive_cube_add(location=(5, 0, 0))
    cube = bpy.context.object
    torus.select_set(True)
    before = [tuple(v.co) for v in cube.data.vertices]
    assert bpy.ops.advgfx.check_invariants() == {"FINISHED"}
    assert reports.get(torus, "invariants")["genus"] == [1]
    r = reports.get(cube, "invariants")
    assert (r["V"], r["E"], r["F"], r["euler"]) == (8, 12, 6, 2)
    assert [tuple(v.co) for v in cube.data.vertices] == before


def test_operator_refuses_empty_and_nan_meshes(blender):
    import bpy

    empty = bpy.data.objects.new("empty_mesh", bpy.data.meshes.new("empty_mesh"))
    bpy.context.scene.collection.objects.link(empty)
    bpy.ops.mesh.primitive_cube_add()
    nan = bpy.context.object
    nan.data.vertices[0].co.x = float("nan")
    for obj, message in ((empty, "empty"), (nan, "NaN")):
        for o in bpy.context.scene.objects:
            o.select_set(o is obj)
        bpy.context.view_layer.objects.active = obj
        # an ERROR report surfaces as RuntimeError when operators are called from Python
        with pytest.raises(RuntimeError, match=message):
            bpy.ops.advgfx.check_invariants()
    assert nan.data.vertices[0].co.x != nan.data.vertices[0].co.x  # still NaN: untouched


def test_poll_says_why(blender):
    import bpy

    assert not bpy.ops.advgfx.check_invariants.poll()


def test_unregister_leaves_nothing_behind(blender):
    import bpy

    pkg = blender
    assert hasattr(bpy.types, "ADVGFX_PT_invariants")

    def ours(fn):
        return "advanced_graphics_toolkit" in getattr(fn, "__module__", "")

    def handlers():
        return [h for name in dir(bpy.app.handlers) if not name.startswith("_")
                for h in (getattr(bpy.app.handlers, name) if isinstance(getattr(bpy.app.handlers, name), list) else [])
                if ours(h)]

    registered = handlers()
    assert registered, "expected the shader batch cache's depsgraph handler while registered"
    pkg.unregister()
    assert [n for n in dir(bpy.types) if n.startswith("ADVGFX")] == []
    assert dir(bpy.ops.advgfx) == [] or not [n for n in dir(bpy.ops.advgfx) if not n.startswith("_")]
    assert handlers() == []
    for owner in (bpy.types.Object, bpy.types.Scene, bpy.types.Mesh, bpy.types.WindowManager):
        assert not [p for p in dir(owner) if p.startswith("advgfx")], owner
    pkg.register()  # the fixture unregisters again
