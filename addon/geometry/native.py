"""Optional native kernels: the ``advgfx_native`` wheel (a small C library loaded by ctypes).

numpy runs each stencil as one pass per operation and per value column, so re-applying a cached
refinement is bound by memory traffic (index arrays and temporaries read again and again). The C
functions in ``_native/advgfx_native.c`` do a level in one pass over the faces with all value
columns at once, about 3x faster than the numpy stencils on 98k quads at level 3 (README). They
are a fast path only: when the wheel is missing (a platform it is not built for) or switched off
(:func:`use_native`), the numpy stencils run, with the same results to rounding.

The library is plain C (no Python API), so one build serves every CPython; it is packed by
``scripts/build_native.py`` into ``wheels/`` and listed in the extension manifest.
"""

from __future__ import annotations

import ctypes

import numpy as np

__all__ = ["available", "use_native", "cc_level", "csr_rows", "normals_spacing", "occluded8", "ao_trace", "round_stats",
           "intersect8", "rad_light8", "mb_eval", "mb_critical", "mb_polygonize", "mb_project", "mb_mesh_distance",
           "mb_closed_topology", "mb_flip_creases", "mb_crossings", "threads", "set_threads", "beside", "shutdown",
           "sm_smooth", "ls_ring_sums", "side_order", "vertex_fans", "split_edges", "ls_ring_offsets",
           "loop_limit_norm", "rs_smooth", "side_edges", "midpoint_moves"]

VERSION = 10  # the C library's ABI (ADVGFX_NATIVE_VERSION): a library of any other is not used
_STATE = {"lib": None, "loaded": False, "on": True, "why": "", "threads": None, "pool": None}

# every entry point and its C signature: a library that lacks one is refused whole
_I64, _PTR = ctypes.c_int64, ctypes.c_void_p
_SIGNATURES = {
    "advgfx_cc_level": [_I64, _I64, _I64, _I64] + [_PTR] * 7,
    "advgfx_csr_rows": [_I64, _I64] + [_PTR] * 6,
    "advgfx_normals_spacing": [_I64, _I64] + [_PTR] * 5,
    "advgfx_finish_normals_spacing": [_I64] + [_PTR] * 3,
    "advgfx_ao_trace": [_PTR, _PTR, _I64, _I64, ctypes.c_int] + [_PTR] * 7 + [ctypes.c_float, _PTR],
    "advgfx_ao_trace_footprint": [_PTR, _PTR, _I64, _I64, ctypes.c_int] + [_PTR] * 10 + [ctypes.c_float, _PTR],
    "advgfx_round_stats": [_I64, _I64, _I64] + [_PTR] * 3,
    "advgfx_occluded8": [_PTR, _PTR, _I64, _I64] + [_PTR] * 7 + [ctypes.c_float, _PTR],
    # radiosity (ABI 6)
    "advgfx_intersect8": [_PTR, _PTR, _I64, _I64] + [_PTR] * 7 + [ctypes.c_float, _PTR, _PTR],
    "advgfx_rad_light8": [_PTR, _PTR, _I64, _I64] + [_PTR] * 4 + [_I64] + [_PTR] * 3,
    # implicit surfaces (#16, ABI 7): a metaball field is (ipar, fpar, elements, start, items)
    "advgfx_mb_eval": [_PTR] * 5 + [_I64] + [_PTR] * 3,
    "advgfx_mb_polygonize": [_PTR] * 12,  # + the lattice's plane coordinates (ABI 9)
    "advgfx_mb_take": [_PTR] * 4,
    "advgfx_mb_march_new": [_PTR] * 11,
    "advgfx_mb_march_blocks": [_PTR, _I64, _I64, _I64],
    "advgfx_mb_march_split": [_PTR],
    "advgfx_mb_march_slabs": [_PTR, _I64, _I64, _I64],
    "advgfx_mb_march_finish": [_PTR, _PTR],
    "advgfx_mb_critical": [_PTR] * 5 + [_I64, _PTR, _PTR, _I64, _PTR, _PTR],  # ABI 9
    "advgfx_mb_project": [_PTR] * 5 + [_I64, _PTR, ctypes.c_double, ctypes.c_double,
                                        ctypes.c_double, _I64, _PTR, _PTR],
    "advgfx_mb_mesh_distance_n": [_PTR] * 7 + [_I64, _PTR, _I64, _PTR, _PTR, _I64, _I64, _PTR, _PTR],
    "advgfx_mb_closed_topology": [_I64, _I64] + [_PTR] * 4,
    "advgfx_mb_crossings": [_PTR, _I64, _PTR, _I64, _PTR, _PTR, _PTR],
    "advgfx_mb_flip_creases": [_PTR] * 7 + [_I64, _I64, _PTR, _PTR, _I64, _PTR],
    # the AO image target's texel fit (#21, ABI 7)
    "advgfx_sm_smooth": [_I64, _I64, _I64] + [_PTR] * 6 + [ctypes.c_double] + [_PTR] * 3,
    # the subdivision operator's limit error (#17, ABI 8)
    "advgfx_ls_ring_sums": [_I64] * 4 + [_PTR] * 2 + [ctypes.c_double] * 2 + [_PTR],
    # and its topology steps (#17, ABI 8)
    "advgfx_ls_side_order": [_I64, _I64] + [_PTR] * 3,
    "advgfx_ls_vertex_fans": [_I64, _I64] + [_PTR] * 4,
    # and the 1-to-4 split's child edges (#17, third round)
    "advgfx_ls_split_edges": [_I64] * 3 + [_PTR] * 8,
    "advgfx_ls_ring_offsets": [_I64] * 4 + [_PTR] * 2 + [ctypes.c_double] * 2 + [_PTR] * 3,
    "advgfx_ls_loop_limit_max": [_I64] * 3 + [_PTR] * 7,
    "advgfx_ls_side_edges": [_I64] * 2 + [_PTR] * 6,
    "advgfx_ls_midpoint_moves": [_I64] * 3 + [_PTR] * 2 + [_I64] + [_PTR] * 2,
    # the radiosity vertex target's fit (#18, ABI 9)
    "advgfx_rs_smooth": [_I64, _PTR, _PTR, _I64, ctypes.c_double, ctypes.c_double] + [_PTR] * 5 + [ctypes.c_double]
    + [_PTR] * 3,
}
_RESTYPES = {"advgfx_mb_polygonize": ctypes.c_void_p, "advgfx_ls_side_order": ctypes.c_int,
             "advgfx_ls_split_edges": ctypes.c_int, "advgfx_rs_smooth": ctypes.c_int,
             "advgfx_ls_side_edges": ctypes.c_int64, "advgfx_ls_midpoint_moves": ctypes.c_double,
             "advgfx_ls_loop_limit_max": ctypes.c_double,
             "advgfx_mb_crossings": ctypes.c_int64, "advgfx_mb_march_new": ctypes.c_void_p,
             "advgfx_mb_march_blocks": ctypes.c_int64, "advgfx_mb_march_split": ctypes.c_int64,
             "advgfx_mb_march_slabs": ctypes.c_int64, "advgfx_mb_march_finish": ctypes.c_int64}


