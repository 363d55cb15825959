"""Edge data and integer/boolean point data through a refinement, from its vertex numbering
(bpy-free).

Catmull-Clark, Loop and Butterfly number every level's vertices the same way: the level's
input vertices first (same ids), then one point per edge, then (Catmull-Clark) one per face.
So in a refined level, an edge joining an old vertex ``u`` to a new one ``m`` is half of the
parent edge ``m`` was made from, and ``m``'s two old neighbours *are* that parent edge's ends;
every other refined edge (edge point to face point, edge point to edge point) lies inside a
parent face. The parent level's edges are thus read off the refined one, level by level down to
the input, with nothing but the per-level vertex counts (:func:`level_sizes`): no scheme code.

- Edge attributes (:func:`edge_parents`): a refined edge lying on an input edge ``e`` inherits
  ``e``'s value, edges inside a face get 0/False. That is what Blender's Subdivision Surface
  modifier does with ``sharp_edge``, ``uv_seam`` and any other edge attribute.
- Integer and boolean point attributes (:func:`point_values`): input vertices keep their value;
  a new point gets the bilinear (ptex) interpolation of the values of the face or edge it was
  made from, level by level (an edge point the mean of its edge's ends, a face point the mean
  of the edge points around it, i.e. of its face's corners), rounded to the nearest integer at
  the end (halves away from zero); a boolean is True when any vertex it is interpolated from is.
  Inside (or first on the edge of) a triangle or n-gon, from two levels on, Blender interpolates
  from the rounded values of its ptex sub-quad's corners (:func:`integer_values`). This is Blender's
  Subdivision Surface modifier's result (tests/subdivision/test_edge_data.py, against bpy).
- Custom normals (``custom_normal``) are dropped as that modifier drops them: normals of the
  unrefined shape do not describe the refined one (:data:`DROPPED_LIKE_BLENDER`).
"""

from __future__ import annotations

import numpy as np

from ..mesh.arrays import Attribute

__all__ = ["carry_discrete", "edge_parents", "point_values", "level_sizes", "refused",
           "DROPPED_LIKE_BLENDER", "POINT_TYPES"]

#: dropped without asking, as Blender's Subdivision Surface modifier drops them (see module notes)
DROPPED_LIKE_BLENDER = ("custom_normal",)
#: point data rounded after interpolation (a boolean: any of its sources)
POINT_TYPES = {"INT", "INT8", "INT32_2D", "BOOLEAN"}
_INT_RANGE = {"INT8": (-128, 127)}


def refused(dropped):
    """The dropped attributes an operator must refuse unless the user opted in (those Blender's
    modifier keeps too)."""
    return [name for name in dropped if name not in DROPPED_LIKE_BLENDER]


def level_sizes(ref):
    """Vertex counts of every level of ``ref``, input first: ``[n_0, ..., n_L]``."""
    shapes = [st.shape for st in ref.stencils] if ref.stencils else None
    if shapes is None or any(s is None for s in shapes):
        shapes = [op.shape for op in ref.ops.ops]
    sizes = [int(ref.n_verts_in)] + [int(s[0]) for s in shapes]
    if any(int(s[1]) != n for s, n in zip(shapes, sizes)):
        raise ValueError("the refinement's levels do not fit together")
    return sizes


def _split(edges, n_old):
    """One level down: ``edges`` (k, 2) of a refined level whose first ``n_old`` vertices are
    the previous level's. Returns the previous level's edges (one sorted row per edge point, in
    edge point order), the edge points and, per refined edge, the row of the edge it lies on
    (-1: inside a face). No sort: an edge point's two old neighbours are one of them (either)
    and their sum minus it."""
    a, b = edges[:, 0], edges[:, 1]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    if np.any(hi < n_old):
        raise ValueError("a refined edge joins two old vertices: not a one-point-per-edge refinement")
    half = lo < n_old
    point = hi[half] - n_old
    end = lo[half]
    n_points = int(point.max()) + 1 if point.size else 0
    if np.any(np.bincount(point, minlength=n_points) != 2):
        raise ValueError("an edge point without exactly two old neighbours: not a one-point-per-edge refinement")
    one = np.empty(n_points, dtype=np.int64)
    one[point] = end
    other = np.bincount(point, weights=end, minlength=n_points).astype(np.int64) - one
    pairs = np.stack([np.minimum(one, other), np.maximum(one, other)], axis=1)
    row = np.full(len(edges), -1, dtype=np.int64)
    row[half] = point
    return pairs, np.arange(n_old, n_old + n_points, dtype=np.int64), row


