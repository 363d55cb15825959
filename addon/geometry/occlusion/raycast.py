"""Occlusion ray engines for :mod:`addon.geometry.occlusion`: batches of rays, never one call per ray.

Two engines answer the same question, "does the segment ``o + t d, 0 < t <= tfar`` hit a
triangle?", for a whole batch of rays at once:

- ``"embree"``: Intel Embree through the ``embreex`` wheel (PyPI), when it is importable. The
  fast path; inside Blender it is present only if bundled with the extension. embreex 4.4
  releases the GIL inside ``EmbreeScene.run`` (checked: a pure-Python loop keeps running in
  another thread meanwhile), so a batch is split across ``threads`` worker threads on one
  shared, committed scene (Embree queries are thread-safe once the scene is committed).
- ``"bvhtree"``: Blender's ``mathutils.bvhtree.BVHTree`` when ``mathutils`` is importable (inside
  Blender), with one ``ray_cast`` call per ray: about 0.4 M rays/s here, 15x the numpy engine,
  an order of magnitude below Embree.
- ``"numpy"``: a bounding-volume hierarchy in plain numpy, always available. The tree is an
  implicit complete binary tree over leaves of ``LEAF`` consecutive triangles in Morton order (a
  linear BVH: Lauterbach et al. 2009), built without recursion, and it is traversed as a
  *wavefront*: every iteration pops one node for every active ray at once, so the Python
  overhead is per iteration (a few hundred per batch), not per ray. It is portable but slow
  (about 0.03 M rays/s on the benchmark scene: ~60 node visits per ray at ~0.5 us each in numpy),
  so it is the last resort.

Both engines work in the caller's coordinates; :mod:`occlusion` hands them a scene normalized
to the unit box, so that the float32 of Embree loses nothing at 1e-6 or 1e6 scales.

``trace`` answers on the calling thread (what :mod:`occlusion`'s worker threads call, each on
its own batch); ``occluded`` may split a large batch across the engine's own threads. With
``make_engine(cache=True)`` a built engine is kept, keyed by a digest of the exact vertex and
index bytes and the options, so a re-bake of unchanged occluders skips the build (for Embree
~12 ms per 82k triangles here, ~45 ms through embreex's own constructor; see
:func:`_fill_embree_scene`).
"""

from __future__ import annotations

import ctypes
import glob
import hashlib
import os
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .. import native

__all__ = ["make_engine", "available_engines", "clear_engine_cache", "ray_triangle", "ENGINES"]

ENGINES = ("auto", "embree", "bvhtree", "numpy")
WAVE = 1 << 15  # rays traversed together by the numpy engine
LEAF = 8  # triangles per BVH leaf: the leaf test is a dense (rays x LEAF) Moller-Trumbore
MIN_SPLIT = 1 << 14  # rays per thread below which a batch is traced on the calling thread
CACHE_ENTRIES = 2  # built engines kept for re-bakes of the same occluders
CACHE_TRIANGLES = 1 << 22  # ... as long as they hold at most this many triangles together
_cache = OrderedDict()
_cache_lock = threading.Lock()


_pools = {}
_pools_lock = threading.Lock()


def tracing_pool(threads):
    """The process's pool of ``threads`` tracing threads, made on first use and kept: starting a
    thread costs 0.1-0.7 ms here, a share of a small bake that makes a new engine every call
    (the radiosity bake at 16 rays: three thread starts a call, ~2 ms of ~40 on the loaded
    machine). Its jobs must not wait on jobs of the same pool (every caller submits leaf
    queries only), else they could hold every worker."""
    with _pools_lock:
        pool = _pools.get(threads)
        if pool is None:
            pool = _pools[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="advgfx-embree")
        return pool


