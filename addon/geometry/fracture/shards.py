"""Shards as meshes: outer faces keep the source's UVs and materials (barycentric transfer),
cut faces get box-projected UVs and the interior material.
"""

from __future__ import annotations

import numpy as np

from .cells import _cross, _offsets


def _barycentric(P, A):
    """(k, 3) barycentric coordinates of points P (k, 3) in triangles A (k, 3, 3)."""
    v0, v1, v2 = A[:, 1] - A[:, 0], A[:, 2] - A[:, 0], P - A[:, 0]
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    den = np.where(den == 0, 1.0, den)
    b = (d11 * d20 - d01 * d21) / den
    c = (d00 * d21 - d01 * d20) / den
    return np.stack([1.0 - b - c, b, c], axis=1)


def shard_mesh(shard, source, tri_corner, tri_face, interior_material=None, name="shard"):
    """The :class:`~addon.geometry.mesh.MeshArrays` of a shard, centred on its centre of mass.

    Outer faces keep the source's face attributes (``material_index``, ``sharp_face``, ...);
    corner and point attributes (UV maps, colours) are interpolated barycentrically inside the
    source triangle each face lies on (integers and booleans from the nearest corner). Cut faces
    get ``material_index = interior_material`` (when given), ``sharp_face = True``, UVs by
    box projection of their position in units of the shard's size, and zeros elsewhere. Edge
    attributes are not carried over (the edges are new).

    Parameters
    ----------
    shard : Shard
    source : MeshArrays
        The fractured mesh with its attributes.
    tri_corner : (T, 3) int64, tri_face : (T,) int64
        The source triangulation (:class:`FractureResult`'s fields).
    interior_material : int, optional

    Returns
    -------
    MeshArrays
        Positions relative to ``shard.centroid``.
    """
    return shard_meshes([shard], source, tri_corner, tri_face, interior_material, [name])[0]


def shard_meshes(shards, source, tri_corner, tri_face, interior_material=None, names=None,
                 with_corner_edge=False):
    """:func:`shard_mesh` of many shards at once (one vectorised pass over all their triangles).

    Returns
    -------
    list of MeshArrays
        With ``with_corner_edge``, also the list of (C,) int64 indices into each mesh's
        ``edges`` of the edge from each corner to the next (what ``bridge.write_mesh`` needs).
    """
    from ..mesh.arrays import Attribute, MeshArrays
    from ..mesh.topology import Topology

    if not shards:
        return ([], []) if with_corner_edge else []
    names = names or [f"shard_{i:03d}" for i in range(len(shards))]
    nv = np.array([len(s.positions) for s in shards], dtype=np.int64)
    nt = np.array([len(s.triangles) for s in shards], dtype=np.int64)
    vbase, tbase = _offsets(nv), _offsets(nt)
    tshard = np.repeat(np.arange(len(shards)), nt)
    positions = np.concatenate([s.positions for s in shards])
    T = np.concatenate([s.triangles for s in shards]) + vbase[tshard][:, None]
    src = np.concatenate([s.source_triangle for s in shards])
    size = np.array([float(np.ptp(s.positions, axis=0).max()) if len(s.positions) else 0.0
                     for s in shards])
    size[size == 0] = 1.0
    attributes = _shard_attributes(positions, T, src, source, tri_corner, tri_face,
                                   interior_material, np.repeat(size[tshard], 3))
    # edges of all shards in one pass: sorted (lo, hi) pairs come grouped by shard
    topo = Topology(len(positions), np.arange(0, 3 * len(T) + 1, 3), T.ravel())
    edges = topo.edges
    vshard = np.repeat(np.arange(len(shards)), nv)
    ebase = _offsets(np.bincount(vshard[edges[:, 0]], minlength=len(shards)))
    out = []
    for k, shard in enumerate(shards):
        t0, t1 = tbase[k], tbase[k + 1]
        attrs = {}
        for name, attr in attributes.items():
            lo, hi = (t0, t1) if attr.domain == "FACE" else (3 * t0, 3 * t1)
            attrs[name] = Attribute(attr.domain, attr.data_type, attr.values[lo:hi])
        out.append(MeshArrays(
            positions=shard.positions - shard.centroid,
            offsets=np.arange(0, 3 * (t1 - t0) + 1, 3, dtype=np.int64), corners=shard.triangles.reshape(-1),
            edges=edges[ebase[k]:ebase[k + 1]] - vbase[k], attributes=attrs,
            uv_maps=list(source.uv_maps), active_uv=source.active_uv,
            color_attributes=[c for c in source.color_attributes if c in attrs],
            active_color=source.active_color if source.active_color in attrs else None,
            name=names[k]))
    if with_corner_edge:
        ce = topo.corner_edge
        return out, [ce[3 * tbase[k]:3 * tbase[k + 1]] - ebase[k] for k in range(len(shards))]
    return out


