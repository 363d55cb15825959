"""``advgfx.add_node_group``: the groups as modifiers on the selected objects, and the panel."""

import numpy as np
import pytest

import meshes
from test_node_groups import add_curve, add_mesh, add_points, evaluated_mesh, link, shard_scene
from test_ui import draw

pytestmark = pytest.mark.bpy


def select(bpy, *objects):
    for o in bpy.context.scene.objects:
        o.select_set(o in objects)
    bpy.context.view_layer.objects.active = objects[0] if objects else None


def nodes_modifiers(obj):
    return [m for m in obj.modifiers if m.type == "NODES"]


def test_each_group_goes_on_its_objects_once(blender):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    curve = add_curve(bpy, "Curve", [("POLY", np.random.default_rng(0).normal(size=(5, 3)), False, None)])
    V, offsets, corners = meshes.cube()
    cube = add_mesh(bpy, "Cube", V, offsets, corners)
    balls = add_points(bpy, "Balls", [[0, 0, 0], [4, 0, 0]])
    for obj, group, name in ((curve, "CHAIKIN", "AG Chaikin Curve"), (cube, "HEAT_MAP", "AG Attribute Heat Map"),
                             (balls, "BLOBS", "AG Blobs")):
        select(bpy, obj)
        for _ in range(2):  # twice: still one modifier and one group
            assert bpy.ops.advgfx.add_node_group(group=group) == {"FINISHED"}
        (modifier,) = nodes_modifiers(obj)
        assert modifier.node_group.name == name
        report = reports.get(obj, "add_node_group")
        assert report["group"] == name and report["version"] >= 1 and report["modifier"] == modifier.name
    assert len(bpy.data.node_groups) == 3
    # counts in the report are of the evaluated result: Chaikin x2 doubles twice, blobs are two spheres
    assert reports.get(curve, "add_node_group")["V"] == 20
    blobs = reports.get(balls, "add_node_group")
    assert blobs["euler"] == 4 and blobs["F"] > 100


def test_wrong_object_types_are_refused_untouched(blender):
    import bpy

    V, offsets, corners = meshes.cube()
    cube = add_mesh(bpy, "Cube", V, offsets, corners)
    select(bpy, cube)
    with pytest.raises(RuntimeError, match="curve"):
        bpy.ops.advgfx.add_node_group(group="CHAIKIN")
    assert not cube.modifiers and not bpy.data.node_groups


def test_shatter_makes_one_exploded_object_of_the_shards_collection(blender):
    import bpy
    from advanced_graphics_toolkit.node_groups.shatter import SHARD_ATTRIBUTE

    collection, parts, host = shard_scene(bpy)
    bpy.data.objects.remove(host)
    shards = list(collection.objects)
    select(bpy, *shards[:2])
    before = set(bpy.data.objects)
    assert bpy.ops.advgfx.add_node_group(group="SHATTER") == {"FINISHED"}
    (new,) = set(bpy.data.objects) - before
    (modifier,) = nodes_modifiers(new)
    assert modifier.node_group.name == "AG Shatter"
    out = evaluated_mesh(bpy, new)
    assert out.n_verts == sum(len(V) for V, _, _ in parts)
    assert sorted(set(out.attributes[SHARD_ATTRIBUTE].values.tolist())) == list(range(len(parts)))
    assert all(not s.modifiers for s in shards)


def test_shatter_needs_a_collection(blender):
    import bpy

    V, offsets, corners = meshes.cube()
    loose = add_mesh(bpy, "Loose", V, offsets, corners)  # in the scene collection only
    select(bpy, loose)
    n = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="collection"):
        bpy.ops.advgfx.add_node_group(group="SHATTER")
    assert len(bpy.data.objects) == n


def test_panel_offers_every_group(blender):
    import bpy
    from advanced_graphics_toolkit.addon import ui

    (panel,) = [c for c in ui.classes if c.report_op == "add_node_group"]
    link(bpy, bpy.data.objects.new("Empty", None))
    log = draw(panel, bpy.context)
    texts = [kw.get("text") for name, _, kw in log if name == "operator"]
    assert texts == ["Chaikin Curve", "Attribute Heat Map", "Shatter", "Blobs"]


@pytest.mark.parametrize("engine", ["BLENDER_WORKBENCH", "CYCLES"])
def test_heat_map_shows_in_solid_and_rendered_views(blender, tmp_path, engine):
    """A ramp attribute renders blue on its negative side, white in the middle, red on the positive."""
    import addon_utils
    import bpy

    bpy.ops.mesh.primitive_grid_add(x_subdivisions=10, y_subdivisions=10, size=2)
    obj = bpy.context.object
    P = np.zeros(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", P)
    obj.data.attributes.new("ramp", "FLOAT", "POINT").data.foreach_set("value", P[0::3].copy())
    assert bpy.ops.advgfx.add_node_group(group="HEAT_MAP", attribute="ramp") == {"FINISHED"}
    bpy.ops.object.camera_add(location=(0, 0, 3))
    scene = bpy.context.scene
    scene.camera = bpy.context.object
    scene.render.engine = engine
    if engine == "CYCLES":
        addon_utils.enable("cycles")
        scene.cycles.samples = 4
        scene.cycles.device = "CPU"
    else:
        scene.display.shading.color_type = "VERTEX"  # Solid view's "Attribute" colours
        scene.display.shading.light = "FLAT"
    scene.world = bpy.data.worlds.new("light")
    if scene.world.node_tree is None:   # Blender < 5.0 (5.0 worlds always have nodes)
        scene.world.use_nodes = True
    scene.world.node_tree.nodes["Background"].inputs[1].default_value = 1.0
    scene.view_settings.view_transform = "Standard"
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.render.resolution_percentage = 100
    scene.render.filepath = str(tmp_path / f"{engine}.png")
    bpy.ops.render.render(write_still=True)
    px = np.array(bpy.data.images.load(scene.render.filepath).pixels[:]).reshape(16, 16, 4)
    left, middle, right = px[8, 1, :3], px[8, 8, :3], px[8, 14, :3]
    assert left[2] > 2 * left[0] and right[0] > 2 * right[2]       # blue ... red
    assert np.ptp(middle) < 0.1 * middle.max()                      # grey/white in between
