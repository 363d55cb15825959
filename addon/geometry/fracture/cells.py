"""Voronoi cells as convex polytopes, clipped in lock step.

:func:`voronoi_cells` computes the cell of every seed as a convex polytope: a bounding convex
region (a 26-DOP around the mesh, see :func:`bounding_planes`) clipped by the bisector
half-spaces ``{x : (x - (s_i + s_j) / 2) . (s_j - s_i) <= 0}`` of the neighbours ``s_j`` that can
matter. As in Voro++ (Rycroft 2009), the neighbours of a seed are visited in order of distance
through a uniform grid of blocks, and the visit stops once the next seed is farther than twice
the cell's current largest vertex distance ``R`` (its bisector lies beyond ``R`` and cannot cut).
The block search only hands out seeds up to the radius ``rho`` that the visited blocks are known
to cover, and grows its block shell when ``rho < 2 R``; so the cost is near-linear in the seed
count for seeds spread in 3D.

Instead of a Python loop per cell (about a millisecond each), every cell is clipped *in lock
step*: all polytopes live in one set of flat arrays (faces sorted by cell, vertex pool shared,
vertices never shared between cells), and each round clips every active cell by its own next
plane with one pass of vectorised numpy. Each round looks at a window of the next ``W``
candidates of every cell at once and skips those whose plane misses the cell (a plane that
misses a polytope misses every smaller one), so the number of rounds is about the number of
faces of the largest cell, not the number of candidates.

Clipping is robust in float64: vertices within ``eps`` (1e-12 of the region's size) of a
plane count as on it and are kept; an edge gets one new vertex, computed once from its inside
and outside end points and shared by both faces that use it; the cap face orders its vertices
by angle in the plane, which is exact for the convex sections a convex polytope has.
Coincident seeds (closer than 1e-8 of the size) are merged and reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mesh.arrays import ragged_arange


_WINDOW = 4  # candidates tested per cell and round
_WINDOW_WIDE = 32  # ... for cells whose last window cut nothing
_EPS_REL = 1e-12  # on-plane tolerance, relative to the region's size
_MERGE_REL = 1e-8  # seeds closer than this (relative) are one seed


# -- small ragged-array helpers ------------------------------------------------------------
def _offsets(sizes):
    out = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=out[1:])
    return out


# -- bounding region -------------------------------------------------------------------------
def _dop_directions():
    """The 13 directions of a 26-DOP: 3 axes, 6 face diagonals, 4 body diagonals (unit)."""
    d = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, -1, 0), (1, 0, 1), (1, 0, -1),
         (0, 1, 1), (0, 1, -1), (1, 1, 1), (1, 1, -1), (1, -1, 1), (-1, 1, 1)]
    d = np.array(d, dtype=np.float64)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def bounding_planes(V, pad=1e-3):
    """A tight convex region around points: the 26 planes of their discrete-orientation polytope.

    Parameters
    ----------
    V : (n, 3) float
    pad : float
        Relative padding (times the bounding-box diagonal) so no plane touches the mesh.

    Returns
    -------
    normals : (26, 3) float64
        Unit outward normals; the region is ``{x : normals @ x <= offsets}``.
    offsets : (26,) float64
    """
    V = np.asarray(V, dtype=np.float64)
    d = _dop_directions()
    proj = V @ d.T
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) or 1.0
    margin = pad * diag
    normals = np.concatenate([d, -d])
    offsets = np.concatenate([proj.max(axis=0) + margin, -proj.min(axis=0) + margin])
    return normals, offsets


# -- the lock-step polytope clipper ----------------------------------------------------------
class _Polytopes:
    """Convex polytopes of many cells in flat arrays.

    ``P`` (nv, 3) the vertices, sorted by cell (cell ``c`` owns ``P[vstart[c]:vstart[c + 1]]``,
    ``vcell`` the cell of each vertex; vertices are never shared between cells and every one is
    used); ``face_cell`` (nf,) cell of each face, nondecreasing; ``face_label`` (nf,) the
    neighbour seed that made the face (``-1 - k`` for bounding plane ``k``); ``face_size`` (nf,);
    ``corners`` (nc,) vertex indices, faces' corners contiguous and in face order,
    counter-clockwise seen from outside.
    """

    def __init__(self, P, vcell, n_cells, face_cell, face_label, face_size, corners, eps):
        self.P = P
        self.vcell = vcell
        self.vstart = _offsets(np.bincount(vcell, minlength=n_cells))
        self.face_cell = face_cell
        self.face_label = face_label
        self.face_size = face_size
        self.corners = corners
        self.eps = eps

    @property
    def n_cells(self):
        return len(self.vstart) - 1

    def clip(self, cut, dv, normal, label):
        """Clip the cells where ``cut`` (n_cells,) is set by a plane of outward ``normal``.

        ``dv`` (nv,) is the signed distance of every vertex to its cell's plane (positive
        outside); it must be ``<= eps`` on the vertices of cells that are not cut.
        """
        eps = self.eps
        n_cells = self.n_cells
        nv = len(self.P)
        sizes = self.face_size
        nf = len(sizes)
        cv = self.corners
        fo = _offsets(sizes)
        d = dv[cv]
        out = d > eps
        nxt = np.arange(1, len(cv) + 1, dtype=np.int64)
        nxt[fo[1:] - 1] = fo[:-1]
        dn = d[nxt]
        cross = ((d < -eps) & (dn > eps)) | (out & (dn < -eps))
        ci = np.flatnonzero(cross)
        a, b = cv[ci], cv[nxt[ci]]
        key = np.minimum(a, b) * np.int64(nv) + np.maximum(a, b)
        uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
        # one new point per edge, from its inside end to its outside end
        ra, rb = a[first], b[first]
        a_in = dv[ra] < 0
        p_in, p_out = np.where(a_in, ra, rb), np.where(a_in, rb, ra)
        d_in, d_out = dv[p_in], dv[p_out]
        t = (d_in / (d_in - d_out))[:, None]
        new_P = self.P[p_in] + t * (self.P[p_out] - self.P[p_in])
        new_cell = self.vcell[p_in]
        n_new = len(uniq)
        # each corner emits itself (unless outside), then its edge's new point (if crossing)
        stay = ~out
        cnt = stay.astype(np.int64) + cross
        pos = np.cumsum(cnt) - cnt
        verts = np.empty(int(pos[-1] + cnt[-1]) if len(cnt) else 0, dtype=np.int64)
        verts[pos[stay]] = cv[stay]
        verts[pos[ci] + stay[ci]] = nv + inv.ravel()
        new_size = np.add.reduceat(cnt, fo[:-1]) if nf else np.zeros(0, np.int64)
        good = new_size >= 3
        verts = verts[np.repeat(good, new_size)]
        used = np.bincount(verts, minlength=nv + n_new) > 0
        # the cap: every used on-plane vertex of a cut cell, in angular order about their mean
        on_plane = np.concatenate([np.abs(dv) <= eps, np.ones(n_new, dtype=bool)]) & used
        on_plane[:nv] &= cut[self.vcell]
        cap_v = np.flatnonzero(on_plane)
        all_cell = np.concatenate([self.vcell, new_cell])
        all_P = np.concatenate([self.P, new_P])
        cap_cell = all_cell[cap_v]
        count = np.bincount(cap_cell, minlength=n_cells)
        pos3 = all_P[cap_v]
        centre = np.stack([np.bincount(cap_cell, pos3[:, k], minlength=n_cells) for k in range(3)], 1)
        centre /= np.maximum(count, 1)[:, None]
        cut_rows = np.flatnonzero(cut)
        e1, e2 = np.zeros((n_cells, 3)), np.zeros((n_cells, 3))
        e1[cut_rows], e2[cut_rows] = _plane_basis(normal[cut_rows])
        rel = pos3 - centre[cap_cell]
        angle = np.arctan2(np.einsum("ij,ij->i", rel, e2[cap_cell]),
                           np.einsum("ij,ij->i", rel, e1[cap_cell]))
        order = np.lexsort((angle, cap_cell))
        cap_v, cap_cell = cap_v[order], cap_cell[order]
        ok = count[cap_cell] >= 3
        cap_v = cap_v[ok]
        cap_cells = np.flatnonzero(count >= 3)
        # merge the surviving faces and the caps, keeping faces sorted by cell
        cells = np.concatenate([self.face_cell[good], cap_cells])
        labels = np.concatenate([self.face_label[good], label[cap_cells]])
        fsize = np.concatenate([new_size[good], count[cap_cells]])
        keys = np.concatenate([2 * self.face_cell[good], 2 * cap_cells + 1])
        all_corners = np.concatenate([verts, cap_v])
        starts = _offsets(fsize)[:-1]
        perm = np.argsort(keys, kind="stable")
        corners = all_corners[ragged_arange(starts[perm], fsize[perm])]
        # drop the vertices cut away, keep the pool sorted by cell
        keep = np.flatnonzero(used)
        keep = keep[np.argsort(all_cell[keep], kind="stable")]
        remap = np.empty(nv + n_new, dtype=np.int64)
        remap[keep] = np.arange(len(keep))
        self.P, self.vcell = all_P[keep], all_cell[keep]
        self.vstart = _offsets(np.bincount(self.vcell, minlength=n_cells))
        self.corners = remap[corners]
        self.face_cell, self.face_label, self.face_size = cells[perm], labels[perm], fsize[perm]

    def take(self, cells_mask):
        """Split off the cells where ``cells_mask`` is set.

        Returns ``(face_cell, face_label, face_size, corners, P, vcell)`` of those cells
        (corners into the returned ``P``); the others stay, renumbered in order.
        """
        fmask = cells_mask[self.face_cell]
        cmask = np.repeat(fmask, self.face_size)
        vmask = cells_mask[self.vcell]
        new_index = np.cumsum(vmask) - 1
        old_index = np.cumsum(~vmask) - 1
        cv = self.corners
        taken = (self.face_cell[fmask], self.face_label[fmask], self.face_size[fmask],
                 new_index[cv[cmask]], self.P[vmask], self.vcell[vmask])
        keep = ~cells_mask
        renum = np.cumsum(keep) - 1
        self.face_cell, self.face_label = renum[self.face_cell[~fmask]], self.face_label[~fmask]
        self.face_size, self.corners = self.face_size[~fmask], old_index[cv[~cmask]]
        self.P, self.vcell = self.P[~vmask], renum[self.vcell[~vmask]]
        self.vstart = _offsets(np.bincount(self.vcell, minlength=int(keep.sum())))
        return taken


def _plane_basis(n):
    """Right-handed unit vectors (e1, e2) with e1 x e2 = n for each unit row of ``n``."""
    axis = np.zeros_like(n)
    axis[np.arange(len(n)), np.argmin(np.abs(n), axis=1)] = 1.0
    e1 = _cross(n, axis)
    e1 /= np.sqrt((e1 * e1).sum(axis=1))[:, None]
    return e1, _cross(n, e1)


def _cross(a, b):
    """Row-wise cross product (np.cross is slow on small arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _box_polytope(lo, hi):
    """Vertices, face sizes and corners of an axis-aligned box (outward, counter-clockwise)."""
    V = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return V, np.full(6, 4, dtype=np.int64), np.array(faces, dtype=np.int64).ravel()


_BOX_NORMALS = np.array([[-1.0, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]])


def _region_box(normals, offsets, eps):
    """The axis-aligned bounding box of the convex region ``normals @ x <= offsets``.

    Raises ValueError when the region is unbounded.
    """
    axis = np.abs(normals @ _BOX_NORMALS.T - 1.0) <= 1e-15  # (k, 6): plane k is box face f
    if axis.any(axis=0).all():  # the region holds its axis planes: their box contains it
        off = np.array([offsets[axis[:, f]].min() for f in range(6)])
        return np.array([-off[0], -off[2], -off[4]]), np.array([off[1], off[3], off[5]])
    big = np.abs(offsets).max() * 4 + 1.0
    V, sizes, corners = _box_polytope(-np.full(3, big), np.full(3, big))
    poly = _Polytopes(V.copy(), np.zeros(8, np.int64), 1, np.zeros(6, np.int64),
                      -1 - np.arange(6, dtype=np.int64) - 1000, sizes, corners, eps)
    for k in range(len(normals)):
        dv = poly.P @ normals[k] - offsets[k]
        if (dv > eps).any():
            poly.clip(np.ones(1, bool), dv, normals[k][None], np.array([-1 - k]))
    if np.any(poly.face_label <= -1000) or len(poly.P) == 0:
        raise ValueError("the bounding planes do not enclose a bounded region")
    return poly.P.min(axis=0), poly.P.max(axis=0)


# -- the seed grid ---------------------------------------------------------------------------
class _Grid:
    """Seeds binned in cubic blocks of side ``h``, about one seed per block."""

    def __init__(self, seeds):
        self.seeds = seeds
        n = len(seeds)
        self.lo = seeds.min(axis=0)
        ext = seeds.max(axis=0) - self.lo
        target = max(1.0, float(n))
        size = float(ext.max()) or 1.0
        lo_h, hi_h = size * 1e-9, size * 1.000001
        for _ in range(60):  # bisection on h for about `target` blocks in all
            h = 0.5 * (lo_h + hi_h)
            if np.prod(np.floor(ext / h) + 1) > target:
                lo_h = h
            else:
                hi_h = h
        self.h = hi_h
        self.dims = (np.floor(ext / self.h) + 1).astype(np.int64)
        b = np.minimum(np.floor((seeds - self.lo) / self.h).astype(np.int64), self.dims - 1)
        self.block_of_seed = b
        flat = (b[:, 0] * self.dims[1] + b[:, 1]) * self.dims[2] + b[:, 2]
        self.order = np.argsort(flat, kind="stable")
        counts = np.bincount(flat, minlength=int(np.prod(self.dims)))
        self.block_start = _offsets(counts)[:-1]
        self.block_count = counts
        volume = float(np.prod(np.maximum(ext, self.h)))
        self.spacing = (volume / n) ** (1.0 / 3.0)

    def shell(self, cells, radius, rho_old):
        """Candidates of each cell: the seeds at distance in ``(rho_old, radius]``.

        Visits the blocks within Chebyshev distance ``ceil(radius / h)`` of each cell's block
        whose nearest point is within ``radius`` (so every seed up to ``radius`` is found).

        Returns
        -------
        owner : (m,) int64
            Position in ``cells`` of each candidate (nondecreasing).
        seed : (m,) int64
        dist : (m,) float64
        rho : (len(cells),) float64
            ``radius``, or ``inf`` where the blocks visited cover the whole grid.
        """
        s = self.seeds[cells]
        b = self.block_of_seed[cells]
        k = np.ceil(radius / self.h).astype(np.int64)
        lo = np.maximum(b - k[:, None], 0)
        hi = np.minimum(b + k[:, None], self.dims - 1)
        ext = hi - lo + 1
        cnt = ext.prod(axis=1)
        t = ragged_arange(np.zeros(len(cells), np.int64), cnt)
        own = np.repeat(np.arange(len(cells)), cnt)
        ex, ey = ext[own, 0], ext[own, 1]
        ijk = np.stack([t % ex, (t // ex) % ey, t // (ex * ey)], axis=1) + lo[own]
        # nearest point of each block to the seed: prune the blocks beyond the radius
        base = self.lo + ijk * self.h
        gap = np.maximum(np.maximum(base - s[own], s[own] - (base + self.h)), 0.0)
        covers = np.all((lo == 0) & (hi == self.dims - 1), axis=1)
        near = ((gap ** 2).sum(axis=1) <= (radius ** 2)[own]) | covers[own]
        ijk, own = ijk[near], own[near]
        blk = (ijk[:, 0] * self.dims[1] + ijk[:, 1]) * self.dims[2] + ijk[:, 2]
        nseed = self.block_count[blk]
        j = self.order[ragged_arange(self.block_start[blk], nseed)]
        owner = np.repeat(own, nseed)
        dist = np.sqrt(((self.seeds[j] - s[owner]) ** 2).sum(axis=1))
        rho = np.where(covers, np.inf, radius)
        keep = (j != cells[owner]) & (dist > rho_old[owner]) & (dist <= rho[owner])
        return owner[keep], j[keep], dist[keep], rho


# -- public: cells -----------------------------------------------------------------------------
@dataclass
class VoronoiCells:
    """The Voronoi cells of ``seeds`` inside a convex region, as polytopes in flat arrays.

    Attributes
    ----------
    seeds : (n, 3) float64
    points : (m, 3) float64
        Vertex pool, sorted by cell: cell ``i`` owns ``points[cell_points_start[i]:
        cell_points_start[i + 1]]`` (cells never share vertices; every vertex is used).
    cell_points_start : (n + 1,) int64
    cell_faces : (n + 1,) int64
        Cell ``i`` owns faces ``cell_faces[i]:cell_faces[i + 1]``.
    offsets : (F + 1,) int64, corners : (C,) int64
        The faces (counter-clockwise seen from outside) into :attr:`points`.
    face_label : (F,) int64
        The neighbour seed whose bisector made the face, or ``-1 - k`` for bounding plane ``k``.
    planes_tested : int
        Bisector candidates looked at in all (the cost measure of the neighbour search).
    rounds : int
        Lock-step clipping rounds.
    """

    seeds: np.ndarray
    points: np.ndarray
    cell_points_start: np.ndarray
    cell_faces: np.ndarray
    offsets: np.ndarray
    corners: np.ndarray
    face_label: np.ndarray
    planes_tested: int = 0
    rounds: int = 0

    def __len__(self):
        return len(self.seeds)

    def cell(self, i):
        """Cell ``i`` as a compact mesh ``(V (k, 3), offsets, corners, face_label)``."""
        f0, f1 = self.cell_faces[i], self.cell_faces[i + 1]
        c0, c1 = self.offsets[f0], self.offsets[f1]
        v0, v1 = self.cell_points_start[i], self.cell_points_start[i + 1]
        return (self.points[v0:v1], self.offsets[f0:f1 + 1] - c0, self.corners[c0:c1] - v0,
                self.face_label[f0:f1])

    def cell_points(self, i):
        """(k, 3) float64 vertices of cell ``i``."""
        return self.points[self.cell_points_start[i]:self.cell_points_start[i + 1]]

    def triangles(self):
        """Fan triangles of every face: (T, 3) int64 into :attr:`points` and (T,) cell of each."""
        tc, tf = _triangulate(self.offsets, self.corners)
        face_cell = np.repeat(np.arange(len(self.seeds), dtype=np.int64), np.diff(self.cell_faces))
        return self.corners[tc], face_cell[tf]


def _plane_candidates(s, normals, offsets, lo, hi):
    """Bounding planes as mirror seeds: plane ``k`` at distance ``h`` from a seed acts like a seed at
    distance ``2 h`` (its bisector is the plane). Returns (owner, -1 - k, 2 h) with ``lo < 2 h <= hi``."""
    eq = 2.0 * (offsets[None, :] - s @ normals.T)
    own, k = np.nonzero((eq > lo[:, None]) & (eq <= hi[:, None]))
    return own, -1 - k, eq[own, k]


def voronoi_cells(seeds, normals, offsets, neighbours="grid", margin=0.0):
    """Voronoi cells of ``seeds`` clipped to the convex region ``normals @ x <= offsets``.

    Parameters
    ----------
    seeds : (n, 3) float
        Distinct points (see :func:`prepare_seeds` to merge coincident ones), inside the region.
    normals : (k, 3) float, offsets : (k,) float
        The bounding region, e.g. from :func:`bounding_planes`; it must be bounded.
    neighbours : {'grid', 'all'}
        ``'grid'`` visits neighbours by distance and stops as soon as no farther seed can cut
        (near-linear cost); ``'all'`` clips every cell by every other seed's bisector, nearest
        first (the naive O(n^2) reference, for tests and benchmarks).
    margin : float
        Shrink every bisector face by ``margin / 2`` (a gap of ``margin`` between neighbours);
        cells that vanish (seeds closer than the margin) come out with no faces.

    Returns
    -------
    VoronoiCells

    Notes
    -----
    Every cell starts as the region's bounding box; the region's planes are candidates like the
    neighbours, each at twice its distance from the seed (a mirror seed), so a plane is only
    applied to the cells it cuts.

    Example
    -------
    >>> import numpy as np
    >>> n, o = bounding_planes(np.array([[0., 0, 0], [1, 1, 1]]), pad=0)
    >>> cells = voronoi_cells(np.array([[0.25, 0.5, 0.5], [0.75, 0.5, 0.5]]), n[[0, 1, 2, 13, 14, 15]],
    ...                       o[[0, 1, 2, 13, 14, 15]])
    >>> len(cells), sorted(cells.face_label[cells.cell_faces[0]:cells.cell_faces[1]].tolist())[-1]
    (2, 1)
    """
    seeds = np.ascontiguousarray(seeds, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    offsets = np.asarray(offsets, dtype=np.float64).ravel()
    n = len(seeds)
    if n == 0:
        raise ValueError("no seed points: give at least one point inside the mesh")
    if not np.isfinite(seeds).all():
        raise ValueError("seed points must be finite")
    if neighbours not in ("grid", "all"):
        raise ValueError(f"neighbours must be 'grid' or 'all', not {neighbours!r}")
    scale = float(np.abs(offsets).max()) + float(np.abs(seeds).max()) + 1e-300
    eps = _EPS_REL * scale
    outside = seeds @ normals.T - offsets > -eps
    if outside.any():
        raise ValueError(f"{int(outside.any(axis=1).sum())} seed points lie outside the bounding region")
    lo, hi = _region_box(normals, offsets, eps)
    pad = 1e3 * eps  # the box lies strictly outside the region: its faces are all cut away
    V0, sizes0, corners0 = _box_polytope(lo - pad, hi + pad)
    box_label = -1 - np.argmax(_BOX_NORMALS @ normals.T, axis=1)
    poly = _Polytopes(np.tile(V0, (n, 1)), np.repeat(np.arange(n, dtype=np.int64), 8), n,
                      np.repeat(np.arange(n, dtype=np.int64), 6), np.tile(box_label, n),
                      np.tile(sizes0, n), (corners0[None] + 8 * np.arange(n)[:, None]).ravel(), eps)

    # candidate lists, flat; cell i reads cand_j/cand_d[ptr[i]:end[i]], complete up to rho[i];
    # j >= 0 is a seed, j < 0 the bounding plane -1 - j
    cells = np.arange(n, dtype=np.int64)
    if neighbours == "all":
        grid = None
        owner = np.repeat(cells, n)
        j = np.tile(cells, n)
        d = np.linalg.norm(seeds[j] - seeds[owner], axis=1)
        keep = j != owner
        po, pj, pd = _plane_candidates(seeds, normals, offsets, np.full(n, -np.inf), np.full(n, np.inf))
        owner, j, d = (np.concatenate([owner[keep], po]), np.concatenate([j[keep], pj]),
                       np.concatenate([d[keep], pd]))
        order = np.lexsort((j, d, owner))
        owner, cand_j, cand_d = owner[order], j[order], d[order]
        rho = np.full(n, np.inf)
    else:
        grid = _Grid(seeds)
        # a first radius that holds the 2 R of a typical cell (R ~ 0.9 seed spacing)
        first = np.full(n, 2.0 * grid.spacing)
        owner, cand_j, cand_d, rho = _shell(grid, seeds, normals, offsets, cells, first,
                                            np.full(n, -1.0))
    counts = np.bincount(owner, minlength=n)
    ptr = _offsets(counts)[:-1]
    end = ptr + counts
    cand_j = np.append(cand_j, 0)  # a sentinel, so window gathers never index an empty array
    cand_d = np.append(cand_d, np.inf)

    done = []
    working = cells.copy()  # global id of each local cell of `poly`
    wide = np.zeros(n, dtype=bool)  # cells whose last window cut nothing look at more candidates
    tested = 0
    rounds = 0
    while len(working):
        rounds += 1
        nw = len(working)
        vc, vs = poly.vcell, poly.vstart
        s = seeds[working]
        rel = poly.P - s[vc]
        nonempty = vs[1:] > vs[:-1]
        R2 = np.zeros(nw)
        if nonempty.any():
            R2[nonempty] = np.maximum.reduceat((rel * rel).sum(axis=1), vs[:-1][nonempty])
        R = np.sqrt(R2)
        # a plane at distance (d - margin) / 2 from the seed cuts only if that is below R
        limit = np.minimum(2.0 * R + margin, rho[working]) if grid is not None else np.full(nw, np.inf)
        # (cell, candidate) pairs: the next few candidates of every cell, more for cells whose
        # last window cut nothing; only the candidates within the limit are looked at
        width = np.where(wide[working], _WINDOW_WIDE, _WINDOW)
        width[~nonempty] = 0
        take_w = np.minimum(width, end[working] - ptr[working])
        pc = np.repeat(np.arange(nw), take_w)
        slot = ragged_arange(np.zeros(nw, np.int64), take_w)
        ci = ptr[working][pc] + slot
        cj, cd = cand_j[ci], cand_d[ci]
        valid = cd <= limit[pc]
        pc, slot, cj, cd = pc[valid], slot[valid], cj[valid], cd[valid]
        nvalid = np.bincount(pc, minlength=nw)
        tested += len(pc)
        is_seed = cj >= 0
        sp = s[pc]
        u = np.where(is_seed[:, None], (seeds[np.maximum(cj, 0)] - sp) / cd[:, None],
                     normals[np.maximum(-1 - cj, 0)])
        h = 0.5 * cd - np.where(is_seed, 0.5 * margin, 0.0)  # the plane is u . (x - seed) <= h
        nvert = (vs[1:] - vs[:-1])[pc]
        rows = ragged_arange(vs[pc], nvert)
        prow = np.repeat(np.arange(len(pc)), nvert)
        D = np.einsum("ij,ij->i", rel[rows], u[prow]) - h[prow]
        cut_p = np.zeros(len(pc), dtype=bool)
        if len(pc):
            cut_p = np.maximum.reduceat(D, _offsets(nvert)[:-1]) > eps
        idx = np.flatnonzero(cut_p)
        first = idx[np.r_[True, pc[idx][1:] != pc[idx][:-1]]] if len(idx) else idx
        has = np.zeros(nw, dtype=bool)
        has[pc[first]] = True
        wstar = np.zeros(nw, dtype=np.int64)
        wstar[pc[first]] = slot[first]
        ptr[working] += np.where(has, wstar + 1, nvalid)
        stalled = ~has & (nvalid < width)
        wide[working] = ~has & ~stalled
        finished = stalled & (rho[working] >= 2.0 * R + margin)
        expand = stalled & ~finished
        if has.any():
            chosen = np.zeros(len(pc), dtype=bool)
            chosen[first] = True
            mask = chosen[prow]
            dv = np.full(len(vc), -1.0)
            dv[rows[mask]] = D[mask]
            normal = np.zeros((nw, 3))
            normal[:, 2] = 1.0
            normal[pc[first]] = u[first]
            label = np.zeros(nw, dtype=np.int64)
            label[pc[first]] = cj[first]
            poly.clip(has, dv, normal, label)
            if margin > 0:  # a cell can vanish when its seed is within the margin of another
                finished |= np.bincount(poly.face_cell, minlength=nw) == 0
        if expand.any():
            g = working[expand]
            radius = np.maximum(2.0 * R[expand] + margin, rho[g] + grid.h)
            own, j, d, rho_new = _shell(grid, seeds, normals, offsets, g, radius, rho[g])
            rho[g] = rho_new
            cnt = np.bincount(own, minlength=len(g))
            base = len(cand_j)
            cand_j = np.concatenate([cand_j, j, [0]])
            cand_d = np.concatenate([cand_d, d, [np.inf]])
            ptr[g] = base + _offsets(cnt)[:-1]
            end[g] = ptr[g] + cnt
        if finished.any():
            fc, fl, fs, cv, P, pc = poly.take(finished)
            done.append((working[fc], fl, fs, cv, P, working[pc]))
            working = working[~finished]

    fc, fl, fs, cv, P, pc = (np.concatenate([part[k] for part in done]) for k in range(6))
    base = np.repeat(_offsets([len(part[4]) for part in done])[:-1], [len(part[3]) for part in done])
    cv = cv + base
    vperm = np.argsort(pc, kind="stable")
    vrank = np.empty(len(pc), dtype=np.int64)
    vrank[vperm] = np.arange(len(pc))
    perm = np.argsort(fc, kind="stable")
    starts = _offsets(fs)[:-1]
    corners = vrank[cv[ragged_arange(starts[perm], fs[perm])]]
    fc, fl, fs = fc[perm], fl[perm], fs[perm]
    return VoronoiCells(seeds=seeds, points=P[vperm], cell_points_start=_offsets(np.bincount(pc, minlength=n)),
                        cell_faces=_offsets(np.bincount(fc, minlength=n)),
                        offsets=_offsets(fs), corners=corners, face_label=fl,
                        planes_tested=tested, rounds=rounds)


def _shell(grid, seeds, normals, offsets, cells, radius, rho_old):
    """The grid's candidates in ``(rho_old, rho]`` plus the bounding planes in that range."""
    owner, j, d, rho = grid.shell(cells, radius, rho_old)
    po, pj, pd = _plane_candidates(seeds[cells], normals, offsets, rho_old, rho)
    owner, j, d = np.concatenate([owner, po]), np.concatenate([j, pj]), np.concatenate([d, pd])
    order = np.lexsort((d, owner))  # ties keep the (deterministic) order of the block visit
    return owner[order], j[order], d[order], rho


# -- seeds -------------------------------------------------------------------------------------
def _triangulate(offsets, corners):
    """Fan triangles of every face: (T, 3) corner indices and (T,) face of each triangle."""
    offsets = np.asarray(offsets, dtype=np.int64)
    sizes = np.diff(offsets)
    first = np.repeat(offsets[:-1], sizes - 2)
    k = np.arange(len(first)) - np.repeat(_offsets(sizes - 2)[:-1], sizes - 2)
    tri_corner = np.stack([first, first + 1 + k, first + 2 + k], axis=1)
    return tri_corner, np.repeat(np.arange(len(sizes), dtype=np.int64), sizes - 2)