def default_threads():
    """The cores this process may use (its CPU affinity), at most 16."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        n = os.cpu_count() or 1
    return max(1, min(16, n))


def _embreex():
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError:  # optional fast path (not shipped with Blender)
        return None
    return rtcore_scene, TriangleMesh


_EMBREE_C = {}  # the Embree library embreex loaded, its entry points, the EmbreeScene layout
# embreex releases whose ``EmbreeScene`` layout (the ``RTCScene`` pointer just before
# ``is_committed``) was checked by reading it back through Embree; any other version builds its
# scenes through embreex's own constructor (slower, never a guessed pointer). Checked on CPython
# 3.11 and 3.13 (the layout is the pxd's, after the 16-byte object head of both): 4.4.0 and
# 4.4.0.post1 have the same pxd and bundle the same Embree 4 library; 2.17.x binds Embree 2 (no
# embree4 library to find, so it is refused even if listed here).
VERIFIED_EMBREEX = ("4.4.0", "4.4.0.post1")


def _embreex_version():
    """The installed embreex's version string ('' when unknown)."""
    try:
        from importlib.metadata import PackageNotFoundError, version
    except ImportError:  # pragma: no cover (Python < 3.8)
        return ""
    try:
        return version("embreex")
    except PackageNotFoundError:  # e.g. a copy bundled without its metadata
        import embreex

        try:  # (embreex 4.4's __version__ looks the metadata up again, and raises)
            return str(getattr(embreex, "__version__", ""))
        except ImportError:
            return ""


def _embree_c():
    """Embree's C API through ``ctypes`` (the very library embreex is linked to), or None.

    embreex has no bulk path into a scene (its ``TriangleMesh`` copies element by element with
    Python-level indexing, ~30 ms for 82k triangles), so the geometry is handed to Embree
    directly: a new geometry on the scene's device, its buffers filled by numpy in one copy,
    attached to the ``EmbreeScene``'s ``RTCScene`` and committed (~10 ms, and the commit
    releases the GIL). The ``RTCScene`` pointer is the C field declared just before the public
    ``is_committed`` in embreex's ``rtcore_scene.pxd``; its offset is found by writing a marker
    through ``is_committed`` and looking for it in the object (so it follows the CPython's
    object head: 16 bytes on 3.11 and 3.13), and anything unexpected (an embreex release not in
    ``VERIFIED_EMBREEX``, whose layout could differ and whose pointer could then be garbage; no
    library file inside embreex's own installation; no marker, or an object size other than
    the pxd's three fields after it; a device error) turns this path off for good, back to
    embreex's constructor.
    """
    if "lib" in _EMBREE_C:
        return _EMBREE_C["lib"]
    _EMBREE_C["lib"] = None
    try:
        if _embreex_version() not in VERIFIED_EMBREEX:  # checked before any pointer is read
            return None
        import embreex
        from embreex import rtcore_scene

        here = os.path.dirname(os.path.abspath(embreex.__file__))
        found = []
        for folder in (os.path.join(os.path.dirname(here), "embreex.libs"), os.path.join(here, ".dylibs"), here):
            found += sorted(glob.glob(os.path.join(folder, "*embree4*")))
        found = [f for f in found if not f.endswith((".py", ".pyx", ".pxd", ".pyi"))]
        if not found:
            return None
        lib = ctypes.CDLL(found[0])
        vp, uint = ctypes.c_void_p, ctypes.c_uint
        for name, res, args in (
                ("rtcGetSceneDevice", vp, [vp]), ("rtcNewGeometry", vp, [vp, ctypes.c_int]),
                ("rtcSetNewGeometryBuffer", vp, [vp, ctypes.c_int, uint, ctypes.c_int, ctypes.c_size_t,
                                                 ctypes.c_size_t]),
                ("rtcCommitGeometry", None, [vp]), ("rtcAttachGeometry", uint, [vp, vp]),
                ("rtcReleaseGeometry", None, [vp]), ("rtcCommitScene", None, [vp]),
                ("rtcGetDeviceError", ctypes.c_int, [vp])):
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args
        if not ctypes.cast(lib.rtcOccluded8, vp).value:  # what the native packet path calls
            return None
        probe = rtcore_scene.EmbreeScene()
        size = type(probe).__basicsize__
        marker = 0x5A17C0DE
        probe.is_committed = marker
        raw = ctypes.string_at(id(probe), size)
        probe.is_committed = 0
        at = raw.find(marker.to_bytes(4, "little"))
        if at < 24 or at % 8 or raw.find(marker.to_bytes(4, "little"), at + 1) >= 0:
            return None
        # the pxd's fields, in order: RTCScene scene_i, int is_committed (+4 bytes of padding),
        # EmbreeDevice device, and nothing after them (any other build or release of the class)
        if size != at + 16:
            return None
        _EMBREE_C.update(offset=at - 8)
        scene = ctypes.c_void_p.from_address(id(probe) + at - 8).value
        if not scene or not lib.rtcGetSceneDevice(scene):
            return None
        _EMBREE_C["lib"] = lib
    except (ImportError, OSError, AttributeError, TypeError, ValueError):
        return None
    return _EMBREE_C["lib"]


