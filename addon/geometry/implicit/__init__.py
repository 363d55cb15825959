"""Implicit surfaces: metaball fields, force functions, signed distances and the polygonizer.

- :mod:`.forces`: the course's force (falloff) functions and Blender's;
- :mod:`.metaballs`: the field of a set of elements (every Blender metaball type), with a
  box hash (:mod:`.spatial_hash`) for the elements near a point;
- :mod:`.sdf`: signed-distance primitives for the GLSL ray marcher;
- :mod:`.polygonize`: the iso-surface of a field as a closed, oriented mesh, by marching cubes
  (:mod:`.cubes`, ambiguous faces decided by the field) or tetrahedra (:mod:`.tetrahedra`);
- :mod:`.distance`: the distance of a mesh's faces from the surface (the reported error);
- :mod:`.error`: the first-order residual ``|F - T| / |grad F|`` at the vertices.
"""

from .distance import mesh_distance
from .error import surface_error
from .forces import FORCES
from .metaballs import metaball_field

__all__ = ["FORCES", "mesh_distance", "metaball_field", "surface_error"]  # and polygonize.polygonize
