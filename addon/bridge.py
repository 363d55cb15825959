"""Blender mesh <-> :class:`~addon.geometry.mesh.arrays.MeshArrays`, by bulk transfer only.

This is the one entry point that converts between Blender data and numpy: every read and write
is a ``foreach_get``/``foreach_set`` into a preallocated array of the property's exact C type
(float32, int32, bool), never a Python loop over elements. Split by concern, it re-exports the
curve and Curves functions of :mod:`.bridge_curves` and the shape keys of :mod:`.bridge_keys`
(both on the attribute buffers of :mod:`.bridge_attributes`; metaballs: :mod:`.bridge_meta`).

Blender stores positions and float attributes as float32; they arrive here as float64 (exact) and
go back rounded to float32.
"""

from __future__ import annotations

import bpy
import numpy as np

from .bridge_attributes import _LAYOUT, _get, _get_elements, _read_attribute, _set, _set_elements, _store
from .bridge_curves import read_curves, read_splines, write_curves, write_splines
from .bridge_keys import read_shape_keys, write_shape_keys
from .geometry.mesh.arrays import FLAGS, Attribute, MeshArrays

__all__ = ["read_mesh", "read_object", "read_loose_edges", "write_mesh", "set_attributes", "replace_object_mesh", "new_object",
           "read_shape_keys", "write_shape_keys", "read_splines", "write_splines", "read_curves", "write_curves",
           "read_triangles", "write_image", "read_vertex_groups", "write_vertex_groups"]


def read_mesh(mesh, name=None, only=None):
    """Read a ``bpy.types.Mesh`` into :class:`MeshArrays`.

    Every attribute Blender exposes is read except internal ones (names starting with ``.``),
    ``position`` (read as :attr:`MeshArrays.positions`) and string attributes. ``only`` (names):
    just those attributes and the UV maps, no shape keys and no selection or hidden flags (all
    False), for a reader that needs the surface alone (a bake reading a whole scene: every
    colour attribute it wrote before would be read back otherwise).
    """
    n, E, F, C = len(mesh.vertices), len(mesh.edges), len(mesh.polygons), len(mesh.loops)
    positions = _geometry_get(mesh, "positions", 3 * n).reshape(n, 3).astype(np.float64)
    offsets = np.empty(F + 1, dtype=np.int64)
    _get_elements(mesh.polygons, "loop_start", np.int32, F, offsets[:F])
    offsets[F] = C
    corners = _geometry_get(mesh, "corners", C).astype(np.int64)
    edges = _geometry_get(mesh, "edges", 2 * E).reshape(E, 2).astype(np.int64)
    sizes = {"POINT": n, "EDGE": E, "FACE": F, "CORNER": C}
    attributes = {}
    if only is None:
        chosen = mesh.attributes
    else:
        chosen = (mesh.attributes.get(a) for a in dict.fromkeys([*only, *(uv.name for uv in mesh.uv_layers)]))
    for attr in chosen:
        if attr is None or attr.name.startswith(".") or attr.name == "position" or attr.data_type not in _LAYOUT:
            continue
        attributes[attr.name] = Attribute(attr.domain, attr.data_type,
                                          _read_attribute(attr, sizes[attr.domain]))
    colors = mesh.color_attributes
    shape_keys, key_settings = read_shape_keys(mesh, n) if only is None else ([], {})
    return MeshArrays(
        positions=positions, offsets=offsets, corners=corners, edges=edges,
        attributes=attributes,
        uv_maps=[uv.name for uv in mesh.uv_layers],
        active_uv=mesh.uv_layers.active.name if mesh.uv_layers.active else None,
        color_attributes=[c.name for c in colors],
        active_color=colors.active_color_name or None,
        name=name or mesh.name,
        shape_keys=shape_keys, key_settings=key_settings,
        flags={flag: _flag_get(mesh, flag, sizes[FLAGS[flag]]) if only is None else
               np.zeros(sizes[FLAGS[flag]], dtype=bool) for flag in FLAGS},
    )


