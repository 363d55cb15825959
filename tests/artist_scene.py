"""Scenes as an artist leaves them, for the operator tests (tests/test_editmode.py,
tests/test_linked_data.py, tests/subdivision/test_shape_keys.py): a cube in Edit Mode with
unflushed edits, a cube with shape keys, linked duplicates, library data; and readers of what
an operator left behind."""

import numpy as np

MOVE = (0.5, 0.25, 0.0)  # the unflushed Edit Mode edit: every vertex moved by this


def read(collection, prop, k, dtype=np.float32):
    out = np.zeros(len(collection) * k, dtype)
    collection.foreach_get(prop, out)
    return out.reshape(-1, k) if k > 1 else out


def positions(mesh):
    return read(mesh.vertices, "co", 3).astype(np.float64)


def key_positions(mesh):
    """{name: (n, 3)} of every key block (empty without shape keys)."""
    if mesh.shape_keys is None:
        return {}
    return {b.name: read(b.data, "co", 3).astype(np.float64) for b in mesh.shape_keys.key_blocks}


def flags(mesh):
    return {f"{kind}_{dom}": read(coll, kind, 1, bool)
            for dom, coll in (("vert", mesh.vertices), ("edge", mesh.edges), ("face", mesh.polygons))
            for kind in ("select", "hide")}


def only(bpy, *objects):
    """Select exactly ``objects``, the first one active."""
    bpy.context.view_layer.update()  # objects linked since the last update join its list
    for o in bpy.context.view_layer.objects:
        o.select_set(o in objects)
    bpy.context.view_layer.objects.active = objects[0]


def object_mode(bpy):
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")


def cube(bpy, name="Cube", location=(0, 0, 0), size=2.0):
    object_mode(bpy)
    bpy.ops.mesh.primitive_cube_add(size=size, location=location)
    obj = bpy.context.object
    obj.name = obj.data.name = name
    return obj


