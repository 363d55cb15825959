"""Implicit surfaces: metaball fields, force functions, signed distances and the polygonizer.

- :mod:`.forces`: the course's force (falloff) functions and Blender's;
- :mod:`.metaballs`: the field of a set of elements (every Blender metaball type), with a
  box hash (:mod:`.spatial_hash`) for the elements near a point;
- :mod:`.sdf`: signed-distance primitives for the GLSL ray marcher;
- :mod:`.polygonize`: the iso-surface of a field as a closed, oriented mesh;
- :mod:`.error`: the first-order surface error ``|F - T| / |grad F|``.
"""

from .error import surface_error
from .forces import FORCES
from .metaballs import metaball_field

__all__ = ["FORCES", "metaball_field", "surface_error"]  # and polygonize.polygonize