def read_loose_edges(mesh):
    """(E,) bool: the edges of ``mesh`` that no face uses, from Blender's own corner edges (one
    buffer copy, where :meth:`MeshArrays.topology` sorts every corner's edge)."""
    loose = np.ones(len(mesh.edges), dtype=bool)
    loose[_geometry_get(mesh, "corner_edges", len(mesh.loops))] = False
    return loose


def _flag_collection(mesh, flag):
    return {"POINT": mesh.vertices, "EDGE": mesh.edges, "FACE": mesh.polygons}[FLAGS[flag]]


# The mesh's own arrays as Blender 4.x+ stores them: generic attributes whose ``foreach_get`` /
# ``foreach_set`` copy the whole buffer at once, where the RNA element collections
# (``vertices.co``, ``edges.vertices``, ``loops.vertex_index``, ``vertices.select``...) go through
# one getter or setter call per element: measured on a 393k-face mesh, 8 ms against 170 ms for
# the positions and 6 ms against 640 ms for the corner edges (Blender 5.3). Each entry:
# attribute name, its property, buffer type, and the element collection property used where
# the attribute is absent (an empty mesh, or another layout).
_GEOMETRY = {
    "positions": ("position", "vector", np.float32, "vertices", "co"),
    "edges": (".edge_verts", "value", np.int32, "edges", "vertices"),
    "corners": (".corner_vert", "value", np.int32, "loops", "vertex_index"),
    "corner_edges": (".corner_edge", "value", np.int32, "loops", "edge_index"),
}
_FLAG_ATTRIBUTES = {"select_vert": ".select_vert", "hide_vert": ".hide_vert", "select_edge": ".select_edge",
                    "hide_edge": ".hide_edge", "select_face": ".select_poly", "hide_face": ".hide_poly"}


def _geometry_get(mesh, what, count):
    name, prop, dtype, collection, element_prop = _GEOMETRY[what]
    attr = mesh.attributes.get(name)
    if attr is not None and count:
        return _get(attr.data, prop, dtype, count)
    return _get(getattr(mesh, collection), element_prop, dtype, count)


def _geometry_set(mesh, what, values, k=1):
    """Write one of :data:`_GEOMETRY` (``k`` components an element) into a mesh just built
    here: straight into its attribute's array where :func:`_set_elements` can show it is one."""
    name, prop, dtype, collection, element_prop = _GEOMETRY[what]
    attr = mesh.attributes.get(name)
    if attr is not None:
        _set_elements(attr.data, prop, values, dtype, k)
    else:
        _set(getattr(mesh, collection), element_prop, values, dtype)


def _flag_get(mesh, flag, count):
    """A selection or hidden flag: its boolean attribute (absent: all False, as Blender reads it)."""
    attr = mesh.attributes.get(_FLAG_ATTRIBUTES[flag])
    if attr is None or attr.data_type != "BOOLEAN" or attr.domain != FLAGS[flag]:
        return (_get(_flag_collection(mesh, flag), flag.split("_")[0], bool, count) if attr is not None
                else np.zeros(count, dtype=bool))
    return _get(attr.data, "value", bool, count)


def _flag_set(mesh, flag, values):
    name, domain = _FLAG_ATTRIBUTES[flag], FLAGS[flag]
    attr = mesh.attributes.get(name) or mesh.attributes.new(name, "BOOLEAN", domain)
    if attr.name == name and attr.data_type == "BOOLEAN" and attr.domain == domain:
        _set(attr.data, "value", values, bool)
        return
    if attr.name != name:  # another layout (the name is not Blender's flag): through the elements
        mesh.attributes.remove(attr)
    _set(_flag_collection(mesh, flag), flag.split("_")[0], values, bool)


def read_object(obj, evaluated=False, depsgraph=None, only=None):
    """Read a mesh object's data; with ``evaluated=True`` the modifier-applied mesh (``only``:
    :func:`read_mesh`'s)."""
    if obj.type != "MESH":
        raise ValueError(f"object '{obj.name}' is a {obj.type.lower()}, not a mesh")
    if not evaluated:
        return read_mesh(obj.data, name=obj.name, only=only)
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    evaluated_obj = obj.evaluated_get(depsgraph)
    mesh = evaluated_obj.to_mesh()
    try:
        return read_mesh(mesh, name=obj.name, only=only)
    finally:
        evaluated_obj.to_mesh_clear()