def _levels(edges, sizes):
    """Every level's edges, finest first, each with its split (:func:`_split`)."""
    out, cur = [], np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    for n_old in reversed(sizes[:-1]):
        pairs, points, row = _split(cur, n_old)
        out.append((cur, pairs, points, row))
        cur = pairs
    return out, cur


def edge_parents(edges_in, edges, sizes, split=None):
    """The input edge every refined edge lies on.

    Parameters
    ----------
    edges_in : (E, 2) int
        The input mesh's edges (any order, either orientation).
    edges : (E', 2) int
        The refined mesh's edges.
    sizes : list of int
        Vertex counts per level (:func:`level_sizes`).
    split : optional
        ``_levels(edges, sizes)`` when the caller has it already.

    Returns
    -------
    (E',) int64: index into ``edges_in``, -1 for an edge inside a face (or on an edge the
    refinement added itself, e.g. a triangulation's diagonal).
    """
    levels, base = split or _levels(edges, sizes)
    parent = np.arange(len(edges), dtype=np.int64)
    for _, _, _, row in levels:
        parent = np.where(parent >= 0, row[np.maximum(parent, 0)], -1)
    edges_in = np.asarray(edges_in, dtype=np.int64).reshape(-1, 2)
    edges_in = np.stack([edges_in.min(axis=1), edges_in.max(axis=1)], axis=1)
    n = max(int(sizes[0]), 1)
    keys_in = edges_in[:, 0] * n + edges_in[:, 1]
    order = np.argsort(keys_in, kind="stable")
    keys = base[:, 0] * n + base[:, 1]
    at = np.minimum(np.searchsorted(keys_in[order], keys), max(len(order) - 1, 0))
    found = order[at] if len(order) else np.full(len(keys), -1, dtype=np.int64)
    found = np.where((keys_in[found] == keys) if len(order) else False, found, -1)
    return np.where(parent >= 0, found[np.maximum(parent, 0)], -1)


def point_values(values, edges, sizes, first_level=None, split=None):
    """Bilinear (ptex) interpolation of point values through the levels (see module notes).

    Parameters
    ----------
    values : (n_0, ...) numeric
    edges : (E', 2) int
        The refined mesh's edges.
    sizes : list of int
        Vertex counts per level (:func:`level_sizes`).
    first_level : callable, optional
        Applied to the first level's values before the next levels are made from them.
    split : optional
        ``_levels(edges, sizes)`` when the caller has it already.

    Returns
    -------
    (n_L, ...) float64.
    """
    levels, _ = split or _levels(edges, sizes)
    v = np.asarray(values, dtype=np.float64)
    for (cur, pairs, points, _), n_new in zip(reversed(levels), sizes[1:]):
        n_old = len(v)
        out = np.zeros((n_new,) + v.shape[1:])
        out[:n_old] = v
        out[points] = 0.5 * (v[pairs[:, 0]] + v[pairs[:, 1]])
        is_edge_point = np.zeros(n_new, dtype=bool)
        is_edge_point[points] = True
        is_edge_point[:n_old] = False
        # face points: the mean of the edge points around them
        a, b = cur[:, 0], cur[:, 1]
        face_a = (a >= n_old) & ~is_edge_point[a] & is_edge_point[b]
        face_b = (b >= n_old) & ~is_edge_point[b] & is_edge_point[a]
        face, around = np.concatenate([a[face_a], b[face_b]]), np.concatenate([b[face_a], a[face_b]])
        if face.size:
            flat = out.reshape(n_new, -1)
            count = np.bincount(face, minlength=n_new)
            for k in range(flat.shape[1]):
                total = np.bincount(face, weights=flat[around, k], minlength=n_new)
                flat[count > 0, k] = total[count > 0] / count[count > 0]
        v = out if first_level is None or n_old != sizes[0] else first_level(out)
    return v


