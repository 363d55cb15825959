"""Shape keys and Edit Mode flags through :func:`refine_mesh` (bpy-free)."""

import numpy as np

import meshes
from addon.geometry.mesh.arrays import MeshArrays, ShapeKey
from addon.geometry.subdivision.catmull_clark import catmull_clark_refinement
from addon.geometry.subdivision.transfer import refine_mesh


def _cube_arrays(flags=None, keys=()):
    V, offsets, corners = meshes.cube()
    return MeshArrays(V, offsets, corners, shape_keys=list(keys), flags=flags or {})


def test_keys_go_through_the_positions_operator_with_the_limit():
    V, _, _ = meshes.cube()
    keys = [ShapeKey("Basis", V, {"value": 0.0}), ShapeKey("Up", V + [0, 0, 1], {"relative_key": "Basis"})]
    arrays = _cube_arrays(keys=keys)
    for limit in (False, True):
        ref = catmull_clark_refinement(8, arrays.offsets, arrays.corners, 2, limit=limit)
        refined, _, _ = refine_mesh(arrays, ref, limit=limit)
        basis, up = refined.shape_keys
        np.testing.assert_allclose(basis.positions, refined.positions, atol=1e-12)
        np.testing.assert_allclose(up.positions - basis.positions, np.tile([0, 0, 1.0], (len(up.positions), 1)),
                                   atol=1e-12)  # affine invariance: a relative key stays relative
        assert (up.name, up.settings) == ("Up", {"relative_key": "Basis"})


def test_flags_follow_the_parent_faces():
    n_faces = 6
    select_face = np.zeros(n_faces, bool)
    select_face[0] = True
    hide_face = np.zeros(n_faces, bool)
    hide_face[1] = True
    arrays = _cube_arrays(flags={"select_face": select_face, "hide_face": hide_face})
    ref = catmull_clark_refinement(8, arrays.offsets, arrays.corners, 1)
    refined, _, _ = refine_mesh(arrays, ref)
    f = refined.flags
    assert f["select_face"].sum() == 4 and f["select_vert"].sum() == 9 and f["select_edge"].sum() == 12
    assert f["hide_face"].sum() == 4 and f["hide_vert"].sum() == 1 and f["hide_edge"].sum() == 4
    assert np.array_equal(f["select_face"], select_face[ref.face_parent])
    assert refine_mesh(_cube_arrays(), ref)[0].flags == {}


def test_flags_of_a_mesh_selected_whole():
    # every face selected (Edit Mode's usual state): every child face, vertex and edge is, as
    # counted on the refined cube (6 * 4^2 faces, 98 vertices, 192 edges), and nothing hidden
    arrays = _cube_arrays(flags={"select_face": np.ones(6, bool), "hide_face": np.zeros(6, bool)})
    ref = catmull_clark_refinement(8, arrays.offsets, arrays.corners, 2)
    f = refine_mesh(arrays, ref)[0].flags
    assert f["select_face"].sum() == 96 and f["select_vert"].sum() == 98 and f["select_edge"].sum() == 192
    assert not any(f[k].any() for k in ("hide_face", "hide_vert", "hide_edge"))
    # one face hidden: the general rule again (its children hidden and unselected)
    arrays.flags["hide_face"][2] = True
    f = refine_mesh(arrays, ref)[0].flags
    assert f["hide_face"].sum() == 16 and f["select_face"].sum() == 80
