"""The "AG Attribute Heat Map" group: any float attribute -> the toolkit's diverging colours.

The colours are exactly :func:`addon.geometry.colormap.diverging_colors` of
``value - Center`` with ``limit = Limit`` (the formula in that module's docstring, in
scene-linear RGB)::

    t = clamp((value - center) / limit, -1, 1)
    rgb = (1 + min(t, 0),  1 + min(t, 0) - max(t, 0),  1 - max(t, 0)),  alpha 1

stored as the point-domain FLOAT_COLOR attribute ``ag_heat`` (attributes on other domains are
interpolated to points by Blender). The group also assigns the material "AG Heat Map", which
shows ``ag_heat`` in Material Preview and Rendered views; in Solid view, choose *Attribute* as
the colour (``advgfx.add_node_group`` makes ``ag_heat`` the mesh's active colour attribute so
that this works). A missing attribute reads as 0 (white everywhere).
"""

from __future__ import annotations

from ._build import ensure_group, ensure_material
from ._compat import GEOMETRY

NAME = "AG Attribute Heat Map"
MATERIAL = "AG Heat Map"
COLOR_ATTRIBUTE = "ag_heat"
VERSION = 1
MATERIAL_VERSION = 1


def _populate_material(t):
    attr = t.node("ShaderNodeAttribute", attribute_type="GEOMETRY", attribute_name=COLOR_ATTRIBUTE)
    # Principled BSDF: Base Color is its first colour input, Roughness its second float
    bsdf = t.node("ShaderNodeBsdfPrincipled", {("RGBA", 0): t.out(attr, ("RGBA", 0)), ("VALUE", 1): 0.6})
    output = t.node("ShaderNodeOutputMaterial")
    t.link(t.out(bsdf), t.inp(output, ("SHADER", 0)))  # Surface


def material():
    """The "AG Heat Map" material (Principled BSDF coloured by ``ag_heat``)."""
    mat = ensure_material(MATERIAL, MATERIAL_VERSION, _populate_material)
    mat.diffuse_color = (1.0, 1.0, 1.0, 1.0)
    return mat


def _populate(t):
    t.input("Geometry", "NodeSocketGeometry")
    t.input("Attribute", "NodeSocketString", "gaussian_curvature",
            description="Name of the float attribute to colour by (e.g. gaussian_curvature, ao)")
    t.input("Center", "NodeSocketFloat", 0.0, description="Value shown white")
    t.input("Limit", "NodeSocketFloat", 1.0, 1e-9, description="Center -/+ Limit and beyond are fully blue / red")
    t.input("Material", "NodeSocketMaterial", description="Material shown (AG Heat Map displays ag_heat)")
    t.output("Geometry", "NodeSocketGeometry")
    gi = t.group_input

    value = t.named_attribute(t.out(gi, "Attribute"), "FLOAT")[0]
    shifted = t.math("SUBTRACT", value, t.out(gi, "Center"))
    ratio = t.math("DIVIDE", shifted, t.out(gi, "Limit"))
    # Clamp: (Value, Min, Max)
    tt = t.out(t.node("ShaderNodeClamp", {("VALUE", 0): ratio, ("VALUE", 1): -1.0, ("VALUE", 2): 1.0}))
    neg = t.math("MINIMUM", tt, 0.0)
    pos = t.math("MAXIMUM", tt, 0.0)
    red = t.math("ADD", 1.0, neg)
    green = t.math("SUBTRACT", red, pos)
    blue = t.math("SUBTRACT", 1.0, pos)
    # Combine Color (RGB): (Red, Green, Blue, Alpha)
    color = t.node("FunctionNodeCombineColor", {("VALUE", 0): red, ("VALUE", 1): green, ("VALUE", 2): blue,
                                                ("VALUE", 3): 1.0})
    store = t.store(t.out(gi, "Geometry"), COLOR_ATTRIBUTE, t.out(color), "FLOAT_COLOR")
    shaded = t.node("GeometryNodeSetMaterial", {GEOMETRY: store, ("MATERIAL", 0): t.out(gi, "Material")})
    t.link(t.out(shaded), t.group_output.inputs["Geometry"])


def build():
    """The "AG Attribute Heat Map" group; its Material input defaults to "AG Heat Map"."""
    mat = material()
    group = ensure_group(NAME, VERSION, _populate, builder=__name__.rsplit(".", 1)[-1])
    for item in group.interface.items_tree:
        if item.item_type == "SOCKET" and item.name == "Material" and item.default_value is None:
            item.default_value = mat
    return group
