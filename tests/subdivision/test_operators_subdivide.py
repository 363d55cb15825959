"""``advgfx.subdivide`` and ``advgfx.py subdivide`` in background Blender, against Blender's own
Subdivision Surface modifier through Blender data (float32)."""

import numpy as np
import pytest

import meshes
from test_cli import COMMON, run

pytestmark = pytest.mark.bpy


def positions(mesh):
    out = np.zeros(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", out)
    return out.reshape(-1, 3).astype(np.float64)


def modifier_result(obj, levels, boundary="ALL"):
    import bpy

    mod = obj.modifiers.new("ref", "SUBSURF")
    mod.levels = mod.render_levels = levels
    mod.use_limit_surface = False
    mod.boundary_smooth = boundary
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    P = positions(mesh)
    uv = np.zeros(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers.active.uv.foreach_get("vector", uv) if mesh.uv_layers else None
    counts = (len(mesh.vertices), len(mesh.edges), len(mesh.polygons))
    ev.to_mesh_clear()
    obj.modifiers.remove(mod)
    return P, counts


@pytest.mark.parametrize("levels", [1, 2])
def test_matches_blender_modifier_with_creases(blender, levels):
    import bpy

    bpy.ops.mesh.primitive_monkey_add()
    obj = bpy.context.object
    crease = obj.data.attributes.new("crease_edge", "FLOAT", "EDGE")
    vals = np.zeros(len(obj.data.edges), np.float32)
    vals[::7] = 0.6
    vals[::11] = 1.0
    crease.data.foreach_set("value", vals)
    ref_P, ref_counts = modifier_result(obj, levels)
    assert bpy.ops.advgfx.subdivide(levels=levels) == {"FINISHED"}
    m = obj.data
    assert (len(m.vertices), len(m.edges), len(m.polygons)) == ref_counts
    P = positions(m)
    diag = np.linalg.norm(np.ptp(ref_P, axis=0))
    # Blender numbers edge points in its own edge order; match points by nearest neighbour
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(ref_P).query(P)
    back, _ = cKDTree(P).query(ref_P)
    assert max(dist.max(), back.max()) < 1e-5 * diag


def test_attributes_carried_and_materials_inherited(blender):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.object
    m = obj.data
    for name in ("red", "blue"):
        m.materials.append(bpy.data.materials.new(name))
    mi = np.array([0, 1, 0, 1, 0, 1], np.int32)
    m.attributes["material_index"].data.foreach_set("value", mi) if "material_index" in m.attributes else \
        m.attributes.new("material_index", "INT", "FACE").data.foreach_set("value", mi)
    w = m.attributes.new("weight", "FLOAT", "POINT")
    w.data.foreach_set("value", np.arange(8, dtype=np.float32))
    m.attributes.new("flag", "INT", "CORNER")
    # integer corner data is not carried (edge and integer point data are): refused by default,
    # nothing changed
    with pytest.raises(RuntimeError, match=r"flag \(corner int\) cannot be carried.*Drop Attributes"):
        bpy.ops.advgfx.subdivide(levels=2)
    assert obj.data == m and len(m.polygons) == 6 and "flag" in m.attributes
    bpy.ops.advgfx.subdivide(levels=2, drop_attributes=True)  # the user opts in
    m = obj.data
    assert len(m.polygons) == 96 and [mat.name for mat in m.materials] == ["red", "blue"]
    out = np.zeros(96, np.int32)
    m.attributes["material_index"].data.foreach_get("value", out)
    assert np.bincount(out).tolist() == [48, 48]
    weights = np.zeros(len(m.vertices), np.float32)
    m.attributes["weight"].data.foreach_get("value", weights)
    assert 0 < weights.min() and weights.max() < 7  # smoothed, inside the original range
    assert "UVMap" in m.uv_layers and len(m.uv_layers["UVMap"].uv) == len(m.loops)
    r = reports.get(obj, "subdivide")
    assert r["dropped_attributes"] == ["flag"] and r["euler"] == r["euler_in"] == 2
    assert 0 < r["limit_error"] < 0.1


def test_uv_seams_stay_seams(blender):
    import bpy

    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8)
    obj = bpy.context.object
    bpy.ops.advgfx.subdivide(levels=1)
    uv = np.zeros(len(obj.data.loops) * 2, np.float32)
    obj.data.uv_layers.active.uv.foreach_get("vector", uv)
    uv = uv.reshape(-1, 2)
    # the sphere's seam sits at u = 0 / u = 1: both sides keep their own values
    assert np.isclose(uv[:, 0], 0, atol=1e-6).any() and np.isclose(uv[:, 0], 1, atol=1e-6).any()


def test_doo_sabin_counts_and_limit_surface(blender):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.subdivision.doo_sabin import doo_sabin_weights

    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.object
    before = bridge.read_object(obj)
    bpy.ops.advgfx.subdivide(scheme="DOO_SABIN", levels=1)
    m = obj.data
    assert (len(m.vertices), len(m.edges), len(m.polygons)) == (24, 48, 6 + 12 + 8)
    assert reports.get(obj, "subdivide")["dropped_attributes"] == []
    # UVs carried (the cube's map has seams): every F-face corner is the Doo-Sabin average
    # of its parent face's corner UVs, in float32
    after = bridge.read_object(obj)
    uv0, uv1 = before.attributes["UVMap"].values, after.attributes["UVMap"].values
    assert after.active_uv == "UVMap" and len(uv1) == len(m.loops)
    for f in range(6):
        a, b = before.offsets[f], before.offsets[f + 1]
        w = doo_sabin_weights(b - a)
        expected = [w[(np.arange(b - a) - j) % (b - a)] @ uv0[a:b] for j in range(b - a)]
        np.testing.assert_allclose(uv1[after.offsets[f]:after.offsets[f + 1]], expected, atol=1e-6)
    bpy.ops.mesh.primitive_torus_add(location=(5, 0, 0))
    torus = bpy.context.object
    for o in bpy.context.scene.objects:
        o.select_set(o is torus)
    P0 = positions(torus.data)
    bpy.ops.advgfx.subdivide(levels=1, limit=True)
    r = reports.get(torus, "subdivide")
    assert r["limit_error"] == 0 and 1e-4 < r["limit_offset"] < 1e-2
    # limit points of a torus of radii 1, 0.25 lie close to the smooth torus
    P = positions(torus.data)  # object space
    rho = np.hypot(np.hypot(P[:, 0], P[:, 1]) - 1.0, P[:, 2])
    assert np.abs(rho - 0.25).max() < 0.02 and len(P0) < len(P)


@pytest.mark.parametrize("scheme", ["LOOP", "BUTTERFLY"])
def test_triangle_schemes_through_blender_match_kernel(blender, scheme):
    import bpy
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.subdivision.butterfly import butterfly
    from advanced_graphics_toolkit.addon.geometry.subdivision.loop import loop

    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2)
    obj = bpy.context.object
    a = bridge.read_object(obj)
    kernel = loop if scheme == "LOOP" else butterfly
    V, offsets, corners, _ = kernel(a.positions, a.offsets, a.corners, levels=2)
    assert bpy.ops.advgfx.subdivide(scheme=scheme, levels=2) == {"FINISHED"}
    b = bridge.read_object(obj)
    assert np.array_equal(b.offsets, offsets) and np.array_equal(b.corners, corners)
    assert np.abs(b.positions - V).max() < 1e-6  # float32 storage
    if scheme == "BUTTERFLY":  # interpolating: the original vertices stay where they were
        assert np.array_equal(b.positions[:len(a.positions)], a.positions)
    assert "UVMap" in obj.data.uv_layers and len(obj.data.uv_layers["UVMap"].uv) == len(obj.data.loops)