def _load():
    """The library, or None (the reason in ``_STATE["why"]``): not installed, not loadable here,
    another ABI (an older or newer wheel than this add-on's), or an entry point missing. Every
    check runs before the library is handed out, so a mismatch means the numpy paths, never a
    call with the wrong signature."""
    if _STATE["loaded"]:
        return _STATE["lib"]
    _STATE["loaded"] = True
    try:
        import advgfx_native
        lib = ctypes.CDLL(advgfx_native.LIBRARY)
        lib.advgfx_native_version.restype = ctypes.c_int
        lib.advgfx_native_version.argtypes = []
        found = lib.advgfx_native_version()
        if found != VERSION:
            _STATE["why"] = f"advgfx_native has ABI {found}, this add-on needs {VERSION}"
            return None
        for name, args in _SIGNATURES.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = _RESTYPES.get(name), args
    except (ImportError, OSError, AttributeError) as exc:
        _STATE["why"] = f"advgfx_native not loaded: {exc}"
        return None
    _STATE["lib"] = lib
    return lib


def available():
    """Whether the native kernels are loaded and switched on."""
    return _STATE["on"] and _load() is not None


def threads():
    """Threads the marcher uses: 2 where this process may run on two or more cores, else 1
    (:func:`set_threads` overrides)."""
    if _STATE["threads"] is None:
        import os

        try:
            cores = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cores = os.cpu_count() or 1
        _STATE["threads"] = 2 if cores >= 2 else 1
    return _STATE["threads"]


def set_threads(n):
    """Use ``n`` (1 or 2) threads in the marcher (tests, benchmarks); returns the old number."""
    if n not in (1, 2):
        raise ValueError(f"threads must be 1 or 2 (got {n})")
    old = threads()
    _STATE["threads"] = n
    return old


def beside(first, second):
    """``first()`` here and ``second()`` on one worker thread at the same time where
    :func:`threads` is 2 and the library is in use (its C calls release the GIL: ctypes), else
    one after the other; both results. Two independent computations, so the results do not
    depend on it."""
    if threads() < 2 or not available():
        return first(), second()
    if _STATE["pool"] is None:
        from concurrent.futures import ThreadPoolExecutor

        _STATE["pool"] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="advgfx_native")
    later = _STATE["pool"].submit(second)
    try:
        here = first()
    finally:
        there = later.result()
    return here, there


def shutdown():
    """Stop :func:`beside`'s worker thread (the add-on's ``unregister``: a disabled add-on
    leaves no thread behind); a later :func:`beside` starts it again."""
    pool, _STATE["pool"] = _STATE["pool"], None
    if pool is not None:
        pool.shutdown(wait=True)


def use_native(flag):
    """Switch the native kernels on or off (for tests and benchmarks); returns the old flag."""
    old = _STATE["on"]
    _STATE["on"] = bool(flag)
    return old


def _ptr(a, dtype):
    if a.dtype != dtype or not a.flags.c_contiguous:
        raise ValueError(f"native kernels need C-contiguous {np.dtype(dtype).name} arrays")
    return a.ctypes.data


def cc_level(offsets, corners, corner_edge, a, b, X, out, n_edges):
    """One smooth Catmull-Clark level into ``out`` ((n + E + F, k) float64), see the C source.
    Every array is kept referenced by the caller for the duration of the call."""
    n, k = X.shape
    F = offsets.size - 1
    if out.shape != (n + n_edges + F, k):
        raise ValueError("output rows must be n + E + F")
    _load().advgfx_cc_level(n, n_edges, F, k, _ptr(offsets, np.int64), _ptr(corners, np.int64),
                            _ptr(corner_edge, np.int64), _ptr(a, np.float64), _ptr(b, np.float64),
                            _ptr(X, np.float64), _ptr(out, np.float64))
    return out


