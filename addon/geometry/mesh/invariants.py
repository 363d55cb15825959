"""Topological and Gauss-Bonnet invariants of a polygon mesh.

Discrete Gauss-Bonnet: with corner angles ``theta`` (see :mod:`.angles`), the angle deficit
``2*pi - sum(theta)`` at interior vertices plus the boundary turning ``pi - sum(theta)`` at
boundary vertices adds up to ``2*pi*chi``. For vertices on non-manifold or loose edges the
base angle generalises to ``2*pi - (pi/2) * sum over incident edges of (2 - faces on edge)``,
which is the bookkeeping that keeps the identity exact on any mesh whose faces' angles sum to
``(k - 2) * pi``; the residual therefore measures only how far the corner angles are from that.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from .angles import corner_angles
from .topology import Topology
from .validate import finite_positions

__all__ = ["Invariants", "invariants", "vertex_base_angle", "angle_sums"]


@dataclass
class Invariants:
    V: int
    E: int
    F: int
    euler: int
    components: int
    boundary_loops: int
    genus: list = field(default_factory=list)
    manifold: bool = True
    oriented: bool = True
    nonmanifold_edges: int = 0
    nonmanifold_vertices: int = 0
    angle_deficit_sum: float = 0.0
    boundary_turning_sum: float = 0.0
    gauss_bonnet_residual: float = 0.0

    def as_dict(self):
        return asdict(self)


def vertex_base_angle(topo: Topology):
    """(n,) float64: 2*pi in the interior, pi on a manifold boundary, generalised elsewhere."""
    e = topo.edges
    deficit_per_edge = (2 - topo.edge_face_count).astype(np.float64)
    per_vertex = np.bincount(e.ravel(), weights=np.repeat(deficit_per_edge, 2), minlength=topo.n_verts)
    return 2 * np.pi - 0.5 * np.pi * per_vertex


def angle_sums(V, topo: Topology):
    """(n,) float64 sum of face corner angles at each vertex."""
    theta = corner_angles(V, topo.offsets, topo.corners, topo)
    return np.bincount(topo.corners, weights=theta, minlength=topo.n_verts)


def invariants(V, offsets, corners, extra_edges=None, topo=None):
    """All invariants of a polygon mesh.

    Parameters
    ----------
    V : (n, 3) float
        Vertex positions (must be finite).
    offsets : (F + 1,) int
    corners : (C,) int
    extra_edges : (k, 2) int, optional
        Loose edges besides the face edges.
    topo : Topology, optional
        Reuse an existing topology of the same faces.

    Returns
    -------
    Invariants
        ``genus`` lists ``(2 - chi_c) / 2`` for every closed, manifold, orientable component.

    Raises
    ------
    ValueError
        On non-finite coordinates or faces referring to missing vertices.
    """
    V = finite_positions(V)
    if topo is None:
        topo = Topology(len(V), offsets, corners, extra_edges)
    n, E, F = topo.n_verts, topo.n_edges, topo.n_faces
    chi = n - E + F

    comp = topo.vertex_component
    k = topo.n_components
    Vc = np.bincount(comp, minlength=k)
    Ec = np.bincount(comp[topo.edges[:, 0]], minlength=k) if E else np.zeros(k, np.int64)
    Fc = np.bincount(comp[topo.corners[topo.offsets[:-1]]], minlength=k) if F else np.zeros(k, np.int64)
    chi_c = Vc - Ec + Fc
    open_c = np.zeros(k, dtype=bool)
    open_c[comp[topo.edges[topo.boundary_edge_mask | topo.loose_edge_mask].ravel()]] = True
    nonman_c = np.zeros(k, dtype=bool)
    nonman_c[comp[np.flatnonzero(topo.nonmanifold_vertex_mask)]] = True
    _, orientable_c = topo.face_orientable_flip
    closed_ok = (~open_c) & (~nonman_c) & orientable_c & (Fc > 0)
    genus = [int((2 - c) // 2) for c in chi_c[closed_ok]]

    base = vertex_base_angle(topo)
    total = base - angle_sums(V, topo)
    boundary_v = np.zeros(n, dtype=bool)
    boundary_v[topo.edges[topo.boundary_edge_mask].ravel()] = True
    interior = ~boundary_v & (topo.vertex_degree > 0)
    deficit_sum = float(total[interior].sum())
    turning_sum = float(total[boundary_v].sum())
    # isolated vertices carry 2*pi and chi 1 each; they are part of the identity too
    residual = float(total.sum() - 2 * np.pi * chi)

    return Invariants(
        V=n, E=E, F=F, euler=int(chi), components=int(k),
        boundary_loops=topo.n_boundary_loops, genus=genus,
        manifold=topo.is_manifold, oriented=topo.is_oriented,
        nonmanifold_edges=int(topo.nonmanifold_edge_mask.sum()),
        nonmanifold_vertices=int(topo.nonmanifold_vertex_mask.sum()),
        angle_deficit_sum=deficit_sum, boundary_turning_sum=turning_sum,
        gauss_bonnet_residual=residual,
    )