def test_bad_input_leaves_mesh_untouched(blender):
    import bpy

    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.object
    obj.data.vertices[0].co.x = float("nan")
    mesh = obj.data
    with pytest.raises(RuntimeError, match="NaN"):
        bpy.ops.advgfx.subdivide(levels=1)
    assert obj.data is mesh and len(mesh.polygons) == 6
    obj.data.vertices[0].co.x = 0
    mesh.vertices.add(1)
    mesh.edges.add(1)
    mesh.edges[-1].vertices = (0, 8)
    with pytest.raises(RuntimeError, match="loose edges"):
        bpy.ops.advgfx.subdivide(levels=1)
    assert obj.data is mesh and len(mesh.polygons) == 6


def test_loop_refuses_loose_edges_and_counts_euler_from_blenders_edges(blender):
    """Loop reads which edges are loose from Blender's corner edges (no topology of its own
    input): a wire edge is refused, the mesh left as it was; without it the report's
    ``euler_in`` is the icosphere's 2 (igl's edge count as the oracle)."""
    import bpy
    import igl
    from advanced_graphics_toolkit.addon import reports

    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2)
    obj = bpy.context.object
    mesh = obj.data
    F = np.array([p.vertices[:] for p in mesh.polygons])
    n = len(mesh.vertices)
    assert bpy.ops.advgfx.subdivide(scheme="LOOP", levels=1) == {"FINISHED"}
    assert reports.get(obj, "subdivide")["euler_in"] == n - len(igl.edges(F)) + len(F) == 2
    mesh = obj.data
    mesh.vertices.add(1)
    mesh.edges.add(1)
    mesh.edges[-1].vertices = (0, len(mesh.vertices) - 1)
    faces = len(mesh.polygons)
    with pytest.raises(RuntimeError, match="1 loose edges"):
        bpy.ops.advgfx.subdivide(scheme="LOOP", levels=1)
    assert obj.data is mesh and len(mesh.polygons) == faces


