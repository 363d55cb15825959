"""``advgfx.bake_radiosity`` in an artist's scene (issue #20): from Edit Mode (the unflushed edit
is baked), in world space under a parent, the evaluated surface on request, linked duplicates
baked once and library meshes refused. The oracle is the closed form of a point light over a
grey plane: L = rho I cos(theta) / (pi d^2) with I = P / (4 pi), as in test_radiosity_operator."""

import math

import numpy as np
import pytest

import artist_scene as scene
from artist_scene import MOVE

pytestmark = pytest.mark.bpy

POWER, RHO = 100.0, 0.5
LAMP = np.array([0.0, 0.0, 1.0])


def _grey_plane(bpy, name="Plane"):
    scene.object_mode(bpy)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=5, y_subdivisions=5, size=2)
    plane = bpy.context.object
    plane.name = plane.data.name = name
    mat = bpy.data.materials.get("grey") or bpy.data.materials.new("grey")
    if mat.node_tree is None:
        mat.use_nodes = True
    mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (RHO, RHO, RHO, 1)
    plane.data.materials.append(mat)
    return plane


def _lamp(bpy, location=LAMP):
    light = bpy.data.objects.new("lamp", bpy.data.lights.new("lamp", "POINT"))
    light.data.energy, light.data.shadow_soft_size = POWER, 0.0
    light.location = tuple(location)
    bpy.context.scene.collection.objects.link(light)
    return light


def _exact(world, normal, lamp=LAMP):
    """Outgoing radiance at world points ``world`` (n, 3) of a plane with unit ``normal``."""
    d = lamp - world
    r = np.linalg.norm(d, axis=1)
    cos = d @ normal / r
    return RHO * POWER / (4 * math.pi) * cos / r**2 / math.pi


def _radiance(obj):
    attr = obj.data.color_attributes["radiosity"]
    return scene.read(attr.data, "color", 4)[:, :3].astype(np.float64)


def _world(obj):
    M = np.array(obj.matrix_world)
    return scene.positions(obj.data) @ M[:3, :3].T + M[:3, 3], M[:3, :3] @ [0, 0, 1]


def _bake(bpy, **options):
    assert bpy.ops.advgfx.bake_radiosity(samples=16, seed=1, **options) == {"FINISHED"}


def _report(obj):
    from advanced_graphics_toolkit.addon import reports

    return reports.get(obj, "bake_radiosity")


