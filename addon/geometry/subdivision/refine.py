"""Shared machinery of the refinement schemes: the refined topology, its operator, a cache.

A scheme's topology step sees only faces (and creases) and returns a :class:`Refinement`:
the refined faces, a child-to-parent face map and the per-level sparse operators
(``new_values = S @ old_values``, see :mod:`.sparse`). Positions, colours, vertex groups and any
float attribute go through the same operator; face-corner data (UVs) is refined on its own
corner topology (:func:`refine_corner_values`) so seams stay seams. Topology steps are cached
by their inputs (looked up by shapes and scalars, then compared array by array), so
re-applying to new positions (animation, shape keys) costs only the sparse products.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import native
from .sparse import CSR, OperatorChain
from ..mesh.topology import Topology

__all__ = ["Refinement", "cached_refinement", "clear_cache", "corner_topology", "refine_corner_values",
           "check_positions", "ragged_arange", "use_stencils", "refine_positions",
           "check_scheme_args", "check_creases", "check_crease_shapes", "scheme_refinement",
           "limit_distance", "exact_limit_operator", "LevelStencil"]

from ..mesh.arrays import ragged_arange  # noqa: F401  (re-exported for the schemes)
from ..mesh.bounds import bounding_box_diagonal, largest_row_norm


@dataclass
class Refinement:
    """Result of a topology step (no positions involved).

    Attributes
    ----------
    n_verts_in : int
        Number of vertices the operator expects.
    offsets, corners : (F' + 1,) int64, (C',) int64
        Refined faces.
    face_parent : (F',) int64
        Original face of every refined face (for material indices and face attributes).
    ops : OperatorChain
        One CSR per level; ``ops @ X`` maps (n_verts_in, ...) values to (n_verts, ...).
    limit_op : CSR or None
        Optional last step pushing the refined vertices to their limit positions.
    extra : dict
        Scheme-specific data of the last level (e.g. sharpness values).
    stencils : list or None
        Optional structured fast path, one object per level with ``shape`` and
        ``apply_columns(XT (k, n) float64) -> (k, m) float64`` computing exactly ``op @ X``
        on column-major values (numpy only; e.g. Catmull-Clark face, edge and vertex points
        from gathers and ``bincount``). :meth:`apply` uses it when present; the CSR ``ops``
        stay the reference (:meth:`apply_operators`, :meth:`operator`). A stencil may also
        take ``out`` (a possibly strided (k, m) view) and ``work`` (a float64 scratch buffer of
        at least its ``work_size`` values); :meth:`apply` keeps those buffers between calls
        (one refinement is not meant to be applied from two threads at once).
    """

    n_verts_in: int
    offsets: np.ndarray
    corners: np.ndarray
    face_parent: np.ndarray
    ops: OperatorChain
    limit_op: CSR | None = None
    extra: dict = field(default_factory=dict)
    stencils: list | None = None
    nonnegative: bool = False

    def support(self, member):
        """Which refined vertices depend on a member vertex: (n_verts_in, g) bool ->
        (n_verts, g) bool, by the operators' sparsity (an entry of weight 0 does not count).
        Runs through the stencils when every weight is known to be >= 0 (:attr:`nonnegative`,
        so no sum cancels), else through the CSR levels with absolute weights."""
        member = np.asarray(member, dtype=np.float64)
        if self.nonnegative and self.stencils is not None:
            return self.apply(member, limit=False) > 0
        for op in self.ops.ops:
            member = (CSR(op.indptr, op.indices, np.abs(op.data), op.shape) @ member) > 0
            member = member.astype(np.float64)
        return member > 0

    @property
    def n_verts(self):
        return self.ops.shape[0] if len(self.ops) else self.n_verts_in

    @property
    def n_faces(self):
        return self.offsets.size - 1

    @property
    def nbytes(self):
        """Memory held by the CSR operators built so far (bytes; a :class:`~.sparse.LazyChain`
        counts nothing until its levels are assembled)."""
        return self.ops.nbytes + (self.limit_op.nbytes if self.limit_op is not None else 0)

    @property
    def held_nbytes(self):
        """Everything this refinement holds for re-application: built CSR operators, the
        stencils and their scratch buffers, a corner-space operator (bytes)."""
        corner_ops = self.extra.get("corner_ops")
        return self.nbytes + self.stencil_nbytes + (corner_ops.nbytes if corner_ops is not None else 0)

    @property
    def stencil_nbytes(self):
        """Memory held by the fast path (bytes): the stencils' index arrays and the scratch
        buffers :meth:`apply` keeps between calls (for the last column count used)."""
        total = sum(getattr(st, "nbytes", 0) for st in self.stencils or ())
        work = self.__dict__.get("_work")
        if work is not None:
            total += work["scratch"].nbytes + sum(b.nbytes for b in work["levels"])
        work = self.__dict__.get("_rows_work")
        if work is not None:
            total += sum(b.nbytes for b in work["levels"])
        return int(total)

    def apply(self, values, limit=None):
        """Refine per-vertex values: (n_verts_in, ...) float -> (n_verts, ...) float64.

        ``limit`` (default: whether the refinement was built with a limit step) also applies
        the limit-position masks. Uses the structured :attr:`stencils` when the refinement has
        them (numpy only, as fast as scipy's CSR product), else the CSR operators.
        """
        values = np.asarray(values)
        if values.shape[0] != self.n_verts_in:
            raise ValueError(f"expected {self.n_verts_in} values, got {values.shape[0]}")
        if limit is None:
            limit = self.extra.get("limit", False)
        if limit and self.limit_op is None:
            raise ValueError("this refinement has no limit step")
        if self.stencils is None or not _USE_STENCILS or values.dtype.kind not in "biuf":
            return self.apply_operators(values, limit)
        if native.available() and all(hasattr(st, "apply_rows") for st in self.stencils):
            return self._apply_rows(values, limit)
        flat = values.reshape(values.shape[0], -1)
        XT = np.ascontiguousarray(flat.T, dtype=np.float64)
        k = XT.shape[0]
        work = self._scratch(k)
        last = len(self.stencils) - 1
        final = None
        for i, st in enumerate(self.stencils):
            if i < last:
                out = work["levels"][i]
            elif limit:
                out = None
            else:  # the last level writes straight into the row-major result
                final = np.empty((st.shape[0], k))
                out = final.T
            if hasattr(st, "work_size"):
                XT = st.apply_columns(XT, out=out, work=work["scratch"])
            else:  # the minimal protocol: apply_columns(XT) -> new (k, m) array
                XT = st.apply_columns(XT)
                if final is not None:
                    final[:] = XT.T
        if limit:
            final = np.ascontiguousarray(self.limit_op.matmul_columns(XT).T)
        elif final is None:
            final = np.ascontiguousarray(XT.T)
        return final.reshape((final.shape[0],) + values.shape[1:])

    def _apply_rows(self, values, limit):
        """:meth:`apply` through the stencils' native row-major form (:mod:`.native`)."""
        X = np.ascontiguousarray(values.reshape(values.shape[0], -1), dtype=np.float64)
        k = X.shape[1]
        work = self.__dict__.get("_rows_work")
        if work is None or work["k"] != k:
            work = {"k": k, "levels": [np.empty((st.shape[0], k)) for st in self.stencils[:-1]]}
            self.__dict__["_rows_work"] = work
        for i, st in enumerate(self.stencils):
            out = work["levels"][i] if i < len(self.stencils) - 1 else np.empty((st.shape[0], k))
            X = st.apply_rows(X, out)
        if limit:
            rows = np.arange(self.limit_op.shape[0], dtype=np.int64)
            X = native.csr_rows(self.limit_op, rows, X, np.empty((rows.size, k)))
        return X.reshape((X.shape[0],) + values.shape[1:])

    def _scratch(self, k):
        """Reusable buffers of :meth:`apply` for ``k`` value columns (kept between calls, so
        re-applying a cached refinement allocates only its result)."""
        work = self.__dict__.get("_work")
        if work is None or work["k"] != k:
            size = max((getattr(st, "work_size", 0) for st in self.stencils), default=0)
            work = {"k": k, "scratch": np.empty(size),
                    "levels": [np.empty((k, st.shape[0])) for st in self.stencils[:-1]]}
            self.__dict__["_work"] = work
        return work

    def apply_operators(self, values, limit=None):
        """:meth:`apply` through the CSR operators (the reference for the stencils)."""
        values = np.asarray(values)
        if values.shape[0] != self.n_verts_in:
            raise ValueError(f"expected {self.n_verts_in} values, got {values.shape[0]}")
        out = self.ops @ values if len(self.ops) else np.array(values, dtype=np.float64)
        if limit is None:
            limit = self.extra.get("limit", False)
        if limit:
            if self.limit_op is None:
                raise ValueError("this refinement has no limit step")
            out = self.limit_op @ out
        return out

    def operator(self, limit=None):
        """The composed single matrix (stencils grow each level; prefer :meth:`apply`)."""
        op = self.ops.composed() if len(self.ops) else CSR.identity(self.n_verts_in)
        if limit is None:
            limit = self.extra.get("limit", False)
        if limit and self.limit_op is not None:
            op = self.limit_op @ op
        return op


_USE_STENCILS = True


def use_stencils(flag):
    """Switch the structured stencil fast path of :meth:`Refinement.apply` on or off (for
    benchmarks and tests); returns the old flag."""
    global _USE_STENCILS
    old = _USE_STENCILS
    _USE_STENCILS = bool(flag)
    return old


# -- cache ----------------------------------------------------------------------------------
# entries (shape key, the key's arrays, refinement), oldest first; a lookup compares the arrays
# only of entries whose shapes, dtypes and scalars already match (a miss, the first click on a
# mesh, then costs nothing: a SHA-256 of an 81,920-triangle mesh's 2.6 MB of faces took 1.9 ms)
_CACHE: "list[tuple[tuple, tuple, Refinement]]" = []
_CACHE_SIZE = 8


def _shape_key(parts):
    """What ``parts`` (arrays and scalars) are without their arrays' values: every array's dtype
    and shape, every scalar's repr, and where the arrays stand among them."""
    return tuple(("array", p.dtype.str, p.shape) if isinstance(p, np.ndarray) else ("value", repr(p))
                 for p in parts)


def cached_refinement(key, build):
    """The cached :class:`Refinement` for ``key`` (a tuple of arrays and scalars), building it with
    ``build()`` if absent. A hit needs every scalar equal (by repr, as the key tells 1 from 1.0)
    and every array equal in dtype, shape and values (the cache keeps its own copies)."""
    shape = _shape_key(key)
    arrays = [p for p in key if isinstance(p, np.ndarray)]
    for i, (s, held, ref) in enumerate(_CACHE):
        if s == shape and all(np.array_equal(a, b) for a, b in zip(held, arrays)):
            _CACHE.append(_CACHE.pop(i))
            return ref
    ref = build()
    _CACHE.append((shape, tuple(np.array(a, copy=True) for a in arrays), ref))
    del _CACHE[:-_CACHE_SIZE]
    return ref


def clear_cache():
    _CACHE.clear()


# -- validation -----------------------------------------------------------------------------
def check_positions(V, n=None):
    """(n, k) float64 copy-free view of ``V``; ValueError on NaN/inf or a wrong row count."""
    V = np.asarray(V, dtype=np.float64)
    if V.ndim == 1:
        V = V[:, None]
    if n is not None and V.shape[0] != n:
        raise ValueError(f"expected {n} vertex rows, got {V.shape[0]}")
    if not np.isfinite(V).all():
        bad = int((~np.isfinite(V)).any(axis=tuple(range(1, V.ndim))).sum())
        raise ValueError(f"{bad} vertices have NaN or infinite coordinates; fix or delete them first")
    return V


# -- the skeleton every scheme shares ---------------------------------------------------------
def refine_positions(refinement, V, *args, **options):
    """``refinement(len(V), *args, **options)`` applied to ``V``: the ``scheme(V, ...)`` API.

    Returns ``(V', offsets', corners', face_parent)``."""
    V = check_positions(V)
    ref = refinement(V.shape[0], *args, **options)
    return ref.apply(V), ref.offsets, ref.corners, ref.face_parent


def check_scheme_args(offsets, corners, levels, **choices):
    """int64 faces and ``levels >= 0``; each ``name=(value, allowed)`` of ``choices`` checked.

    Returns ``(offsets, corners, levels)``."""
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    levels = int(levels)
    if levels < 0:
        raise ValueError("levels must be >= 0")
    for name, (value, allowed) in choices.items():
        if value not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return offsets, corners, levels


def check_creases(edge_crease, vertex_crease):
    """float64 crease arrays (or None), finite."""
    out = []
    for name, a in (("edge_crease", edge_crease), ("vertex_crease", vertex_crease)):
        a = None if a is None else np.asarray(a, dtype=np.float64)
        if a is not None and not np.isfinite(a).all():
            raise ValueError(f"{name} contains NaN or infinite values")
        out.append(a)
    return out


def check_crease_shapes(ec, vc, n_edges, n_verts):
    """One edge crease per edge and one vertex crease per vertex, when given."""
    if ec is not None and ec.shape != (n_edges,):
        raise ValueError(f"edge_crease must have one value per edge ({n_edges}), got shape {ec.shape}")
    if vc is not None and vc.shape != (n_verts,):
        raise ValueError(f"vertex_crease must have one value per vertex ({n_verts}), got shape {vc.shape}")


def scheme_refinement(build, cache, *key):
    """``build()``, or the cached result for the topology key of ``key`` (arrays and scalars;
    None counts as the word "none")."""
    if not cache:
        return build()
    return cached_refinement(tuple("none" if k is None else k for k in key), build)


def limit_distance(L, V_refined, diagonal=None):
    """Largest ``|L @ V - V|`` over the refined vertices, relative to ``diagonal`` (the bounding
    box diagonal of ``V_refined`` unless given): the limit error of the schemes."""
    V_refined = np.asarray(V_refined, dtype=np.float64)
    if diagonal is None:
        diagonal = bounding_box_diagonal(V_refined)
    d = largest_row_norm(L @ V_refined - V_refined)
    return float(d / diagonal) if diagonal > 0 else float(d)


def exact_limit_operator(topo, es, vs, boundary, manifold, refine_level, limit_operator, sharpen):
    """Limit masks, exact also where semi-sharp creases remain.

    The limit masks hold only once every sharpness has decayed to 0 or infinity, so refine
    ``ceil(max semi-sharpness)`` more levels first (``refine_level(topo, es, vs) -> (S, child,
    es, vs)``, re-tagging with ``sharpen`` on non-manifold input): a vertex keeps its index when
    refined (vertex points come first), so its limit is row ``i`` of the finer level's masks
    (``limit_operator(topo, es, vs)``) carried back through those levels.
    """
    from .sharpness import INFINITE_SHARPNESS

    semi = np.concatenate([es[(es > 0) & (es < INFINITE_SHARPNESS)],
                           vs[(vs > 0) & (vs < INFINITE_SHARPNESS)]])
    extra = int(np.ceil(semi.max())) if semi.size else 0
    n = topo.n_verts
    chain = []
    for _ in range(extra):
        if not manifold:
            es, vs = sharpen(topo, es, vs, boundary)
        S, topo, es, vs = refine_level(topo, es, vs)
        chain.append(S)
    L = limit_operator(topo, es, vs)
    for S in reversed(chain):
        L = L.head(S.shape[0]) @ S if L.shape[0] > S.shape[0] else L @ S
    return L.head(n)


class LevelStencil:
    """What the schemes' one-level stencils share: output and scratch buffers, the vertex
    points ``a x + s`` and the special rows recomputed from their exact CSR rows (``fix``)."""

    def _buffers(self, XT, out, work):
        if out is None:
            out = np.empty((XT.shape[0], self.shape[0]))
        if work is None or work.size < self.work_size:
            work = np.empty(self.work_size)
        return out, work

    def _vertex_points(self, row, x, s):
        np.multiply(x, self.a, out=row)
        row += s

    def _fixed_rows(self, XT, out):
        if self.fix_rows.size:
            out[:, self.fix_rows] = self.fix.matmul_columns(XT)
        return out


# -- face-corner data -----------------------------------------------------------------------
def corner_topology(offsets, corners, values, split_fans=False):
    """The mesh face-corner data (UVs) is refined on, so seams stay seams.

    Corners that share a vertex *and* an equal value are welded into one value vertex; the
    value mesh has the same faces, its corners pointing at value vertices. Where UV islands
    touch at a single point (or seams meet with equal values on both sides), one value vertex
    gets several fans of faces, i.e. the value mesh is pinched there although the surface is
    not; ``split_fans`` gives such a vertex one copy per fan (same value), so every island is
    refined on its own, as if the touching point were a seam.

    Parameters
    ----------
    offsets : (F + 1,) int64
    corners : (C,) int64
    values : (C, k) float
        One value per face corner.
    split_fans : bool

    Returns
    -------
    vertex_values : (m, k) float64
        Value of every value vertex.
    value_index : (C,) int64
        Value vertex of every corner (the value mesh's corners).
    split : int
        Number of pinched value vertices that were split (0 without ``split_fans``).
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    corners = np.asarray(corners, dtype=np.int64)
    if values.shape[0] != corners.size:
        raise ValueError(f"expected one value per corner ({corners.size}), got {values.shape[0]}")
    vertex_values, value_index = _weld(corners, values)
    split = 0
    if split_fans and corners.size:
        value_topo = Topology(len(vertex_values), offsets, value_index)
        fans = value_topo.vertex_fans
        split = int((fans > 1).sum())
        if split:
            fan = value_topo.corner_fan   # one label per (value vertex, fan), 0..k-1
            parent = np.empty(int(fan.max()) + 1, dtype=np.int64)
            parent[fan] = value_index
            vertex_values, value_index = np.take(vertex_values, parent, axis=0), fan
    return vertex_values, value_index, split


def _weld(corners, values):
    """Value vertices of :func:`corner_topology`: ``(vertex_values (m, k), value_index (C,))``.

    Without a sort: each corner is compared with one representative corner of its vertex;
    the corners that agree with it (all of them away from seams) take the representative's
    value vertex, and only the others (seam corners) are welded by :func:`_unique_rows`.
    Value vertices come in vertex order, those of the seam corners after them."""
    if not corners.size:
        return values[:0].copy(), np.zeros(0, dtype=np.int64)
    n = int(corners.max()) + 1
    representative = np.empty(n, dtype=np.int64)
    representative[corners] = np.arange(corners.size, dtype=np.int64)   # any corner of the vertex
    used = np.zeros(n, dtype=bool)
    used[corners] = True
    vertex_id = np.cumsum(used) - 1
    n_used = int(vertex_id[-1]) + 1
    rep = representative[corners]
    differs = np.zeros(corners.size, dtype=bool)
    for k in range(values.shape[1]):   # (column by column: see ..mesh.bounds)
        column = values[:, k]
        differs |= column != column[rep]
    other = np.flatnonzero(differs)
    value_index = vertex_id[corners]
    vertex_values = np.take(values, representative[used], axis=0)   # (np.take: faster than fancy indexing)
    if other.size:
        keyed = np.concatenate([corners[other, None].astype(np.float64), values[other]], axis=1)
        uniq, inverse = _unique_rows(keyed)
        value_index[other] = n_used + inverse
        vertex_values = np.concatenate([vertex_values, uniq[:, 1:]])
    return vertex_values, value_index


def _unique_rows(a):
    """``np.unique(a, axis=0, return_inverse=True)`` (same rows, order and inverse) by one
    lexicographic sort, several times faster than numpy's structured-row unique."""
    if not len(a):
        return a.copy(), np.zeros(0, dtype=np.int64)
    order = np.lexsort(a.T[::-1])
    rows = a[order]
    first = np.empty(len(rows), dtype=bool)
    first[0] = True
    np.any(rows[1:] != rows[:-1], axis=1, out=first[1:])
    inverse = np.empty(len(rows), dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    return rows[first], inverse


def refine_corner_values(refiner, offsets, corners, values, split_fans=False, **options):
    """Refine face-corner data (UVs) on its own topology (:func:`corner_topology`).

    The value mesh is refined by ``refiner`` — a function ``refiner(n_verts, offsets, corners,
    **options) -> Refinement`` whose child faces come in the same order for any corner indexing,
    like the schemes in this package — and the refined values are read back per refined corner.

    Parameters
    ----------
    refiner : callable
    offsets : (F + 1,) int64
    corners : (C,) int64
    values : (C, k) float
        One value per face corner.
    split_fans : bool
        See :func:`corner_topology` (for schemes that need a manifold value mesh: Butterfly).

    Returns
    -------
    (C', k) float64 values of the refined corners.
    """
    vertex_values, value_index, _ = corner_topology(offsets, corners, values, split_fans)
    ref = refiner(len(vertex_values), offsets, value_index, **options)
    return np.take(ref.apply(vertex_values), ref.corners, axis=0)   # (faster than fancy indexing)
