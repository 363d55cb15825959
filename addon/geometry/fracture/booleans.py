"""The fracture of a closed mesh: each Voronoi cell intersected with it by exact booleans.

:func:`fracture` intersects each cell with a closed (possibly non-convex) mesh using the
Manifold library (``manifold3d``, the engine of Blender 4.5+'s Manifold boolean solver, here in
double precision via ``Mesh64``). Manifold's booleans are exact in their topology and guarantee
manifold output; every source triangle keeps its identity (``face_id``), so materials and UVs of
the outer surface are carried over by barycentric interpolation (:mod:`.shards`), while
triangles from the cells are the cut (interior) faces. ``manifold3d`` is imported lazily:
:func:`have_manifold` tells whether it is present; without it the Blender layer uses Blender's
own Boolean modifier.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..mesh.arrays import ragged_arange
from .cells import _cross, _offsets, _triangulate, bounding_planes, voronoi_cells
from .inside import points_inside
from .seeds import prepare_seeds, random_seeds


# -- fracture ----------------------------------------------------------------------------------
def have_manifold():
    """True when the ``manifold3d`` package (the exact boolean engine) is importable."""
    try:
        import manifold3d  # noqa: F401
    except ImportError:
        return False
    return True


# manifold3d releases whose behaviour the fracture tests verified: [first, end) ranges. Inside
# Blender all extensions share one wheel folder and the highest version wins, so any release
# can turn up; an unverified one is refused rather than risking wrong shards.
_MANIFOLD_VERIFIED = (((3, 5, 5), (3, 6, 0)), ((4, 0, 0), (4, 1, 0)))
_MANIFOLD_VERIFIED_TEXT = "3.5.5 to 3.5.x and 4.0.x"


def _manifold_version(m3d):
    """(major, minor, patch) of the imported ``manifold3d``: the module's own ``version()``
    (4.0+), else the installed distribution's metadata (3.x); None when neither tells."""
    import re

    try:
        return tuple(int(x) for x in m3d.version())[:3]
    except Exception:
        pass
    try:
        from importlib.metadata import version
        m = re.match(r"(\d+)\.(\d+)(?:\.(\d+))?", version("manifold3d"))
    except Exception:
        return None
    return (int(m[1]), int(m[2]), int(m[3] or 0)) if m else None


def _manifold():
    try:
        import manifold3d
    except ImportError as err:
        raise ValueError("the fracture kernel needs the 'manifold3d' package "
                         "(pip install manifold3d)") from err
    found = _manifold_version(manifold3d)
    if found is None or not any(lo <= found < hi for lo, hi in _MANIFOLD_VERIFIED):
        shown = "of unknown version" if found is None else ".".join(map(str, found))
        raise ValueError(f"manifold3d {shown} is not a release the fracture was verified with "
                         f"({_MANIFOLD_VERIFIED_TEXT}); install one of those "
                         f"(pip install \"manifold3d>=3.5.5,<4.1\")")
    return manifold3d


def _mesh64(m3d, V, triangles, face_id):
    """A ``Mesh64`` marked with a new unique original ID (one run).

    manifold3d 4.0 gives a mesh without ``run_original_id`` the shared ID 0 (3.x gave it a new
    one), and a Boolean of two ID-0 operands merges them into one run: the source triangles
    could no longer be told from the cut faces. Reserving the ID works in both.
    """
    T = np.ascontiguousarray(triangles, dtype=np.uint64).reshape(-1, 3)
    return m3d.Mesh64(np.ascontiguousarray(V, dtype=np.float64), T,
                      run_index=np.array([0, 3 * len(T)], dtype=np.uint64),
                      run_original_id=np.array([m3d.Manifold.reserve_ids(1)], dtype=np.uint32),
                      face_id=None if face_id is None else np.ascontiguousarray(face_id, dtype=np.uint64))


def _solid(m3d, mesh):
    """``(Manifold(mesh), None)``, or ``(None, reason)`` when the engine refuses the mesh (3.x
    sets an error status, 4.0 raises ``ManifoldError``)."""
    try:
        solid = m3d.Manifold(mesh)
        status = solid.status()
    except getattr(m3d, "ManifoldError", ()) as err:  # 4.0
        return None, getattr(getattr(err, "code", None), "name", str(err))
    return (solid, None) if status == m3d.Error.NoError else (None, status.name)


