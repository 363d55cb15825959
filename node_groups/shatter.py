"""The "AG Shatter" group: an exploded view of fracture shards (a collection).

Every object of the *Shards* collection is one shard (Collection Info, separate children, in
the modifier object's space). With ``c`` the shard's centre (the mean of its vertices), ``p``
the impact point and ``d = |c - p|``, the shard moves rigidly by::

    offset = Factor * (c - p) * w(d),   w(d) = 1 / (1 + (d / Falloff)^2)   (w = 1 if Falloff = 0)

so near shards fly apart in proportion to their distance and far ones are held back. With
*Rotation* > 0 each shard also turns about its centre by Euler angles drawn uniformly from
``[-Rotation, Rotation]`` per axis (Random Value with the shard's index as ID and *Seed*).
Rigid motions keep each shard's volume; the centres move by exactly ``offset``.

The output carries the point attribute ``ag_shard`` (int): the shard's index in the
collection. The modifier object's own geometry is joined in unchanged (use an empty mesh).
"""

from __future__ import annotations

from ._build import ensure_group
from ._compat import GEOMETRY
from ._compat import socket_type as kind_of

NAME = "AG Shatter"
SHARD_ATTRIBUTE = "ag_shard"
VERSION = 1


def _populate(t):
    t.input("Geometry", "NodeSocketGeometry")
    t.input("Shards", "NodeSocketCollection", description="Collection of shard objects")
    t.input("Impact", "NodeSocketVector", (0.0, 0.0, 0.0), description="Impact point (object space)",
            subtype="TRANSLATION")
    t.input("Factor", "NodeSocketFloat", 0.5, 0.0, description="Offset as a multiple of the distance to the impact")
    t.input("Falloff", "NodeSocketFloat", 0.0, 0.0,
            description="Distance at which the offset is halved; 0 = no falloff", subtype="DISTANCE")
    t.input("Rotation", "NodeSocketFloat", 0.0, 0.0,
            description="Largest random rotation per axis", subtype="ANGLE")
    t.input("Seed", "NodeSocketInt", 0)
    t.output("Geometry", "NodeSocketGeometry")
    gi = t.group_input

    # Collection Info: (Collection) (Separate Children, Reset Children)
    info = t.node("GeometryNodeCollectionInfo",
                  {("COLLECTION", 0): t.out(gi, "Shards"), ("BOOLEAN", 0): True, ("BOOLEAN", 1): False},
                  transform_space="RELATIVE")
    index = t.out(t.node("GeometryNodeInputIndex"))
    tagged = t.store(t.out(info), SHARD_ATTRIBUTE, index, "INT", domain="INSTANCE")
    real = t.node("GeometryNodeRealizeInstances", {GEOMETRY: tagged})

    shard = t.named_attribute(SHARD_ATTRIBUTE, "INT")[0]
    position = t.out(t.node("GeometryNodeInputPosition"))

    def total(value, data_type):
        # Accumulate Field: (Value) (Group ID) in, (Leading, Trailing, Total) out
        kind = kind_of(data_type)
        node = t.node("GeometryNodeAccumulateField", {(kind, 0): value, ("INT", -1): shard},
                      data_type=data_type, domain="POINT")
        return t.out(node, (kind, 2))

    center = t.vmath("SCALE", total(position, "FLOAT_VECTOR"), scale=t.math("DIVIDE", 1.0, total(1.0, "FLOAT")))

    away = t.vmath("SUBTRACT", center, t.out(gi, "Impact"))
    dist = t.vmath("LENGTH", away)
    falloff = t.out(gi, "Falloff")
    # divide by zero gives 0 in Blender's Math node, so Falloff = 0 gives w = 1
    scaled = t.math("DIVIDE", dist, falloff)
    w = t.math("DIVIDE", 1.0, t.math("ADD", 1.0, t.math("MULTIPLY", scaled, scaled)))
    offset = t.vmath("SCALE", away, scale=t.math("MULTIPLY", t.out(gi, "Factor"), w))

    angle = t.out(gi, "Rotation")
    # Random Value (vector): (Min, Max) (ID, Seed)
    random = t.node("FunctionNodeRandomValue",
                    {("VECTOR", 0): (-1.0, -1.0, -1.0), ("VECTOR", 1): (1.0, 1.0, 1.0), ("INT", 0): shard,
                     ("INT", 1): t.out(gi, "Seed")},
                    data_type="FLOAT_VECTOR")
    euler = t.vmath("SCALE", t.out(random), scale=angle)
    # Vector Rotate (Euler): (Vector, Center, Rotation)
    turned = t.node("ShaderNodeVectorRotate", {("VECTOR", 0): position, ("VECTOR", 1): center, ("VECTOR", 2): euler},
                    rotation_type="EULER_XYZ")
    # Set Position: (Geometry) (Selection) (Position, Offset)
    moved = t.node("GeometryNodeSetPosition",
                   {GEOMETRY: t.out(real), ("VECTOR", 0): t.out(turned), ("VECTOR", 1): offset})
    joined = t.node("GeometryNodeJoinGeometry")
    t.link(t.out(moved), t.inp(joined, GEOMETRY))
    t.link(t.out(gi, "Geometry"), t.inp(joined, GEOMETRY))
    t.link(t.out(joined), t.group_output.inputs["Geometry"])


def build():
    """The "AG Shatter" group (created, reused or rebuilt; see :mod:`._build`)."""
    return ensure_group(NAME, VERSION, _populate, builder=__name__.rsplit(".", 1)[-1])