def integer_values(values, edges, sizes, parent, offsets_in, face_parent, offsets, corners, split=None):
    """Integer point data as Blender's Subdivision Surface modifier makes it (unrounded float64;
    round with :func:`round_half_away`).

    Blender interpolates a quad's points bilinearly from its corners; a triangle's or n-gon's
    from its ptex sub-quads, whose corners (a vertex, its two edges' midpoints, the face centre)
    hold rounded values; a point on an input edge takes the first face around it (in face
    order). So a new point whose first face is not a quad is the bilinear result from the first
    level's values rounded; every other point (inside or first on a quad, or with one level
    only) is the plain bilinear value (:func:`point_values`). Matched exactly against Blender
    on Suzanne (quads and triangles) at 1-3 levels (tests/subdivision/test_edge_data.py).

    Parameters
    ----------
    values : (n_0, ...) numeric
    edges, sizes, parent
        The refined edges, :func:`level_sizes` and :func:`edge_parents`.
    offsets_in : (F + 1,) int
        The input faces.
    face_parent : (F',) int
        Input face of every refined face.
    offsets, corners : the refined faces.
    """
    exact = point_values(values, edges, sizes, split=split)
    sides = np.diff(np.asarray(offsets_in, dtype=np.int64))
    n_in, n_out = sizes[0], sizes[-1]
    # face points on the first level (one per input face after one per edge): Catmull-Clark
    with_face_points = sizes[1] - n_in == int(np.sum(parent >= 0)) // 2 ** (len(sizes) - 1) + len(sides)
    if len(sizes) < 3 or not with_face_points or np.all(sides == 4):
        return exact
    rounded = point_values(values, edges, sizes, first_level=round_half_away, split=split)
    # a point on an input edge is written by the first face around it (in face order)
    vertex_face = np.full(n_out, len(sides), dtype=np.int64)
    np.minimum.at(vertex_face, corners, np.repeat(np.asarray(face_parent, dtype=np.int64), np.diff(offsets)))
    use = sides[vertex_face] != 4
    use[:n_in] = False
    return np.where(use.reshape((-1,) + (1,) * (exact.ndim - 1)), rounded, exact)


def round_half_away(x):
    """Nearest integer, halves away from zero (as Blender rounds interpolated integers)."""
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


def carry_discrete(arrays, refined, ref, dropped):
    """Carry what :func:`.transfer.refine_mesh` dropped and the vertex numbering allows: edge
    attributes (:func:`edge_parents`) and integer/boolean point attributes
    (:func:`point_values`), into ``refined.attributes``.

    Parameters
    ----------
    arrays, refined : MeshArrays
        The input mesh and its refinement by ``ref`` (Catmull-Clark, Loop or Butterfly).
    ref : Refinement
    dropped : list of str
        Names :func:`.transfer.refine_mesh` left out.

    Returns
    -------
    list of str: what is still dropped (sorted). A refinement that does not number its vertices
    so (e.g. Doo-Sabin) carries nothing here.
    """
    todo = [n for n in dropped if n in arrays.attributes
            and (arrays.attributes[n].domain == "EDGE"
                 or (arrays.attributes[n].domain == "POINT" and arrays.attributes[n].data_type in POINT_TYPES))]
    if not todo:
        return sorted(dropped)
    try:
        sizes = level_sizes(ref)
        split = _levels(refined.edges, sizes)  # checks the numbering before anything is carried
        parent = edge_parents(arrays.edges, refined.edges, sizes, split)
    except ValueError:
        return sorted(dropped)
    for name in todo:
        attr = arrays.attributes[name]
        if attr.domain == "EDGE":
            values = np.zeros((len(parent),) + attr.values.shape[1:], dtype=attr.values.dtype)
            values[parent >= 0] = attr.values[parent[parent >= 0]]
        elif attr.data_type == "BOOLEAN":
            values = point_values(np.asarray(attr.values, dtype=bool), refined.edges, sizes, split=split) > 0
        else:
            # halves away from zero, as Blender; a half reached through thirds (a triangle's
            # centre) may come out a rounding error short of it
            mean = integer_values(attr.values, refined.edges, sizes, parent, arrays.offsets, ref.face_parent,
                                  refined.offsets, refined.corners, split)
            values = round_half_away(mean * (1.0 + 1e-12))
            lo, hi = _INT_RANGE.get(attr.data_type, (-2 ** 31, 2 ** 31 - 1))
            values = np.clip(values, lo, hi).astype(attr.values.dtype)
        refined.attributes[name] = Attribute(attr.domain, attr.data_type, values)
    return sorted(n for n in dropped if n not in todo)