@dataclass
class FractureSettings:
    """Options of :func:`fracture`.

    Attributes
    ----------
    margin : float
        Gap between neighbouring shards (each bisector face moves in by ``margin / 2``);
        0 keeps the volume.
    split_islands : bool
        Give every connected piece of a shard its own shard (a cell can cut a non-convex mesh
        into several pieces).
    recursion : int
        Levels of re-fracturing: each level fractures the largest ``recursion_share`` of the
        shards again into ``recursion_cells`` cells each.
    recursion_share : float
    recursion_cells : int
    seed : int
        Random seed for the seeds of the recursion levels.
    """

    margin: float = 0.0
    split_islands: bool = False
    recursion: int = 0
    recursion_share: float = 0.25
    recursion_cells: int = 8
    seed: int = 0


@dataclass
class Shard:
    """One piece of the fractured mesh.

    Attributes
    ----------
    positions : (k, 3) float64
    triangles : (T, 3) int64
        Outward oriented; the shard is a closed 2-manifold.
    source_triangle : (T,) int64
        Index of the source triangle (see :func:`fracture`'s ``tri_corner``) each triangle lies
        on, or -1 for a cut (interior) face.
    cell : int
        Index of the seed whose cell made the shard.
    volume : float
    centroid : (3,) float64
        Centre of mass (uniform density).
    """

    positions: np.ndarray
    triangles: np.ndarray
    source_triangle: np.ndarray
    cell: int
    volume: float = 0.0
    centroid: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class FractureResult:
    """What :func:`fracture` returns: the shards and the figures of the run."""

    shards: list
    tri_corner: np.ndarray  # (T, 3) corners of the source triangulation
    tri_face: np.ndarray  # (T,) source face of each source triangle
    volume: float  # of the input mesh
    seeds: np.ndarray  # the seeds used (inside, merged)
    seeds_outside: int = 0
    seeds_merged: int = 0
    empty_cells: int = 0
    timings: dict = field(default_factory=dict)
    interior_cells: int = 0  # cells wholly inside the mesh: shards without a boolean

    @property
    def volume_error(self):
        """Relative difference between the shards' total volume and the input's."""
        return abs(sum(s.volume for s in self.shards) - self.volume) / abs(self.volume)


def check_closed(V, offsets, corners):
    """Raise ValueError unless the mesh is a closed, oriented 2-manifold with positive volume."""
    from ..mesh.topology import Topology
    from ..mesh.volume import volume

    topo = Topology(len(V), offsets, corners)
    boundary = int(topo.boundary_edge_mask.sum())
    if boundary:
        raise ValueError(f"the mesh is not closed ({boundary} boundary edges in "
                         f"{topo.n_boundary_loops} holes): fill the holes, or use the repair option")
    if not topo.is_manifold:
        raise ValueError(f"the mesh is not manifold ({int(topo.nonmanifold_edge_mask.sum())} "
                         f"non-manifold edges): clean it up, or use the repair option")
    if not topo.is_oriented:
        raise ValueError("the mesh's faces are not consistently oriented: recalculate normals")
    vol = volume(V, offsets, corners)
    if not vol > 0:
        raise ValueError("the mesh encloses no volume or its normals point inwards: "
                         "recalculate normals (outside)")
    return vol


def _to_manifold(m3d, V, triangles, face_id=None):
    solid, reason = _solid(m3d, _mesh64(m3d, V, triangles, face_id))
    if solid is None:
        raise ValueError(f"the boolean engine refused the mesh ({reason}): it must be a "
                         f"closed, oriented 2-manifold")
    return solid


