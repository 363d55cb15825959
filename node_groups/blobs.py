"""The "AG Blobs" group: points -> OpenVDB volume -> mesh, a live preview of a metaball field.

Blender's OpenVDB path: Points to Volume (a fog volume of density *Density* inside a sphere of
radius ``Radius * radius`` around every point, where ``radius`` is the point's own ``radius``
attribute if it has one) and Volume to Mesh at *Threshold*, both at *Voxel Size*. Spheres that
overlap merge into one closed blob; far apart ones stay separate closed components, each
a topological sphere (Euler characteristic 2). It is a union of balls rather than the sum of
falloff functions that ``advgfx.polygonize`` contours, so it previews a metaball scene's
shape and topology, not its exact surface: the operator is the accurate, reported path.
"""

from __future__ import annotations

from ._build import ensure_group
from ._compat import GEOMETRY

NAME = "AG Blobs"
VERSION = 1


def _populate(t):
    t.input("Points", "NodeSocketGeometry", description="Mesh vertices or point cloud points: the ball centres")
    t.input("Radius", "NodeSocketFloat", 1.0, 1e-4, description="Ball radius (times the points' radius attribute, if any)",
            subtype="DISTANCE")
    t.input("Voxel Size", "NodeSocketFloat", 0.1, 1e-3, description="Volume and meshing resolution",
            subtype="DISTANCE")
    t.input("Density", "NodeSocketFloat", 1.0, 0.0)
    t.input("Threshold", "NodeSocketFloat", 0.1, 0.0, description="Density level of the surface")
    t.input("Adaptivity", "NodeSocketFloat", 0.0, 0.0, 1.0, "Reduce the face count in flat regions",
            subtype="FACTOR")
    t.output("Mesh", "NodeSocketGeometry")
    gi = t.group_input

    attribute, exists = t.named_attribute("radius", "FLOAT")
    scale = t.switch("FLOAT", exists, 1.0, attribute)
    radius = t.math("MULTIPLY", t.out(gi, "Radius"), scale)
    # Points to Volume: (Points) (Density, Voxel Size, [Voxel Amount: 5.x shows both], Radius)
    volume = t.node("GeometryNodePointsToVolume",
                    {GEOMETRY: t.out(gi, "Points"), ("VALUE", 0): t.out(gi, "Density"),
                     ("VALUE", 1): t.out(gi, "Voxel Size"), ("VALUE", -1): radius},
                    menus=[("resolution_mode", "VOXEL_SIZE", "Size")])
    # Volume to Mesh: (Volume) ([Voxel Size, Voxel Amount: 5.x shows both], Threshold, Adaptivity)
    mesh = t.node("GeometryNodeVolumeToMesh",
                  {GEOMETRY: t.out(volume), ("VALUE", -2): t.out(gi, "Threshold"),
                   ("VALUE", -1): t.out(gi, "Adaptivity")},
                  menus=[("resolution_mode", "GRID", "Grid")])
    t.link(t.out(mesh), t.group_output.inputs["Mesh"])


def build():
    """The "AG Blobs" group (created, reused or rebuilt; see :mod:`._build`)."""
    return ensure_group(NAME, VERSION, _populate, builder=__name__.rsplit(".", 1)[-1])
