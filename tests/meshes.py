"""Test meshes: generated solids with known answers, and the catalogues of real shapes.

Generators return ``(V, offsets, corners)`` with ``V`` float64.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from addon.geometry.mesh.topology import Topology, faces_from_lists

SHARED = Path(__file__).resolve().parents[2] / "shared"
OPENSUBDIV = SHARED / "meshes" / "opensubdiv"


def shared_obj_paths():
    """Every OpenSubdiv regression shape (OBJ) in ../shared."""
    return sorted(OPENSUBDIV.glob("*.obj"))


def pymeshlab_sample_paths():
    """The real meshes shipped with pymeshlab (without importing it: see conftest)."""
    import importlib.util

    spec = importlib.util.find_spec("pymeshlab")
    if spec is None or not spec.submodule_search_locations:
        return []
    root = Path(list(spec.submodule_search_locations)[0]) / "tests" / "sample_meshes"
    return sorted(p for p in root.iterdir() if p.suffix in (".obj", ".ply"))


def read_obj(path):
    """``(V, offsets, corners)`` of an OBJ file (OpenSubdiv's tag lines are read by objio)."""
    from objio import read_obj as read_tagged

    m = read_tagged(path)
    return m.V, m.offsets, m.corners


def tagged_shape(name):
    """An OpenSubdiv shape with its tags as Blender crease values.

    Returns ``(ObjMesh, Topology, edge_crease (E,), vertex_crease (n,))``; sharpness s becomes
    crease ``sqrt(s / 10)``, the inverse of Blender's ``10 c^2``.
    """
    from objio import read_obj as read_tagged

    m = read_tagged(OPENSUBDIV / f"{name}.obj")
    topo = Topology(len(m.V), m.offsets, m.corners)
    ec = np.zeros(topo.n_edges)
    if m.creases:
        pairs = np.array([c[:2] for c in m.creases])
        s = np.array([c[2] for c in m.creases])
        idx = topo.edge_index(pairs[:, 0], pairs[:, 1])
        ec[idx[idx >= 0]] = np.sqrt(np.minimum(s[idx >= 0], 10.0) / 10.0)
    vc = np.zeros(len(m.V))
    for v, s in m.corner_tags:
        vc[v] = np.sqrt(min(s, 10.0) / 10.0)
    return m, topo, ec, vc


def assert_rel(a, b, rel=1e-12):
    """``a`` equals ``b`` to ``rel`` times the largest magnitude of ``b``."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    scale = max(float(np.abs(b).max()) if b.size else 0.0, np.finfo(float).tiny)
    err = float(np.abs(a - b).max()) / scale if b.size else 0.0
    assert err <= rel, f"relative difference {err:.2e} > {rel:.0e}"


def mesh(V, faces):
    offsets, corners = faces_from_lists(faces)
    return np.asarray(V, dtype=np.float64), offsets, corners


def cube():
    V = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    return mesh(V, [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])


def prism(n=5):
    """Closed n-gonal prism: V 2n, E 3n, F n + 2."""
    t = 2 * np.pi * np.arange(n) / n
    V = np.concatenate([np.stack([np.cos(t), np.sin(t), np.zeros(n)], 1),
                        np.stack([np.cos(t), np.sin(t), np.ones(n)], 1)])
    sides = [[i, (i + 1) % n, n + (i + 1) % n, n + i] for i in range(n)]
    return mesh(V, sides + [list(range(n))[::-1], list(range(n, 2 * n))])


def tetrahedron():
    V = [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]
    return mesh(V, [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])


def torus(n=24, m=12, R=2.0, r=0.5, triangles=False):
    """Quad (or triangle) torus; returns also the (u, v) parameters of each vertex."""
    u = 2 * np.pi * np.arange(n) / n
    v = 2 * np.pi * np.arange(m) / m
    U, W = np.meshgrid(u, v, indexing="ij")
    V = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U), r * np.sin(W)], -1)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a, b = i * m + j, ((i + 1) % n) * m + j
    c, d = ((i + 1) % n) * m + (j + 1) % m, i * m + (j + 1) % m
    if triangles:
        F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    else:
        F = np.stack([a, b, c, d], -1).reshape(-1, 4)
    offsets, corners = faces_from_lists(F)
    return V.reshape(-1, 3), offsets, corners


def grid(n=6, bump=0.1):
    """Open (n x n)-vertex quad grid on a bumpy height field: one boundary loop, chi = 1."""
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    V = np.stack([x, y, bump * np.sin(x) * np.cos(y)], -1).reshape(-1, 3)
    faces = [[i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1]
             for i in range(n - 1) for j in range(n - 1)]
    return mesh(V, faces)


def icosphere(level=2, radius=1.0):
    """Icosahedron subdivided ``level`` times (midpoints projected to the sphere)."""
    t = (1 + 5 ** 0.5) / 2
    V = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    V = np.array(V, dtype=float)
    for _ in range(level):
        e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        inv = inv.ravel()
        mid = len(V) + inv.reshape(3, -1).T  # midpoints of edges 01, 12, 20
        V = np.concatenate([V, (V[uniq[:, 0]] + V[uniq[:, 1]]) / 2])
        a, b, c = F.T
        ab, bc, ca = mid.T
        F = np.concatenate([np.stack(s, 1) for s in ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))])
    V = radius * V / np.linalg.norm(V, axis=1, keepdims=True)
    offsets, corners = faces_from_lists(F)
    return V, offsets, corners


def disjoint_union(*meshes):
    """Several meshes as one (vertex indices shifted)."""
    Vs, offs, cors, shift, cshift = [], [np.zeros(1, np.int64)], [], 0, 0
    for V, o, c in meshes:
        Vs.append(V)
        offs.append(o[1:] + cshift)
        cors.append(c + shift)
        shift += len(V)
        cshift += len(c)
    return np.concatenate(Vs), np.concatenate(offs), np.concatenate(cors)


def random_rays(seed, k, half=1.5):
    """``k`` rays for the ray-casting engines: origins uniform in the cube ``[-half, half]^3``
    and unit directions uniform on the sphere, both (k, 3) float64."""
    rng = np.random.default_rng(seed)
    o = rng.uniform(-half, half, (k, 3))
    d = rng.standard_normal((k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d


def bipyramid(k):
    """Two cones over a k-gon: valence k at the apexes (k = 3: valence 3 and 4)."""
    t = 2 * np.pi * np.arange(k) / k
    V = np.concatenate([np.stack([np.cos(t), np.sin(t), 0 * t], 1), [[0, 0, 1.0], [0, 0, -1.0]]])
    i = np.arange(k)
    F = np.concatenate([np.stack([i, (i + 1) % k, np.full(k, k)], 1),
                        np.stack([(i + 1) % k, i, np.full(k, k + 1)], 1)])
    return V, F
