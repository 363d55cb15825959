"""Carry a mesh's attributes through a refinement (bpy-free).

One topology step serves every attribute (see :mod:`.refine`):

- point attributes of float kind (positions' siblings: colours, weights, vectors, UV-like
  FLOAT2) go through the refinement's operator, ``S @ values``;
- face-corner attributes of float kind (UV maps, corner colours) are refined on their own corner
  topology (:func:`.refine.corner_topology`), so seams stay seams (optionally with UV islands
  that touch at a point split there, for schemes that need a manifold value mesh), or, for a
  refinement that carries a corner-space operator (``ref.extra['corner_ops']``, Doo-Sabin), by
  that one;
- vertex groups (:func:`refine_vertex_groups`) go through the same operator as positions, and
  a child vertex belongs to a group when a parent member has a nonzero weight in its stencil;
- face attributes (``material_index``, ``sharp_face``, any other) are inherited by child faces;
- shape keys (every key block's positions) go through the same operator as the positions,
  limit step included, so relative keys stay relative and the Basis stays the basis; their
  settings are carried as they are;
- Edit Mode selection and hidden state (:data:`~..mesh.arrays.FLAGS`): child faces inherit
  their parent's, and a vertex or edge is selected when it lies on a selected child face and
  hidden when every face around it is hidden (:func:`refine_flags`);
- what can't be interpolated (integer or boolean point/corner data, edge data, whose child edges
  need scheme-specific parentage) is left out here and named in ``dropped`` (edge data and
  integer/boolean point data are carried afterwards by :mod:`.edge_data`).
"""

from __future__ import annotations

import numpy as np

from ..mesh.arrays import FLAGS, Attribute, MeshArrays, ShapeKey
from ..mesh.topology import Topology
from .refine import corner_topology


__all__ = ["refine_mesh", "refine_vertex_groups", "refine_shape_keys", "refine_flags", "FLOAT_TYPES"]

FLOAT_TYPES = {"FLOAT", "FLOAT_VECTOR", "FLOAT2", "FLOAT_COLOR", "BYTE_COLOR"}