def write_mesh(arrays: MeshArrays, name=None, attributes=None, corner_edge=None):
    """Build a new ``bpy.types.Mesh`` from arrays, with the attributes it was given.

    Parameters
    ----------
    arrays : MeshArrays
    name : str, optional
    attributes : iterable of str, optional
        Which of ``arrays.attributes`` to write (default: all).
    corner_edge : (C,) int, optional
        Index into ``arrays.edges`` of the edge from each corner to the next, when the caller
        already has it (skips recomputing the topology; it is trusted as given).

    Returns
    -------
    bpy.types.Mesh
    """
    arrays.validate()
    if corner_edge is None:
        corner_edge = arrays.corner_edge_in_mesh_order()  # fails before anything is created
    mesh = bpy.data.meshes.new(name or arrays.name)
    try:
        mesh.vertices.add(arrays.n_verts)
        mesh.edges.add(len(arrays.edges))
        mesh.loops.add(len(arrays.corners))
        mesh.polygons.add(arrays.n_faces)
        _geometry_set(mesh, "positions", arrays.positions, 3)
        _geometry_set(mesh, "edges", arrays.edges, 2)
        _geometry_set(mesh, "corners", arrays.corners)
        _geometry_set(mesh, "corner_edges", corner_edge)
        # the face offsets: Blender's one array, written in one copy (measured at 327,680
        # faces, Blender 5.3: 0.3 ms against 8.6 ms through each face's setter)
        _set_elements(mesh.polygons, "loop_start", arrays.offsets[:-1], np.int32)
        names = arrays.attributes.keys() if attributes is None else attributes
        for attr_name in names:
            _write_attribute(mesh, arrays, attr_name)
        for flag, values in arrays.flags.items():
            if values.any():  # Blender stores no attribute for an all-False flag
                _flag_set(mesh, flag, values)
        if arrays.active_uv and arrays.active_uv in mesh.uv_layers:
            mesh.uv_layers.active = mesh.uv_layers[arrays.active_uv]
        if arrays.active_color and arrays.active_color in mesh.color_attributes:
            mesh.color_attributes.active_color_name = arrays.active_color
        mesh.update()
    except Exception:
        bpy.data.meshes.remove(mesh)
        raise
    return mesh


def _write_attribute(mesh, arrays, attr_name):
    attr = arrays.attributes[attr_name]
    kind = "UV" if attr_name in arrays.uv_maps else "COLOR" if attr_name in arrays.color_attributes else None
    _store(mesh, attr_name, attr, kind, fresh=True)


def set_attributes(mesh, attributes, colors=(), active_color=None):
    """Add or overwrite attributes of an existing mesh in place (its geometry is untouched).

    Parameters
    ----------
    mesh : bpy.types.Mesh
    attributes : dict of str -> Attribute
        Sizes are checked against the mesh before anything is written.
    colors : iterable of str
        Names among ``attributes`` to create as colour attributes.
    active_color : str, optional
        Make this colour attribute the active and the rendered one.
    """
    sizes = {"POINT": len(mesh.vertices), "EDGE": len(mesh.edges), "FACE": len(mesh.polygons),
             "CORNER": len(mesh.loops)}
    for name, attr in attributes.items():
        if len(attr.values) != sizes[attr.domain]:
            raise ValueError(f"attribute '{name}' has {len(attr.values)} values for "
                             f"{sizes[attr.domain]} {attr.domain.lower()} elements")
    colors = set(colors)
    for name, attr in attributes.items():
        _store(mesh, name, attr, "COLOR" if name in colors else None)
    if active_color:
        mesh.color_attributes.active_color_name = active_color
        mesh.color_attributes.render_color_index = mesh.color_attributes.active_color_index
    mesh.update()


