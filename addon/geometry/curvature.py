"""Discrete Gaussian curvature of a polygon mesh: angle deficit over a vertex area.

The integrated curvature at a vertex is its angle deficit ``AD(v) = 2*pi - sum(theta)`` (face
corner angles ``theta`` from :func:`.angles.corner_angles`, ``atan2`` form, n-gons measured in
their Newell plane). At boundary vertices the same formula with base angle ``pi`` gives the
boundary turning ``pi - sum(theta)``; the base angle comes from
:func:`.invariants.vertex_base_angle`, so vertices on non-manifold or loose edges use its
generalised base angle and ``sum(AD) = 2*pi*chi`` holds on any mesh (discrete Gauss-Bonnet).

The pointwise curvature is ``K(v) = AD(v) / A(v)`` with the vertex area ``A`` either

- ``'MIXED'`` (default): the mixed Voronoi area of Meyer, Desbrun, Schroeder & Barr,
  "Discrete Differential-Geometry Operators for Triangulated 2-Manifolds" (VisMath 2002,
  published 2003), Fig. 4: the Voronoi region inside non-obtuse triangles,
  ``(|pq|^2 cot r + |pr|^2 cot q) / 8`` at ``p``; in an obtuse triangle ``area / 2`` at the
  obtuse corner and ``area / 4`` at the other two. The areas tile the surface exactly.
- ``'BARYCENTRIC'``: one third of the area of each incident triangle.

n-gons are fan-split from their first corner for the areas only (the angles are the polygon's
own). On non-planar or strongly non-convex n-gons the mixed area therefore depends on the
fan's starting corner; the angles do not.

Degenerate input
----------------
Nothing produces NaN or Inf. Zero-area faces (and fan triangles) contribute no area; a vertex
with zero total area (isolated vertices included) gets ``K = 0`` and is flagged ``degenerate``.

Angles and exact Gauss-Bonnet. A zero-area triangle with three distinct collinear points keeps
its angles ``0, 0, pi``: they are the true limit of a flattening triangle, and the ``pi`` is
what makes a vertex sitting on a sliver (a T-junction closed by a zero-area triangle) flat
rather than a spurious ``+pi`` spike. A corner on a zero-length edge has no defined angle;
:func:`.angles.corner_angles` measures 0 there, which would leave its face ``pi`` (or more)
short of ``(k - 2) * pi`` and break Gauss-Bonnet by that much. Here such corners are instead
given an equal share of their face's missing angle, so every face's angles still sum to
``(k - 2) * pi``. This is the limit consistent with collapsing the edge (merging its two end
vertices leaves ``chi`` and the merged vertex's deficit unchanged), keeps the residual a
pure rounding figure, and only moves angle between the coincident end points of the edge
(vertex ``a`` and ``a'`` of the collapsed edge, or one vertex listed twice in a face). A
zero-area polygon folded back on itself without a zero-length edge (``a b a c``) shares its
missing angle among all its corners. Faces of positive area always keep their measured
angles, so only a self-intersecting polygon can leave a Gauss-Bonnet residual.

Comparison with other implementations
-------------------------------------
- ``igl.gaussian_curvature`` returns ``2*pi - sum(theta)`` at every vertex, boundary
  included; ours equals it to rounding on interior vertices and is exactly ``pi`` lower on
  boundary vertices. ``igl.massmatrix(..., MASSMATRIX_TYPE_VORONOI)`` is the same Meyer mixed
  area, so ``igl`` defect / ``igl`` mass is ``K`` to rounding on closed triangle meshes.
- pymeshlab (VCG's ``UpdateCurvature::MeanAndGaussian``) uses the same Meyer area but
  accumulates ``2*pi - sum(theta)`` and the areas in single precision, so on fine meshes,
  where the deficit is small, ``2*pi - sum`` cancels catastrophically: errors of order
  ``1e-7 * valence / AD`` relative (percent level at a million faces; ours stays at the
  discretisation error). VCG also sets ``K = 0`` where the vertex area is below float
  epsilon (about ``1.2e-7``), so small-scale meshes come out all zero, and at boundary
  vertices it subtracts the angle between the two boundary edges as well (the deficit of
  the mesh mirrored across the boundary), where we report the boundary turning.

Example
-------
>>> import numpy as np
>>> V = np.array([[1., 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
>>> tet = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
>>> res = curvature(V, np.arange(0, 13, 3), tet.ravel())
>>> np.round(res.angle_deficit / np.pi, 12)
array([1., 1., 1., 1.])
>>> abs(res.gauss_bonnet_residual) < 1e-12
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh.angles import _triangle_terms, corner_angles
from .mesh.invariants import vertex_base_angle
from .mesh.topology import Topology
from .mesh.validate import finite_positions

__all__ = ["Curvature", "curvature", "value_stats", "AREA_KINDS"]

AREA_KINDS = ("MIXED", "BARYCENTRIC")

# A face whose angle sum is off by more than this is checked for zero-length edges; a face
# with one is short by at least pi, any regular face is exact to rounding.
_FACE_SUM_TOL = 1e-6


@dataclass
class Curvature:
    """Per-vertex curvature arrays and the summary figures of one mesh.

    Attributes
    ----------
    angle_deficit : (n,) float64
        ``2*pi - sum(theta)`` at interior vertices, boundary turning ``pi - sum(theta)`` at
        boundary vertices (generalised base angle on non-manifold edges).
    gaussian_curvature : (n,) float64
        ``angle_deficit / area``; 0 where ``degenerate``. At boundary vertices this is the
        boundary turning per area (not a Gaussian curvature); see ``boundary``.
    area : (n,) float64
        Vertex area of the chosen kind; sums to the total surface area.
    boundary : (n,) bool
        Vertex on an edge that does not have exactly two faces (boundary, loose or
        non-manifold edge): its ``angle_deficit`` is not an interior deficit.
    degenerate : (n,) bool
        Vertex with zero area (only zero-area faces, or none): ``gaussian_curvature`` is 0.
    area_kind : str
        ``'MIXED'`` or ``'BARYCENTRIC'``.
    euler : int
        ``V - E + F``.
    angle_deficit_sum, boundary_turning_sum : float
        Sums of ``angle_deficit`` over non-boundary and boundary vertices.
    gauss_bonnet_residual : float
        ``sum(angle_deficit) - 2*pi*euler`` (rounding only, see the module notes).
    total_area : float
    min, max, p05, p95 : float
        Of ``gaussian_curvature`` over interior, non-degenerate vertices (0.0 if none).
    degenerate_vertices : int
        Number of ``degenerate`` vertices.
    degenerate_faces : int
        Faces of zero area.
    """

    angle_deficit: np.ndarray
    gaussian_curvature: np.ndarray
    area: np.ndarray
    boundary: np.ndarray
    degenerate: np.ndarray
    area_kind: str = "MIXED"
    euler: int = 0
    angle_deficit_sum: float = 0.0
    boundary_turning_sum: float = 0.0
    gauss_bonnet_residual: float = 0.0
    total_area: float = 0.0
    min: float = 0.0
    max: float = 0.0
    p05: float = 0.0
    p95: float = 0.0
    degenerate_vertices: int = 0
    degenerate_faces: int = 0

    @property
    def interior(self):
        """(n,) bool: vertices whose ``gaussian_curvature`` is a Gaussian curvature."""
        return ~self.boundary & ~self.degenerate

    def summary(self):
        """The scalar figures as a JSON-ready dict."""
        keys = ("area_kind", "euler", "angle_deficit_sum", "boundary_turning_sum",
                "gauss_bonnet_residual", "total_area", "min", "max", "p05", "p95",
                "degenerate_vertices", "degenerate_faces")
        return {k: getattr(self, k) for k in keys}


def value_stats(values, mask):
    """``min``, ``max``, ``p05``, ``p95`` of ``values[mask]`` as floats (all 0.0 if empty).

    Parameters
    ----------
    values : (n,) float
    mask : (n,) bool
    """
    v = np.asarray(values, dtype=np.float64)[np.asarray(mask, dtype=bool)]
    if not v.size:
        return {"min": 0.0, "max": 0.0, "p05": 0.0, "p95": 0.0}
    p05, p95 = np.percentile(v, [5.0, 95.0])
    return {"min": float(v.min()), "max": float(v.max()), "p05": float(p05), "p95": float(p95)}


def curvature(V, offsets, corners, area="MIXED", topo=None):
    """Angle deficit and Gaussian curvature at every vertex of a polygon mesh.

    Parameters
    ----------
    V : (n, 3) float
        Vertex positions (must be finite).
    offsets : (F + 1,) int
        Face ``f`` owns corners ``offsets[f]:offsets[f + 1]``.
    corners : (C,) int
        Vertex index of every face corner.
    area : {'MIXED', 'BARYCENTRIC'}
        Vertex area: Meyer et al. 2003 mixed Voronoi area (obtuse-triangle rule), or one
        third of the incident triangle areas.
    topo : Topology, optional
        Reuse an existing topology of the same faces (its loose edges count in ``euler``
        and ``boundary``).

    Returns
    -------
    Curvature
        Per-vertex ``angle_deficit``, ``gaussian_curvature``, ``area``, ``boundary``,
        ``degenerate`` and the summary figures.

    Raises
    ------
    ValueError
        On a bad ``area`` name, positions not of shape (n, 3), non-finite coordinates, or
        faces that refer to missing vertices.

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[x, y, z] for x in (0., 1) for y in (0., 1) for z in (0., 1)])
    >>> quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    >>> res = curvature(V, np.arange(0, 25, 4), np.array(quads).ravel())
    >>> np.allclose(res.angle_deficit, np.pi / 2), res.euler
    (True, 2)
    """
    kind = str(area).upper()
    if kind not in AREA_KINDS:
        raise ValueError(f"area must be one of {AREA_KINDS}, got {area!r}")
    V = finite_positions(V)
    if topo is None:
        topo = Topology(len(V), offsets, corners)
    elif topo.n_verts != len(V):
        raise ValueError(f"topology has {topo.n_verts} vertices but positions have {len(V)}")
    offsets, corners, sizes = topo.offsets, topo.corners, topo.face_sizes
    n, F = topo.n_verts, topo.n_faces

    all_tris = F > 0 and sizes.min() == 3 == sizes.max()
    if all_tris:
        # one pass gives the angles and the area terms of the same triangles
        tri = corners.reshape(-1, 3)
        theta, dots, dbl = _triangle_terms(V, tri)
        theta = theta.ravel()
    else:
        tri, tri_face = _fan_triangles(offsets, corners, sizes)
        theta = corner_angles(V, offsets, corners, topo)
        _, dots, dbl = _triangle_terms(V, tri, with_angles=False)
    if all_tris:
        face_area = 0.5 * dbl
    else:
        face_area = np.bincount(tri_face, weights=0.5 * dbl, minlength=F)
    theta = _close_degenerate_faces(V, topo, theta, face_area)

    base = vertex_base_angle(topo)
    deficit = base - np.bincount(corners, weights=theta, minlength=n)

    if kind == "MIXED":
        w = _mixed_area_weights(dots, dbl)
    else:
        w = np.repeat(dbl[:, None] / 6.0, 3, axis=1)
    A = np.bincount(tri.ravel(), weights=w.ravel(), minlength=n)

    degenerate = ~(A > 0)
    K = np.zeros(n)
    np.divide(deficit, A, out=K, where=~degenerate)

    boundary = np.zeros(n, dtype=bool)
    boundary[topo.edges[topo.edge_face_count != 2].ravel()] = True
    stats = value_stats(K, ~boundary & ~degenerate)

    euler = n - topo.n_edges + F
    return Curvature(
        angle_deficit=deficit, gaussian_curvature=K, area=A,
        boundary=boundary, degenerate=degenerate, area_kind=kind, euler=int(euler),
        angle_deficit_sum=float(deficit[~boundary].sum()),
        boundary_turning_sum=float(deficit[boundary].sum()),
        gauss_bonnet_residual=float(deficit.sum() - 2 * np.pi * euler),
        total_area=float(A.sum()),
        **stats,
        degenerate_vertices=int(degenerate.sum()),
        degenerate_faces=int((face_area == 0).sum()),
    )


def _fan_triangles(offsets, corners, sizes):
    """Fan split of every face from its first corner.

    Returns
    -------
    tri : (T, 3) int64 vertex indices, ``T = sum(sizes - 2)``
    tri_face : (T,) int64 face of each triangle
    """
    per_face = sizes - 2
    tri_face = np.repeat(np.arange(len(sizes), dtype=np.int64), per_face)
    first = offsets[:-1][tri_face]
    starts = np.zeros(len(sizes), dtype=np.int64)
    np.cumsum(per_face[:-1], out=starts[1:])
    local = np.arange(len(tri_face), dtype=np.int64) - starts[tri_face] + 1
    tri = np.stack([corners[first], corners[first + local], corners[first + local + 1]], axis=1)
    return tri, tri_face


def _mixed_area_weights(dots, dbl):
    """Meyer et al. 2003 mixed area of each triangle corner.

    Parameters
    ----------
    dots : (T, 3) float64
        ``e1 . e0`` at each corner (negative at an obtuse corner).
    dbl : (T,) float64
        Twice the triangle areas.

    Returns
    -------
    (T, 3) float64, each row summing to the triangle's area.

    Notes
    -----
    With ``d_i`` the corner dots, ``cot(theta_i) = d_i / dbl`` and the squared edge opposite
    corner ``k`` is ``d_i + d_j``, so the Voronoi area at corner ``i`` (Meyer et al. 2003,
    eq. 7) ``(|e_ij|^2 cot k + |e_ik|^2 cot j) / 8`` becomes
    ``(d_i (d_j + d_k) + 2 d_j d_k) / (8 dbl)``: no trigonometry, and every term is
    non-negative in the non-obtuse triangles where it is used.
    """
    d0, d1, d2 = dots[:, 0], dots[:, 1], dots[:, 2]
    obtuse = dots < 0
    any_obtuse = obtuse.any(axis=1)
    voronoi = (~any_obtuse) & (dbl > 0)
    w = np.where(obtuse, dbl[:, None] / 4.0, dbl[:, None] / 8.0)  # A/2 obtuse corner, A/4 others
    w[~any_obtuse] = 0.0
    if voronoi.any():
        a, b, c = d0[voronoi], d1[voronoi], d2[voronoi]
        inv = 1.0 / (8.0 * dbl[voronoi])
        w[voronoi] = np.stack([(a * (b + c) + 2.0 * b * c) * inv,
                               (b * (c + a) + 2.0 * c * a) * inv,
                               (c * (a + b) + 2.0 * a * b) * inv], axis=1)
    return w


def _close_degenerate_faces(V, topo, theta, face_area):
    """Give degenerate faces the angle sum ``(k - 2) * pi`` (see the module notes).

    Only faces whose measured angle sum is off are examined, so regular meshes pay one
    reduction. Of those, a face with corners on zero-length edges (no defined angle,
    measured 0) shares its missing angle equally among those corners; a zero-area face
    without such corners (a polygon folded back on itself, e.g. ``a b a c``) shares it among
    all its corners. Faces of positive area keep their measured angles (a self-intersecting
    polygon then shows up in the Gauss-Bonnet residual).
    """
    offsets, sizes = topo.offsets, topo.face_sizes
    if sizes.size == 0:
        return theta
    if sizes.min() == 3 == sizes.max():
        face_sum = theta.reshape(-1, 3).sum(axis=1)
    else:
        face_sum = np.add.reduceat(theta, offsets[:-1])
    expected = (sizes - 2) * np.pi
    suspect = np.flatnonzero(np.abs(face_sum - expected) > _FACE_SUM_TOL)
    if suspect.size == 0:
        return theta
    k = sizes[suspect]
    starts = np.repeat(np.cumsum(k) - k, k)
    c = np.repeat(offsets[suspect], k) + np.arange(int(k.sum()), dtype=np.int64) - starts
    corners = topo.corners
    p = V[corners[c]]
    undefined = ((p == V[corners[topo.corner_next[c]]]).all(axis=1)
                 | (p == V[corners[topo.corner_prev[c]]]).all(axis=1))
    face_of_c = topo.corner_face[c]
    has_undefined = np.zeros(topo.n_faces, dtype=bool)
    has_undefined[face_of_c[undefined]] = True
    undefined |= ~has_undefined[face_of_c] & (face_area[face_of_c] == 0)
    fix = c[undefined]
    if fix.size == 0:
        return theta
    faces = face_of_c[undefined]
    count = np.bincount(faces, minlength=topo.n_faces)
    measured = np.bincount(faces, weights=theta[fix], minlength=topo.n_faces)
    theta = theta.copy()
    theta[fix] = (expected - face_sum + measured)[faces] / count[faces]
    return theta