def test_cli_subdivide(tmp_path):
    torus = meshes.OPENSUBDIV / "catmark_torus.obj"
    out = tmp_path / "torus2.obj"
    code, lines, err = run("subdivide", "--scheme", "catmull-clark", "--levels", "2", torus, "-o", out)
    assert code == 0, err
    (line,) = lines
    assert COMMON | {"scheme", "levels", "limit_error"} <= set(line)
    assert (line["F"], line["euler"], line["levels"]) == (32 * 16, 0, 2)
    code, lines, err = run("invariants", out)
    assert lines[0]["F"] == 512 and lines[0]["genus"] == [1]
    code, lines, err = run("subdivide", "--scheme", "doo-sabin", "--levels", "1", torus)
    assert code == 0 and lines[0]["limit_error"] is None
    code, _, err = run("subdivide", "--scheme", "doo-sabin", "--limit", torus)
    assert code == 2 and "Catmull-Clark and Loop only" in err
    ico = tmp_path / "ico.obj"
    # its OBJ normals import as custom normals and sharp edges: the sharp edges are carried, the
    # custom normals dropped as Blender's Subdivision Surface modifier drops them, and named
    source = meshes.OPENSUBDIV / "loop_icosahedron.obj"
    code, lines, err = run("subdivide", "--scheme", "loop", "--levels", "1", source, "-o", ico)
    assert code == 0, err
    # (Blender 4.2's OBJ importer makes no custom normals)
    assert set(lines[0]["dropped_attributes"]) <= {"custom_normal"}
    for args, field in ((("--scheme", "loop", "--beta", "warren"), "limit_error"),
                        (("--scheme", "butterfly", "--rules", "classic"), "level_change")):
        code, lines, err = run("subdivide", *args, "--levels", "2", ico)
        assert code == 0, err
        assert lines[0]["F"] == 80 * 16 and lines[0]["euler"] == 2 and 0 < lines[0][field] < 0.1
    code, _, err = run("subdivide", "--scheme", "loop", torus)
    assert code == 2 and "triangles" in err
    code, lines, err = run("subdivide", "--scheme", "loop", "--triangulate", torus)
    assert code == 0 and lines[0]["F"] == 32 * 2 * 4


def test_error_figures_can_be_skipped_and_change_nothing_else(blender):
    """``error_figures=False`` leaves the report's figures empty and the mesh exactly as with them;
    the phases of ``time_s`` add up to it."""
    import bpy
    from advanced_graphics_toolkit.addon import reports

    results = []
    for figures in (True, False):
        bpy.ops.mesh.primitive_cube_add()
        obj = bpy.context.object
        bpy.ops.advgfx.subdivide(levels=2, error_figures=figures)
        r = reports.get(obj, "subdivide")
        uv = np.zeros(len(obj.data.loops) * 2, np.float32)
        obj.data.uv_layers.active.uv.foreach_get("vector", uv)
        results.append((positions(obj.data), uv, r))
        bpy.data.objects.remove(obj)
    (P1, uv1, r1), (P2, uv2, r2) = results
    assert np.array_equal(P1, P2) and np.array_equal(uv1, uv2)
    assert 0 < r1["limit_error"] < 0.1 and r2["limit_error"] is None
    assert set(r1["phase_s"]) == {"read", "refine", "apply", "error", "write"}
    assert sum(r1["phase_s"].values()) <= r1["time_s"] * 1.001 + 1e-6
