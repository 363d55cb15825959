"""bpy-free numpy kernels, one package per capability.

Every kernel takes plain arrays and returns plain arrays. Meshes are given as

- ``V`` : (n, 3) float64 vertex positions,
- ``offsets`` : (F + 1,) int64, face ``f`` owns corners ``offsets[f]:offsets[f + 1]``,
- ``corners`` : (C,) int64 vertex index of every face corner (Blender's loops),

so polygons of any size share one representation. Nothing in this package imports ``bpy``.

Packages: :mod:`.mesh` (arrays, topology, angles, invariants), :mod:`.subdivision`,
:mod:`.implicit` (metaballs and the polygonizer), :mod:`.fracture` (Voronoi), :mod:`.occlusion`
(ambient occlusion); modules: :mod:`.curvature`, :mod:`.colormap`, :mod:`.native` (the optional
C kernels of ``_native/``, loaded by ctypes).
"""