def ls_ring_sums(n, corners, size, X, w_next, w_opp=0.0):
    """(n, k): per vertex, the sum over its corners of ``w_next`` x[next corner] + ``w_opp``
    x[the corner after], on faces of ``size`` corners (``corners`` face by face)."""
    corners = np.ascontiguousarray(corners, dtype=np.int64)
    X = np.ascontiguousarray(X, dtype=np.float64)
    if corners.size % size or X.ndim != 2:
        raise ValueError("corners must fill whole faces and values be (n, k)")
    out = np.empty((n, X.shape[1]))
    _load().advgfx_ls_ring_sums(n, corners.size // size, size, X.shape[1], _ptr(corners, np.int64),
                                _ptr(X, np.float64), float(w_next), float(w_opp), _ptr(out, np.float64))
    return out


def side_order(n, a, b=None):
    """(m,) int64 stable argsort of the sides ``(a[i], b[i])`` by ``(min, max)``: equal to
    ``np.argsort(np.minimum(a, b) * n + np.maximum(a, b), kind="stable")`` (two counting sorts,
    O(m + n)); without ``b`` the stable argsort of ``a``. Every value in ``[0, n)``."""
    a = np.ascontiguousarray(a, dtype=np.int64)
    b = None if b is None else np.ascontiguousarray(b, dtype=np.int64)
    if a.ndim != 1 or (b is not None and a.shape != b.shape):
        raise ValueError("a and b must be (m,) arrays of one length")
    order = np.empty(a.size, dtype=np.int64)
    if _load().advgfx_ls_side_order(int(n), a.size, _ptr(a, np.int64), None if b is None else _ptr(b, np.int64),
                                    _ptr(order, np.int64)):
        raise MemoryError("advgfx_ls_side_order: out of memory")
    return order


def ls_ring_offsets(n, corners, size, X, w_next, w_opp, w_self, scale):
    """(n, k): ``scale[v] * (ring sum - w_self[v] x[v])`` per vertex, the ring sum as in
    :func:`ls_ring_sums` (the same operations as that and two numpy passes)."""
    corners, X, w_self, scale = _ring_arguments(n, corners, size, X, w_self, scale)
    out = np.empty((n, X.shape[1]))
    _load().advgfx_ls_ring_offsets(n, corners.size // size, size, X.shape[1], _ptr(corners, np.int64),
                                   _ptr(X, np.float64), float(w_next), float(w_opp), _ptr(w_self, np.float64),
                                   _ptr(scale, np.float64), _ptr(out, np.float64))
    return out


def loop_limit_norm(n, corners, X, degree, corner_count, eligible, chi_of):
    """``(largest row length, number of vertices not clean)`` of Loop's local limit offsets on
    triangles ``corners`` (:func:`..subdivision.loop._largest_limit_offset`): a vertex is clean
    when its corner count is its degree (and ``eligible``, (n,) bool or None); its ring weight
    is ``chi_of[max(degree, 1)]``; rows not clean count 0."""
    corners = np.ascontiguousarray(corners, dtype=np.int64)
    X = np.ascontiguousarray(X, dtype=np.float64)
    degree = np.ascontiguousarray(degree, dtype=np.int64)
    corner_count = np.ascontiguousarray(corner_count, dtype=np.int64)
    chi_of = np.ascontiguousarray(chi_of, dtype=np.float64)
    if eligible is not None:
        eligible = np.ascontiguousarray(eligible, dtype=np.uint8)
    if (corners.size % 3 or X.ndim != 2 or len(X) != n or degree.shape != (n,) or corner_count.shape != (n,)
            or (eligible is not None and eligible.shape != (n,)) or chi_of.size <= int(degree.max(initial=1))):
        raise ValueError("loop_limit_norm: triangles, (n, k) values, (n,) counts and a weight per valence")
    special = np.zeros(1, dtype=np.int64)
    best = _load().advgfx_ls_loop_limit_max(n, corners.size // 3, X.shape[1], _ptr(corners, np.int64),
                                            _ptr(X, np.float64), _ptr(degree, np.int64),
                                            _ptr(corner_count, np.int64),
                                            None if eligible is None else _ptr(eligible, np.uint8),
                                            _ptr(chi_of, np.float64), _ptr(special, np.int64))
    if best < 0:
        raise MemoryError("advgfx_ls_loop_limit_max: out of memory")
    return float(np.sqrt(best)), int(special[0])


def _ring_arguments(n, corners, size, X, w_self, scale):
    corners = np.ascontiguousarray(corners, dtype=np.int64)
    X = np.ascontiguousarray(X, dtype=np.float64)
    w_self = np.ascontiguousarray(w_self, dtype=np.float64)
    scale = np.ascontiguousarray(scale, dtype=np.float64)
    if corners.size % size or X.ndim != 2 or w_self.shape != (n,) or scale.shape != (n,) or len(X) != n:
        raise ValueError("corners must fill whole faces, values be (n, k) and the weights (n,)")
    return corners, X, w_self, scale


