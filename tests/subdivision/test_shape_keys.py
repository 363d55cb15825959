"""Shape keys through ``advgfx.subdivide`` (every key block refined by the operator that refines
the positions) and left untouched by every other family (issue #20)."""

import numpy as np
import pytest

import artist_scene as scene

pytestmark = pytest.mark.bpy

SCHEMES = [("CATMULL_CLARK", {}), ("CATMULL_CLARK", {"limit": True}), ("DOO_SABIN", {}),
           ("LOOP", {"triangulate": True}), ("BUTTERFLY", {"triangulate": True})]


def _block_settings(mesh):
    return [(b.name, b.relative_key.name, round(b.value, 6), b.slider_min, b.slider_max, b.vertex_group, b.mute)
            for b in mesh.shape_keys.key_blocks]


def _kernel_refinement(obj, scheme, options):
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.operators.subdivide import SubdivideSettings, refine

    arrays = bridge.read_mesh(obj.data)
    settings = SubdivideSettings(scheme=scheme, levels=2, **options)
    return refine(arrays, settings)[0], settings.limit


@pytest.mark.parametrize("scheme,options", SCHEMES)
def test_every_key_is_refined_by_the_positions_operator(blender, scheme, options):
    import bpy

    obj = scene.add_shape_keys(scene.cube(bpy))
    keys = scene.key_positions(obj.data)
    settings = _block_settings(obj.data)
    ref, limit = _kernel_refinement(obj, scheme, options)
    assert bpy.ops.advgfx.subdivide(scheme=scheme, levels=2, **options) == {"FINISHED"}
    mesh = obj.data
    assert _block_settings(mesh) == settings  # names, order, relative keys, values, ranges, groups
    assert mesh.shape_keys.reference_key.name == "Basis" and mesh.shape_keys.use_relative
    after = scene.key_positions(mesh)
    for name, co in keys.items():
        np.testing.assert_allclose(after[name], ref.apply(co, limit=limit), atol=1e-5)
    np.testing.assert_allclose(after["Basis"], scene.positions(mesh), atol=1e-6)
    # relative keys stay relative: 'Up' is still the Basis lifted by 0.5 everywhere
    np.testing.assert_allclose(after["Up"] - after["Basis"], np.tile([0, 0, 0.5], (len(mesh.vertices), 1)),
                               atol=1e-5)
    from advanced_graphics_toolkit.addon import reports

    assert reports.get(obj, "subdivide")["shape_keys"] == ["Basis", "Up", "Twist"]
    assert "top" in obj.vertex_groups


def test_key_drivers_survive(blender):
    import bpy

    obj = scene.add_shape_keys(scene.cube(bpy))
    fcurve = obj.data.shape_keys.key_blocks["Up"].driver_add("value")
    fcurve.driver.expression = "0.25"
    bpy.ops.advgfx.subdivide(levels=1)
    drivers = obj.data.shape_keys.animation_data.drivers
    assert [d.data_path for d in drivers] == ['key_blocks["Up"].value']
    assert drivers[0].driver.expression == "0.25"


def test_keys_refined_from_edit_mode(blender):
    import bpy

    obj = scene.add_shape_keys(scene.cube(bpy))
    obj.active_shape_key_index = 1
    scene.enter_edit_mode(bpy, obj)
    assert bpy.ops.advgfx.subdivide(levels=1) == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    keys = scene.key_positions(obj.data)
    assert list(keys) == ["Basis", "Up", "Twist"] and len(keys["Up"]) == 26


@pytest.mark.parametrize("op,kwargs", [
    ("curvature", {}), ("bake_ao", {"samples": 4, "occluders": "SELF"}),
    ("bake_ao", {"samples": 4, "occluders": "SELF", "use_modifiers": True}),
    ("bake_ao", {"samples": 4, "occluders": "SELF", "target": "IMAGE", "image_size": 16}),
    ("bake_radiosity", {"samples": 4}), ("bake_radiosity", {"samples": 4, "use_modifiers": True}),
    ("bake_radiosity", {"samples": 4, "target": "IMAGE", "image_size": 16}),
    ("check_invariants", {}), ("add_node_group", {"group": "HEAT_MAP"}),
    ("assign_shader", {"shader": "GOOCH"})])
def test_other_families_leave_the_keys_as_they_were(blender, tmp_path, op, kwargs):
    import bpy

    if kwargs.get("target") == "IMAGE" and op == "bake_ao":
        kwargs = dict(kwargs, image_path=str(tmp_path) + "/")
    obj = scene.add_shape_keys(scene.cube(bpy))
    keys, settings = scene.key_positions(obj.data), _block_settings(obj.data)
    assert getattr(bpy.ops.advgfx, op)(**kwargs) == {"FINISHED"}
    after = scene.key_positions(obj.data)
    assert list(after) == list(keys) and _block_settings(obj.data) == settings
    for name in keys:
        np.testing.assert_array_equal(after[name], keys[name])


def test_fracture_leaves_the_keys_on_the_original(blender):
    import bpy

    from advanced_graphics_toolkit.operators.fracture import voronoi

    if not voronoi.have_manifold():
        pytest.skip("manifold3d missing")
    obj = scene.add_shape_keys(scene.cube(bpy))
    keys = scene.key_positions(obj.data)
    assert bpy.ops.advgfx.voronoi_fracture(count=3) == {"FINISHED"}
    after = scene.key_positions(obj.data)
    assert all(np.array_equal(after[n], keys[n]) for n in keys)


def test_chaikin_on_a_keyed_mesh_is_refused_untouched(blender):
    """Chaikin on a mesh refines its loose edge chains: a mesh with keys is refused as a curve is."""
    import bpy

    mesh = bpy.data.meshes.new("Chain")
    mesh.from_pydata([(0, 0, 0), (1, 0, 1), (2, 0, 0), (3, 0, 1)], [(0, 1), (1, 2), (2, 3)], [])
    obj = bpy.data.objects.new("Chain", mesh)
    bpy.context.scene.collection.objects.link(obj)
    scene.add_shape_keys(obj)
    keys = scene.key_positions(obj.data)
    scene.only(bpy, obj)
    with pytest.raises(RuntimeError, match="shape keys.*Basis, Up, Twist"):
        bpy.ops.advgfx.chaikin()
    after = scene.key_positions(obj.data)
    assert len(obj.data.vertices) == 4 and all(np.array_equal(after[k], keys[k]) for k in keys)


def test_chaikin_refuses_keys_it_cannot_carry(blender):
    import bpy

    obj, _ = scene.poly_curve(bpy, "Keyed", 4)
    obj.shape_key_add(name="Basis")
    obj.shape_key_add(name="Bend")
    scene.only(bpy, obj)
    with pytest.raises(RuntimeError, match="shape keys.*Basis, Bend"):
        bpy.ops.advgfx.chaikin()
    assert len(obj.data.splines[0].points) == 4 and len(obj.data.shape_keys.key_blocks) == 2