# -- fracture: which cells need a boolean, and which can share one ---------------------------
def _box_pairs(lo_a, hi_a, lo_b, hi_b, h, same=False):
    """Pairs ``(i, j)`` of overlapping closed boxes ``[lo_a[i], hi_a[i]]`` and ``[lo_b[j], hi_b[j]]``.

    Boxes are binned in a uniform voxel grid of side ``h``; a pair is reported once, from the
    voxel holding the lower corner of the boxes' intersection. With ``same`` (A is B), only
    ``i < j``.

    Returns
    -------
    i, j : (m,) int64
    """
    origin = np.minimum(lo_a.min(axis=0), lo_b.min(axis=0))
    top = np.maximum(hi_a.max(axis=0), hi_b.max(axis=0))
    h = max(float(h), float((top - origin).max()) / 512.0, 1e-300)
    dims = np.floor((top - origin) / h).astype(np.int64) + 1

    def voxels(lo, hi):
        a = np.minimum(np.floor((lo - origin) / h).astype(np.int64), dims - 1)
        b = np.minimum(np.floor((hi - origin) / h).astype(np.int64), dims - 1)
        ext = b - a + 1
        cnt = ext.prod(axis=1)
        own = np.repeat(np.arange(len(lo)), cnt)
        t = ragged_arange(np.zeros(len(lo), np.int64), cnt)
        ex, ey = ext[own, 0], ext[own, 1]
        ijk = np.stack([t % ex, (t // ex) % ey, t // (ex * ey)], axis=1) + a[own]
        return (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2], own

    key_a, own_a = voxels(lo_a, hi_a)
    key_b, own_b = (key_a, own_a) if same else voxels(lo_b, hi_b)
    order = np.argsort(key_b, kind="stable")
    key_b, own_b = key_b[order], own_b[order]
    first = np.searchsorted(key_b, key_a, side="left")
    count = np.searchsorted(key_b, key_a, side="right") - first
    i = np.repeat(own_a, count)
    j = own_b[ragged_arange(first, count)]
    key = np.repeat(key_a, count)
    keep = np.all((lo_a[i] <= hi_b[j]) & (lo_b[j] <= hi_a[i]), axis=1)
    if same:
        keep &= i < j
    i, j, key = i[keep], j[keep], key[keep]
    corner = np.minimum(np.floor((np.maximum(lo_a[i], lo_b[j]) - origin) / h).astype(np.int64), dims - 1)
    keep = (corner[:, 0] * dims[1] + corner[:, 1]) * dims[2] + corner[:, 2] == key
    return i[keep], j[keep]


def _interior_cells(cells, V, triangles, tol):
    """(n,) bool: cells that no mesh triangle meets and whose centre is inside the mesh.

    Such a cell lies wholly inside the mesh (it is connected and never crosses the surface),
    so it is its own shard. A (cell, triangle) pair counts as apart only when a separating
    plane is found with a gap above ``tol``: the triangle's plane, or one of the cell's face
    planes; pairs that could touch send the cell to the boolean.
    """
    n = len(cells)
    vs = cells.cell_points_start
    nvert = np.diff(vs)
    P = cells.points
    alive = nvert >= 4
    if not alive.any():
        return np.zeros(n, dtype=bool)
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    starts = vs[:-1][alive]
    lo[alive] = np.minimum.reduceat(P, starts, axis=0)
    hi[alive] = np.maximum.reduceat(P, starts, axis=0)
    # a mesh vertex in a cell (its nearest seed's, up to rounding) puts the cell on the surface
    touched = np.zeros(n, dtype=bool)
    touched[_nearest(V, cells.seeds)] = True
    test = alive & ~touched
    A = V[triangles]
    tlo, thi = A.min(axis=1) - tol, A.max(axis=1) + tol
    size = np.median((hi - lo)[alive].max(axis=1))
    if not test.any():
        return test
    ci, ti = _box_pairs(lo[test], hi[test], tlo, thi, size)
    ci = np.flatnonzero(test)[ci]
    # 1. the triangle's plane: all cell vertices strictly on one side
    tn = _cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0])
    tn /= np.maximum(np.sqrt((tn * tn).sum(axis=1)), 1e-300)[:, None]
    rows = ragged_arange(vs[ci], nvert[ci])
    prow = np.repeat(np.arange(len(ci)), nvert[ci])
    dist = np.einsum("ij,ij->i", P[rows] - A[ti[prow], 0], tn[ti[prow]])
    seg = _offsets(nvert[ci])[:-1]
    apart = (np.minimum.reduceat(dist, seg) > tol) | (np.maximum.reduceat(dist, seg) < -tol) \
        if len(ci) else np.zeros(0, dtype=bool)
    ci, ti = ci[~apart], ti[~apart]
    # 2. a face plane of the cell with the whole triangle strictly outside it
    if len(ci):
        fo = cells.offsets
        cf = cells.cell_faces
        nface = np.diff(cf)[ci]
        face = ragged_arange(cf[ci], nface)
        pair = np.repeat(np.arange(len(ci)), nface)
        fn, fp = _face_planes(P, fo, cells.corners)
        d3 = np.einsum("ikj,ij->ik", A[ti[pair]] - fp[face][:, None], fn[face])
        outside = d3.min(axis=1) > tol
        separated = np.zeros(len(ci), dtype=bool)
        np.logical_or.at(separated, pair[outside], True)
        ci = ci[~separated]
    interior = test.copy()
    interior[ci] = False
    if interior.any():
        centre = (np.add.reduceat(P, starts, axis=0) / nvert[alive][:, None])
        idx = np.flatnonzero(interior)
        inside = points_inside(centre[np.searchsorted(np.flatnonzero(alive), idx)], V, triangles)
        interior[idx[~inside]] = False
    return interior


def _nearest(points, seeds, chunk=1 << 22):
    """(m,) index of the nearest seed of every point (brute force in blocks, BLAS distances).

    The expanded squared distance can pick a nearly equidistant neighbour instead; callers
    only use the answer as a hint.
    """
    c = seeds.mean(axis=0)
    S = seeds - c
    s2 = (S * S).sum(axis=1)
    out = np.empty(len(points), dtype=np.int64)
    step = max(1, chunk // max(len(seeds), 1))
    for a in range(0, len(points), step):
        Q = points[a:a + step] - c
        out[a:a + step] = np.argmin(s2[None, :] - 2.0 * (Q @ S.T), axis=1)
    return out


def _face_planes(P, offsets, corners):
    """Unit Newell normal and centroid of every face of a polygon mesh."""
    sizes = np.diff(offsets)
    nxt = np.arange(1, len(corners) + 1)
    nxt[offsets[1:] - 1] = offsets[:-1]
    a, b = P[corners], P[corners[nxt]]
    terms = np.stack([(a[:, 1] - b[:, 1]) * (a[:, 2] + b[:, 2]),
                      (a[:, 2] - b[:, 2]) * (a[:, 0] + b[:, 0]),
                      (a[:, 0] - b[:, 0]) * (a[:, 1] + b[:, 1])], axis=1)
    n = np.add.reduceat(terms, offsets[:-1], axis=0)
    n /= np.maximum(np.sqrt((n * n).sum(axis=1)), 1e-300)[:, None]
    c = np.add.reduceat(a, offsets[:-1], axis=0) / sizes[:, None]
    return n, c


def _groups(lo, hi, gap):
    """Greedy colouring of cells whose boxes (grown by ``gap``) overlap: (n,) group of each cell.

    Cells of one group are apart by more than ``gap``, so one boolean can cut them all and
    their pieces stay separate components.
    """
    n = len(lo)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    size = np.median((hi - lo).max(axis=1)) + gap
    i, j = _box_pairs(lo - gap, hi + gap, lo - gap, hi + gap, size, same=True)
    a, b = np.concatenate([i, j]), np.concatenate([j, i])
    order = np.lexsort((b, a))
    a, b = a[order], b[order]
    start = _offsets(np.bincount(a, minlength=n)).tolist()
    nbrs = b.tolist()
    colour = [-1] * n
    for c in range(n):
        used = {colour[k] for k in nbrs[start[c]:start[c + 1]]}
        g = 0
        while g in used:
            g += 1
        colour[c] = g
    return np.array(colour, dtype=np.int64)


def _shard_pieces(m3d, mesh, source_id):
    """Arrays of a Manifold result: positions, triangles, source triangle (-1 cut), face id."""
    P = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    T = np.asarray(mesh.tri_verts, dtype=np.int64).reshape(-1, 3)
    run = np.asarray(mesh.run_index, dtype=np.int64) // 3
    ids = np.asarray(mesh.run_original_id, dtype=np.int64)
    tri_id = np.repeat(ids, np.diff(run)) if len(ids) else np.zeros(len(T), np.int64)
    face = np.asarray(mesh.face_id, dtype=np.int64)
    is_source = tri_id == source_id
    return P, T, np.where(is_source, face, -1), np.where(is_source, -1, face)


def _cell_boxes(cells, which):
    """(lo, hi) bounding boxes of the cells ``which`` (each with at least one vertex)."""
    vs = cells.cell_points_start
    nvert = vs[which + 1] - vs[which]
    rows = ragged_arange(vs[which], nvert)
    seg = _offsets(nvert)[:-1]
    P = cells.points[rows]
    return np.minimum.reduceat(P, seg, axis=0), np.maximum.reduceat(P, seg, axis=0)


def _cell_booleans(m3d, solid, source_id, cells, todo, tri, tri_cell, gap):
    """Intersect the cells ``todo`` with the mesh, several far-apart cells per boolean.

    Returns a list of ``(P, T, source, cell_hint, group_cells)``: the result of one boolean,
    the cell of each cut triangle (-1 on source triangles) and the cells that went in.
    """
    vs = cells.cell_points_start
    lo, hi = _cell_boxes(cells, todo)
    group = _groups(lo, hi, gap)
    n_cells = len(cells)
    group_of = np.full(n_cells, -1, dtype=np.int64)
    group_of[todo] = group
    vcell = np.repeat(np.arange(n_cells), np.diff(vs))
    vgroup = group_of[vcell]
    vorder = np.argsort(vgroup, kind="stable")
    gstart = np.searchsorted(vgroup[vorder], np.arange(group.max() + 2))
    vrank = np.empty(len(vgroup), dtype=np.int64)
    vrank[vorder] = np.arange(len(vgroup)) - gstart[np.maximum(vgroup[vorder], 0)]
    tgroup = group_of[tri_cell]
    torder = np.argsort(tgroup, kind="stable")
    tstart = np.searchsorted(tgroup[torder], np.arange(group.max() + 2))
    out = []
    for g in range(group.max() + 1):
        verts = vorder[gstart[g]:gstart[g + 1]]
        tris = torder[tstart[g]:tstart[g + 1]]
        members = todo[group == g]
        cutter, _ = _solid(m3d, _mesh64(m3d, cells.points[verts], vrank[tri[tris]], tri_cell[tris]))
        if cutter is None:
            # a degenerate cell: fall back to convex hulls, one boolean per cell
            for i in members:
                piece = solid ^ m3d.Manifold.hull_points(cells.cell_points(i))
                P, T, src, _ = _shard_pieces(m3d, piece.to_mesh64(), source_id)
                out.append((P, T, src, np.full(len(T), i), members[:0]))
            continue
        P, T, src, hint = _shard_pieces(m3d, (solid ^ cutter).to_mesh64(), source_id)
        out.append((P, T, src, hint, members))
    return out


def _assemble(pieces, seeds, split_islands):
    """Shards from the boolean results and the interior cells.

    Every result is split into its connected components; a component takes the cell of its
    cut triangles, or, with none (a whole mesh component inside one cell), the nearest seed
    among the cells that went into its boolean.

    Returns
    -------
    list of Shard, in cell order (islands of a cell consecutive)
    """
    from ..mesh.topology import connected_components

    if not pieces:
        return []
    nverts = [len(p[0]) for p in pieces]
    vbase = _offsets(nverts)
    P = np.concatenate([p[0] for p in pieces])
    T = np.concatenate([p[1] + vbase[k] for k, p in enumerate(pieces)])
    src = np.concatenate([p[2] for p in pieces])
    hint = np.concatenate([p[3] for p in pieces])
    piece_of_tri = np.repeat(np.arange(len(pieces)), [len(p[1]) for p in pieces])
    if len(T) == 0:
        return []
    label, ncomp = connected_components(len(P), np.concatenate([T[:, 0], T[:, 1]]),
                                        np.concatenate([T[:, 1], T[:, 2]]))
    tcomp = label[T[:, 0]]
    comp_cell = np.full(ncomp, -1, dtype=np.int64)
    np.maximum.at(comp_cell, tcomp, hint)
    lost = np.flatnonzero(comp_cell < 0)
    for c in lost:  # rare: a mesh component inside one cell, cut by nothing
        tris = np.flatnonzero(tcomp == c)
        members = pieces[piece_of_tri[tris[0]]][4]
        centre = P[T[tris].ravel()].mean(axis=0)
        comp_cell[c] = members[np.argmin(((seeds[members] - centre) ** 2).sum(axis=1))]
    tri_cell = comp_cell[tcomp]
    if split_islands:
        # components numbered by cell, then in order of first appearance
        first_tri = np.full(ncomp, len(T), dtype=np.int64)
        np.minimum.at(first_tri, tcomp, np.arange(len(T)))
        rank = np.empty(ncomp, dtype=np.int64)
        rank[np.lexsort((first_tri, comp_cell))] = np.arange(ncomp)
        tshard = rank[tcomp]
    else:
        uniq, tshard = np.unique(tri_cell, return_inverse=True)
        tshard = tshard.ravel()
    nshard = int(tshard.max()) + 1
    shard_cell = np.empty(nshard, dtype=np.int64)
    shard_cell[tshard] = tri_cell
    torder = np.argsort(tshard, kind="stable")
    vshard = np.full(len(P), -1, dtype=np.int64)
    vshard[T.ravel()] = np.repeat(tshard, 3)
    used = np.flatnonzero(vshard >= 0)
    vorder = used[np.argsort(vshard[used], kind="stable")]
    vrank = np.empty(len(P), dtype=np.int64)
    vstart = _offsets(np.bincount(vshard[vorder], minlength=nshard))
    vrank[vorder] = np.arange(len(vorder)) - np.repeat(vstart[:-1], np.diff(vstart))
    Ps = P[vorder]
    Ts = vrank[T[torder]]
    srcs = src[torder]
    tstart = _offsets(np.bincount(tshard, minlength=nshard))
    vol, cen = _volumes_centroids(Ps, Ts, vstart, tstart)
    shards = []
    for k in range(nshard):
        v0, v1, t0, t1 = vstart[k], vstart[k + 1], tstart[k], tstart[k + 1]
        shards.append(Shard(Ps[v0:v1], Ts[t0:t1], srcs[t0:t1], int(shard_cell[k]),
                            float(vol[k]), cen[k]))
    return shards


def _volumes_centroids(P, T, vstart, tstart):
    """Volume and centre of mass of many closed triangle meshes at once (as :mod:`.volume`).

    ``P[vstart[k]:vstart[k + 1]]`` are the vertices of mesh ``k`` and ``T[tstart[k]:
    tstart[k + 1]]`` its triangles, indexing them locally.
    """
    nmesh = len(vstart) - 1
    vcount = np.diff(vstart)
    vmesh = np.repeat(np.arange(nmesh), vcount)
    origin = np.stack([np.bincount(vmesh, P[:, k], minlength=nmesh) for k in range(3)], axis=1)
    origin /= np.maximum(vcount, 1)[:, None]
    tmesh = np.repeat(np.arange(nmesh), np.diff(tstart))
    G = T + vstart[tmesh][:, None]
    a, b, c = (P[G[:, k]] - origin[tmesh] for k in range(3))
    vol6 = np.einsum("ij,ij->i", a, _cross(b, c))
    total = np.bincount(tmesh, vol6, minlength=nmesh)
    s = (a + b + c) * vol6[:, None]
    moment = np.stack([np.bincount(tmesh, s[:, k], minlength=nmesh) for k in range(3)], axis=1)
    safe = np.where(total == 0, 1.0, total)
    centroid = np.where((total == 0)[:, None], origin, origin + moment / (4.0 * safe[:, None]))
    return total / 6.0, centroid


def fracture(V, offsets, corners, seeds, settings=None, _trusted=False):
    """Fracture a closed mesh along the Voronoi cells of ``seeds``.

    Parameters
    ----------
    V : (n, 3) float, offsets : (F + 1,) int, corners : (C,) int
        A closed, oriented 2-manifold (non-convex is fine). Faces are fanned into triangles.
    seeds : (m, 3) float
        Points; those outside the mesh are ignored and coincident ones merged (both counted).
    settings : FractureSettings, optional

    Returns
    -------
    FractureResult
        ``shards`` in cell order (islands of one cell consecutive); with ``margin = 0`` their
        volumes add up to the input's to float64 precision.

    Raises
    ------
    ValueError
        Open, non-manifold or inside-out mesh; no seed inside the mesh; manifold3d missing.
    """
    import time

    settings = settings or FractureSettings()
    m3d = _manifold()
    clock = {}
    t0 = time.perf_counter()
    V = np.asarray(V, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    if not np.isfinite(V).all():
        raise ValueError("the mesh has NaN or infinite coordinates")
    vol = check_closed(V, offsets, corners)
    tri_corner, tri_face = _triangulate(offsets, corners)
    triangles = corners[tri_corner]
    kept, outside, merged = prepare_seeds(seeds, V, triangles)
    if len(kept) == 0:
        raise ValueError(f"none of the {outside} seed points is inside the mesh")
    if settings.margin < 0:
        raise ValueError("the margin must be zero or positive")
    solid = _to_manifold(m3d, V, triangles, np.arange(len(triangles)))
    source_id = int(np.asarray(solid.to_mesh64().run_original_id)[0])
    clock["seeds_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    normals, offs = bounding_planes(V)
    cells = voronoi_cells(kept, normals, offs, margin=settings.margin)
    clock["cells_s"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    alive = np.diff(cells.cell_points_start) >= 4
    interior = _interior_cells(cells, V, triangles, 1e-10 * diag)
    tri, tri_cell = cells.triangles()
    clock["classify_s"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    todo = np.flatnonzero(alive & ~interior)
    pieces = (_cell_booleans(m3d, solid, source_id, cells, todo, tri, tri_cell, 1e-6 * diag)
              if len(todo) else [])
    clock["boolean_s"] = time.perf_counter() - t3
    t4 = time.perf_counter()
    inner = np.flatnonzero(interior)
    if len(inner):  # cells wholly inside the mesh are their own shards, no boolean needed
        vs = cells.cell_points_start
        verts = ragged_arange(vs[inner], vs[inner + 1] - vs[inner])
        local = np.full(len(cells.points), -1, dtype=np.int64)
        local[verts] = np.arange(len(verts))
        sel = interior[tri_cell]
        pieces.append((cells.points[verts], local[tri[sel]], np.full(int(sel.sum()), -1),
                       tri_cell[sel], inner))
    shards = _assemble(pieces, kept, settings.split_islands)
    empty = len(kept) - len({s.cell for s in shards})
    clock["assemble_s"] = time.perf_counter() - t4
    result = FractureResult(shards, tri_corner, tri_face, vol, kept, outside, merged, empty, clock,
                            interior_cells=len(inner))
    for level in range(settings.recursion):
        result.shards = _refracture(result.shards, settings, level)
    return result


def _refracture(shards, settings, level):
    """Fracture the largest ``recursion_share`` of ``shards`` again (source ids carried over)."""
    k = max(1, int(round(settings.recursion_share * len(shards))))
    order = np.argsort([-s.volume for s in shards], kind="stable")
    chosen = set(order[:k].tolist())
    out = []
    sub = FractureSettings(margin=settings.margin, split_islands=settings.split_islands)
    for i, shard in enumerate(shards):
        if i not in chosen:
            out.append(shard)
            continue
        T = shard.triangles
        offsets = np.arange(0, 3 * len(T) + 1, 3)
        seeds = random_seeds(shard.positions, T, settings.recursion_cells,
                             seed=(settings.seed, level, i))
        res = fracture(shard.positions, offsets, T.ravel(), seeds, sub)
        for piece in res.shards:
            # the sub-fracture's triangles index the shard's triangles: map back to the source
            src = piece.source_triangle
            piece.source_triangle = np.where(src >= 0, shard.source_triangle[np.maximum(src, 0)], -1)
            piece.cell = shard.cell
            out.append(piece)
    return out