def test_from_edit_mode_the_edited_plane_is_baked(blender):
    import bpy

    plane = _grey_plane(bpy)
    _lamp(bpy)
    moved = scene.positions(plane.data) + MOVE
    scene.enter_edit_mode(bpy, plane)
    _bake(bpy)
    assert plane.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_allclose(scene.positions(plane.data), moved, atol=1e-6)
    exact = _exact(moved, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(_radiance(plane), np.repeat(exact[:, None], 3, 1), rtol=5e-4)
    report = _report(plane)
    assert report["edit_mode"] is True and report["scope"] == "the whole mesh"
    assert scene.flags(plane.data)["select_face"].sum() == 1  # the face selection kept


def test_a_parented_plane_is_baked_in_world_space(blender):
    import bpy

    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.location, parent.rotation_euler = (3.0, -2.0, -0.5), (0.3, 0.0, 0.8)
    plane = _grey_plane(bpy)
    plane.parent = parent
    _lamp(bpy, location=(3.0, -2.0, 0.6))
    bpy.context.view_layer.update()
    scene.only(bpy, plane)
    _bake(bpy)
    world, normal = _world(plane)
    exact = _exact(world, normal, lamp=np.array([3.0, -2.0, 0.6]))
    np.testing.assert_allclose(_radiance(plane), np.repeat(exact[:, None], 3, 1), rtol=5e-4)
    # the image target (the evaluated mesh) too: the texels of the same plane unparented where
    # the parent puts it, and not those of the plane where it would stand without the parent
    images = {}
    for case in ("parented", "unparented", "own matrix"):
        if case == "unparented":
            world_matrix = plane.matrix_world.copy()
            plane.parent = None
            plane.matrix_world = world_matrix
        elif case == "own matrix":
            plane.matrix_world = np.eye(4).T.tolist()
        bpy.context.view_layer.update()
        _bake(bpy, target="IMAGE", image_size=16)
        px = np.empty(16 * 16 * 4, np.float32)
        bpy.data.images["Plane_radiosity"].pixels.foreach_get(px)
        images[case] = px.reshape(16, 16, 4)[..., 0]
    np.testing.assert_allclose(images["parented"], images["unparented"], rtol=1e-5, atol=1e-7)
    assert np.abs(images["parented"] - images["own matrix"]).max() > 0.1 * images["parented"].max()


def test_with_modifiers_bakes_the_shape_key_mix_and_refuses_new_vertices(blender):
    import bpy

    plane = _grey_plane(bpy)
    _lamp(bpy)
    plane.shape_key_add(name="Basis", from_mix=False)
    up = plane.shape_key_add(name="Up", from_mix=False)
    co = scene.read(up.data, "co", 3)
    up.data.foreach_set("co", (co + [0, 0, 0.5]).astype(np.float32).ravel())
    up.value = 1.0
    keys = scene.key_positions(plane.data)
    base = scene.positions(plane.data)
    normal = np.array([0.0, 0.0, 1.0])
    _bake(bpy)  # the mesh as stored: the Basis
    np.testing.assert_allclose(_radiance(plane)[:, 0], _exact(base, normal), rtol=5e-4)
    _bake(bpy, use_modifiers=True)  # what renders: lifted by the key
    np.testing.assert_allclose(_radiance(plane)[:, 0], _exact(base + [0, 0, 0.5], normal), rtol=5e-4)
    assert _report(plane)["use_modifiers"] is True
    after = scene.key_positions(plane.data)
    assert list(after) == list(keys) and all(np.array_equal(after[k], keys[k]) for k in keys)
    before = _radiance(plane)
    plane.modifiers.new("Sub", "SUBSURF")
    with pytest.raises(RuntimeError, match=r"change its vertex count \(36 -> 121\)"):
        bpy.ops.advgfx.bake_radiosity(samples=4, use_modifiers=True)
    np.testing.assert_array_equal(_radiance(plane), before)


@pytest.mark.parametrize("target", ["VERTEX", "IMAGE"])
def test_linked_duplicates_are_baked_once_by_the_active_one(blender, target):
    import bpy

    a = _grey_plane(bpy, "A")
    b = scene.linked_duplicate(bpy, a, offset=(0.0, 0.0, 0.0))
    b.location = (6.0, 0.0, 0.0)  # far from the lamp: its own bake would be much darker
    _lamp(bpy)
    scene.only(bpy, a, b)  # both selected, A active
    _bake(bpy, target=target, image_size=16)
    assert a.data == b.data and a.data.users == 2
    ra, rb = _report(a), _report(b)
    assert ra["shared_with"] == ["A.001"] and rb["shared_with"] == ["A"] and rb["data"] == "A"
    assert ra["receivers"] == 1 and ra["time_s"] == rb["time_s"]
    if target == "IMAGE":
        assert "A_radiosity" in bpy.data.images and "A.001_radiosity" not in bpy.data.images
        return
    world, normal = _world(a)
    np.testing.assert_allclose(_radiance(a)[:, 0], _exact(world, normal), rtol=5e-4)  # A's placement


def test_library_mesh_is_refused_untouched(blender, tmp_path):
    import bpy

    obj = scene.library_object(bpy, tmp_path)
    names = sorted(a.name for a in obj.data.attributes)
    for target in ("VERTEX", "IMAGE"):
        with pytest.raises(RuntimeError, match="linked from .*library.blend"):
            bpy.ops.advgfx.bake_radiosity(samples=4, target=target, image_size=16)
    assert sorted(a.name for a in obj.data.attributes) == names
    assert not any(i.name.startswith("LibCube") for i in bpy.data.images)


def test_cli_bakes_linked_duplicates_once(blender, tmp_path):
    import bpy

    from test_cli import run

    a = _grey_plane(bpy, "A")
    b = scene.linked_duplicate(bpy, a, offset=(6.0, 0.0, 0.0))
    _lamp(bpy)
    path, out = tmp_path / "pair.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    code, lines, err = run("bake-radiosity", "--samples", "8", path, "-o", out)
    assert code == 0, err
    assert [(r["object"], r["shared_with"], r["receivers"]) for r in lines] == [("A", ["A.001"], 1),
                                                                              ("A.001", ["A"], 1)]
    bpy.ops.wm.open_mainfile(filepath=str(out))
    a, b = bpy.data.objects["A"], bpy.data.objects["A.001"]
    assert a.data == b.data and a.data.users == 2
    world, normal = _world(a)
    np.testing.assert_allclose(_radiance(a)[:, 0], _exact(world, normal), rtol=5e-4)  # A's bake, by name


def _nan_vertex(mesh, index=3):
    co = scene.positions(mesh)
    co[index] = np.nan
    mesh.vertices.foreach_set("co", co.astype(np.float32).ravel())


def test_a_mesh_with_nan_vertices_is_refused_by_name_untouched(blender):
    """A receiver with a NaN vertex: refused with what is wrong and where, nothing written; the
    same mesh as another mesh of the scene is left out of the bake (it failed the bake of the
    selected one, under that one's name), and the report and its summary say so; an empty mesh
    takes part in nothing, unnamed (it failed the bake too)."""
    import bpy

    from advanced_graphics_toolkit.operators.radiosity import summary

    plane = _grey_plane(bpy)
    _nan_vertex(plane.data)
    _lamp(bpy)
    scene.only(bpy, plane)
    with pytest.raises(RuntimeError, match=r"mesh 'Plane': 1 vertices have NaN or infinite coordinates "
                                           r"\(first: vertex 3\)"):
        _bake(bpy)
    assert "radiosity" not in plane.data.color_attributes and _report(plane) is None
    good = _grey_plane(bpy, "Good")
    good.location = (0, 0, -0.5)
    empty = bpy.data.objects.new("Empty", bpy.data.meshes.new("Empty"))  # reflects nothing: not named
    bpy.context.scene.collection.objects.link(empty)
    scene.only(bpy, good)
    _bake(bpy, others="REFLECTORS")
    report = _report(good)
    assert list(report["left_out"]) == ["Plane"] and "NaN" in report["left_out"]["Plane"]
    assert "left out: the evaluated mesh 'Plane': 1 vertices have NaN" in summary(report)
    assert "radiosity" not in plane.data.color_attributes