def refine_mesh(arrays: MeshArrays, ref, corner_refiner=None, limit=None, name=None, exclude=(),
                split_fans=False):
    """Positions and attributes of ``arrays`` refined by ``ref``.

    Parameters
    ----------
    arrays : MeshArrays
        The input mesh (``ref`` was built from its faces).
    ref : Refinement
    corner_refiner : callable, optional
        ``corner_refiner(n_verts, offsets, corners) -> Refinement`` used for face-corner data
        (e.g. the same scheme without creases). Without it, corner attributes go through
        ``ref.extra['corner_ops']`` when the refinement has one (Doo-Sabin), else are dropped.
    limit : bool, optional
        Passed to ``ref.apply`` for the positions (attributes are never pushed to the limit).
    exclude : iterable of str
        Attributes the refinement consumed (e.g. creases): neither carried nor reported.
    split_fans : bool
        Give a corner value vertex one copy per fan before ``corner_refiner`` sees it
        (:func:`.refine.corner_topology`): UV islands touching at a point are refined each on
        its own instead of making the value mesh non-manifold there (Butterfly needs this).

    Returns
    -------
    refined : MeshArrays
    dropped : list of str
        Attributes that could not be carried.
    split : dict of str to int
        Corner attributes whose value mesh was split at pinched vertices (``split_fans``), with
        the number of those vertices; attributes without any are left out.
    """
    positions = ref.apply(arrays.positions, limit=limit)
    shape_keys = refine_shape_keys(ref, arrays.shape_keys, limit=limit)
    attributes, dropped, split = {}, [], {}
    parent = ref.face_parent
    has_parent = parent >= 0
    every_parent = bool(has_parent.all())
    corner_ops = ref.extra.get("corner_ops") if corner_refiner is None else None
    corner_ok = corner_refiner is not None or corner_ops is not None
    corner_attrs = [(n, a) for n, a in arrays.attributes.items()
                    if a.domain == "CORNER" and a.data_type in FLOAT_TYPES and n not in exclude]
    exclude = set(exclude)
    for attr_name, attr in arrays.attributes.items():
        if attr_name in exclude:
            continue
        if attr.domain == "POINT" and attr.data_type in FLOAT_TYPES:
            values = ref.apply(attr.values.reshape(len(attr.values), -1), limit=False)
            attributes[attr_name] = Attribute("POINT", attr.data_type, values.reshape((-1,) + attr.values.shape[1:]))
        elif attr.domain == "FACE":
            if every_parent:   # (np.take: the same rows, without a masked gather and scatter)
                values = np.take(attr.values, parent, axis=0)
            else:
                values = np.zeros((len(parent),) + attr.values.shape[1:], dtype=attr.values.dtype)
                values[has_parent] = attr.values[parent[has_parent]]
            attributes[attr_name] = Attribute("FACE", attr.data_type, values)
        elif attr.domain == "CORNER" and attr.data_type in FLOAT_TYPES and corner_ok:
            continue  # below, all corner attributes share one corner topology each
        else:
            dropped.append(attr_name)
    for attr_name, attr in corner_attrs:
        if not corner_ok:
            dropped.append(attr_name)
            continue
        flat = attr.values.reshape(len(attr.values), -1)
        if corner_refiner is not None:
            vertex_values, value_index, n_split = corner_topology(arrays.offsets, arrays.corners, flat,
                                                                  split_fans)
            corner_ref = corner_refiner(len(vertex_values), arrays.offsets, value_index)
            # (np.take: numpy's row gather by fancy indexing is ~10x slower on (C', 2) values)
            values = np.take(corner_ref.apply(vertex_values), corner_ref.corners, axis=0)
            if n_split:
                split[attr_name] = n_split
        elif corner_ops.ops:
            values = corner_ops @ np.asarray(flat, dtype=np.float64)
        else:
            values = np.array(flat, dtype=np.float64)
        attributes[attr_name] = Attribute("CORNER", attr.data_type, values.reshape((-1,) + attr.values.shape[1:]))
    # the refined edges come from the refinement's own last topology (built while refining), so
    # neither the arrays nor the writer sort the refined corners again
    topo = ref.extra.get("topology")
    if topo is None or topo.n_corners != len(ref.corners) or topo.n_verts != len(positions):
        topo = Topology(len(positions), ref.offsets, ref.corners)
    refined = MeshArrays(
        positions=positions, offsets=ref.offsets, corners=ref.corners,
        edges=topo.edges, corner_edge=topo.corner_edge,
        attributes=attributes,
        uv_maps=[u for u in arrays.uv_maps if u in attributes],
        active_uv=arrays.active_uv if arrays.active_uv in attributes else None,
        color_attributes=[c for c in arrays.color_attributes if c in attributes],
        active_color=arrays.active_color if arrays.active_color in attributes else None,
        name=name or arrays.name,
        shape_keys=shape_keys, key_settings=dict(arrays.key_settings),
    )
    refined.flags = refine_flags(refined, ref.face_parent, arrays.flags, face_edges=True,
                                 corner_count=lambda: topo.vertex_corner_count)
    return refined, sorted(dropped), split


def refine_shape_keys(ref, keys, limit=None):
    """Key blocks through ``ref``: every key's (n, 3) positions side by side as columns of one
    ``ref.apply`` (so a key refines exactly as the positions would, limit step included).

    Parameters
    ----------
    ref : Refinement
    keys : list of ShapeKey
    limit : bool, optional
        As for the positions (see :meth:`.refine.Refinement.apply`).

    Returns
    -------
    list of ShapeKey with (n', 3) positions and the same names and settings.
    """
    if not keys:
        return []
    columns = np.concatenate([k.positions for k in keys], axis=1)
    out = ref.apply(columns, limit=limit)
    return [ShapeKey(k.name, out[:, 3 * i:3 * i + 3], dict(k.settings)) for i, k in enumerate(keys)]


