"""Subdivision: the refinement schemes, their shared machinery, and attribute transfer.

- :mod:`.refine`: :class:`Refinement` (refined faces + per-level sparse operators), the cache,
  and the skeleton every scheme shares (argument checks, ``scheme(V, ...)`` wrapper, limit
  error and exact limit masks, the stencil base class);
- :mod:`.sparse`: CSR operators and chains (numpy, scipy when present, native C);
- :mod:`.sharpness`: crease tagging and rule blending shared by Catmull-Clark and Loop;
- one module per scheme: :mod:`.catmull_clark` (with :mod:`.quad_stencil`), :mod:`.doo_sabin`,
  :mod:`.loop` and :mod:`.butterfly` (both on :mod:`.triangles`), :mod:`.chaikin` and
  :mod:`.polylines` (curves and loose edge chains);
- :mod:`.transfer`: a whole :class:`~addon.geometry.mesh.MeshArrays` through a refinement
  (float attributes, UVs on their own corner topology, vertex groups, face data).

Adding a scheme is one weights/stencil module whose ``*_refinement`` returns a Refinement.
"""

# (the schemes' functions share their modules' names, so only the topology steps are exported)
from .butterfly import butterfly_refinement
from .catmull_clark import catmull_clark_refinement
from .doo_sabin import doo_sabin_refinement
from .loop import loop_refinement
from .refine import Refinement, clear_cache

__all__ = ["Refinement", "butterfly_refinement", "catmull_clark_refinement", "clear_cache",
           "doo_sabin_refinement", "loop_refinement"]
