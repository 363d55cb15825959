"""Subdivision of a selection of faces only, the rest of the mesh left as it is (bpy-free).

The selected faces are refined as one patch by the scheme's own refinement with their border
held: every vertex shared with an unselected face is an infinitely sharp corner and every edge
shared with one is infinitely sharp (Blender creases 1.0 added to the user's, which the patch
keeps). A held border edge thus stays the straight segment it was, cut at ``k / 2**levels``
(midpoints; the crease rule ``3/4 v + 1/8 (a + b)`` leaves a point of a straight, evenly cut
chain where it is), and those points are inserted into the unselected faces along the edge:
they gain vertices (n-gons), the mesh has no T-junction and no crack, and no vertex of an
unselected face moves.

- Catmull-Clark and Loop take the held border as creases (:mod:`.sharpness`: sharpness 10 is
  infinite, a sharp vertex is a corner), so with every face selected the result is the
  whole-mesh one, and away from the border (where a vertex's stencils see selected faces only,
  at every level) the patch is the whole-mesh refinement.
- Butterfly has no creases: its levels are run here (:func:`.butterfly._level`) with the rows
  of the held edges' points replaced by midpoints (the patch's other rules see the border as a
  boundary, Zorin's boundary rules). Butterfly is interpolating, so no vertex moves anyway.
- Doo-Sabin is not offered: it replaces every vertex by a face, so the patch's border moves
  inwards and no border can be held with the unselected faces' vertices fixed.

The result is a :class:`~.refine.Refinement` (no structured stencils, CSR levels): vertices
``[0, n)`` are the input vertices (an unselected face's are the identity), then the patch's new
vertices in the scheme's order; faces: the patch's refined faces (in the scheme's order, their
parent the selected face), then the unselected faces in their order. So every attribute goes
through :func:`.transfer.refine_mesh` as for the whole mesh. Face-corner data (UVs) is refined
on its own value mesh with the border taken from the geometry (``geometry``): the patch's value
mesh held the same way, an unselected face's corners on the new border points interpolated
linearly along its side (so a UV seam on the border stays a seam, and without one the values
agree across the border).

Example
-------
>>> import numpy as np
>>> offsets, corners = np.array([0, 4, 8]), np.array([0, 1, 4, 3, 1, 2, 5, 4])  # two quads
>>> ref = partial_refinement(6, offsets, corners, np.array([True, False]), "CATMULL_CLARK")
>>> ref.n_faces, np.diff(ref.offsets).tolist()   # 4 quads, and the neighbour gained a vertex
(5, [4, 4, 4, 4, 5])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import butterfly as bf
from . import catmull_clark as cc
from . import loop as lp
from .edge_data import carry_discrete
from .refine import Refinement, check_scheme_args
from .sparse import CSR, OperatorChain
from .triangles import triangle_topology
from ..mesh.arrays import Attribute, MeshArrays, ragged_arange
from ..mesh.topology import Topology
from ..mesh.bounds import bounding_box_diagonal, largest_row_norm

__all__ = ["partial_refinement", "Patch", "SCHEMES", "patch_arrays", "keep_rest_attributes", "carry_patch_discrete",
           "level_change"]

SCHEMES = ("CATMULL_CLARK", "LOOP", "BUTTERFLY")
HELD = 1.0  # Blender crease of a held border edge or vertex: sharpness 10, infinitely sharp


@dataclass
class Patch:
    """The refined selection inside a partial refinement (``ref.extra['patch']``).

    Attributes
    ----------
    refinement : Refinement
        The scheme's refinement of the selected faces alone (border held).
    vertices_in : (n_p,) int64
        Input vertex of each patch vertex.
    vertices_out : (N,) int64
        Refined vertex (of the whole result) of each refined patch vertex.
    faces : (k,) int64
        The selected faces.
    offsets, corners : (k + 1,) int64, (C_p,) int64
        The patch's faces on its own vertices (the refinement's input).
    border : (H, 2) int64
        The held edges (input vertices).
    chains : (H, 2**levels + 1) int64
        The refined vertices along each held edge, from its first vertex to its second.
    """

    refinement: Refinement
    vertices_in: np.ndarray
    vertices_out: np.ndarray
    faces: np.ndarray
    offsets: np.ndarray
    corners: np.ndarray
    border: np.ndarray
    chains: np.ndarray


def partial_refinement(n_verts, offsets, corners, selected, scheme="CATMULL_CLARK", levels=1,
                       edge_crease=None, vertex_crease=None, geometry=None, **options):
    """Refinement of the ``selected`` faces only, their border held (see the module notes).

    Parameters
    ----------
    n_verts, offsets, corners
        The mesh (:mod:`addon.geometry`), or with ``geometry`` a value mesh of the same faces
        (UVs, :func:`.refine.corner_topology`).
    selected : (F,) bool
        The faces to refine (at least one).
    scheme : {"CATMULL_CLARK", "LOOP", "BUTTERFLY"}
    levels : int
    edge_crease : (E,) float in [0, 1], optional
        Blender crease per edge of ``Topology(n_verts, offsets, corners).edges``.
    vertex_crease : (n_verts,) float in [0, 1], optional
    geometry : (C,) int64, optional
        The geometric vertex of every corner when ``corners`` index a value mesh: the border is
        the geometry's, and an unselected face's corners on new border points are interpolated
        along its side where the value mesh is cut there (a seam).
    **options
        The scheme's own options: ``boundary``, ``limit`` (Catmull-Clark, Loop), ``beta``,
        ``triangulate`` (Loop, Butterfly), ``tension``, ``rules``, ``what`` (Butterfly).

    Returns
    -------
    Refinement
        As the whole-mesh refinements; ``extra['patch']`` is the :class:`Patch`.
    """
    offsets, corners, levels = check_scheme_args(offsets, corners, levels, scheme=(scheme, SCHEMES))
    n = int(n_verts)
    F = offsets.size - 1
    selected = np.asarray(selected, dtype=bool)
    if selected.shape != (F,):
        raise ValueError(f"expected one selection flag per face ({F}), got shape {selected.shape}")
    if not selected.any():
        raise ValueError("no face is selected: select the faces to subdivide (Edit Mode, face "
                         "selection), or subdivide the whole mesh")
    topo = Topology(n, offsets, corners)
    if geometry is None:
        geo_topo = topo
    else:
        geometry = np.asarray(geometry, dtype=np.int64)
        geo_topo = Topology(int(geometry.max(initial=-1)) + 1, offsets, geometry)
    held_side, held_corner = _held_border(geo_topo, selected)

    # the patch: the selected faces, their vertices numbered in input order
    faces = np.flatnonzero(selected)
    sizes = topo.face_sizes
    pc = ragged_arange(offsets[faces], sizes[faces])
    p_off = np.zeros(faces.size + 1, dtype=np.int64)
    np.cumsum(sizes[faces], out=p_off[1:])
    verts_in, p_cor = np.unique(corners[pc], return_inverse=True)
    p_cor = p_cor.reshape(-1).astype(np.int64)
    if scheme == "BUTTERFLY":
        # faces of the selection touching at a held vertex only: one patch vertex per fan
        # (all of them fixed at the input vertex), so that Butterfly sees a manifold patch
        verts_in, p_cor = _split_held_fans(Topology(verts_in.size, p_off, p_cor), verts_in, held_corner[pc])
    n_p = verts_in.size
    ptopo = Topology(n_p, p_off, p_cor)
    held_e = np.zeros(ptopo.n_edges, dtype=bool)
    held_e[ptopo.corner_edge[held_side[pc]]] = True
    held_v = np.zeros(n_p, dtype=bool)
    held_v[p_cor[held_corner[pc]]] = True
    ec = vc = None
    if edge_crease is not None:
        edge_crease = np.asarray(edge_crease, dtype=np.float64)
        if edge_crease.shape != (topo.n_edges,):
            raise ValueError(f"edge_crease must have one value per edge ({topo.n_edges}), got shape "
                             f"{edge_crease.shape}")
        ec = edge_crease[topo.edge_index(verts_in[ptopo.edges[:, 0]], verts_in[ptopo.edges[:, 1]])]
    if vertex_crease is not None:
        vertex_crease = np.asarray(vertex_crease, dtype=np.float64)
        if vertex_crease.shape != (n,):
            raise ValueError(f"vertex_crease must have one value per vertex ({n}), got shape "
                             f"{vertex_crease.shape}")
        vc = vertex_crease[verts_in]
    patch = _patch_refinement(scheme, n_p, p_off, p_cor, levels, ec, vc, held_e, held_v, options)

    # the global numbering: input vertices keep theirs, new patch vertices follow
    ops = [_embed(S, n, verts_in) for S in patch.ops.ops]
    out_of_patch = _to_global(np.arange(patch.n_verts, dtype=np.int64), n, verts_in)
    n_out = n + patch.n_verts - n_p
    held_ends = ptopo.edges[held_e]
    border = verts_in[held_ends]
    chains = out_of_patch[_border_chains(patch.ops.ops, held_ends)]
    rest = np.flatnonzero(~selected)
    rest_sizes, rest_corners, interpolated = _rest_faces(topo, rest, held_side, levels, n_out, border, chains)
    if interpolated is not None:
        ops.append(interpolated)
    out_offsets = np.concatenate([patch.offsets, patch.offsets[-1] + np.cumsum(rest_sizes)])
    out_corners = np.concatenate([out_of_patch[patch.corners], rest_corners])
    face_parent = np.concatenate([faces[patch.face_parent], rest])
    limit_op = None
    if patch.limit_op is not None:
        limit_op = _embed(patch.limit_op, n, verts_in)
    info = Patch(patch, verts_in, out_of_patch, faces, p_off, p_cor, border, chains)
    return Refinement(n, out_offsets, out_corners, face_parent, OperatorChain(ops), limit_op=limit_op,
                      extra={"limit": patch.extra.get("limit", False), "patch": info})


def _rest_faces(topo, rest, held_side, levels, n_out, border, chains):
    """The unselected faces ``rest`` with the points of the held edges inserted along their
    held sides: ``(sizes, corners, op)``. A side whose held edge the patch does not have (a value
    mesh cut there, a seam) gets new vertices interpolated along it, ``op`` (None when there are
    none) appending them to the ``n_out`` refined vertices."""
    offsets, corners = topo.offsets, topo.corners
    sizes = topo.face_sizes[rest]
    uc = ragged_arange(offsets[rest], sizes)
    m = 2 ** levels - 1
    side = held_side[uc]
    hs = uc[side]
    inserted = np.empty((hs.size, m), dtype=np.int64)
    op = None
    if hs.size and m:
        u0, u1 = corners[hs], corners[topo.corner_next[hs]]
        keys = _pair_keys(border[:, 0], border[:, 1], topo.n_verts)
        by_key = np.argsort(keys)
        want = _pair_keys(u0, u1, topo.n_verts)
        row = by_key[np.minimum(np.searchsorted(keys[by_key], want), max(keys.size - 1, 0))] if keys.size else want
        found = keys[row] == want if keys.size else np.zeros(hs.size, dtype=bool)
        inner = chains[row[found]][:, 1:-1]
        forward = border[row[found], 0] == u0[found]
        inserted[found] = np.where(forward[:, None], inner, inner[:, ::-1])
        k = int((~found).sum())
        if k:
            inserted[~found] = n_out + np.arange(k * m, dtype=np.int64).reshape(k, m)
            t = np.arange(1, m + 1) / (m + 1.0)
            keep = np.arange(n_out)
            rows = np.concatenate([keep, np.repeat(inserted[~found].ravel(), 2)])
            cols = np.concatenate([keep, np.stack([np.repeat(u0[~found], m), np.repeat(u1[~found], m)], 1).ravel()])
            vals = np.concatenate([np.ones(n_out), np.stack([np.tile(1.0 - t, k), np.tile(t, k)], 1).ravel()])
            op = CSR.from_coo(rows, cols, vals, (n_out + k * m, n_out))
    count = 1 + m * side
    start = np.cumsum(count) - count
    out = np.empty(int(count.sum()), dtype=np.int64)
    out[start] = corners[uc]
    if m:
        out[(start[side][:, None] + np.arange(1, m + 1)).ravel()] = inserted.ravel()
    out_sizes = np.add.reduceat(count, np.cumsum(sizes) - sizes) if rest.size else count[:0]
    return out_sizes, out, op


def patch_arrays(arrays, refined, ref):
    """The patch of a partial refinement as meshes of its own, for error figures:
    ``(input patch, refined patch, patch Refinement)`` (positions and faces only)."""
    info = ref.extra["patch"]
    p = info.refinement
    before = MeshArrays(arrays.positions[info.vertices_in], info.offsets, info.corners, name=arrays.name)
    after = MeshArrays(refined.positions[info.vertices_out], p.offsets, p.corners, name=refined.name)
    return before, after, p


def keep_rest_attributes(arrays, refined, ref, names):
    """Carry the attributes ``names`` that a refinement can't interpolate (edge data, creases)
    where the mesh was left as it was: an edge of the unselected faces keeps its value (each
    piece of a border edge that of the edge), a vertex outside the patch or on its border its
    value; the refined patch gets 0 (a crease is used up there, as by the whole-mesh path).
    ``refined.attributes`` gains them (in ``refined.edges`` order for edge data).

    Parameters
    ----------
    arrays, refined : MeshArrays
        The input and its partial refinement ``ref`` (:func:`partial_refinement`).
    names : iterable of str
        Attribute names of ``arrays`` (POINT or EDGE domain; others are ignored).

    Returns
    -------
    list of str: the names carried.
    """
    info = ref.extra["patch"]
    n = arrays.n_verts
    wanted = [k for k in names if k in arrays.attributes and arrays.attributes[k].domain in ("POINT", "EDGE")]
    if not wanted:
        return []
    # the input edge (in arrays.edges order) each refined edge is a piece of, or -1
    out = refined.edges
    parent = np.full(len(out), -1, dtype=np.int64)
    old = (out[:, 0] < n) & (out[:, 1] < n)      # patch edges all reach a new vertex
    parent[old] = _edge_rows(n, arrays.edges, out[old, 0], out[old, 1])
    if info.chains.shape[1] > 2:
        border = _edge_rows(n, arrays.edges, info.border[:, 0], info.border[:, 1])
        pieces = _edge_rows(refined.n_verts, out, info.chains[:, :-1].ravel(), info.chains[:, 1:].ravel())
        parent[pieces] = np.repeat(border, info.chains.shape[1] - 1)
    kept_vertex = np.ones(n, dtype=bool)       # outside the patch, or on an unselected face
    kept_vertex[info.vertices_in] = False
    rest = np.ones(arrays.n_faces, dtype=bool)
    rest[info.faces] = False
    kept_vertex[arrays.corners[np.repeat(rest, np.diff(arrays.offsets))]] = True
    carried = []
    for name in wanted:
        attr = arrays.attributes[name]
        size = refined.n_verts if attr.domain == "POINT" else len(out)
        values = np.zeros((size,) + attr.values.shape[1:], dtype=attr.values.dtype)
        if attr.domain == "POINT":
            values[:n][kept_vertex] = attr.values[kept_vertex]
        else:
            values[parent >= 0] = attr.values[parent[parent >= 0]]
        refined.attributes[name] = Attribute(attr.domain, attr.data_type, values)
        carried.append(name)
    return carried


def _edge_rows(n_verts, edges, a, b):
    """Row in ``edges`` (E, 2) of every vertex pair ``(a[i], b[i])`` (either order), -1 for a
    pair that is not one of them."""
    keys = _pair_keys(edges[:, 0], edges[:, 1], n_verts)
    order = np.argsort(keys)
    want = _pair_keys(np.asarray(a), np.asarray(b), n_verts)
    if not keys.size:
        return np.full(want.shape, -1, dtype=np.int64)
    row = order[np.minimum(np.searchsorted(keys[order], want), keys.size - 1)]
    return np.where(keys[row] == want, row, -1)


def carry_patch_discrete(arrays, refined, ref, names):
    """Carry edge data and integer/boolean point data into the refined patch as the whole-mesh
    path carries them (:func:`.edge_data.carry_discrete`, Blender's Subdivision Surface rules):
    the patch is refined on its own (:class:`Patch`), so the rules run on it alone, and its
    values overwrite the patch part of what :func:`keep_rest_attributes` wrote (the rest's values
    are kept). A piece of a held border edge gets the border edge's value either way; a vertex
    on the border keeps its own.

    Parameters
    ----------
    arrays, refined : MeshArrays
        The input and its partial refinement ``ref``; ``refined.attributes`` already holds
        ``names`` (from :func:`keep_rest_attributes`).
    ref : Refinement
    names : iterable of str
        Edge attributes and integer/boolean point attributes of ``arrays``.

    Returns
    -------
    list of str: the names the patch could not carry (sorted; their patch values stay 0).
    """
    info = ref.extra["patch"]
    p = info.refinement
    names = [k for k in names if k in arrays.attributes and k in refined.attributes]
    if not names:
        return []
    vin, vout = info.vertices_in, info.vertices_out
    before = MeshArrays(arrays.positions[vin], info.offsets, info.corners)
    rows_in = _edge_rows(arrays.n_verts, arrays.edges, vin[before.edges[:, 0]], vin[before.edges[:, 1]])
    for name in names:
        attr = arrays.attributes[name]
        values = attr.values[vin] if attr.domain == "POINT" else attr.values[rows_in]
        before.attributes[name] = Attribute(attr.domain, attr.data_type, values)
    topo = p.extra.get("topology")   # the patch's last level's, when the refinement kept it
    last = topo is not None and topo.n_corners == len(p.corners) and topo.n_verts == len(vout)
    after = MeshArrays(refined.positions[vout], p.offsets, p.corners, edges=topo.edges if last else None)
    left = carry_discrete(before, after, p, names)
    rows_out = _edge_rows(refined.n_verts, refined.edges, vout[after.edges[:, 0]], vout[after.edges[:, 1]])
    for name in names:
        if name in left:
            continue
        attr = refined.attributes[name]
        values = attr.values.copy()
        if attr.domain == "POINT":
            values[vout] = after.attributes[name].values
        else:
            values[rows_out] = after.attributes[name].values
        refined.attributes[name] = Attribute(attr.domain, attr.data_type, values)
    return sorted(left)


# -- the border -----------------------------------------------------------------------------
def _held_border(topo, selected):
    """Per corner: is its side on an edge shared by a selected and an unselected face, and is
    its vertex shared by both (``(held_side, held_corner)``, (C,) bool each)."""
    sel = selected[topo.corner_face]
    ce = topo.corner_edge
    E, n = topo.n_edges, topo.n_verts
    edge = (np.bincount(ce[sel], minlength=E) > 0) & (np.bincount(ce[~sel], minlength=E) > 0)
    vert = (np.bincount(topo.corners[sel], minlength=n) > 0) & (np.bincount(topo.corners[~sel], minlength=n) > 0)
    return edge[ce], vert[topo.corners]


def _patch_refinement(scheme, n, offsets, corners, levels, ec, vc, held_e, held_v, options):
    """The scheme's refinement of the patch with its border held."""
    if scheme == "BUTTERFLY":
        return _butterfly_held(n, offsets, corners, levels, held_e, **options)
    if held_e.any() or held_v.any():
        ec = np.maximum(np.zeros(held_e.size) if ec is None else ec, HELD * held_e)
        vc = np.maximum(np.zeros(n) if vc is None else vc, HELD * held_v)
    if scheme == "CATMULL_CLARK":
        return cc.catmull_clark_refinement(n, offsets, corners, levels, ec, vc, **options)
    return lp.loop_refinement(n, offsets, corners, levels, edge_crease=ec, vertex_crease=vc, **options)


def _butterfly_held(n, offsets, corners, levels, held, tension=1.0 / 16.0, rules="MODIFIED",
                    triangulate=False, what="the mesh"):
    """Butterfly levels (as :func:`.butterfly.butterfly_refinement`) with the points of the
    ``held`` edges (of the input faces' edges) at their midpoints on every level."""
    topo, tri_parent = triangle_topology(n, offsets, corners, triangulate, who="Butterfly subdivision")
    bf._check_manifold(topo, tri_parent, f"{what} (its selected faces, their vertices and faces counted among them)")
    if tri_parent is not None:    # the held edges among the triangles' (diagonals are inside)
        e0 = Topology(n, offsets, corners).edges[held]
        held = np.zeros(topo.n_edges, dtype=bool)
        held[topo.edge_index(e0[:, 0], e0[:, 1])] = True
    face_parent = tri_parent if tri_parent is not None else np.arange(topo.n_faces, dtype=np.int64)
    ops = []
    for _ in range(levels):
        S, child, held = _held_level(topo, tension, rules, held)
        ops.append(S)
        topo = child
        face_parent = np.repeat(face_parent, 4)
    return Refinement(n, topo.offsets, topo.corners, face_parent, OperatorChain(ops),
                      extra={"topology": topo, "tension": float(tension), "rules": rules, "held": held})


def _held_level(topo, tension, rules, held):
    """One Butterfly level (operator, child) with the points of the ``held`` edges at their
    midpoints, and the held halves of the child's edges."""
    S, child, _ = bf._level(topo, float(tension), rules, child=True, stencil=False)
    k = topo.n_verts
    e = np.flatnonzero(held)
    ends = topo.edges[e]
    S = _replace_rows(S, k + e, ends, 0.5)
    child_held = np.zeros(child.n_edges, dtype=bool)
    child_held[child.edge_index(ends[:, 0], k + e)] = True
    child_held[child.edge_index(k + e, ends[:, 1])] = True
    return S, child, child_held


def level_change(V_refined, ref, diagonal=None):
    """Butterfly's :func:`.butterfly.level_change` of a partial refinement ``ref``: how far the
    next level (border held) moves the patch's new points off its current surface, relative to
    the bounding-box diagonal of the patch (unless ``diagonal`` is given)."""
    info = ref.extra["patch"]
    p = info.refinement
    V = np.asarray(V_refined, dtype=np.float64)[info.vertices_out]
    topo = p.extra["topology"]
    S, _, _ = _held_level(topo, p.extra["tension"], p.extra["rules"], p.extra["held"])
    mid = 0.5 * (V[topo.edges[:, 0]] + V[topo.edges[:, 1]])
    if diagonal is None:
        diagonal = bounding_box_diagonal(V)
    d = largest_row_norm((S @ V)[topo.n_verts:] - mid)
    return float(d / diagonal) if diagonal > 0 else float(d)


def _replace_rows(S, rows, cols, weight):
    """``S`` with each row of ``rows`` replaced by ``weight`` on the columns of ``cols`` (r, k)."""
    keep = ~np.isin(S.row_of_entry, rows)
    k = cols.shape[1]
    return CSR.from_coo(np.concatenate([S.row_of_entry[keep], np.repeat(rows, k)]),
                        np.concatenate([S.indices[keep], cols.ravel()]),
                        np.concatenate([S.data[keep], np.full(cols.size, weight)]), S.shape)


def _border_chains(ops, ends):
    """(H, 2**levels + 1) int64: the refined patch vertices along each held edge ``ends``
    (H, 2) from its first end to its second. A held edge's point on a level is the one new row
    whose stencil is exactly its two ends (a sharp edge's midpoint rule; an edge is the only
    one between its ends)."""
    chain = np.asarray(ends, dtype=np.int64).reshape(-1, 2)
    for S in ops:
        k = S.shape[1]
        new = np.arange(k, S.shape[0], dtype=np.int64)
        two = new[np.diff(S.indptr)[new] == 2]
        a, b = S.indices[S.indptr[two]], S.indices[S.indptr[two] + 1]
        keys = np.minimum(a, b) * k + np.maximum(a, b)
        order = np.argsort(keys)
        keys = keys[order]
        p, q = chain[:, :-1], chain[:, 1:]
        want = np.minimum(p, q) * k + np.maximum(p, q)
        pos = np.minimum(np.searchsorted(keys, want), max(keys.size - 1, 0))
        if want.size and (keys.size == 0 or np.any(keys[pos] != want)):
            raise RuntimeError("internal: a held border edge has no midpoint on this level")
        out = np.empty((chain.shape[0], 2 * chain.shape[1] - 1), dtype=np.int64)
        out[:, 0::2] = chain
        out[:, 1::2] = two[order[pos]] if want.size else out[:, 1::2]
        chain = out
    return chain


# -- numbering --------------------------------------------------------------------------------
def _to_global(i, n, verts_in):
    """Global index of patch vertices ``i``: an input vertex keeps its index, a new one follows
    the ``n`` input vertices in the patch's order."""
    n_p = verts_in.size
    return np.where(i < n_p, verts_in[np.minimum(i, max(n_p - 1, 0))], n + i - n_p)


def _pair_keys(a, b, n):
    return np.minimum(a, b) * n + np.maximum(a, b)


def _split_held_fans(topo, verts_in, held_corner):
    """``(verts_in, corners)`` of the patch with each held vertex that has several fans of
    faces meeting there only (no edge of more than two faces at it) split into one vertex per
    fan (the copies after the others)."""
    n = topo.n_verts
    split = np.zeros(n, dtype=bool)
    split[topo.corners[held_corner]] = True
    split &= topo.vertex_fans > 1
    # only fans that touch at the vertex alone (an edge of three faces stays, and is refused)
    split[topo.edges[(topo.edge_face_count > 2) | ~topo.edge_is_consistent].ravel()] = False
    if not split.any():
        return verts_in, topo.corners
    key = np.where(split[topo.corners], n + topo.corner_fan, topo.corners)
    uniq, corners = np.unique(key, return_inverse=True)
    parent = np.empty(uniq.size, dtype=np.int64)
    parent[corners.reshape(-1)] = topo.corners
    return verts_in[parent], corners.reshape(-1).astype(np.int64)


def _embed(S, n, verts_in):
    """A patch-level operator (N', N) in the global numbering: (n + N' - n_p, n + N - n_p),
    the input vertices outside the patch carried as they are (a vertex split into several
    patch vertices, all held, takes the row of its first copy). Rows are gathered, columns
    renumbered: no sort."""
    n_p = verts_in.size
    cols = n + S.shape[1] - n_p
    moved = CSR(S.indptr, _to_global(S.indices, n, verts_in), S.data, (S.shape[0], cols))
    outside = np.setdiff1d(np.arange(n, dtype=np.int64), verts_in)
    carried = CSR(np.arange(outside.size + 1, dtype=np.int64), outside, np.ones(outside.size), (outside.size, cols))
    source = np.empty(n + S.shape[0] - n_p, dtype=np.int64)
    uniq, first = np.unique(verts_in, return_index=True)
    source[uniq] = first
    source[outside] = S.shape[0] + np.arange(outside.size)
    source[n:] = np.arange(n_p, S.shape[0])
    return CSR.vstack([moved, carried]).take_rows(source)
