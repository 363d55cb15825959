"""The geometry-node groups, evaluated through the depsgraph in background Blender, against the
Python kernels: Chaikin point for point, the heat map colour for colour, shatter's rigid
motions and the blobs' topology."""

import numpy as np
import pytest

from addon.geometry.colormap import diverging_colors, symmetric_limit
from addon.geometry.mesh.invariants import invariants
from addon.geometry.mesh.volume import volume, volume_centroid
import meshes

pytestmark = pytest.mark.bpy


# -- helpers ------------------------------------------------------------------------------------
def link(bpy, obj):
    bpy.context.scene.collection.objects.link(obj)
    return obj


def add_curve(bpy, name, splines):
    """A curve object from ``[(kind, points (k, 3), cyclic, radius (k,) or None), ...]``."""
    curve = bpy.data.curves.new(name, "CURVE")
    curve.dimensions = "3D"
    for kind, P, cyclic, radius in splines:
        spline = curve.splines.new(kind)
        points = spline.bezier_points if kind == "BEZIER" else spline.points
        points.add(len(P) - 1)
        co = P if kind == "BEZIER" else np.c_[P, np.ones(len(P))]
        points.foreach_set("co", co.astype(np.float32).ravel())
        if radius is not None:
            points.foreach_set("radius", radius.astype(np.float32))
        spline.use_cyclic_u = cyclic
    return link(bpy, bpy.data.objects.new(name, curve))


def add_mesh(bpy, name, V, offsets, corners, collection=None):
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.mesh.arrays import MeshArrays

    return bridge.new_object(MeshArrays(np.asarray(V, float), offsets, corners, name=name), name=name,
                             collection=collection)


def add_points(bpy, name, centers):
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(centers))
    mesh.vertices.foreach_set("co", np.asarray(centers, np.float32).ravel())
    return link(bpy, bpy.data.objects.new(name, mesh))


def with_group(obj, group, **values):
    from advanced_graphics_toolkit.node_groups import _build

    modifier = obj.modifiers.new(group.name, "NODES")
    modifier.node_group = group
    # keyword arguments name the inputs: keep_end_points -> "Keep End Points"
    _build.set_modifier_inputs(modifier, {k.replace("_", " ").title(): v for k, v in values.items()})
    return modifier


def evaluated_curves(bpy, obj):
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.node_groups import _compat

    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    with _compat.evaluated_geometry(obj, depsgraph) as geometry:
        positions, offsets, cyclic, attributes = bridge.read_curves(geometry.curves)
    radius = attributes["radius"].values if "radius" in attributes else None
    return positions, offsets, cyclic, radius


def evaluated_mesh(bpy, obj):
    from advanced_graphics_toolkit.addon import bridge

    bpy.context.evaluated_depsgraph_get().update()
    return bridge.read_object(obj, evaluated=True)


def splines_of(bpy, obj):
    from advanced_graphics_toolkit.addon import bridge

    splines = bridge.read_splines(obj.data)
    P = np.concatenate([s["co"][:, :3] for s in splines])
    offsets = np.concatenate([[0], np.cumsum([len(s["co"]) for s in splines])])
    return P, offsets, np.array([s["cyclic"] for s in splines]), np.concatenate([s["radius"] for s in splines])