def split_edges(n, E, ce, own_sorted, edge_sorted, pos, slot_out, slot_in):
    """The 1-to-4 split's ``(child_edges (2E + 3F, 2), corner_edge (12 F,))`` from the parent's
    (see the C source and :class:`..subdivision.triangles._ChildEdges`), or None when two
    corners span the same two edges."""
    a = [np.ascontiguousarray(x, dtype=np.int64) for x in (ce, own_sorted, edge_sorted, pos, slot_out, slot_in)]
    F = a[0].size // 3
    if a[0].size != 3 * F or a[4].size != 3 * F or a[5].size != 3 * F or not a[1].size == a[2].size == a[3].size == 2 * E:
        raise ValueError("split_edges: ce, slot_out, slot_in must be (F, 3) and the ends (2E,)")
    child_edges = np.empty((2 * E + 3 * F, 2), dtype=np.int64)
    cedge = np.empty(12 * F, dtype=np.int64)
    status = _load().advgfx_ls_split_edges(int(n), int(E), F, *(_ptr(x, np.int64) for x in a),
                                           _ptr(child_edges, np.int64), _ptr(cedge, np.int64))
    if status < 0:
        raise MemoryError("advgfx_ls_split_edges: out of memory")
    return None if status else (child_edges, cedge)


def side_edges(n, a, b=None):
    """``(edges (E, 2), side_edge (m,), count (E,), order (m,))`` of the sides ``(a[i], b[i])``
    with ends in ``[0, n)``: the distinct ``(min, max)`` sorted, every side's among them, how
    many sides each has, and ``np.argsort(min * n + max, kind="stable")``, in one call (the
    arrays :class:`..mesh.topology.Topology` and :func:`..subdivision.triangles.triangle_edges`
    compute). Without ``b``, ``a`` holds triangles, side ``i`` running from corner ``i`` to the
    next of its face. ``edges`` and ``count`` are the first E rows of (m,)-row buffers."""
    a = np.ascontiguousarray(a, dtype=np.int64)
    b = None if b is None else np.ascontiguousarray(b, dtype=np.int64)
    m = a.size
    if a.ndim != 1 or (b is None and m % 3) or (b is not None and b.shape != a.shape):
        raise ValueError("side_edges: a and b must be (m,) arrays of one length (without b: whole triangles)")
    order, side_edge = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64)
    edges, count = np.empty((m, 2), dtype=np.int64), np.empty(m, dtype=np.int64)
    E = _load().advgfx_ls_side_edges(int(n), m, _ptr(a, np.int64), None if b is None else _ptr(b, np.int64),
                                     _ptr(order, np.int64), _ptr(side_edge, np.int64), _ptr(edges, np.int64),
                                     _ptr(count, np.int64))
    if E < 0:
        raise MemoryError("advgfx_ls_side_edges: out of memory")
    return edges[:E], side_edge, count[:E], order


