"""Radiosity with colour bleeding on the occlusion ray engines (issue #18).

- :mod:`.patches`: triangles split to a patch size (:func:`split_patches`);
- :mod:`.formfactors`: form factors by cosine-weighted rays (:func:`form_factors`);
- :mod:`.solve`: gathering (Jacobi) sweeps to a residual, with the energy bookkeeping (:func:`gather`);
- :mod:`.lights`: Blender's point, spot, sun and area lights as direct sources (:func:`irradiance`);
- :mod:`.bake`: the whole bake with a final gather at the output points (:func:`radiosity`).
"""

from .bake import BakeCancelled, Radiosity, RadiositySettings, radiosity, radiosity_steps
from .formfactors import Links, form_factors
from .lights import Light, irradiance
from .patches import Patches, split_patches
from .solve import Solution, gather

__all__ = ["BakeCancelled", "Radiosity", "RadiositySettings", "radiosity", "radiosity_steps", "Links",
           "form_factors", "Light", "irradiance", "Patches", "split_patches", "Solution", "gather"]
