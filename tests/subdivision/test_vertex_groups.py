"""Vertex groups: the bulk bridge path (geometry nodes) against the per-vertex API, the
membership rule of ``refine_vertex_groups``, and subdivision through the operator, checked
against the kernel and, through positions, against Blender's Subdivision Surface modifier.

Blender's modifier is not an oracle for the weights themselves: it interpolates vertex groups
bilinearly (an original vertex keeps its weight, an edge point gets the mean of its edge's two
weights) instead of by the Catmull-Clark stencil, which is what our operator applies to every
point attribute as the issue asks. ``test_blender_modifier_interpolates_groups_bilinearly``
pins that difference down. What *is* checked against Blender: weights that are an affine
function of the positions must stay that function of Blender's subdivided positions.
"""

import numpy as np
import pytest

from addon.geometry.subdivision.catmull_clark import catmull_clark_refinement
from addon.geometry.mesh.topology import faces_from_lists
from addon.geometry.subdivision.transfer import refine_vertex_groups


def groups_per_vertex(obj, mesh=None):
    """(names, weights, membership) through ``vertices[i].groups`` (the slow reference)."""
    mesh = mesh or obj.data
    names = [g.name for g in obj.vertex_groups]
    W = np.zeros((len(mesh.vertices), len(names)))
    M = np.zeros(W.shape, dtype=bool)
    for v in mesh.vertices:
        for e in v.groups:
            W[v.index, e.group] = e.weight
            M[v.index, e.group] = True
    return names, W, M


def fill_groups(obj, names, W, M):
    """Set groups through the per-vertex API (one ``add`` per member)."""
    for k, name in enumerate(names):
        group = obj.vertex_groups.new(name=name)
        for i in np.flatnonzero(M[:, k]):
            group.add([int(i)], float(W[i, k]), "REPLACE")


def random_groups(n, g, seed=0):
    rng = np.random.default_rng(seed)
    W = rng.random((n, g)).astype(np.float32).astype(np.float64)
    M = rng.random((n, g)) < 0.6
    M[:, 0] = True
    W[M & (rng.random((n, g)) < 0.1)] = 0.0  # members with weight 0
    W[~M] = 0.0
    return W, M


# -- kernel ---------------------------------------------------------------------------------
def test_membership_rule_and_weights():
    """A child is a member iff a parent member has a nonzero weight in its composed stencil;
    weights are the operator applied with non-members as 0; zero-weight members still pass
    membership on."""
    x, y = np.meshgrid(np.arange(7.0), np.arange(6.0))
    i = np.arange(6)[None, :] + 7 * np.arange(5)[:, None]
    off, cor = faces_from_lists(np.stack([i, i + 1, i + 8, i + 7], -1).reshape(-1, 4))
    n = 42
    ref = catmull_clark_refinement(n, off, cor, 2)
    S = ref.operator().toarray()
    W, M = random_groups(n, 3, seed=1)
    M[:, 2] = False
    M[[0, 20], 2] = True
    W[:, 2] = 0.0  # group 2: two members, both of weight 0
    W1, M1 = refine_vertex_groups(ref, W, M)
    np.testing.assert_allclose(W1, S @ W, atol=1e-12)
    np.testing.assert_array_equal(M1, (np.abs(S) @ M.astype(float)) > 0)
    assert M1[:, 2].sum() > 2 and not W1[:, 2].any()
    assert not W1[~M1].any()
    with pytest.raises(ValueError, match="NaN"):
        refine_vertex_groups(ref, np.full((n, 1), np.nan), np.ones((n, 1), bool))
    with pytest.raises(ValueError, match="rows"):
        refine_vertex_groups(ref, W[:-1], M[:-1])


