"""closed_topology against the general Topology (the oracle): the same edges, corner edges and
components on the polygonizer's meshes, and None wherever the mesh is open, pinched, non-manifold
or inconsistently oriented."""

import numpy as np
import pytest

from addon.geometry import native
from addon.geometry.implicit.closed_mesh import closed_topology
from addon.geometry.implicit.metaballs import metaball_field
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.mesh.topology import Topology

# an octahedron: closed, oriented (outward)
_OCTA = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                  [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])


def _general(n, tri):
    return Topology(n, np.arange(0, 3 * len(tri) + 1, 3), tri.ravel())


@pytest.fixture(params=["C", "numpy"], autouse=True)
def path(request):
    """Every test on the C path (when the library is there) and the numpy one."""
    if request.param == "C" and not native.available():
        pytest.skip("advgfx_native not loaded")
    old = native.use_native(request.param == "C")
    yield
    native.use_native(old)


def test_matches_the_general_topology_on_polygonized_meshes():
    centres = np.random.default_rng(3).uniform(0, 5, (30, 3))
    f = metaball_field(centres, radius=1.3, stiffness=2.0, threshold=0.6,
                       negative=np.arange(30) < 3)
    p = polygonize(f, 0.25, measure=False)
    tri = p.corners.reshape(-1, 3)
    c, t = closed_topology(len(p.positions), tri), _general(len(p.positions), tri)
    assert c is not None and t.is_manifold and t.is_oriented and not t.boundary_edge_mask.any()
    assert np.array_equal(c.edges, t.edges) and np.array_equal(c.corner_edge, t.corner_edge)
    assert c.n_components == t.n_components > 1


def test_octahedron_and_two_of_them():
    c = closed_topology(6, _OCTA)
    assert c is not None and c.n_edges == 12 and c.n_components == 1
    two = np.vstack([_OCTA, _OCTA + 6])
    assert closed_topology(12, two).n_components == 2


@pytest.mark.parametrize("case", ["open", "flipped", "pinched", "unused vertex", "doubled"])
def test_refuses_what_is_not_a_closed_oriented_manifold(case):
    n, tri = 6, _OCTA.copy()
    if case == "open":
        tri = tri[1:]
    elif case == "flipped":
        tri[0] = tri[0, ::-1]
    elif case == "pinched":  # two octahedra sharing one vertex: edge-manifold, vertex not
        b = _OCTA + 5
        b[b == 5] = 4  # the second's vertex 0 is the first's apex 4
        n, tri = 11, np.vstack([_OCTA, b])
        t = _general(n, tri)
        assert not t.is_manifold and not t.boundary_edge_mask.any()  # the oracle agrees
    elif case == "unused vertex":
        n = 7
    else:
        tri = np.vstack([tri, tri])
    assert closed_topology(n, tri) is None


@pytest.mark.parametrize("threads", [1, 2])
def test_polygonize_topology_is_the_final_meshes(threads):
    """``polygonize(topology=True)`` (the operator's path; with two threads beside the distance
    figure) gives the final mesh's topology, and a mesh replaced afterwards is checked itself."""
    from dataclasses import replace

    f = metaball_field([[0, 0, 0], [1.8, 0, 0], [0.9, 1.4, 0.3]], radius=1.2, stiffness=2.0,
                       threshold=0.6)
    old = native.set_threads(threads)
    try:
        p = polygonize(f, 0.2, topology=True)
    finally:
        native.set_threads(old)
    tri = p.corners.reshape(-1, 3)
    got, oracle = p.closed_topology(), _general(len(p.positions), tri)
    assert got is not None and p.error["samples"] > 0
    np.testing.assert_array_equal(got.edges, oracle.edges)
    np.testing.assert_array_equal(got.corner_edge, oracle.corner_edge)
    assert got.n_components == oracle.n_components
    opened = replace(p, corners=tri[1:].ravel(), offsets=p.offsets[:-1])
    assert opened.closed_topology() is None  # not the one verified on the whole mesh