def enter_edit_mode(bpy, obj, select_face=0):
    """Edit Mode on ``obj`` with every vertex moved by :data:`MOVE` (not flushed to the mesh)
    and only face ``select_face`` selected (face select mode)."""
    import bmesh

    only(bpy, obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(obj.data)
    for v in bm.verts:
        v.co += type(v.co)(MOVE)
    bm.select_mode = {"FACE"}
    for elem in (*bm.verts, *bm.edges, *bm.faces):
        elem.select = False
    bm.faces.ensure_lookup_table()
    bm.faces[select_face].select = True  # selects its vertices and edges too
    bm.select_flush(True)
    bmesh.update_edit_mesh(obj.data)
    return obj


def add_shape_keys(obj):
    """Basis, 'Up' (+z 0.5, value 0.3, range -1..2, vertex group 'top') relative to the Basis,
    and 'Twist' relative to 'Up' (muted)."""
    group = obj.vertex_groups.new(name="top")
    group.add(list(range(len(obj.data.vertices))), 0.5, "REPLACE")
    obj.shape_key_add(name="Basis", from_mix=False)
    up = obj.shape_key_add(name="Up", from_mix=False)
    co = read(up.data, "co", 3)
    up.data.foreach_set("co", (co + [0, 0, 0.5]).astype(np.float32).ravel())
    up.value, up.slider_min, up.slider_max, up.vertex_group = 0.3, -1.0, 2.0, "top"
    twist = obj.shape_key_add(name="Twist", from_mix=False)
    co = read(twist.data, "co", 3)
    twist.data.foreach_set("co", (co[:, [1, 0, 2]] * [1, -1, 1]).astype(np.float32).ravel())
    twist.relative_key, twist.mute, twist.value = up, True, 0.7
    return obj


def poly_curve(bpy, name="Zig", n=5):
    """A 3D poly curve object of ``n`` zig-zag points; returns it and the (n, 3) points."""
    curve = bpy.data.curves.new(name, "CURVE")
    curve.dimensions = "3D"
    spline = curve.splines.new("POLY")
    spline.points.add(n - 1)
    x = np.arange(float(n))
    P = np.stack([x, 0 * x, x % 2], 1)
    spline.points.foreach_set("co", np.hstack([P, np.ones((n, 1))]).astype(np.float32).ravel())
    obj = bpy.data.objects.new(name, curve)
    bpy.context.scene.collection.objects.link(obj)
    return obj, P


def loose_chain(bpy, name="Chain"):
    """A mesh object of one loose edge chain of 4 points (no faces); returns it and the (4, 3)
    points."""
    P = np.array([[0, 0, 0], [1, 0, 1], [2, 0, 0], [3, 0, 1]], float)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(P.tolist(), [(0, 1), (1, 2), (2, 3)], [])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj, P


def hair(bpy, name="Hair", seed=3):
    """A Curves object of one 4-point curve at random points; returns it and the (4, 3) points."""
    curves = bpy.data.hair_curves.new(name)
    curves.add_curves([4])
    P = np.random.default_rng(seed).normal(size=(4, 3))
    curves.position_data.foreach_set("vector", P.astype(np.float32).ravel())
    obj = bpy.data.objects.new(name, curves)
    bpy.context.scene.collection.objects.link(obj)
    return obj, P


def metaball(bpy, name="Blob"):
    """A metaball object of one selected ball of radius 1 at the origin."""
    mb = bpy.data.metaballs.new(name)
    element = mb.elements.new()
    element.radius, element.select = 1.0, True
    obj = bpy.data.objects.new(name, mb)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def linked_duplicate(bpy, obj, offset=(4.0, 0.0, 0.0)):
    """A second object sharing ``obj``'s data (Alt+D), both selected, ``obj`` active."""
    other = obj.copy()
    other.location = tuple(a + b for a, b in zip(obj.location, offset))
    bpy.context.scene.collection.objects.link(other)
    only(bpy, obj, other)
    return other


def pyramid(bpy, name="Pyramid"):
    """A closed pyramid mesh of volume 1/3 (unit square base, apex at height 1), faces oriented
    outwards (the base seen from below)."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0.5, 0.5, 1)], [],
                     [(3, 2, 1, 0), (0, 1, 4), (1, 2, 4), (2, 3, 4), (3, 0, 4)])
    return mesh


def library_object(bpy, tmp_path, name="LibCube"):
    """An object of this file whose mesh is linked from another .blend (not editable)."""
    object_mode(bpy)
    path = str(tmp_path / "library.blend")
    mesh = pyramid(bpy, name)
    bpy.data.libraries.write(path, {mesh})
    bpy.data.meshes.remove(mesh)
    with bpy.data.libraries.load(path, link=True) as (src, dst):
        dst.meshes = [name]
    obj = bpy.data.objects.new(name, dst.meshes[0])
    bpy.context.scene.collection.objects.link(obj)
    only(bpy, obj)
    return obj


def linked_object(bpy, tmp_path, data, name="LibObject"):
    """An object linked (itself, with its ``data``) from another .blend into this scene, selected."""
    object_mode(bpy)
    path = str(tmp_path / "objects.blend")
    obj = bpy.data.objects.new(name, data)
    bpy.data.libraries.write(path, {obj})
    bpy.data.objects.remove(obj)
    with bpy.data.libraries.load(path, link=True) as (src, dst):
        dst.objects = [name]
    obj = dst.objects[0]
    bpy.context.scene.collection.objects.link(obj)
    only(bpy, obj)
    return obj


def from_library(bpy, tmp_path, data, how, name):
    """``data`` (a new data block of this file, then removed from it) read back from a library
    .blend, its object ``name`` selected: on an object of this file (``how="data"``), the object
    itself linked (``"object"``), or the object in a linked collection ``Props``, which can't
    take new objects or children (``"collection"``)."""
    if how == "object":
        return linked_object(bpy, tmp_path, data, name=name)
    object_mode(bpy)
    kind = {"MESH": "meshes", "META": "metaballs", "CURVE": "curves", "CURVES": "hair_curves"}[data.id_type]
    path, data_name = str(tmp_path / f"{how}.blend"), data.name
    if how == "collection":
        obj = bpy.data.objects.new(name, data)
        props = bpy.data.collections.new("Props")
        props.objects.link(obj)
        bpy.data.libraries.write(path, {props})
        bpy.data.collections.remove(props)
        bpy.data.objects.remove(obj)
    else:
        bpy.data.libraries.write(path, {data})
    getattr(bpy.data, kind).remove(data)
    with bpy.data.libraries.load(path, link=True) as (src, dst):
        if how == "collection":
            dst.collections = ["Props"]
        else:
            setattr(dst, kind, [data_name])
    if how == "collection":
        bpy.context.scene.collection.children.link(dst.collections[0])
        obj = bpy.data.objects[name]
    else:
        obj = bpy.data.objects.new(name, getattr(dst, kind)[0])
        bpy.context.scene.collection.objects.link(obj)
    only(bpy, obj)
    return obj