def replace_object_mesh(obj, arrays: MeshArrays, attributes=None, vertex_groups=None):
    """Replace ``obj``'s mesh with a new one built from ``arrays``, for every object using it
    (linked duplicates stay linked), keeping its name and materials.

    The new mesh is complete before any object is touched; then the vertex groups
    (``vertex_groups``: the arguments of :func:`write_vertex_groups` after ``obj``, written
    before the keys, which their fast path would drop) and the shape keys of ``arrays`` (with
    the old key's drivers) are added and the old mesh is removed.
    """
    old = obj.data
    name = old.name
    mesh = write_mesh(arrays, name=name, attributes=attributes)
    for material in old.materials:
        mesh.materials.append(material)
    old.user_remap(mesh)
    if vertex_groups is not None:
        write_vertex_groups(obj, *vertex_groups)
    write_shape_keys(obj, arrays, like=old.shape_keys)
    mesh = obj.data
    if old.users == 0:
        bpy.data.meshes.remove(old)
        mesh.name = name
    return mesh


def new_object(arrays: MeshArrays, name=None, collection=None, like=None, corner_edge=None):
    """A new mesh object from ``arrays`` linked to ``collection`` (default: the scene's)."""
    mesh = write_mesh(arrays, name=name, corner_edge=corner_edge)
    obj = bpy.data.objects.new(name or arrays.name, mesh)
    if like is not None:
        obj.matrix_world = like.matrix_world
        for material in like.data.materials:
            mesh.materials.append(material)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def read_triangles(obj, depsgraph=None, normals=True, attribute=None):
    """The evaluated mesh of ``obj`` as triangles for drawing, in per-corner float32 buffers.

    Only what is asked for is read: the viewport shaders upload exactly these arrays. Values
    stay float32 (as Blender stores them and as the GPU takes them).

    Parameters
    ----------
    obj : bpy.types.Object of type MESH
    depsgraph : bpy.types.Depsgraph, optional (default: the context's evaluated one)
    normals : bool
        Read the corner normals (split normals: sharp edges and custom normals included).
    attribute : str, optional
        A scalar (FLOAT, INT, INT8 or BOOLEAN) attribute on the POINT, CORNER or FACE domain,
        returned per corner.

    Returns
    -------
    dict with ``pos`` (C, 3) float32 object-space corner positions, ``tris`` (T, 3) int32
    corner indices, ``counts`` (V, E, F) and, if asked, ``nor`` (C, 3) float32, ``value``
    (C,) float32 and ``domain_value`` (the attribute on its own domain, float64: what a colour
    range is computed from).

    Raises
    ------
    ValueError
        Not a mesh; the attribute is missing, not scalar, or on the EDGE domain.
    """
    if obj.type != "MESH":
        raise ValueError(f"object '{obj.name}' is a {obj.type.lower()}, not a mesh")
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    evaluated_obj = obj.evaluated_get(depsgraph)
    mesh = evaluated_obj.to_mesh()
    try:
        n, C, F = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
        mesh.calc_loop_triangles()
        T = len(mesh.loop_triangles)
        corner_vert = _get(mesh.loops, "vertex_index", np.int32, C)
        out = {
            "pos": _get(mesh.vertices, "co", np.float32, 3 * n).reshape(n, 3)[corner_vert],
            "tris": _get(mesh.loop_triangles, "loops", np.int32, 3 * T).reshape(T, 3),
            "counts": (n, len(mesh.edges), F),
        }
        if normals:
            out["nor"] = _get(mesh.corner_normals, "vector", np.float32, 3 * C).reshape(C, 3)
        if attribute:
            attr = mesh.attributes.get(attribute)
            if attr is None:
                raise ValueError(f"object '{obj.name}' has no attribute '{attribute}'")
            if attr.data_type not in ("FLOAT", "INT", "INT8", "BOOLEAN") or attr.domain == "EDGE":
                raise ValueError(f"attribute '{attribute}' is {attr.data_type} on {attr.domain}; "
                                 f"a scalar attribute on points, corners or faces is needed")
            sizes = {"POINT": n, "CORNER": C, "FACE": F}
            values = _read_attribute(attr, sizes[attr.domain]).astype(np.float64)
            out["domain_value"] = values
            values = values.astype(np.float32)
            if attr.domain == "POINT":
                values = values[corner_vert]
            elif attr.domain == "FACE":
                totals = _get(mesh.polygons, "loop_total", np.int32, F)
                values = np.repeat(values, totals)
            out["value"] = values
        return out
    finally:
        evaluated_obj.to_mesh_clear()


