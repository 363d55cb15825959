"""Bridge round trips and the invariants operator, in background Blender."""

import numpy as np
import pytest

import meshes

pytestmark = pytest.mark.bpy

ALL_SHAPES = meshes.shared_obj_paths() + meshes.pymeshlab_sample_paths()


def _import(bpy, path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    axes = {"forward_axis": "Y", "up_axis": "Z"}
    if path.suffix == ".obj":
        bpy.ops.wm.obj_import(filepath=str(path), **axes)
    else:
        bpy.ops.wm.ply_import(filepath=str(path), **axes)
    return [o for o in bpy.data.objects if o.type == "MESH"]


def _same(a, b):
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.offsets, b.offsets) and np.array_equal(a.corners, b.corners)
    assert np.array_equal(a.edges, b.edges)
    assert sorted(a.attributes) == sorted(b.attributes)
    for name, attr in a.attributes.items():
        other = b.attributes[name]
        assert (attr.domain, attr.data_type) == (other.domain, other.data_type), name
        assert np.array_equal(attr.values, other.values), name
    assert (a.uv_maps, a.active_uv, a.color_attributes, a.active_color) == \
           (b.uv_maps, b.active_uv, b.color_attributes, b.active_color)


@pytest.mark.parametrize("path", ALL_SHAPES, ids=lambda p: p.stem)
def test_counts_equal_blender_and_round_trip_is_lossless(blender, path):
    import bpy
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.mesh.invariants import invariants

    for obj in _import(bpy, path):
        arrays = bridge.read_object(obj)
        m = obj.data
        r = invariants(arrays.positions, arrays.offsets, arrays.corners, topo=arrays.topology())
        assert (r.V, r.E, r.F) == (len(m.vertices), len(m.edges), len(m.polygons))
        if r.manifold and r.boundary_loops == 0:
            assert abs(r.gauss_bonnet_residual) < 1e-9
        if r.F and (arrays.topology().face_sizes == 3).all():
            import igl

            # igl takes V = max(F) + 1: vertices past the last used one are not counted
            beyond = r.V - 1 - int(arrays.corners.max())
            assert r.euler - beyond == igl.euler_characteristic(arrays.corners.reshape(-1, 3))
        _same(arrays, bridge.read_mesh(bridge.write_mesh(arrays)))


def test_every_attribute_type_round_trips(blender):
    import bpy
    from advanced_graphics_toolkit.addon import bridge

    bpy.ops.mesh.primitive_monkey_add()
    m = bpy.context.object.data
    types = [("FLOAT", "POINT"), ("INT", "FACE"), ("BOOLEAN", "EDGE"), ("INT8", "POINT"),
             ("INT32_2D", "EDGE"), ("QUATERNION", "FACE"), ("FLOAT4X4", "POINT"),
             ("FLOAT_VECTOR", "CORNER"), ("INT16_2D", "POINT"), ("FLOAT2", "EDGE")]
    known = {e.identifier for e in bpy.types.Attribute.bl_rna.properties["data_type"].enum_items}
    types = [(t, d) for t, d in types if t in known]  # INT16_2D is 4.3+
    for t, d in types:
        m.attributes.new(f"a_{t}", t, d)
    m.color_attributes.new("bytes", "BYTE_COLOR", "CORNER")
    m.color_attributes.new("floats", "FLOAT_COLOR", "POINT")
    m.uv_layers.new(name="second")
    for name, t in (("crease_edge", "EDGE"), ("crease_vert", "POINT")):
        m.attributes.new(name, "FLOAT", t)
    rng = np.random.default_rng(7)
    for attr in m.attributes:
        if attr.name.startswith(".") or attr.name == "position":
            continue
        for prop in ("value", "vector", "color_srgb"):
            if prop in attr.data[0].bl_rna.properties:
                k = len(attr.data) * max(1, attr.data[0].bl_rna.properties[prop].array_length)
                kind = attr.data[0].bl_rna.properties[prop].type
                vals = {"FLOAT": rng.random(k).astype(np.float32), "BOOLEAN": rng.random(k) > 0.5,
                        "INT": rng.integers(-100, 100, k).astype(np.int32)}[kind]
                attr.data.foreach_set(prop, vals)
                break
    m.color_attributes.active_color_name = "floats"
    a = bridge.read_mesh(m)
    assert {f"a_{t}" for t, _ in types} <= set(a.attributes)
    b = bridge.read_mesh(bridge.write_mesh(a))
    _same(a, b)
    assert not np.all(a.attributes["crease_edge"].values == 0)