def _fill_embree_scene(scene, V32, T32):
    """Put the triangles ``V32[T32]`` into an empty embreex ``EmbreeScene`` and commit it;
    False (the scene untouched) when the direct path is not available."""
    lib = _embree_c()
    if lib is None:
        return False
    ptr = ctypes.c_void_p.from_address(id(scene) + _EMBREE_C["offset"]).value
    device = lib.rtcGetSceneDevice(ptr)
    # Embree's enums: RTC_GEOMETRY_TYPE_TRIANGLE 0, RTC_BUFFER_TYPE_INDEX 0 / VERTEX 1,
    # RTC_FORMAT_UINT3 0x5003, RTC_FORMAT_FLOAT3 0x9003
    geom = lib.rtcNewGeometry(device, 0)
    if not geom:
        return False
    vb = lib.rtcSetNewGeometryBuffer(geom, 1, 0, 0x9003, 16, len(V32))  # 16-byte rows, as embreex
    ib = lib.rtcSetNewGeometryBuffer(geom, 0, 0, 0x5003, 12, len(T32))
    if not vb or not ib:
        lib.rtcReleaseGeometry(geom)
        return False
    np.ctypeslib.as_array((ctypes.c_float * (4 * len(V32))).from_address(vb)).reshape(-1, 4)[:, :3] = V32
    np.ctypeslib.as_array((ctypes.c_uint32 * (3 * len(T32))).from_address(ib)).reshape(-1, 3)[:] = T32
    lib.rtcCommitGeometry(geom)
    lib.rtcAttachGeometry(ptr, geom)
    lib.rtcReleaseGeometry(geom)  # the scene holds it now
    lib.rtcCommitScene(ptr)  # the BVH build (ctypes lets the GIL go meanwhile)
    if lib.rtcGetDeviceError(device) != 0:  # (the caller starts again with a new scene)
        return False
    scene.is_committed = 1
    return True


def _bvhtree():
    try:
        from mathutils.bvhtree import BVHTree
    except ImportError:  # outside Blender
        return None
    return BVHTree


def available_engines():
    """The engines usable in this process, fastest first."""
    found = [name for name, probe in (("embree", _embreex), ("bvhtree", _bvhtree)) if probe() is not None]
    return tuple(found) + ("numpy",)


def clear_engine_cache():
    """Forget the engines kept by :func:`make_engine` (their memory is freed with the last user)."""
    with _cache_lock:
        _cache.clear()


def _geometry_key(V, T):
    """A digest of the exact vertex and index bytes: equal keys, equal scenes."""
    h = hashlib.sha1()
    for A in (V, T):
        h.update(str(A.shape).encode())
        h.update(memoryview(np.ascontiguousarray(A)).cast("B"))
    return h.digest()