def write_image(name, pixels, float_buffer=False, colorspace="Non-Color"):
    """Image ``name`` holding ``pixels``, created or overwritten in place (same name, resized).

    Parameters
    ----------
    name : str
    pixels : (H, W, 4) float
        RGBA in [0, 1], row 0 at the bottom (Blender's order).
    float_buffer : bool
        32-bit float pixels (saved as 16-bit PNG) instead of 8-bit.
    colorspace : str
        ``Non-Color`` keeps values as data (no sRGB transfer), as baked AO needs.

    Returns
    -------
    bpy.types.Image
    """
    pixels = np.asarray(pixels, dtype=np.float32)
    H, W = pixels.shape[:2]
    if pixels.shape != (H, W, 4) or H < 1 or W < 1:
        raise ValueError(f"image pixels must be (H, W, 4), got {pixels.shape}")
    old = bpy.data.images.get(name)
    image = old
    if old is None or old.is_float != bool(float_buffer) or tuple(old.size) != (W, H):
        # another size or pixel type: a new image takes the old one's place (its users too:
        # material nodes keep working); resizing in place is unreliable once saved to a file
        image = bpy.data.images.new(name, W, H, alpha=False, float_buffer=bool(float_buffer))
        if old is not None:
            old.user_remap(image)
            bpy.data.images.remove(old)
            image.name = name
    image.colorspace_settings.name = colorspace
    image.pixels.foreach_set(pixels.ravel())
    image.update()
    return image



# -- vertex groups --------------------------------------------------------------------------
# Blender has no foreach_get/foreach_set for deform weights (``mesh.vertices[i].groups``). The
# bulk path goes through a temporary object sharing the mesh and a modifier stack on it:
# geometry nodes read a vertex group by name as a float attribute and store it as a plain one
# (then ``foreach_get``), and write a float attribute into a vertex group of the same name.
# Measured at 100k vertices x 4 groups (scripts/bench_vertex_groups.py): read 23 ms against
# 100 ms through a bmesh deform layer and 180 ms through ``vertices[i].groups``; write 70 ms
# against 170 ms (bmesh) and 430 ms (``VertexGroup.add`` grouped by equal weights).
_VG_PREFIX = "__advgfx_vg_"


def _float_copy_tree(steps, name):
    """A geometry-nodes group storing, in order, POINT float attribute ``target`` = ``source``
    for every ``(source, target)`` of ``steps`` (vertex groups read and write by name)."""
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    geometry = tree.nodes.new("NodeGroupInput").outputs[0]
    for source, target in steps:
        read = tree.nodes.new("GeometryNodeInputNamedAttribute")
        read.data_type = "FLOAT"
        read.inputs["Name"].default_value = source
        store = tree.nodes.new("GeometryNodeStoreNamedAttribute")
        store.data_type, store.domain = "FLOAT", "POINT"
        store.inputs["Name"].default_value = target
        tree.links.new(geometry, store.inputs["Geometry"])
        tree.links.new(read.outputs["Attribute"], store.inputs["Value"])
        geometry = store.outputs["Geometry"]
    tree.links.new(geometry, tree.nodes.new("NodeGroupOutput").inputs[0])
    return tree


class _ModifierProbe:
    """A temporary object sharing ``mesh`` (linked to the scene so the depsgraph sees it), for
    evaluating a modifier stack on the mesh alone; removed with its node groups on exit."""

    def __init__(self, mesh):
        self.mesh, self.trees = mesh, []

    def __enter__(self):
        self.obj = bpy.data.objects.new(".advgfx_probe", self.mesh)
        bpy.context.scene.collection.objects.link(self.obj)
        return self

    def nodes(self, steps):
        tree = _float_copy_tree(steps, ".advgfx_vertex_groups")
        self.trees.append(tree)
        self.obj.modifiers.new("advgfx", "NODES").node_group = tree

    def evaluated(self):
        depsgraph = bpy.context.evaluated_depsgraph_get()
        return self.obj.evaluated_get(depsgraph), depsgraph

    def __exit__(self, *exc):
        bpy.data.objects.remove(self.obj)
        for tree in self.trees:
            bpy.data.node_groups.remove(tree)
        return False