def midpoint_moves(X, first, a, b, largest=True):
    """``(largest_row_norm(X[first:first + m] - 0.5 * (X[a] + X[b])), np.abs(X).max(initial=0.0))``
    of the (n, k) values ``X`` and the (m,) ends ``a``, ``b`` (the same numbers: the same
    operations in the same order, without the temporaries; NaN where numpy's would be);
    without ``largest`` the second is 0.0 (not computed)."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    a = np.ascontiguousarray(a, dtype=np.int64)
    b = np.ascontiguousarray(b, dtype=np.int64)
    if X.ndim != 2 or a.shape != b.shape or a.ndim != 1 or first + a.size > len(X) or first < 0:
        raise ValueError("midpoint_moves: X must be (n, k) with rows first .. first + m and a, b (m,)")
    if a.size and (min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= len(X)):
        raise ValueError("midpoint_moves: ends out of range")
    top = ctypes.c_double()
    sq = _load().advgfx_ls_midpoint_moves(a.size, X.shape[1], int(first), _ptr(a, np.int64), _ptr(b, np.int64),
                                          len(X) if largest else 0, _ptr(X, np.float64), ctypes.addressof(top))
    return float(np.sqrt(sq)), float(top.value)


def vertex_fans(n, corners, succ):
    """(n,) int64 number of fans around each vertex from ``succ`` (C,), the corner after each
    corner around its vertex (-1 at a boundary); ``succ`` must be injective (see the C source)."""
    corners = np.ascontiguousarray(corners, dtype=np.int64)
    succ = np.ascontiguousarray(succ, dtype=np.int64)
    fans = np.empty(int(n), dtype=np.int64)
    visited = np.empty(corners.size, dtype=np.uint8)
    _load().advgfx_ls_vertex_fans(int(n), corners.size, _ptr(corners, np.int64), _ptr(succ, np.int64),
                                  _ptr(fans, np.int64), _ptr(visited, np.uint8))
    return fans


def csr_rows(op, rows, X, out):
    """``out[rows] = op @ X`` for a :class:`~.sparse.CSR` ``op`` and row-major ``X`` / ``out``."""
    if rows.size != op.shape[0] or X.shape[0] != op.shape[1] or X.shape[1] != out.shape[1]:
        raise ValueError("rows, operator and values do not fit together")
    _load().advgfx_csr_rows(rows.size, X.shape[1], _ptr(op.indptr, np.int64), _ptr(op.indices, np.int64),
                            _ptr(op.data, np.float64), _ptr(rows, np.int64), _ptr(X, np.float64),
                            _ptr(out, np.float64))
    return out


def normals_spacing(V, offsets, corners, normals=True):
    """(n, 3) unit corner-angle-weighted vertex normals and (n,) mean edge length per vertex
    over its corners' edges, as ``occlusion.vertex_normals`` / ``occlusion.corner_spacing``
    (``normals=False``: the spacing only, the normals returned as None)."""
    V = np.ascontiguousarray(V, dtype=np.float64).reshape(-1, 3)
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    corners = np.ascontiguousarray(corners, dtype=np.int64)
    n = len(V)
    if corners.size and (corners.min() < 0 or corners.max() >= n):
        raise ValueError("corner indices out of range")
    out = np.empty((n, 3)) if normals else None
    spacing = np.empty(n)
    lib = _load()
    lib.advgfx_normals_spacing(n, offsets.size - 1, _ptr(offsets, np.int64), _ptr(corners, np.int64),
                               _ptr(V, np.float64), None if out is None else out.ctypes.data,
                               _ptr(spacing, np.float64))
    count = np.bincount(corners, minlength=n).astype(np.int64)
    lib.advgfx_finish_normals_spacing(n, _ptr(count, np.int64), None if out is None else out.ctypes.data,
                                      _ptr(spacing, np.float64))
    return out, spacing


def occluded8(function, scene, origins, directions, tfar):
    """(k,) bool hits of rays through Embree's ``rtcOccluded8`` (``function``: its address,
    ``scene``: an ``RTCScene``), 8 consecutive rays a packet. ``origins``, ``directions``:
    (k, 3) float32 arrays of any (equal, 4-byte multiple) strides; ``tfar`` scalar or (k,)."""
    rays, keep = _packet_rays(origins, directions, tfar)
    out = np.empty(len(origins), dtype=np.int8)
    _load().advgfx_occluded8(function, scene, *rays, out.ctypes.data)
    del keep
    return out.view(bool)


def _packet_rays(origins, directions, tfar):
    """The ray arguments of the packet kernels (count, stride, the six coordinate pointers,
    tfar pointer or None, scalar tfar) and the arrays they point into (keep them alive)."""
    k = len(origins)
    o = np.asarray(origins, dtype=np.float32)
    d = np.asarray(directions, dtype=np.float32)
    if o.strides != d.strides or o.shape != (k, 3) or d.shape != (k, 3) or o.strides[0] % 4 or o.strides[1] % 4:
        o = np.ascontiguousarray(o)
        d = np.ascontiguousarray(d)
    stride, comp = o.strides[0] // 4, o.strides[1]
    t_arr = None if np.ndim(tfar) == 0 else np.ascontiguousarray(np.broadcast_to(tfar, (k,)), dtype=np.float32)
    t0 = float(tfar) if t_arr is None else 0.0
    ob, db = o.ctypes.data, d.ctypes.data
    return ((k, stride, ob, ob + comp, ob + 2 * comp, db, db + comp, db + 2 * comp,
             None if t_arr is None else t_arr.ctypes.data, t0), (o, d, t_arr))


def ao_trace(function, scene, m, N, O, tfar, turn, net=None, words=None, jitter=None, strata=None,
             footprint=None):
    """(n, m) int8, 1 where a ray is unoccluded: the ``m`` AO rays of every point made (as
    ``occlusion._direction_block`` makes them, from the same random words) and traced through
    ``rtcOccluded8`` in one C call. Sobol: ``net`` (2, m) uint32, ``words`` (2, 2, n) uint32;
    jitter: ``jitter`` (2, n, m) float32 uniforms, ``strata`` (2m + 2,) float32.
    ``footprint``: ``(D, B, fwords)`` to jitter every ray over its texel (``D`` (n, 4, 3) float64
    dP/dx, dP/dy, dN/dx, dN/dy; ``B`` (n, 3, 3) float64 b, db/dx, db/dy; ``fwords`` (n,) uint32:
    see ``occlusion.sampler._footprint_offsets``), ABI 7."""
    N = np.ascontiguousarray(N, dtype=np.float64)
    O = np.ascontiguousarray(O, dtype=np.float64)
    turn = np.ascontiguousarray(turn, dtype=np.float64)
    n = len(N)
    if O.shape != (n, 3) or N.shape != (n, 3) or turn.shape != (n,):
        raise ValueError("points, normals and turns do not fit together")
    sobol = net is not None
    if sobol:
        net = np.ascontiguousarray(net, dtype=np.uint32)
        words = np.ascontiguousarray(words, dtype=np.uint32)
        if net.shape != (2, m) or words.shape != (2, 2, n):
            raise ValueError("Sobol net or words of the wrong shape")
    else:
        jitter = np.ascontiguousarray(jitter, dtype=np.float32)
        strata = np.ascontiguousarray(strata, dtype=np.float32)
        if jitter.shape != (2, n, m) or strata.shape != (2 * m + 2,):
            raise ValueError("jitter or strata of the wrong shape")
    f = np.empty((n, m), dtype=np.int8)
    args = (function, scene, n, m, int(sobol),
            net.ctypes.data if sobol else None, words.ctypes.data if sobol else None,
            None if sobol else jitter.ctypes.data, None if sobol else strata.ctypes.data,
            turn.ctypes.data, N.ctypes.data, O.ctypes.data)
    t = float(tfar) if np.isfinite(tfar) else float("inf")
    if footprint is None:
        _load().advgfx_ao_trace(*args, t, f.ctypes.data)
        return f
    D, B, fw = (np.ascontiguousarray(a, dtype=d) for a, d in zip(footprint, (np.float64, np.float64, np.uint32)))
    if D.shape != (n, 4, 3) or B.shape != (n, 3, 3) or fw.shape != (n,):
        raise ValueError("texel footprints of the wrong shape")
    _load().advgfx_ao_trace_footprint(*args, D.ctypes.data, B.ctypes.data, fw.ctypes.data, t, f.ctypes.data)
    return f


def round_stats(f, k1, k2):
    """Unoccluded count (n,) int64 and block-contrast variance (n,) float64 of an AO round
    ``f`` (n, k1 * k2) int8, ``k1`` and ``k2`` even (``occlusion._round_variance``'s main case)."""
    f = np.ascontiguousarray(f, dtype=np.int8)
    n, m = f.shape
    if m != k1 * k2 or k1 % 2 or k2 % 2:
        raise ValueError("the round must be a k1 x k2 grid of even sides")
    hits = np.empty(n, dtype=np.int64)
    var = np.empty(n)
    _load().advgfx_round_stats(n, k1, k2, f.ctypes.data, hits.ctypes.data, var.ctypes.data)
    return hits, var


# --- radiosity (issue #18, ABI 6) -------------------------------------------------------------

def intersect8(function, scene, origins, directions, tfar):
    """(prim (k,) int64, t (k,) float32): the first triangle each ray meets through Embree's
    ``rtcIntersect8`` (``function``: its address, ``scene``: an ``RTCScene``), -1 and ``tfar``
    where none; 8 consecutive rays a packet, arguments as :func:`occluded8`."""
    rays, keep = _packet_rays(origins, directions, tfar)
    prim = np.empty(len(origins), dtype=np.int64)
    t = np.empty(len(origins), dtype=np.float32)
    _load().advgfx_intersect8(function, scene, *rays, prim.ctypes.data, t.ctypes.data)
    del keep
    return prim, t


def rad_light8(function, scene, e, u1, u2, table, O, N):
    """(n, k, 3) float64: the emitters' light samples of :meth:`.radiosity.emitters.EmitterSampler._block`
    made and traced in C (``function``, ``scene``: ``rtcOccluded8`` and the ``RTCScene``): ``e``
    (n, k) int64 emitter columns of ``table`` (16, ne), ``u1`` (n, k) the rescaled radial uniform,
    ``u2`` (n, k) the other, ``O`` / ``N`` (n, 3) origins and normals; 0 where blocked."""
    e = np.ascontiguousarray(e, dtype=np.int64)
    u1 = np.ascontiguousarray(u1, dtype=np.float64)
    u2 = np.ascontiguousarray(u2, dtype=np.float64)
    table = np.ascontiguousarray(table, dtype=np.float64)
    O = np.ascontiguousarray(O, dtype=np.float64)
    N = np.ascontiguousarray(N, dtype=np.float64)
    n, k = e.shape
    if table.shape[0] != 16 or O.shape != (n, 3) or N.shape != (n, 3) or u1.shape != (n, k) or u2.shape != (n, k):
        raise ValueError("light-sample arrays do not fit together")
    if e.size and (e.min() < 0 or e.max() >= table.shape[1]):
        raise ValueError("emitter index out of range")
    x = np.empty((n, k, 3))
    _load().advgfx_rad_light8(function, scene, n, k, _ptr(e, np.int64), _ptr(u1, np.float64), _ptr(u2, np.float64),
                              _ptr(table, np.float64), table.shape[1], _ptr(O, np.float64), _ptr(N, np.float64),
                              x.ctypes.data)
    return x


# -- implicit surfaces (#16, ABI 7) ------------------------------------------------------------
# ``packed``: a metaball field as ``MetaballField.native_arrays()`` gives it, a tuple
# (ipar (5,) int64, fpar (5,) float64, elements (k, 26) float64, start, items int64), see the C
# source for the layout. Each function keeps the arrays referenced for the call.

def _field_args(packed):
    ipar, fpar, el, start, items = packed
    return (_ptr(ipar, np.int64), _ptr(fpar, np.float64), _ptr(el, np.float64),
            _ptr(start, np.int64), _ptr(items, np.int64))


def mb_eval(packed, P, grad=True):
    """F (n,) and, with ``grad``, its gradient (n, 3) at points ``P`` (n, 3) of a metaball field."""
    P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
    F = np.empty(len(P))
    G = np.empty((len(P), 3)) if grad else None
    _load().advgfx_mb_eval(*_field_args(packed), len(P), P.ctypes.data, F.ctypes.data,
                           None if G is None else G.ctypes.data)
    return F, G


def mb_critical(packed, seeds, T, h, scale, cap, band, iterations):
    """Newton's method on ``grad F = 0`` from ``seeds`` (n, 3) with the analytic Hessian (see the
    C source): (n, 5) rows of point, ``F - T`` and the largest ``|eigenvalue|`` of the Hessian
    there (NaN where a seed found no critical point in the band), and the evaluations spent."""
    seeds = np.ascontiguousarray(seeds, dtype=np.float64).reshape(-1, 3)
    par = np.array([T, h, scale, cap, *band], dtype=np.float64)
    out = np.empty((len(seeds), 5))
    stats = np.zeros(2, dtype=np.int64)
    _load().advgfx_mb_critical(*_field_args(packed), len(seeds), seeds.ctypes.data,
                               par.ctypes.data, int(iterations), out.ctypes.data,
                               stats.ctypes.data)
    return out, int(stats[1])


_TWO_THREAD_CELLS = 1 << 15  # smaller lattices: one thread (a thread's start is ~0.1 ms)


def mb_polygonize(packed, origin, h, T, n, block, edge_steps, amb, table, count, axes=None):
    """Marching cubes of a metaball field on the lattice ``origin + (i, j, l) h`` (``n`` (3,) cells
    per axis), or on the planes ``axes`` (three increasing arrays of ``n[a] + 1`` coordinates,
    see ``polygonize._lattice_axes``); ``amb`` (256,) int64, ``table`` (256 * 64, 12, 3) int8 and
    ``count`` (256 * 64,) int64 as :mod:`~.implicit.cubes` traces them. Returns V (nv, 3), F and
    its gradient at the vertices (nv,), (nv, 3), triangles (nt, 3) int64 and the stats (8,)
    int64 (V, F, lattice evaluations, face samples, root evaluations, blocks tested, blocks
    kept, mixed cells)."""
    gpar = np.array([origin[0], origin[1], origin[2], h, T], dtype=np.float64)
    gi = np.array([n[0], n[1], n[2], block, edge_steps], dtype=np.int64)
    stats = np.zeros(8, dtype=np.int64)
    planes = None
    if axes is not None:
        if [len(a) for a in axes] != [int(m) + 1 for m in n]:
            raise ValueError("lattice axes do not fit the cell counts")
        planes = np.ascontiguousarray(np.concatenate(axes), dtype=np.float64)
    lib = _load()
    args = (*_field_args(packed), gpar.ctypes.data, gi.ctypes.data, _ptr(amb, np.int64),
            _ptr(table, np.int8), _ptr(count, np.int64),
            None if planes is None else planes.ctypes.data)
    B = int(block)
    rows = -(-int(n[2]) // B)
    if threads() == 2 and rows >= 2 and int(np.prod(n)) >= _TWO_THREAD_CELLS and B <= 8:
        # two parts along z at the same time: the block rows' interval tests, then the slabs
        # cut where the kept blocks are halved; the mesh is the one-part mesh
        handle = lib.advgfx_mb_march_new(*args)
        if not handle:
            raise MemoryError("advgfx_mb_march_new: out of memory")
        try:
            half = rows // 2
            ok = beside(lambda: lib.advgfx_mb_march_blocks(handle, 0, 0, half),
                         lambda: lib.advgfx_mb_march_blocks(handle, 1, half, rows))
            if min(ok) == 0:
                cut = int(lib.advgfx_mb_march_split(handle)) * B
                ok = beside(lambda: lib.advgfx_mb_march_slabs(handle, 0, 0, cut),
                             lambda: lib.advgfx_mb_march_slabs(handle, 1, cut, int(n[2])))
            if min(ok) < 0 or lib.advgfx_mb_march_finish(handle, stats.ctypes.data) < 0:
                raise MemoryError("advgfx_mb_march: out of memory")
        except BaseException:
            lib.advgfx_mb_take(handle, None, None, None)
            raise
    else:
        handle = lib.advgfx_mb_polygonize(*args, stats.ctypes.data)
    if not handle:
        raise MemoryError("advgfx_mb_polygonize: out of memory")
    V, FG = np.empty((stats[0], 3)), np.empty((stats[0], 4))
    tri = np.empty((stats[1], 3), dtype=np.int64)
    lib.advgfx_mb_take(handle, V.ctypes.data, FG.ctypes.data, tri.ctypes.data)
    return V, FG[:, 0].copy(), np.ascontiguousarray(FG[:, 1:]), tri, stats


def mb_project(packed, P, T, reach, rtol, iters):
    """Distance (n,) of each point ``P`` (n, 3) from ``F = T`` along its gradient line, at most
    ``reach`` (``implicit.distance``'s search), the number of unbracketed points, evaluations."""
    P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
    dist = np.empty(len(P))
    stats = np.zeros(2, dtype=np.int64)
    _load().advgfx_mb_project(*_field_args(packed), len(P), P.ctypes.data, float(T), float(reach),
                              float(rtol), int(iters), dist.ctypes.data, stats.ctypes.data)
    return dist, int(stats[0]), int(stats[1])


def mb_mesh_distance(packed, V, tri, edges, T, reach, delta, rtol, iters, on_surface, normals=None):
    """``implicit.distance.mesh_distance``'s default samples (centroids of ``tri`` (m, 3), midpoints
    of ``edges`` (k, 2) int64, or None: of the ``a < b`` half-edges of ``tri``) measured in one
    pass; ``normals`` (n, 3) the vertices' unit normals (or None) for the second-order estimates
    of the samples that cannot raise the maximum. Returns (max upper bound, sum of estimates,
    samples, unbracketed, evaluations, first-order estimates accepted, second-order estimates
    taken)."""
    V = np.ascontiguousarray(V, dtype=np.float64).reshape(-1, 3)
    tri = np.ascontiguousarray(tri, dtype=np.int64).reshape(-1, 3)
    if edges is not None:
        edges = np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2)
    if normals is not None:
        normals = np.ascontiguousarray(normals, dtype=np.float64).reshape(-1, 3)
        if len(normals) != len(V):
            raise ValueError(f"{len(normals)} normals for {len(V)} vertices")
    par = np.array([T, reach, delta, rtol], dtype=np.float64)
    out = np.zeros(2)
    stats = np.zeros(5, dtype=np.int64)
    _load().advgfx_mb_mesh_distance_n(*_field_args(packed), V.ctypes.data,
                                      None if normals is None else normals.ctypes.data, len(tri),
                                      tri.ctypes.data, 0 if edges is None else len(edges),
                                      None if edges is None else edges.ctypes.data, par.ctypes.data,
                                      int(iters), int(bool(on_surface)), out.ctypes.data,
                                      stats.ctypes.data)
    if out[0] < 0:
        raise MemoryError("advgfx_mb_mesh_distance_n: out of memory")
    return float(out[0]), float(out[1]), *(int(x) for x in stats)


def mb_closed_topology(n, tri):
    """``implicit.closed_mesh.closed_topology`` in C: (edges (E, 2), corner_edge (3F,),
    components), or None when ``tri`` (F, 3) over ``n`` vertices is not closed, oriented and
    manifold with every vertex on a face."""
    tri = np.ascontiguousarray(tri, dtype=np.int64).reshape(-1, 3)
    edges = np.empty((3 * len(tri) // 2, 2), dtype=np.int64)
    corner_edge = np.empty(3 * len(tri), dtype=np.int64)
    stats = np.zeros(2, dtype=np.int64)
    _load().advgfx_mb_closed_topology(int(n), len(tri), tri.ctypes.data, edges.ctypes.data,
                                      corner_edge.ctypes.data, stats.ctypes.data)
    if stats[0] < 0:
        raise MemoryError("advgfx_mb_closed_topology: out of memory")
    return (edges, corner_edge, int(stats[1])) if stats[0] == 1 else None


def mb_crossings(V, tri, P, Q):
    """``implicit.polygonize._crossings`` in C: how many triangles ``tri`` (F, 3) of ``V`` each
    segment ``P``-``Q`` (m, 3) crosses, (m,) int64."""
    V = np.ascontiguousarray(V, dtype=np.float64).reshape(-1, 3)
    tri = np.ascontiguousarray(tri, dtype=np.int64).reshape(-1, 3)
    P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
    Q = np.ascontiguousarray(Q, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(P), dtype=np.int64)
    if _load().advgfx_mb_crossings(V.ctypes.data, len(tri), tri.ctypes.data, len(P),
                                   P.ctypes.data, Q.ctypes.data, out.ctypes.data) < 0:
        raise MemoryError("advgfx_mb_crossings: out of memory")
    return out


def mb_flip_creases(packed, V, tri, normals, T, min_dot, gain, rounds):
    """``implicit.flips.flip_creased_edges`` in C: (the flipped triangles (F, 3) int64, a new
    array; flips; evaluations)."""
    V = np.ascontiguousarray(V, dtype=np.float64).reshape(-1, 3)
    N = np.ascontiguousarray(normals, dtype=np.float64).reshape(-1, 3)
    out = np.array(tri, dtype=np.int64, order="C").reshape(-1, 3)  # a copy, flipped in place
    par = np.array([T, min_dot, gain], dtype=np.float64)
    stats = np.zeros(3, dtype=np.int64)
    _load().advgfx_mb_flip_creases(*_field_args(packed), V.ctypes.data, N.ctypes.data, len(V),
                                   len(out), out.ctypes.data, par.ctypes.data, int(rounds),
                                   stats.ctypes.data)
    if stats[2] < 0:
        raise MemoryError("advgfx_mb_flip_creases: out of memory")
    return out, int(stats[0]), int(stats[1])


# --- the AO image target's texel fit (issue #21, ABI 7) ------------------------------------------

def sm_smooth(size, radius, index, patch, y, s, var, G, ridge):
    """``(ao, var, smoothed)`` per texel of ``occlusion.smoothing.smooth_texels`` (see the C
    source): ``patch``, ``y``, ``s`` images of size * size, ``index`` and ``var`` per texel."""
    index = np.ascontiguousarray(index, dtype=np.int64)
    patch, y, s = (np.ascontiguousarray(a, dtype=d).reshape(-1) for a, d in
                   ((patch, np.int64), (y, np.float64), (s, np.float64)))
    var, G = np.ascontiguousarray(var, dtype=np.float64), np.ascontiguousarray(G, dtype=np.float64).reshape(36)
    k = len(index)
    if not (len(patch) == len(y) == len(s) == size * size and len(var) == k):
        raise ValueError("texel images and lists of the wrong size")
    out_ao, out_var, smoothed = np.empty(k), np.empty(k), np.empty(k, dtype=np.int8)
    _load().advgfx_sm_smooth(size, k, radius, index.ctypes.data, patch.ctypes.data, y.ctypes.data, s.ctypes.data,
                             var.ctypes.data, G.ctypes.data, float(ridge), out_ao.ctypes.data,
                             out_var.ctypes.data, smoothed.ctypes.data)
    return out_ao, out_var, smoothed.view(bool)


# --- the radiosity vertex target's fit (issue #18, h_rad) ----------------------------------------

def rs_smooth(adj_ptr, adj, rings, cos_window, max_offset, V, N, usable, y, s, ridge):
    """``(est, fvar, kept)`` (n, 3) of ``radiosity.smoothing.smooth_vertices``' fit (see the C
    source): the sheet's pairs as a CSR ``(adj_ptr, adj)``, positions ``V`` and unit normals
    ``N`` (n, 3), ``usable`` (n,) bool, the incident light ``y`` and its variances ``s`` (n, 3)."""
    adj_ptr, adj = (np.ascontiguousarray(a, dtype=np.int64) for a in (adj_ptr, adj))
    V, N, y, s = (np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 3) for a in (V, N, y, s))
    usable = np.ascontiguousarray(usable, dtype=np.int8)
    n = len(V)
    if not (len(adj_ptr) == n + 1 and len(N) == len(y) == len(s) == len(usable) == n and adj_ptr[-1] == len(adj)):
        raise ValueError("vertex arrays of the wrong size")
    est, fvar, kept = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3), dtype=np.int8)
    if _load().advgfx_rs_smooth(n, adj_ptr.ctypes.data, adj.ctypes.data, int(rings), float(cos_window),
                                float(max_offset), V.ctypes.data, N.ctypes.data, usable.ctypes.data, y.ctypes.data, s.ctypes.data,
                                float(ridge), est.ctypes.data, fvar.ctypes.data, kept.ctypes.data) != 0:
        raise MemoryError("advgfx_rs_smooth: out of memory")
    return est, fvar, kept.view(bool)
