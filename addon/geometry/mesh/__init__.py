"""The mesh core: arrays, topology, corner angles, invariants, validation and volume.

- :mod:`.arrays`: :class:`MeshArrays` and :class:`Attribute`, a mesh and its attributes as
  plain arrays (what :mod:`addon.bridge` reads from and writes to Blender);
- :mod:`.topology`: :class:`Topology`, edges, fans, components and boundaries of a polygon mesh;
- :mod:`.angles`: corner angles (reflex-aware, Newell plane) and face normals;
- :mod:`.invariants`: Euler characteristic, genus, manifoldness, Gauss-Bonnet residual;
- :mod:`.validate`, :mod:`.volume`: finite positions; signed volume and centroid.
"""

from .arrays import Attribute, MeshArrays
from .topology import Topology, connected_components, faces_from_lists
from .volume import volume_centroid

# (invariants.invariants and volume.volume share their modules' names: import them from there)
__all__ = ["Attribute", "MeshArrays", "Topology", "connected_components", "faces_from_lists",
           "volume_centroid"]