def _vertex_group_clash(mesh, names):
    """Names that would be ambiguous as attributes (a mesh attribute of that name exists)."""
    return [n for n in names if n in mesh.attributes or n.startswith(_VG_PREFIX)]


def read_vertex_groups(obj):
    """The vertex groups of a mesh object as arrays (of its own mesh, not the evaluated one).

    Parameters
    ----------
    obj : bpy.types.Object of type MESH

    Returns
    -------
    names : list of str
        In the object's group order.
    weights : (n, g) float64
        Weight of every vertex in every group (float32 values; 0 where not a member).
    membership : (n, g) bool
        Whether the vertex is in the group (members may have weight 0).

    Notes
    -----
    One modifier evaluation on a temporary object sharing the mesh: geometry nodes store each
    group's weights as a float attribute; a Vertex Weight Mix per group then sets its members'
    weights to 1 (``mix_set='A'`` selects members, whatever their weight) and a second node
    group stores those as membership. Falls back to a bmesh deform layer when a group name is
    also the name of a mesh attribute.
    """
    if obj.type != "MESH":
        raise ValueError(f"object '{obj.name}' is a {obj.type.lower()}, not a mesh")
    mesh = obj.data
    names = [g.name for g in obj.vertex_groups]
    n, g = len(mesh.vertices), len(names)
    if g == 0 or n == 0:
        return names, np.zeros((n, g)), np.zeros((n, g), dtype=bool)
    if _vertex_group_clash(mesh, names):
        return (names, *_read_vertex_groups_bmesh(mesh, g))
    weights = np.empty((g, n), dtype=np.float32)
    members = np.empty((g, n), dtype=np.float32)
    with _ModifierProbe(mesh) as probe:
        probe.nodes([(name, f"{_VG_PREFIX}w{i}") for i, name in enumerate(names)])
        for name in names:
            mix = probe.obj.modifiers.new("advgfx", "VERTEX_WEIGHT_MIX")
            mix.vertex_group_a, mix.mix_set, mix.mix_mode = name, "A", "SET"
            mix.default_weight_b = 1.0
        probe.nodes([(name, f"{_VG_PREFIX}m{i}") for i, name in enumerate(names)])
        evaluated, _ = probe.evaluated()
        result = evaluated.to_mesh()
        try:
            if len(result.vertices) != n:
                raise RuntimeError("evaluating the vertex groups changed the vertex count")
            for i in range(g):
                result.attributes[f"{_VG_PREFIX}w{i}"].data.foreach_get("value", weights[i])
                result.attributes[f"{_VG_PREFIX}m{i}"].data.foreach_get("value", members[i])
        finally:
            evaluated.to_mesh_clear()
    return names, weights.T.astype(np.float64), members.T > 0.5


def _read_vertex_groups_bmesh(mesh, g):
    """(weights, membership) through a bmesh deform layer (one Python dict per vertex)."""
    import bmesh

    n = len(mesh.vertices)
    bm = bmesh.new()
    try:
        bm.from_mesh(mesh)
        layer = bm.verts.layers.deform.active
        rows, cols, vals = [], [], []
        if layer is not None:
            for i, v in enumerate(bm.verts):
                for k, w in v[layer].items():
                    rows.append(i)
                    cols.append(k)
                    vals.append(w)
    finally:
        bm.free()
    weights, membership = np.zeros((n, g)), np.zeros((n, g), dtype=bool)
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    ok = cols < g
    weights[rows[ok], cols[ok]] = np.asarray(vals, np.float32)[ok]
    membership[rows[ok], cols[ok]] = True
    return weights, membership