def test_face_offsets_written_in_one_copy_equal_blender_per_face_setter(blender, monkeypatch):
    """Faces of mixed sizes (3-6 corners, and a cube): the copy into (and out of) Blender's
    face-offset array, taken on this Blender, gives what ``foreach_set`` (``foreach_get``)
    through each face's setter (getter) gives, and Blender's own face sizes and corner
    vertices agree."""
    import bpy
    from advanced_graphics_toolkit.addon import bridge, bridge_attributes
    from advanced_graphics_toolkit.addon.geometry.mesh.arrays import MeshArrays

    rng = np.random.default_rng(3)
    sizes = rng.integers(3, 7, 5000)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    n = int(offsets[-1])
    a = MeshArrays(rng.random((n, 3)), offsets, np.arange(n, dtype=np.int64))   # disjoint polygons
    small = MeshArrays(*meshes.cube())
    taken = []
    real = bridge_attributes._element_buffer
    monkeypatch.setattr(bridge_attributes, "_element_buffer",
                        lambda c, prop, *args, **kw: (lambda v: (taken.append((prop, v is not None)), v)[1])(
                            real(c, prop, *args, **kw)))
    fast = [bridge.write_mesh(m) for m in (a, small)]
    fast_read = [bridge.read_mesh(f) for f in fast]
    # written (positions, edges, corners, corner edges, face offsets) and read back in one copy
    assert [p for p, _ in taken] == ["vector", "value", "value", "value", "loop_start"] * 2 + ["loop_start"] * 2
    assert all(ok for _, ok in taken)
    monkeypatch.setattr(bridge_attributes, "_element_buffer", lambda *args, **kw: None)
    slow = [bridge.write_mesh(m) for m in (a, small)]
    for m, f, s, got in zip((a, small), fast, slow, fast_read):
        assert np.array_equal(got.offsets, m.offsets) and np.array_equal(got.positions, m.positions.astype(np.float32))
        _same(got, bridge.read_mesh(s))
        F = len(m.offsets) - 1
        for mesh in (f, s):
            start, total = np.empty(F, np.int32), np.empty(F, np.int32)
            mesh.polygons.foreach_get("loop_start", start)
            mesh.polygons.foreach_get("loop_total", total)
            assert np.array_equal(start, m.offsets[:-1]) and np.array_equal(total, np.diff(m.offsets))
            assert np.array_equal(np.array(mesh.polygons[F - 1].vertices), m.corners[m.offsets[-2]:])
        assert f.validate(verbose=False) is False   # nothing for Blender to fix
        bpy.data.meshes.remove(f)
        bpy.data.meshes.remove(s)


def test_write_refuses_bad_arrays_and_creates_nothing(blender):
    import bpy
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.mesh.arrays import MeshArrays

    V, o, c = meshes.cube()
    before = len(bpy.data.meshes)
    for bad in (MeshArrays(V[:0], o[:1], c[:0]), MeshArrays(np.full_like(V, np.nan), o, c),
                MeshArrays(V, o, c, edges=np.array([[0, 1]]))):
        with pytest.raises(ValueError):
            bridge.write_mesh(bad)
    assert len(bpy.data.meshes) == before


def test_evaluated_mesh_is_read_with_modifiers(blender):
    import bpy
    from advanced_graphics_toolkit.addon import bridge

    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.object
    obj.modifiers.new("sub", "SUBSURF").levels = 1
    assert bridge.read_object(obj).n_faces == 6
    assert bridge.read_object(obj, evaluated=True).n_faces == 24
