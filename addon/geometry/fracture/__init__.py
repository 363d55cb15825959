"""Voronoi fracture of a closed mesh into closed shards whose volumes add up.

- :mod:`.cells`: Voronoi cells as convex polytopes, clipped in lock step;
- :mod:`.inside`: the point-in-mesh test;
- :mod:`.seeds`: uniform and impact-weighted seeds inside the mesh;
- :mod:`.booleans`: each cell intersected with the mesh by exact booleans (``manifold3d``),
  the fracture driver (:func:`fracture`);
- :mod:`.shards`: the shards as meshes, with UVs and materials carried over.
"""

from .booleans import FractureResult, FractureSettings, Shard, check_closed, fracture, have_manifold
from .cells import VoronoiCells, bounding_planes, voronoi_cells
from .inside import points_inside
from .seeds import impact_seeds, prepare_seeds, random_seeds
from .shards import closed_shards, shard_mesh, shard_meshes

__all__ = ["VoronoiCells", "voronoi_cells", "bounding_planes", "points_inside", "random_seeds",
           "impact_seeds", "prepare_seeds", "FractureSettings", "FractureResult", "Shard", "fracture",
           "check_closed", "shard_mesh", "shard_meshes", "closed_shards", "have_manifold"]