def write_vertex_groups(obj, names, weights, membership, active=None):
    """Give a mesh object the vertex groups ``names`` with these weights.

    Groups of these names are created (in this order, after the object's other groups) or, if
    they exist, emptied and refilled; other groups are untouched.

    Parameters
    ----------
    obj : bpy.types.Object of type MESH
    names : sequence of str
    weights : (n, g) float
        Stored as float32, clipped to [0, 1] (Blender's range); ignored where not a member.
    membership : (n, g) bool
    active : str, optional
        Make this group the active one.

    Notes
    -----
    Geometry nodes on a temporary object store each group twice, first membership (a nonzero
    value makes a vertex a member) then the weights (a zero value keeps an existing member and
    adds no one), and the evaluated mesh replaces the object's mesh for all its users (same
    name and materials). A mesh with shape keys goes through a bmesh deform layer instead
    (evaluation would drop its keys).
    """
    if obj.type != "MESH":
        raise ValueError(f"object '{obj.name}' is a {obj.type.lower()}, not a mesh")
    mesh = obj.data
    names = list(names)
    n, g = len(mesh.vertices), len(names)
    weights = np.asarray(weights, dtype=np.float64)
    membership = np.asarray(membership, dtype=bool)
    if weights.shape != (n, g) or membership.shape != (n, g):
        raise ValueError(f"vertex group weights and membership must be ({n}, {g}) for {n} vertices, "
                         f"{g} groups; got {np.shape(weights)} and {membership.shape}")
    if len(set(names)) != g or not all(names):
        raise ValueError("vertex group names must be unique and non-empty")
    if active is not None and active not in names and active not in obj.vertex_groups:
        raise ValueError(f"active vertex group '{active}' is not among the groups")
    if not np.isfinite(weights).all():
        raise ValueError("vertex group weights contain NaN or infinite numbers")
    weights = np.where(membership, np.clip(weights, 0.0, 1.0), 0.0).astype(np.float32)
    all_verts = list(range(n))
    for name in names:
        group = obj.vertex_groups.get(name)
        if group is None:
            obj.vertex_groups.new(name=name)
        elif n:
            group.remove(all_verts)
    if g and n:
        if mesh.shape_keys is not None or _vertex_group_clash(mesh, names):
            _write_vertex_groups_bmesh(obj, names, weights, membership)
        else:
            _write_vertex_groups_nodes(obj, names, weights, membership)
    if active is not None:
        obj.vertex_groups.active_index = obj.vertex_groups[active].index


def _write_vertex_groups_nodes(obj, names, weights, membership):
    mesh = obj.data
    temporary = []
    for i in range(len(names)):
        for kind, values in (("m", membership[:, i].astype(np.float32)), ("w", weights[:, i])):
            attr = mesh.attributes.new(f"{_VG_PREFIX}{kind}{i}", "FLOAT", "POINT")
            attr.data.foreach_set("value", values)
            temporary.append(attr.name)
    try:
        with _ModifierProbe(mesh) as probe:
            probe.nodes([(f"{_VG_PREFIX}{kind}{i}", name) for i, name in enumerate(names) for kind in "mw"])
            evaluated, depsgraph = probe.evaluated()
            result = bpy.data.meshes.new_from_object(evaluated, preserve_all_data_layers=True, depsgraph=depsgraph)
    finally:
        for attr_name in temporary:
            mesh.attributes.remove(mesh.attributes[attr_name])
    for attr_name in temporary:
        result.attributes.remove(result.attributes[attr_name])
    name = mesh.name
    mesh.user_remap(result)
    bpy.data.meshes.remove(mesh)
    result.name = name


def _write_vertex_groups_bmesh(obj, names, weights, membership):
    import bmesh

    index = [obj.vertex_groups[name].index for name in names]
    bm = bmesh.new()
    try:
        bm.from_mesh(obj.data)
        layer = bm.verts.layers.deform.verify()
        for v, w_row, m_row in zip(bm.verts, weights.tolist(), membership.tolist()):
            entry = v[layer]
            for k, w, m in zip(index, w_row, m_row):
                if m:
                    entry[k] = w
        bm.to_mesh(obj.data)
    finally:
        bm.free()
    obj.data.update()