def closed_shards(shards):
    """(len(shards),) bool: which shards are closed 2-manifolds (one topology pass for all)."""
    from ..mesh.topology import Topology

    if not shards:
        return np.zeros(0, dtype=bool)
    nv = np.array([len(s.positions) for s in shards], dtype=np.int64)
    nt = np.array([len(s.triangles) for s in shards], dtype=np.int64)
    vbase = _offsets(nv)
    tshard = np.repeat(np.arange(len(shards)), nt)
    T = np.concatenate([s.triangles for s in shards]) + vbase[tshard][:, None]
    topo = Topology(int(nv.sum()), np.arange(0, 3 * len(T) + 1, 3), T.ravel())
    vshard = np.repeat(np.arange(len(shards)), nv)
    bad_edge = topo.boundary_edge_mask | topo.nonmanifold_edge_mask
    bad = np.bincount(vshard[topo.edges[bad_edge, 0]], minlength=len(shards))
    bad += np.bincount(vshard[np.flatnonzero(topo.nonmanifold_vertex_mask)], minlength=len(shards))
    return (bad == 0) & (nt >= 4)


def _shard_attributes(positions, T, src, source, tri_corner, tri_face, interior_material, size):
    """Attributes of triangles ``T`` (into ``positions``) carved from ``source`` (see shard_mesh)."""
    from ..mesh.arrays import Attribute

    k = len(T)
    outer = src >= 0
    corner_pos = positions[T.reshape(-1)]  # (3k, 3)
    corner_src = np.repeat(np.where(outer, src, 0), 3)
    src_corners = tri_corner[corner_src]  # (3k, 3) source corners of the source triangle
    A = source.positions[source.corners[src_corners]]
    lam = _barycentric(corner_pos, A)
    lam[~np.repeat(outer, 3)] = 0.0
    nearest = src_corners[np.arange(3 * k), np.argmax(lam, axis=1)]
    face_src = tri_face[np.where(outer, src, 0)]
    attributes = {}
    for attr_name, attr in source.attributes.items():
        values = attr.values
        if attr.domain == "EDGE" or (attr.domain == "POINT" and attr_name not in source.color_attributes):
            continue  # new edges; point data other than colours (creases, weights) has no meaning here
        if attr.domain == "FACE":
            out = values[face_src].copy()
            out[~outer] = 0
            if attr_name == "sharp_face":
                out[~outer] = True
        elif attr.domain in ("CORNER", "POINT"):
            per_corner = values if attr.domain == "CORNER" else values[source.corners]
            if np.issubdtype(values.dtype, np.floating):
                gathered = per_corner[src_corners]  # (3k, 3, ...)
                w = lam.reshape(lam.shape + (1,) * (gathered.ndim - 2))
                out = (gathered * w).sum(axis=1)
            else:
                out = per_corner[nearest]
            cut = ~np.repeat(outer, 3)
            out[cut] = 0
            if attr.domain == "CORNER" and attr_name in source.uv_maps and cut.any():
                n = _normals_of(positions, T)
                out[cut] = _box_uv(corner_pos[cut], np.repeat(n, 3, axis=0)[cut], size[cut])
            if attr.domain == "POINT":
                # point attributes become corner attributes: a shard vertex can sit on a seam
                attributes[attr_name] = Attribute("CORNER", attr.data_type, out)
                continue
        else:
            continue
        attributes[attr_name] = Attribute(attr.domain, attr.data_type, out)
    if interior_material is not None:
        mat = attributes.get("material_index")
        mat = mat.values.copy() if mat is not None else np.zeros(k, dtype=np.int32)
        mat[~outer] = interior_material
        attributes["material_index"] = Attribute("FACE", "INT", mat.astype(np.int32))
    if "sharp_face" not in attributes and (~outer).any():
        attributes["sharp_face"] = Attribute("FACE", "BOOLEAN", ~outer)
    return attributes


def _normals_of(P, T):
    A = P[T]
    n = _cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _box_uv(P, n, size):
    """UVs of points by box projection along their face normal's dominant axis."""
    axis = np.argmax(np.abs(n), axis=1)
    u_axis = np.where(axis == 0, 1, 0)
    v_axis = np.where(axis == 2, 1, 2)
    rows = np.arange(len(P))
    return np.stack([P[rows, u_axis], P[rows, v_axis]], axis=1) / np.reshape(size, (-1, 1))
