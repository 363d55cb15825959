"""Baked ambient occlusion: the Monte Carlo estimator, its ray engines and the bake targets.

- :mod:`.ao`: the estimator with a per-point standard error and adaptive rounds
  (:func:`ambient_occlusion`, its steps and the bake driver);
- :mod:`.sampler`: stratified / Owen-scrambled Sobol ray directions and a round's variance;
- :mod:`.raycast`: ray engines (Embree through ``embreex``, Blender's BVHTree, numpy);
- :mod:`.surface`: normals and edge spacing of a polygon mesh;
- :mod:`.targets`: AO per vertex and per texel (:mod:`.texels` rasterizes the UV map).
"""

from .ao import IMAGE_SIZES, AOSettings, BakeCancelled, Occlusion, ambient_occlusion, ambient_occlusion_steps, drive
from .surface import corner_normals, corner_spacing, fan_triangles, normals_and_spacing, vertex_normals, vertex_spacing
from .targets import ao_image, texel_ambient_occlusion, vertex_ambient_occlusion

__all__ = ["AOSettings", "Occlusion", "BakeCancelled", "ambient_occlusion", "ambient_occlusion_steps",
           "vertex_ambient_occlusion", "texel_ambient_occlusion", "ao_image", "corner_normals",
           "fan_triangles", "vertex_normals", "vertex_spacing", "corner_spacing", "normals_and_spacing",
           "IMAGE_SIZES", "drive"]