# -- bridge ---------------------------------------------------------------------------------
@pytest.mark.bpy
def test_read_and_write_match_the_per_vertex_api(blender):
    import bpy
    from advanced_graphics_toolkit.addon import bridge

    bpy.ops.mesh.primitive_grid_add(x_subdivisions=20, y_subdivisions=15)
    obj = bpy.context.object
    n = len(obj.data.vertices)
    names = ["Root", "Arm.L", "weight 2"]
    W, M = random_groups(n, 3)
    fill_groups(obj, names, W, M)
    got = bridge.read_vertex_groups(obj)
    assert got[0] == names
    np.testing.assert_array_equal(got[1], W)
    np.testing.assert_array_equal(got[2], M)
    # the bmesh fallback agrees
    fb = bridge._read_vertex_groups_bmesh(obj.data, 3)
    np.testing.assert_array_equal(fb[0], W)
    np.testing.assert_array_equal(fb[1], M)
    # the object's own modifiers don't matter (its mesh is read), nor a group named like an
    # attribute (that takes the bmesh path)
    obj.modifiers.new("s", "SUBSURF")
    obj.vertex_groups.new(name="UVMap").add([3], 0.25, "REPLACE")
    got = bridge.read_vertex_groups(obj)
    assert got[0] == names + ["UVMap"] and got[1].shape == (n, 4)
    np.testing.assert_array_equal(got[1][:, :3], W)
    assert np.flatnonzero(got[2][:, 3]).tolist() == [3] and got[1][3, 3] == 0.25
    obj.vertex_groups.remove(obj.vertex_groups["UVMap"])
    assert bridge.read_vertex_groups(obj)[1].shape == (n, 3)

    # write into a copy without groups: same groups, mesh users and materials kept
    mat = bpy.data.materials.new("m")
    copy = bpy.data.objects.new("copy", obj.data.copy())
    bpy.context.scene.collection.objects.link(copy)
    copy.vertex_groups.clear()
    copy.data.materials.append(mat)
    other = bpy.data.objects.new("instance", copy.data)
    W2 = np.where(M, np.round(W * 0.5 + 0.25, 3), 0.0)
    bridge.write_vertex_groups(copy, names, W2, M, active="Arm.L")
    assert other.data is copy.data and copy.data.name.startswith("Grid")
    assert [m.name for m in copy.data.materials] == ["m"]
    assert not [a.name for a in copy.data.attributes if a.name.startswith("__advgfx")]
    assert copy.vertex_groups.active.name == "Arm.L"
    assert not [o for o in bpy.data.objects if o.name.startswith(".advgfx")]
    assert not [t for t in bpy.data.node_groups if t.name.startswith(".advgfx")]
    back = groups_per_vertex(copy)
    assert back[0] == names
    np.testing.assert_array_equal(back[1], W2.astype(np.float32))
    np.testing.assert_array_equal(back[2], M)

    # existing groups are emptied and refilled; a mesh with shape keys takes the bmesh path
    copy.shape_key_add(name="Basis")
    M3 = M.copy()
    M3[:, 1] = ~M[:, 1]
    bridge.write_vertex_groups(copy, ["Arm.L"], W2[:, 1:2] * 0 + 0.5, M3[:, 1:2])
    back = groups_per_vertex(copy)
    assert back[0] == names and copy.data.shape_keys is not None
    np.testing.assert_array_equal(back[2][:, 1], M3[:, 1])
    np.testing.assert_array_equal(back[1][:, 1], np.where(M3[:, 1], 0.5, 0.0))
    np.testing.assert_array_equal(back[1][:, 0], W2[:, 0].astype(np.float32))
    with pytest.raises(ValueError, match="must be"):
        bridge.write_vertex_groups(copy, ["x"], np.zeros((3, 1)), np.zeros((3, 1), bool))


# -- through the operator -------------------------------------------------------------------
def _cube_with_groups(bpy):
    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.object
    P = np.array([v.co[:] for v in obj.data.vertices])
    a = obj.vertex_groups.new(name="Top")
    a.add([int(i) for i in np.flatnonzero(P[:, 2] > 0)], 1.0, "REPLACE")
    a.add([0], 0.0, "REPLACE")  # a member of weight 0
    b = obj.vertex_groups.new(name="Gradient")
    for i in range(8):
        b.add([i], float(0.5 + 0.25 * P[i, 0] + 0.2 * P[i, 1] - 0.05 * P[i, 2]), "REPLACE")
    obj.vertex_groups.active_index = 0
    a.lock_weight = True
    return obj, P