# -- Chaikin ------------------------------------------------------------------------------------
CASES = {
    "open": [("POLY", 6, False)],
    "closed": [("POLY", 5, True)],
    "two-points": [("POLY", 2, False)],
    "mixed": [("POLY", 4, False), ("POLY", 7, True), ("NURBS", 5, False), ("BEZIER", 4, True), ("POLY", 3, False)],
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("iterations,ratio,keep", [(1, 0.25, True), (3, 0.25, True), (2, 0.3, False),
                                                   (0, 0.25, True), (4, 0.5, True)])
def test_chaikin_group_matches_operator_point_for_point(blender, case, iterations, ratio, keep):
    import bpy
    from advanced_graphics_toolkit.node_groups import chaikin_curve
    from advanced_graphics_toolkit.operators.chaikin import ChaikinSettings, chaikin_report

    rng = np.random.default_rng(len(case) + iterations)
    splines = [(kind, rng.normal(size=(k, 3)) * 3, cyclic, rng.uniform(0.2, 2.0, k))
               for kind, k, cyclic in CASES[case]]
    live = add_curve(bpy, "Live", splines)
    with_group(live, chaikin_curve.build(), iterations=iterations, ratio=ratio, keep_end_points=keep)
    P, offsets, cyclic, radius = evaluated_curves(bpy, live)

    baked = add_curve(bpy, "Baked", splines)
    chaikin_report(baked, ChaikinSettings(iterations, ratio, keep))
    ref_P, ref_offsets, ref_cyclic, ref_radius = splines_of(bpy, baked)

    assert offsets.tolist() == ref_offsets.tolist()
    assert cyclic.tolist() == ref_cyclic.tolist()
    assert np.abs(P - ref_P).max() < 1e-6 * max(1.0, np.abs(ref_P).max())
    assert np.abs(radius - ref_radius).max() < 1e-6 * ref_radius.max()


def test_chaikin_group_on_curves_object(blender):
    import bpy
    from advanced_graphics_toolkit.addon.geometry.subdivision.polylines import chaikin_polylines_operator
    from advanced_graphics_toolkit.node_groups import _compat, chaikin_curve

    P = np.random.default_rng(2).normal(size=(12, 3))
    sizes, closed = [4, 5, 3], np.array([False, True, True])
    curves = bpy.data.hair_curves.new("Live")
    curves.add_curves(sizes)
    curves.position_data.foreach_set("vector", P.astype(np.float32).ravel())
    curves.attributes.new("cyclic", "BOOLEAN", "CURVE").data.foreach_set("value", closed)
    live = link(bpy, bpy.data.objects.new("Live", curves))
    with_group(live, chaikin_curve.build(), iterations=3, ratio=0.2)
    out, offsets, cyclic, _ = evaluated_curves(bpy, live)
    # the kernel of advgfx.chaikin as the reference (the operator on Curves objects is
    # test_operators_chaikin's; writing Curves back needs Curves.resize_curves, Blender 4.3+)
    S, ref_offsets = chaikin_polylines_operator(np.r_[0, np.cumsum(sizes)], closed, levels=3, ratio=0.2)
    assert offsets.tolist() == ref_offsets.tolist() and cyclic.tolist() == closed.tolist()
    assert np.abs(out - S @ P).max() < 1e-6
    # nothing of the per-level bookkeeping is left on the output, named or anonymous
    with _compat.evaluated_geometry(live, bpy.context.evaluated_depsgraph_get()) as geometry:
        names = {a.name for a in geometry.curves.attributes}
    assert names == {"position", "curve_type", "cyclic", "radius"}, names


def test_chaikin_group_limit_is_the_quadratic_bspline(blender):
    """Kernel-independent check: at ratio 1/4, 6 levels put every point within ~4^-6 of the limit."""
    import bpy
    from advanced_graphics_toolkit.addon.geometry.subdivision.polylines import chaikin_limit_error
    from advanced_graphics_toolkit.node_groups import chaikin_curve

    P = np.random.default_rng(5).normal(size=(6, 3))
    errors = []
    for levels in (2, 4, 6):
        obj = add_curve(bpy, f"L{levels}", [("POLY", P, True, None)])
        with_group(obj, chaikin_curve.build(), iterations=levels)
        Q, offsets, cyclic, _ = evaluated_curves(bpy, obj)
        errors.append(chaikin_limit_error(Q, offsets, cyclic))
    # the distance to the limit falls by 4 per level
    assert errors[0] / errors[1] > 12 and errors[1] / errors[2] > 12


# -- heat map -----------------------------------------------------------------------------------
@pytest.mark.parametrize("center,limit", [(0.0, 1.0), (0.5, 1.5), (-1.0, 0.25)])
def test_heat_map_colours_match_the_cpu_map(blender, center, limit):
    import bpy
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.mesh.arrays import Attribute
    from advanced_graphics_toolkit.node_groups import heat_map

    V, offsets, corners = meshes.icosphere(2)
    obj = add_mesh(bpy, "Ico", V, offsets, corners)
    values = 3.0 * V[:, 2] + V[:, 0]
    bridge.set_attributes(obj.data, {"field": Attribute("POINT", "FLOAT", values)})
    with_group(obj, heat_map.build(), attribute="field", center=center, limit=limit)
    out = evaluated_mesh(bpy, obj)
    colors = out.attributes[heat_map.COLOR_ATTRIBUTE]
    assert colors.domain == "POINT" and colors.data_type == "FLOAT_COLOR"
    expected = diverging_colors(values - center, limit)
    assert np.abs(colors.values - expected).max() < 1e-6
    # the range is really exercised: saturated blue, saturated red and in-between colours
    assert (expected[:, 2] == 1).any() and (expected[:, 0] == 1).any() and (expected[:, 1] < 1).sum() > 10


def test_heat_map_material_and_missing_attribute(blender):
    import bpy
    from advanced_graphics_toolkit.node_groups import heat_map

    V, offsets, corners = meshes.cube()
    obj = add_mesh(bpy, "Cube", V, offsets, corners)
    with_group(obj, heat_map.build(), attribute="no_such_attribute")
    out = evaluated_mesh(bpy, obj)
    assert np.allclose(out.attributes[heat_map.COLOR_ATTRIBUTE].values, 1.0)  # missing reads 0: white
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = obj.evaluated_get(depsgraph).to_mesh()
    try:
        assert [m.name for m in mesh.materials] == [heat_map.MATERIAL]
    finally:
        obj.evaluated_get(depsgraph).to_mesh_clear()
    material = bpy.data.materials[heat_map.MATERIAL]
    attr_nodes = [n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeAttribute"]
    assert [n.attribute_name for n in attr_nodes] == [heat_map.COLOR_ATTRIBUTE]
    bsdf = next(n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    assert bsdf.inputs["Base Color"].links[0].from_node == attr_nodes[0]


def test_heat_map_operator_sets_range_and_solid_view_colour(blender):
    import bpy
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.mesh.arrays import Attribute
    from advanced_graphics_toolkit.node_groups import heat_map

    V, offsets, corners = meshes.torus(16, 8)
    obj = add_mesh(bpy, "Torus", V, offsets, corners)
    values = np.sin(3 * V[:, 0]) * 5
    bridge.set_attributes(obj.data, {"ao_like": Attribute("POINT", "FLOAT", values)})
    for o in bpy.context.scene.objects:
        o.select_set(o is obj)
    assert bpy.ops.advgfx.add_node_group(group="HEAT_MAP", attribute="ao_like") == {"FINISHED"}
    out = evaluated_mesh(bpy, obj)
    # the range is the toolkit's robust symmetric one, and the live colours are the active ones
    limit = symmetric_limit(values.astype(np.float32))
    assert np.abs(out.attributes[heat_map.COLOR_ATTRIBUTE].values - diverging_colors(values, limit)).max() < 1e-6
    assert out.active_color == heat_map.COLOR_ATTRIBUTE
    views = [s for a in bpy.context.screen.areas for s in a.spaces if s.type == "VIEW_3D"]
    assert all(v.shading.color_type == "VERTEX" for v in views if v.shading.type == "SOLID")


# -- shatter ------------------------------------------------------------------------------------
def shard_scene(bpy):
    collection = bpy.data.collections.new("Shards")
    bpy.context.scene.collection.children.link(collection)
    parts = []
    for i, (scale, shift) in enumerate([(1.0, (0, 0, 0)), (0.5, (2, 0, 0)), (0.7, (0, 3, 1)), (0.3, (-2, -1, 0.5))]):
        V, offsets, corners = meshes.icosphere(1, radius=scale) if i % 2 else meshes.cube()
        V = V * (1 if i % 2 else scale) + np.array(shift, float)
        parts.append((V, offsets, corners))
        add_mesh(bpy, f"shard{i}", V, offsets, corners, collection)
    host = link(bpy, bpy.data.objects.new("Host", bpy.data.meshes.new("Host")))
    return collection, parts, host


def split_shards(out):
    from advanced_graphics_toolkit.node_groups.shatter import SHARD_ATTRIBUTE

    ids = out.attributes[SHARD_ATTRIBUTE].values
    face_ids = ids[out.corners[out.offsets[:-1]]]
    for k in range(ids.max() + 1):
        verts = np.flatnonzero(ids == k)
        remap = np.full(len(ids), -1)
        remap[verts] = np.arange(len(verts))
        faces = np.flatnonzero(face_ids == k)
        sizes = np.diff(out.offsets)[faces]
        corners = np.concatenate([out.corners[out.offsets[f]:out.offsets[f + 1]] for f in faces])
        yield out.positions[verts], np.concatenate([[0], np.cumsum(sizes)]), remap[corners]


@pytest.mark.parametrize("rotation", [0.0, 0.9])
def test_shatter_moves_shards_rigidly_by_the_expected_offsets(blender, rotation):
    import bpy
    from advanced_graphics_toolkit.node_groups import shatter

    collection, parts, host = shard_scene(bpy)
    impact, factor, falloff = np.array([0.2, 0.1, -0.3]), 0.8, 2.0
    with_group(host, shatter.build(), shards=collection, impact=tuple(impact), factor=factor,
               falloff=falloff, rotation=rotation, seed=3)
    out = evaluated_mesh(bpy, host)
    got = list(split_shards(out))
    assert len(got) == len(parts)
    moved_rigidly = []
    for (V0, o0, c0), (V1, o1, c1) in zip(parts, got):
        assert len(V1) == len(V0)
        c = V0.mean(axis=0)
        d = np.linalg.norm(c - impact)
        offset = factor * (c - impact) / (1 + (d / falloff) ** 2)
        assert np.abs(V1.mean(axis=0) - (c + offset)).max() < 1e-5
        vol0 = volume(V0, o0, c0)
        vol1, _ = volume_centroid(V1, o1, c1)
        assert abs(vol1 - vol0) < 1e-5 * abs(vol0)
        # pairwise distances are kept (a rigid motion); without rotation it is a translation
        D0 = np.linalg.norm(V0[:, None] - V0[None], axis=2)
        D1 = np.linalg.norm(V1[:, None] - V1[None], axis=2)
        assert np.abs(D1 - D0).max() < 1e-5
        moved_rigidly.append(np.abs((V1 - V1.mean(0)) - (V0 - c)).max())
    if rotation:
        assert min(moved_rigidly) > 1e-2
    else:
        assert max(moved_rigidly) < 1e-5


def test_shatter_falloff_zero_is_a_plain_exploded_view_and_seed_matters(blender):
    import bpy
    from advanced_graphics_toolkit.node_groups import shatter

    collection, parts, host = shard_scene(bpy)
    modifier = with_group(host, shatter.build(), shards=collection, factor=1.0, falloff=0.0, rotation=1.0, seed=1)
    first = evaluated_mesh(bpy, host).positions
    for (V0, _, _), (V1, _, _) in zip(parts, split_shards(evaluated_mesh(bpy, host))):
        assert np.abs(V1.mean(0) - 2 * V0.mean(0)).max() < 1e-5  # impact at the origin, factor 1
    from advanced_graphics_toolkit.node_groups import _build

    _build.set_modifier_inputs(modifier, {"Seed": 2})
    assert np.abs(evaluated_mesh(bpy, host).positions - first).max() > 1e-2


# -- blobs --------------------------------------------------------------------------------------
@pytest.mark.parametrize("centers,euler,components", [
    ([[0, 0, 0]], 2, 1),
    ([[0, 0, 0], [6, 0, 0]], 4, 2),
    ([[0, 0, 0], [1.2, 0, 0]], 2, 1),  # overlapping balls merge into one blob
])
def test_blobs_closed_with_expected_euler_characteristic(blender, centers, euler, components):
    import bpy
    from advanced_graphics_toolkit.node_groups import blobs

    obj = add_points(bpy, "Centres", centers)
    with_group(obj, blobs.build(), radius=1.0, voxel_size=0.1)
    out = evaluated_mesh(bpy, obj)
    inv = invariants(out.positions, out.offsets, out.corners)
    assert inv.boundary_loops == 0 and inv.manifold and inv.oriented
    assert inv.euler == euler and inv.components == components
    assert inv.genus == [0] * components
    if components == 2:
        # each ball's volume is near 4/3 pi r^3 (the voxel surface sits within a voxel of it)
        assert abs(volume(out.positions, out.offsets, out.corners) / 2 - 4 / 3 * np.pi) < 0.15


# -- building, re-registration, files -----------------------------------------------------------
def test_building_twice_yields_one_group_and_versions_rebuild_in_place(blender):
    import bpy
    from advanced_graphics_toolkit import node_groups
    from advanced_graphics_toolkit.node_groups import _build, chaikin_curve

    first = node_groups.build_all()
    second = node_groups.build_all()
    assert all(first[k] == second[k] for k in first)
    names = [g.name for g in bpy.data.node_groups]
    assert sorted(names) == sorted(g.name for g in first.values()) and not any("." in n for n in names)
    assert len(bpy.data.materials) == 1

    group = first["CHAIKIN"]
    n_nodes = len(group.nodes)
    curve = add_curve(bpy, "Curve", [("POLY", np.eye(3), False, None)])
    with_group(curve, group, iterations=1)
    group[_build.VERSION_KEY] = chaikin_curve.VERSION - 1  # an older toolkit's group
    group.nodes.new("GeometryNodeSetPosition")
    rebuilt = chaikin_curve.build()
    assert rebuilt == group and len(group.nodes) == n_nodes
    assert _build.version_of(group) == chaikin_curve.VERSION
    # the modifier still uses the rebuilt group and keeps its values (1 level, not the default 2):
    # the rebuild keeps the interface sockets' identifiers
    assert curve.modifiers[0].node_group == group
    assert len(evaluated_curves(bpy, curve)[0]) == 6

    group[_build.VERSION_KEY] = chaikin_curve.VERSION + 1  # a newer toolkit's: never downgraded
    assert chaikin_curve.build() == group and _build.version_of(group) == chaikin_curve.VERSION + 1

    blender.unregister()
    blender.register()
    node_groups.build_all()
    assert len(bpy.data.node_groups) == 4


def test_saved_file_reloads_and_reevaluates(blender, tmp_path):
    import bpy
    from advanced_graphics_toolkit import node_groups
    from advanced_graphics_toolkit.node_groups import blobs, chaikin_curve, heat_map

    P = np.random.default_rng(3).normal(size=(5, 3))
    curve = add_curve(bpy, "Curve", [("POLY", P, False, None)])
    with_group(curve, chaikin_curve.build(), iterations=3)
    before_curve = evaluated_curves(bpy, curve)[0]
    V, offsets, corners = meshes.cube()
    cube = add_mesh(bpy, "Cube", V, offsets, corners)
    with_group(cube, heat_map.build(), attribute="position")  # a vector read as float: its length
    before_colors = evaluated_mesh(bpy, cube).attributes[heat_map.COLOR_ATTRIBUTE].values
    balls = add_points(bpy, "Balls", [[0, 0, 0], [5, 0, 0]])
    with_group(balls, blobs.build(), voxel_size=0.2)
    before_blobs = evaluated_mesh(bpy, balls).n_verts

    path = tmp_path / "groups.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert len(bpy.data.node_groups) == 3
    after_curve = evaluated_curves(bpy, bpy.data.objects["Curve"])[0]
    assert after_curve.shape == (40, 3) and np.array_equal(after_curve, before_curve)
    assert np.array_equal(evaluated_mesh(bpy, bpy.data.objects["Cube"]).attributes[heat_map.COLOR_ATTRIBUTE].values,
                          before_colors)
    out = evaluated_mesh(bpy, bpy.data.objects["Balls"])
    assert out.n_verts == before_blobs and invariants(out.positions, out.offsets, out.corners).euler == 4
    # building after the reload reuses the file's groups
    node_groups.build_all()
    assert len(bpy.data.node_groups) == 4 and "AG Chaikin Curve.001" not in bpy.data.node_groups


def test_rebuild_keeps_matching_sockets_and_their_modifier_values(blender):
    import bpy
    from advanced_graphics_toolkit.node_groups import _build

    def v1(t):
        t.input("Geometry", "NodeSocketGeometry")
        t.input("Amount", "NodeSocketFloat", 1.0)
        t.input("Gone", "NodeSocketInt")
        t.output("Geometry", "NodeSocketGeometry")
        t.link(t.out(t.group_input, "Geometry"), t.group_output.inputs["Geometry"])

    def v2(t):
        t.input("Geometry", "NodeSocketGeometry")
        t.input("New", "NodeSocketBool", True)
        t.input("Amount", "NodeSocketFloat", 2.0)
        t.output("Geometry", "NodeSocketGeometry")
        t.link(t.out(t.group_input, "Geometry"), t.group_output.inputs["Geometry"])

    group = _build.ensure_group("AG Test", 1, v1)
    ids = _build.input_identifiers(group)
    obj = link(bpy, bpy.data.objects.new("Host", bpy.data.meshes.new("Host")))
    modifier = with_group(obj, group, amount=7.0)
    assert _build.ensure_group("AG Test", 2, v2) == group
    new_ids = _build.input_identifiers(group)
    assert list(new_ids) == ["Geometry", "New", "Amount"]
    assert new_ids["Amount"] == ids["Amount"] and _build.get_modifier_input(modifier, "Amount") == 7.0
    assert [g.name for g in bpy.data.node_groups] == ["AG Test"]


# -- the compatibility layer --------------------------------------------------------------------
def test_builtin_sockets_are_picked_by_type_and_position(blender):
    import bpy
    from advanced_graphics_toolkit.node_groups import _build, _compat

    tree = bpy.data.node_groups.new("Probe", "GeometryNodeTree")
    t = _build.Tree(tree)
    compare = t.node("FunctionNodeCompare", data_type="INT", operation="EQUAL")
    a, b = _compat.pick(compare.inputs, "INT", 0), _compat.pick(compare.inputs, "INT", -1)
    assert (a.name, b.name) == ("A", "B") and a.enabled and b.enabled
    volume = t.node("GeometryNodePointsToVolume", menus=[("resolution_mode", "VOXEL_SIZE", "Size")])
    # Radius is the last float whether 4.x hides Voxel Amount or 5.x shows it
    assert _compat.pick(volume.inputs, "VALUE", -1).name == "Radius"
    assert _compat.pick(volume.inputs, "VALUE", 1).name == "Voxel Size"
    with pytest.raises(KeyError, match="INT"):
        _compat.pick(compare.inputs, "INT", 2)
    with pytest.raises(TypeError, match="type, position"):
        t.inp(compare, "A")  # names are for the group's own interface only


def test_evaluated_geometry_of_a_curve_object_leaves_nothing_behind(blender):
    import bpy
    from advanced_graphics_toolkit.node_groups import chaikin_curve

    curve = add_curve(bpy, "Curve", [("POLY", np.eye(3), False, None)])
    with_group(curve, chaikin_curve.build(), iterations=1)
    before = (len(bpy.data.objects), len(bpy.data.node_groups), len(bpy.data.hair_curves))
    assert len(evaluated_curves(bpy, curve)[0]) == 6
    assert (len(bpy.data.objects), len(bpy.data.node_groups), len(bpy.data.hair_curves)) == before
