"""``advgfx.bake_ao`` where the object's relations matter (issue #20): parenting (the bake is in
world space), the evaluated surface on request (modifiers, shape key mix) and its refusal when
the vertices cannot hold it."""

import numpy as np
import pytest

import artist_scene as scene

pytestmark = pytest.mark.bpy


def _floor(bpy, z=-1.0):
    scene.object_mode(bpy)
    bpy.ops.mesh.primitive_plane_add(size=20, location=(0, 0, z))
    return bpy.context.object


def _ao(obj):
    return scene.read(obj.data.attributes["ao"].data, "value", 1)


def _bake(bpy, obj, **options):
    scene.only(bpy, obj)
    assert bpy.ops.advgfx.bake_ao(samples=16, occluders="SCENE", seed=3, **options) == {"FINISHED"}
    return _ao(obj)


def test_a_parented_object_is_baked_where_it_stands(blender):
    import bpy

    _floor(bpy)
    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.location, parent.rotation_euler = (6.0, 0.0, 0.5), (0.0, 0.0, 0.7)
    child = scene.cube(bpy, "Child")
    child.parent = parent  # the world matrix is now the parent's: lifted 0.5 off the floor
    bpy.context.view_layer.update()
    parented = _bake(bpy, child)
    world = child.matrix_world.copy()
    child.parent = None
    child.matrix_world = world  # the same place without the parent: the same bake
    bpy.context.view_layer.update()
    np.testing.assert_allclose(_bake(bpy, child), parented, atol=1e-6)
    # where the child would stand without its parent (its own matrix: on the floor) differs
    grounded = scene.cube(bpy, "Grounded", location=(-6.0, 0.0, 0.0))
    assert np.abs(parented - _bake(bpy, grounded)).max() > 0.2


def test_with_modifiers_bakes_the_shape_key_mix(blender):
    import bpy

    _floor(bpy)
    keyed = scene.add_shape_keys(scene.cube(bpy, "Keyed"))
    keyed.data.shape_keys.key_blocks["Up"].value = 1.0
    keyed.data.shape_keys.key_blocks["Up"].vertex_group = ""  # the whole cube lifted by 0.5
    lifted = scene.cube(bpy, "Lifted", location=(0.0, 0.0, 0.5))
    base = _bake(bpy, keyed)
    evaluated = _bake(bpy, keyed, use_modifiers=True)
    np.testing.assert_allclose(evaluated, _bake(bpy, lifted), atol=1e-6)
    assert np.abs(evaluated - base).max() > 0.2
    from advanced_graphics_toolkit.addon import reports

    assert reports.get(keyed, "bake_ao")["use_modifiers"] is True
    assert len(scene.key_positions(keyed.data)) == 3  # the keys themselves untouched


def test_with_modifiers_that_change_the_vertices_is_refused(blender):
    import bpy

    obj = scene.cube(bpy)
    obj.modifiers.new("Sub", "SUBSURF")
    with pytest.raises(RuntimeError, match=r"change its vertex count \(8 -> 26\)"):
        bpy.ops.advgfx.bake_ao(samples=4, use_modifiers=True)
    assert "ao" not in obj.data.attributes


def test_image_target_bakes_the_evaluated_mesh_where_it_stands(blender, tmp_path):
    """The image target always bakes what renders, in world space: a keyed cube (its 'Up' key
    lifting it by 0.5) under a parent gives the texels of a plain cube standing where that
    puts it (same seed: the same rays through the same texels)."""
    import bpy

    def texels(obj):
        scene.only(bpy, obj)
        assert bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=16, samples=8, occluders="SCENE", seed=3,
                                      use_material=False, image_path=str(tmp_path) + "/") == {"FINISHED"}
        px = np.empty(16 * 16 * 4, np.float32)
        bpy.data.images[f"{obj.name}_AO"].pixels.foreach_get(px)
        obj.hide_set(True)  # out of the next bake's scene
        return px.reshape(16, 16, 4)[..., 0]

    floor = _floor(bpy)
    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.location, parent.rotation_euler = (0.0, 0.0, 0.2), (0.0, 0.0, 0.7)
    keyed = scene.add_shape_keys(scene.cube(bpy, "Keyed"))
    keyed.data.shape_keys.key_blocks["Up"].value = 1.0
    keyed.data.shape_keys.key_blocks["Up"].vertex_group = ""
    keyed.parent = parent
    bpy.context.view_layer.update()
    got = texels(keyed)
    plain = scene.cube(bpy, "Plain")
    plain.matrix_world = keyed.matrix_world
    plain.location.z += 0.5  # the key's lift
    bpy.context.view_layer.update()
    np.testing.assert_allclose(got, texels(plain), atol=1e-6)
    grounded = scene.cube(bpy, "Grounded")  # where it would stand without parent and key
    assert np.abs(got - texels(grounded)).max() > 0.1
    assert floor.visible_get()