@pytest.mark.bpy
@pytest.mark.parametrize("scheme", ["CATMULL_CLARK", "DOO_SABIN"])
def test_subdivide_keeps_vertex_groups(blender, scheme):
    import bpy
    from advanced_graphics_toolkit.addon import bridge, reports
    from advanced_graphics_toolkit.operators.subdivide import SubdivideSettings, refine

    obj, _ = _cube_with_groups(bpy)
    names, W, M = groups_per_vertex(obj)
    arrays = bridge.read_object(obj)
    ref, _ = refine(arrays, SubdivideSettings(scheme=scheme, levels=2))
    W_expected, M_expected = refine_vertex_groups(ref, W, M)
    assert bpy.ops.advgfx.subdivide(scheme=scheme, levels=2) == {"FINISHED"}
    got = groups_per_vertex(obj)
    assert got[0] == names == ["Top", "Gradient"]
    assert obj.vertex_groups.active.name == "Top" and obj.vertex_groups["Top"].lock_weight
    assert not obj.vertex_groups["Gradient"].lock_weight
    np.testing.assert_array_equal(got[2], M_expected)
    np.testing.assert_array_equal(got[1], W_expected.astype(np.float32))
    assert M_expected[:, 0].all()  # the zero-weight member at a corner spreads membership
    assert reports.get(obj, "subdivide")["vertex_groups"] == 2


@pytest.mark.bpy
def test_affine_weights_follow_blender_positions(blender):
    """Weights that are an affine function of the positions go through the same operator as
    the positions, so after subdivision they are that function of Blender's own subdivided
    positions (the Subdivision Surface modifier is the oracle for the operator)."""
    import bpy
    from scipy.spatial import cKDTree

    obj, P = _cube_with_groups(bpy)
    mod = obj.modifiers.new("ref", "SUBSURF")
    mod.levels = 2
    mod.use_limit_surface = False
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    ref_P = np.array([v.co[:] for v in mesh.vertices])
    ev.to_mesh_clear()
    obj.modifiers.remove(mod)
    assert bpy.ops.advgfx.subdivide(levels=2) == {"FINISHED"}
    _, W, M = groups_per_vertex(obj)
    ours = np.array([v.co[:] for v in obj.data.vertices])
    dist, match = cKDTree(ref_P).query(ours)
    assert dist.max() < 1e-5
    Q = ref_P[match]
    expected = 0.5 + 0.25 * Q[:, 0] + 0.2 * Q[:, 1] - 0.05 * Q[:, 2]
    assert M[:, 1].all() and np.abs(W[:, 1] - expected).max() < 1e-5


@pytest.mark.bpy
def test_blender_modifier_interpolates_groups_bilinearly(blender):
    """The documented difference: Blender's modifier keeps an original vertex's weight and
    gives an edge point the mean of its edge's weights (and leaves out children whose only
    contributions are zero weights); our operator smooths weights like positions."""
    import bpy

    obj, P = _cube_with_groups(bpy)
    names, W, M = groups_per_vertex(obj)
    mod = obj.modifiers.new("ref", "SUBSURF")
    mod.levels = 1
    mod.use_limit_surface = False
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    _, Wb, Mb = groups_per_vertex(ev, mesh)
    edges = np.array([e.vertices[:] for e in obj.data.edges])
    ev.to_mesh_clear()
    obj.modifiers.remove(mod)
    np.testing.assert_allclose(Wb[:8], W, atol=1e-7)  # original vertices keep their weights
    edge_pts = Wb[8:8 + len(edges)]
    np.testing.assert_allclose(np.sort(edge_pts[:, 1]), np.sort(W[edges, 1].mean(1)), atol=1e-6)
    assert not Mb[:, 0].all()  # children of zero-weight contributions only are left out
    bpy.ops.advgfx.subdivide(levels=1)
    _, Wo, _ = groups_per_vertex(obj)
    assert np.abs(Wo[:8] - W).max() > 0.05