def refine_flags(refined, face_parent, flags, face_edges=False, corner_count=None):
    """Selection and hidden state of a refined mesh from its parent faces' (see module notes).

    Parameters
    ----------
    refined : MeshArrays
        The refined mesh.
    face_parent : (F',) int64
        Parent face of every refined face (-1: none).
    flags : dict of str -> bool array
        The parent mesh's flags (:data:`~..mesh.arrays.FLAGS`); missing ones count as False.
    face_edges : bool
        ``refined.edges`` are its face topology's (every edge lies on a face), as
        :func:`refine_mesh` builds them: with every face selected, so is every edge.
    corner_count : callable, optional
        Returns the (n',) number of corners at each refined vertex (a refinement's topology
        knows it from its parent's): with every face selected, a vertex is when it has one.

    Returns
    -------
    dict with all six flags of the refined mesh (empty when ``flags`` is).
    """
    if not flags:
        return {}
    if not any(np.any(v) for v in flags.values()):   # nothing selected or hidden: nor is any child
        return {name: np.zeros(refined.domain_size(domain), dtype=bool) for name, domain in FLAGS.items()}
    parent = np.asarray(face_parent, dtype=np.int64)
    has_parent = parent >= 0
    if (not np.any(flags.get("hide_face", False)) and np.all(flags.get("select_face", False))
            and has_parent.all()):
        # every face selected and none hidden (a mesh subdivided whole in Edit Mode): so is
        # every child face, and every vertex and edge on one
        out = {}
        for kind, index, size in (("vert", refined.corners, refined.n_verts),
                                  ("edge", None if face_edges else refined.corner_edge_in_mesh_order(),
                                   len(refined.edges))):
            if index is None:
                selected = np.ones(size, dtype=bool)
            elif kind == "vert" and corner_count is not None:
                selected = corner_count() > 0
            else:
                selected = np.zeros(size, dtype=bool)
                selected[index] = True
            out[f"select_{kind}"], out[f"hide_{kind}"] = selected, np.zeros(size, dtype=bool)
        return {"select_face": np.ones(len(parent), dtype=bool), "hide_face": np.zeros(len(parent), dtype=bool),
                **out}

    def inherited(name):
        out = np.zeros(len(parent), dtype=bool)
        values = flags.get(name)
        if values is not None:
            out[has_parent] = np.asarray(values, dtype=bool)[parent[has_parent]]
        return out

    hide_face = inherited("hide_face")
    select_face = inherited("select_face") & ~hide_face
    corner_face = np.repeat(np.arange(refined.n_faces), np.diff(refined.offsets))
    corner_edge = refined.corner_edge_in_mesh_order()
    out = {"select_face": select_face, "hide_face": hide_face}
    hidden_corner = hide_face[corner_face] if hide_face.any() else None
    selected_corner = select_face[corner_face]
    for kind, index, size in (("vert", refined.corners, refined.n_verts),
                              ("edge", corner_edge, len(refined.edges))):
        # (boolean scatters: an element is marked when any of its corners is)
        selected = np.zeros(size, dtype=bool)
        selected[index[selected_corner]] = True
        hidden = np.zeros(size, dtype=bool)
        if hidden_corner is not None:
            hidden[index] = True                       # has a face ...
            hidden[index[~hidden_corner]] = False      # ... and none of them visible
        out[f"hide_{kind}"] = hidden
        out[f"select_{kind}"] = selected
    return out


def refine_vertex_groups(ref, weights, membership):
    """Vertex groups through a refinement.

    Weights go through the same operator as positions (``ref.apply``; never to the limit),
    with non-members counting as weight 0. Membership rule: a child vertex is a member of a
    group when some parent member has a nonzero weight in its stencil (level by level, on
    the absolute stencil weights, so negative weights as Butterfly's cannot cancel it). A
    member whose weight is 0 thus still passes membership on, and a child that is not a
    member always has weight 0. (Blender's Subdivision Surface modifier keeps a child only
    where a parent's weight times its interpolation weight is nonzero, and interpolates
    weights bilinearly instead of by the scheme's stencil: see tests/test_vertex_groups.py.)

    Parameters
    ----------
    ref : Refinement
    weights : (n, g) float
    membership : (n, g) bool

    Returns
    -------
    weights' : (n', g) float64
    membership' : (n', g) bool
    """
    weights = np.asarray(weights, dtype=np.float64)
    membership = np.asarray(membership, dtype=bool)
    if weights.ndim != 2 or membership.shape != weights.shape:
        raise ValueError(f"weights and membership must both be (n, g); got {weights.shape} and {membership.shape}")
    if weights.shape[0] != ref.n_verts_in:
        raise ValueError(f"expected {ref.n_verts_in} rows of vertex weights, got {weights.shape[0]}")
    if not np.isfinite(weights).all():
        raise ValueError("vertex group weights contain NaN or infinite numbers")
    if weights.shape[1] == 0:
        return np.zeros((ref.n_verts, 0)), np.zeros((ref.n_verts, 0), dtype=bool)
    out = ref.apply(np.where(membership, weights, 0.0), limit=False)
    return out, ref.support(membership)