def make_engine(V, T, engine="auto", back_faces=True, threads=0, cache=False):
    """An occlusion engine over triangles ``V[T]``.

    Parameters
    ----------
    V : (n, 3) float64
    T : (m, 3) int64
    engine : {'auto', 'embree', 'bvhtree', 'numpy'}
        ``auto`` takes the fastest of :func:`available_engines`.
    back_faces : bool
        When False a ray passes through a triangle it meets from behind (its normal, by the
        right-hand rule on ``T``'s order, points along the ray).
    threads : int
        Tracing threads of :meth:`occluded` for the engines that release the GIL (embree); 0:
        one per core.
    cache : bool
        Reuse an engine built earlier over the very same ``V``, ``T`` (a digest of their bytes)
        and options: a re-bake of unchanged occluders skips the build. The last
        ``CACHE_ENTRIES`` engines are kept (up to ``CACHE_TRIANGLES`` triangles in all); see
        :func:`clear_engine_cache`. Engines are read-only once built, so sharing is safe.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown ray engine '{engine}' (use one of {', '.join(ENGINES)})")
    if engine == "auto":
        engine = available_engines()[0]
    if engine == "embree" and _embreex() is None:
        raise ValueError("the 'embree' engine needs the embreex package (pip install embreex); "
                         "use engine='numpy'")
    if engine == "bvhtree" and _bvhtree() is None:
        raise ValueError("the 'bvhtree' engine needs Blender's mathutils; use engine='numpy'")
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T, dtype=np.int64).reshape(-1, 3)
    key = (engine, bool(back_faces), _geometry_key(V, T)) if cache else None
    if key is not None:
        with _cache_lock:
            found = _cache.get(key)
            if found is not None:
                _cache.move_to_end(key)
        if found is not None:
            found.threads = int(threads) if threads else default_threads()
            return found
    kind = {"embree": _EmbreeEngine, "bvhtree": _BVHTreeEngine, "numpy": _NumpyBVH}[engine]
    built = kind(V, T, back_faces, threads)
    if key is not None and built.n_triangles <= CACHE_TRIANGLES:
        with _cache_lock:
            _cache[key] = built
            while len(_cache) > CACHE_ENTRIES or sum(e.n_triangles for e in _cache.values()) > CACHE_TRIANGLES:
                _cache.popitem(last=False)
    return built


class _Engine:
    name = ""
    parallel = False  # whether trace() releases the GIL, so that threads can share the engine

    drops_degenerate = True  # whether zero-area triangles are removed before the build

    def __init__(self, V, T, back_faces, threads=0):
        V = np.asarray(V, dtype=np.float64)
        T = np.asarray(T, dtype=np.int64).reshape(-1, 3)
        self.V, self.T = V, T  # shared vertices: what the builders take
        self._normal = None
        if self.drops_degenerate or not back_faces:
            normal = self._triangle_normals()
            keep = (normal != 0).any(axis=1)  # zero-area triangles can't occlude
            self._normal = normal[keep] if not keep.all() else normal
            self.T = T[keep] if not keep.all() else T
        self.back_faces = back_faces
        self.threads = int(threads) if threads else default_threads()

    def _triangle_normals(self):
        # one coordinate column at a time: several times faster than np.cross on (m, 3) rows
        X = [np.ascontiguousarray(self.V[:, k]) for k in range(3)]
        i0, i1, i2 = (np.ascontiguousarray(self.T[:, k]) for k in range(3))
        a = [x[i1] - x[i0] for x in X]
        b = [x[i2] - x[i0] for x in X]
        normal = np.empty((len(self.T), 3))
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            normal[:, k] = a[i] * b[j] - a[j] * b[i]
        return normal

    @property
    def normal(self):
        """(m, 3) float64 (unnormalized) normals of the triangles, made when first asked for."""
        if self._normal is None:
            self._normal = self._triangle_normals()
        return self._normal

    @normal.setter
    def normal(self, value):
        self._normal = value

    def _corners(self):
        """(m, 3) float64 each: the three corners of every triangle."""
        return self.V[self.T[:, 0]], self.V[self.T[:, 1]], self.V[self.T[:, 2]]

    @property
    def n_triangles(self):
        return len(self.T)

    def close(self):
        """Release worker threads (if any)."""

    def occluded(self, origins, directions, tfar):
        """(k,) bool: whether each ray ``origins + t directions`` (unit), ``0 < t <= tfar``, hits."""
        return self.trace(origins, directions, tfar)

    def trace(self, origins, directions, tfar):
        """:meth:`occluded` on the calling thread only (any strides; ``tfar`` scalar or (k,))."""
        raise NotImplementedError


class _EmbreeEngine(_Engine):
    name = "embree"
    parallel = True  # embreex 4.4 releases the GIL in run()
    drops_degenerate = False  # Embree's own test never hits a zero-area triangle: skip the pass

    def __init__(self, V, T, back_faces, threads=0):
        super().__init__(V, T, back_faces, threads)
        rtcore_scene, TriangleMesh = _embreex()
        self._scene = None
        self._pool = None
        self._packets = None  # (rtcOccluded8, RTCScene) for the native packet queries
        if self.n_triangles:
            self._scene = rtcore_scene.EmbreeScene()
            V32 = np.ascontiguousarray(self.V, dtype=np.float32)
            if _fill_embree_scene(self._scene, V32, self.T.astype(np.uint32)):
                lib = _EMBREE_C["lib"]
                self._packets = (ctypes.cast(lib.rtcOccluded8, ctypes.c_void_p).value,
                                 ctypes.c_void_p.from_address(id(self._scene) + _EMBREE_C["offset"]).value)
            else:
                self._scene = rtcore_scene.EmbreeScene()
                self._build_with_embreex(rtcore_scene, TriangleMesh, V32)

    def _build_with_embreex(self, rtcore_scene, TriangleMesh, V32):
        # embreex's constructor copies element by element with Python-level indexing
        # (``vertices[i, 0]``, ``indices[i][0]``). So: indexed, not flat (~3x fewer shared
        # vertices than corners); the vertices as an object array of Python floats (the
        # float32 values), so an item is not a new numpy scalar; the triangles as a 1-D object
        # array of lists, so ``indices[i]`` is a list, not a new ndarray view: ~30 ms for 82k
        # triangles instead of ~45 (85 flat), then Embree's own build, ~12 ms more.
        try:
            values = np.empty(V32.shape, dtype=object)
            values[...] = V32.astype(np.float64)
            rows = np.fromiter(self.T.tolist(), dtype=object, count=len(self.T))
            TriangleMesh(self._scene, values, rows)
        except (TypeError, ValueError, IndexError):  # an embreex that types its arguments
            self._scene = rtcore_scene.EmbreeScene()
            TriangleMesh(self._scene, V32, np.ascontiguousarray(self.T, dtype=np.int32))
        # embreex commits the scene on the first query: do it now, before threads share it
        one = np.zeros((1, 3), dtype=np.float32)
        self._scene.run(one, one + np.float32(1), dists=np.zeros(1, np.float32), query="OCCLUDED")

    def close(self):
        self._pool = None  # the tracing threads are the process's (tracing_pool), kept

    def __del__(self):
        self.close()

    def occluded(self, origins, directions, tfar):
        k = len(origins)
        if self._scene is None or k == 0:
            return np.zeros(k, dtype=bool)
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        t = np.ascontiguousarray(np.broadcast_to(tfar, (k,)), dtype=np.float32)
        parts = min(self.threads, k // MIN_SPLIT)
        if parts < 2:
            return self.trace(o, d, t)
        pool = self.thread_pool()
        cuts = np.linspace(0, k, parts + 1).astype(np.int64)
        jobs = [pool.submit(self.trace, o[a:b], d[a:b], t[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
        return np.concatenate([job.result() for job in jobs])

    def thread_pool(self):
        """The engine's tracing threads (``threads`` of them: :func:`tracing_pool`, shared by
        the engines of the process): for callers that split a large batch of queries the same
        way (leaf queries only: see :func:`tracing_pool`)."""
        if self._pool is None:
            self._pool = tracing_pool(self.threads)
        return self._pool

    def trace(self, o, d, t):
        k = len(o)
        if self._scene is None or k == 0:
            return np.zeros(k, dtype=bool)
        # float32 (k, 3) views of any strides are read in place (embreex takes strided buffers)
        o = np.asarray(o, dtype=np.float32)
        d = np.asarray(d, dtype=np.float32)
        if np.ndim(t) == 0:
            t = float(t)  # embreex fills its own tfar buffer
        else:
            t = np.ascontiguousarray(t, dtype=np.float32)
        if self.back_faces:
            if self._packets is not None and native.available():
                # 8 rays a packet through Embree's rtcOccluded8 (the rays of one point are
                # consecutive, so a packet shares its origin): ~22% less time per ray than
                # embreex's one rtcOccluded1 per ray (16-wide packets: ~12%), identical hits
                return native.occluded8(*self._packets, o, d, t)
            return self._scene.run(o, d, dists=t, query="OCCLUDED") >= 0
        # Culling back faces: find the nearest hit and, while it is a back face, go on from it.
        o = np.array(o, dtype=np.float32, order="C")  # moved along below: our own copy
        d = np.ascontiguousarray(d)
        t = np.array(np.broadcast_to(t, (k,)), dtype=np.float32)
        hit = np.zeros(k, dtype=bool)
        todo = np.arange(k)
        for _ in range(64):
            if not len(todo):
                break
            out = self._scene.run(o[todo], d[todo], dists=t[todo], query="INTERSECT", output=1)
            prim = out["primID"]
            met = prim >= 0
            front = np.zeros(len(todo), dtype=bool)
            front[met] = np.einsum("ij,ij->i", self.normal[prim[met]], d[todo][met]) < 0
            hit[todo[front]] = True
            again = met & ~front
            step = out["tfar"][again]
            nxt = todo[again]
            # restart just past the back face (relative to the distance travelled)
            adv = step * (1 + 1e-5) + 1e-7
            o[nxt] += d[nxt] * adv[:, None]
            t[nxt] -= adv
            todo = nxt[t[nxt] > 0]
        return hit


class _BVHTreeEngine(_Engine):
    name = "bvhtree"

    def __init__(self, V, T, back_faces, threads=0):
        super().__init__(V, T, back_faces, threads)
        m = self.n_triangles
        tri = np.stack(self._corners(), axis=1).reshape(-1, 3)
        self._tree = _bvhtree().FromPolygons(tri.tolist(), np.arange(3 * m).reshape(m, 3).tolist(),
                                             all_triangles=True) if m else None

    def trace(self, origins, directions, tfar):
        k = len(origins)
        if self._tree is None or k == 0:
            return np.zeros(k, dtype=bool)
        cast = self._tree.ray_cast
        tf = np.broadcast_to(np.asarray(tfar, dtype=np.float64), (k,))
        # mathutils wants a finite distance
        tf = np.minimum(tf, 1e30).tolist()
        o, d = np.asarray(origins, dtype=np.float64), np.asarray(directions, dtype=np.float64)
        if self.back_faces:
            return np.fromiter((cast(a, b, t)[0] is not None
                                for a, b, t in zip(o.tolist(), d.tolist(), tf)), dtype=bool, count=k)
        hit = np.zeros(k, dtype=bool)
        for i, (a, b, t) in enumerate(zip(o.tolist(), d.tolist(), tf)):
            for _ in range(64):
                loc, _n, index, dist = cast(a, b, t)
                if loc is None:
                    break
                if np.dot(self.normal[index], b) < 0:
                    hit[i] = True
                    break
                adv = dist * (1 + 1e-5) + 1e-7
                a = [a[j] + b[j] * adv for j in range(3)]
                t -= adv
                if t <= 0:
                    break
        return hit


class _NumpyBVH(_Engine):
    name = "numpy"

    def __init__(self, V, T, back_faces, threads=0):
        super().__init__(V, T, back_faces, threads)
        m = self.n_triangles
        self.A, self.B, self.C = self._corners()
        lo = np.minimum(np.minimum(self.A, self.B), self.C)
        hi = np.maximum(np.maximum(self.A, self.B), self.C)
        n_leaves = 1
        while n_leaves * LEAF < m:
            n_leaves *= 2
        self.n_leaves = n_leaves
        self.first_leaf = n_leaves - 1  # heap order: node i has children 2i+1, 2i+2
        order = _morton_order((lo + hi) * 0.5) if m else np.zeros(0, dtype=np.int64)
        slots = n_leaves * LEAF
        # leaf triangle table (padded with an index to a dummy degenerate triangle that never hits)
        tri = np.full(slots, m, dtype=np.int64)
        tri[:m] = order
        self.leaf_tri = tri.reshape(n_leaves, LEAF)
        pad = lambda X: np.vstack([X, np.zeros((1, 3))])  # noqa: E731
        self.A, self.B, self.C = pad(self.A), pad(self.B), pad(self.C)
        self.normal = pad(self.normal)
        self.E1, self.E2 = self.B - self.A, self.C - self.A
        tlo = np.vstack([lo, np.full((1, 3), np.inf)])[self.leaf_tri].min(axis=1)
        thi = np.vstack([hi, np.full((1, 3), -np.inf)])[self.leaf_tri].max(axis=1)
        n_nodes = 2 * n_leaves - 1
        self.lo = np.empty((n_nodes, 3))
        self.hi = np.empty((n_nodes, 3))
        self.lo[self.first_leaf:], self.hi[self.first_leaf:] = tlo, thi
        first, count = self.first_leaf, n_leaves
        while count > 1:  # bottom-up: a parent's box holds its two children's
            count //= 2
            first = first - count
            kids = 2 * np.arange(first, first + count) + 1
            self.lo[first:first + count] = np.minimum(self.lo[kids], self.lo[kids + 1])
            self.hi[first:first + count] = np.maximum(self.hi[kids], self.hi[kids + 1])
        self.depth = int(np.log2(n_leaves))

    def _box_hit(self, node, o, inv, tfar):
        t0 = (self.lo[node] - o) * inv
        t1 = (self.hi[node] - o) * inv
        tmin = np.minimum(t0, t1).max(axis=1)
        tmax = np.maximum(t0, t1).min(axis=1)
        return (tmax >= np.maximum(tmin, 0.0)) & (tmin <= tfar), tmin

    def _push_children(self, inner, ray, node, stack, sp, o, inv, tfar):
        """Push the children of the inner nodes ``node[inner]`` that the rays' boxes meet (the
        farther first, so that the nearer one is popped next)."""
        if not len(inner):
            return
        r = ray[inner]
        left = 2 * node[inner] + 1
        hl, tl = self._box_hit(left, o[r], inv[r], tfar[r])
        hr, tr = self._box_hit(left + 1, o[r], inv[r], tfar[r])
        near_left = tl <= tr
        first = np.where(near_left, left + 1, left)
        second = np.where(near_left, left, left + 1)
        hf = np.where(near_left, hr, hl)
        hs = np.where(near_left, hl, hr)
        spi = sp[inner]
        stack[inner[hf], spi[hf]] = first[hf]
        spi = spi + hf
        stack[inner[hs], spi[hs]] = second[hs]
        sp[inner] = spi + hs

    def _leaf_hit(self, leaf, o, d, tfar):
        return np.isfinite(self._leaf_t(leaf, o, d, tfar)[0]).any(axis=1)

    def _leaf_t(self, leaf, o, d, tfar):
        """((k, LEAF) distances, inf where missed; (k, LEAF) triangles) of the rays in their leaves."""
        tri = self.leaf_tri[leaf - self.first_leaf]  # (k, LEAF)
        u, v, t, det = ray_triangle(o[:, None, :], d[:, None, :], self.A[tri], self.E1[tri],
                                    self.E2[tri])
        ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t <= tfar[:, None])
        # det > 0 <=> the ray meets the triangle's front (d . normal < 0)
        ok &= (det > 0) if not self.back_faces else (det != 0)
        return np.where(ok, t, np.inf), tri

    def trace(self, origins, directions, tfar):
        k = len(origins)
        hit = np.zeros(k, dtype=bool)
        if self.n_triangles == 0 or k == 0:
            return hit
        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        tf = np.ascontiguousarray(np.broadcast_to(tfar, (k,)), dtype=np.float64)
        safe = np.where(np.abs(d) < 1e-300, 1e-300, d)
        inv = 1.0 / safe
        ok, _ = self._box_hit(np.zeros(k, dtype=np.int64), o, inv, tf)
        pending = np.flatnonzero(ok)
        # A working set of WAVE rays, refilled from ``pending`` as rays finish, so that the
        # long tail of a few deep rays is paid once per call rather than once per wave.
        ray = np.zeros(0, dtype=np.int64)
        stack = np.zeros((0, self.depth + 2), dtype=np.int64)
        sp = np.zeros(0, dtype=np.int64)
        taken = 0
        while True:
            if len(ray) < WAVE // 2 and taken < len(pending):
                new = pending[taken:taken + WAVE - len(ray)]
                taken += len(new)
                ray = np.concatenate([ray, new])
                stack = np.concatenate([stack, np.zeros((len(new), self.depth + 2), dtype=np.int64)])
                sp = np.concatenate([sp, np.ones(len(new), dtype=np.int64)])  # node 0 on the stack
            if not len(ray):
                break
            rows = np.arange(len(ray))
            sp -= 1
            node = stack[rows, sp]
            leaf = node >= self.first_leaf
            done = np.zeros(len(ray), dtype=bool)
            li = np.flatnonzero(leaf)
            if len(li):
                r = ray[li]
                h = self._leaf_hit(node[li], o[r], d[r], tf[r])
                hit[r[h]] = True
                done[li[h]] = True
            self._push_children(np.flatnonzero(~leaf), ray, node, stack, sp, o, inv, tf)
            keep = ~done & (sp > 0)
            if not keep.all():
                ray, stack, sp = ray[keep], stack[keep], sp[keep]
        return hit


def ray_triangle(o, d, a, e1, e2):
    """Moller-Trumbore for rays ``o + t d`` against triangles ``a, a + e1, a + e2`` (arrays
    broadcasting over their leading axes, 3 coordinates last): ``(u, v, t, det)``, the hit's
    barycentric coordinates and distance (NaN or inf where ``det`` is 0) and the determinant
    (> 0: the ray meets the triangle's front). A ray hits where ``u, v >= 0``, ``u + v <= 1``."""
    p = np.cross(d, e2)
    det = np.einsum("...k,...k->...", e1, p)
    s = o - a
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        u = np.einsum("...k,...k->...", s, p) * inv
        q = np.cross(s, e1)
        v = np.einsum("...k,...k->...", np.broadcast_to(d, q.shape), q) * inv
        t = np.einsum("...k,...k->...", e2, q) * inv
    return u, v, t, det


def _morton_order(X):
    """Triangle order along the Z-order (Morton) curve of their box centres, 21 bits per axis."""
    lo, hi = X.min(axis=0), X.max(axis=0)
    ext = np.where(hi > lo, hi - lo, 1.0)
    q = np.clip(((X - lo) / ext * (2**21 - 1)).astype(np.uint64), 0, 2**21 - 1)
    code = np.zeros(len(X), dtype=np.uint64)
    for axis in range(3):
        code |= _spread_bits(np.ascontiguousarray(q[:, axis])) << np.uint64(axis)
    return np.argsort(code, kind="stable")


# bit b of a 21-bit value to bit 3 b, in five shift-and-mask steps (the classic "part 1 by 2"):
# the codes bit by bit (63 passes over the array) cost 0.4 ms for the radiosity bake's 32
# emitters, a share of its 16-ray call
_SPREAD = ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F), (4, 0x10C30C30C30C30C3),
           (2, 0x1249249249249249))


def _spread_bits(v):
    """(k,) uint64: the bits of ``v`` (k,) uint64 < 2^21 spread out to every third bit."""
    v = v.copy()
    for shift, mask in _SPREAD:
        v |= v << np.uint64(shift)
        v &= np.uint64(mask)
    return v
