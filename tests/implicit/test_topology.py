"""The mesh has the surface's topology at the cell users use (0.2, Blender's default render
resolution) on scenes built to be hard: near-tangent balls, thin necks, face and body saddles,
negative elements. The expected figures are those of skimage's Lewiner marching cubes on a
grid 5x finer (``scripts/metaball_catalogue.py`` prints them beside Blender's own mesh)."""

import numpy as np
import pytest

from addon.geometry.implicit.cubes import AMBIGUOUS, _trace
from addon.geometry.implicit.metaballs import metaball_field
from addon.geometry.implicit.polygonize import polygonize
from addon.geometry.mesh.invariants import invariants


def _field(centers, radius=1.5, stiffness=2.0, negative=None):
    return metaball_field(np.asarray(centers, float), radius=radius, stiffness=stiffness,
                          negative=negative, threshold=0.6)


_SQUARE = [[0, 0, 0], [2.0, 0, 0], [0, 2.0, 0], [2.0, 2.0, 0]]
_CUBE = [[x, y, z] for x in (0, 2.0) for y in (0, 2.0) for z in (0, 2.0)]
_SLAB = [[x, y, 0] for x in np.arange(-2, 2.1, 1.0) for y in np.arange(-2, 2.1, 1.0)]
_RING = [[2 * np.cos(a), 2 * np.sin(a), 0] for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]

# (name, field, components, euler) -- a single ball of these has radius 0.863: two join below a
# centre distance of 2.054
CATALOGUE = [
    ("thin neck", lambda: _field([[0, 0, 0], [2.04, 0, 0]]), 1, 2),
    ("near-tangent, apart", lambda: _field([[0, 0, 0], [2.07, 0, 0]]), 2, 4),
    ("square of 4: a face saddle in the hole", lambda: _field(_SQUARE), 1, 0),
    ("cube of 8: genus 5", lambda: _field(_CUBE), 1, -8),
    ("ring of 8", lambda: _field(_RING), 1, 0),
    ("slab with a negative hole", lambda: _field(
        np.vstack([_SLAB, [[0, 0, 0]]]), radius=np.r_[np.full(len(_SLAB), 1.2), 1.6],
        stiffness=np.r_[np.full(len(_SLAB), 2.0), 3.0],
        negative=np.r_[np.zeros(len(_SLAB), bool), True]), 1, 0),
    # the catalogue's 60 balls, six negative (Blender's own mesh at 0.2: 10 components, chi 12)
    ("60 balls, 6 negative", lambda: _field(
        np.random.default_rng(1).uniform(0, 8, (60, 3)),
        negative=np.r_[np.ones(6, bool), np.zeros(54, bool)]), 9, 8),
]


@pytest.mark.parametrize("name, make, components, euler", CATALOGUE, ids=[c[0] for c in CATALOGUE])
def test_catalogue_topology_at_the_default_render_resolution(name, make, components, euler):
    p = polygonize(make(), 0.2, measure=False)
    inv = invariants(p.positions, p.offsets, p.corners)
    assert inv.manifold and inv.oriented and inv.boundary_loops == 0
    assert (inv.components, inv.euler) == (components, euler)


@pytest.mark.parametrize("cell", [0.3, 0.25, 0.15, 0.1])
@pytest.mark.parametrize("name, make, components, euler", CATALOGUE, ids=[c[0] for c in CATALOGUE])
def test_catalogue_topology_at_coarser_and_finer_cells(name, make, components, euler, cell):
    # where the mesh has the wrong side of T at a narrow critical point of the field, it is
    # marched again on planes through it (implicit/critical.py), so the topology does not hang
    # on where the planes happen to fall (at 0.4 the 60 balls still get one handle too many,
    # as Blender's mesh gets two)
    p = polygonize(make(), cell, measure=False)
    inv = invariants(p.positions, p.offsets, p.corners)
    assert inv.manifold and inv.oriented and inv.boundary_loops == 0
    assert (inv.components, inv.euler) == (components, euler)


def test_benchmark_scene_where_the_tetrahedra_add_a_handle():
    # 100 balls of the benchmark: reference chi -20 (fine Lewiner MC); the six-tetrahedra split
    # joins across ambiguous faces the field keeps apart
    f = metaball_field(np.random.default_rng(1).uniform(0, 10, (100, 3)), radius=2.0,
                       stiffness=2.0, threshold=0.6)
    cubes = polygonize(f, 0.2, measure=False)
    tets = polygonize(f, 0.2, measure=False, method="tetrahedra")
    ic = invariants(cubes.positions, cubes.offsets, cubes.corners)
    it = invariants(tets.positions, tets.offsets, tets.corners)
    assert (ic.components, ic.euler) == (2, -20)
    assert it.euler != -20
    assert len(cubes.positions) < 0.45 * len(tets.positions)  # one vertex per crossed cube edge


def test_every_cube_pattern_traces_closed_oriented_polygons():
    # each crossed edge has one polygon edge in and one out, for every face choice
    for config in range(1, 255):
        amb = int(AMBIGUOUS[config])
        for joined in range(64):
            if joined & ~amb:
                continue
            tris = _trace(config, joined)
            directed = {(t[i], t[(i + 1) % 3]) for t in tris for i in range(3)}
            assert len(directed) == 3 * len(tris)  # no directed edge twice: oriented
            crossed = {e for t in tris for e in t}
            assert len(crossed) == bin(_crossings(config)).count("1")


def _crossings(config):
    from addon.geometry.implicit.cubes import _EDGES

    return sum(1 << i for i, (a, k) in enumerate(_EDGES)
               if (config >> a & 1) != (config >> (a | 1 << k) & 1))
