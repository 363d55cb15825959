"""The "AG Chaikin Curve" group: Chaikin corner cutting of curves in a Repeat zone.

It gives the points of :func:`addon.geometry.subdivision.polylines.chaikin_polylines_operator` (and so of
``advgfx.chaikin``) in the same order: per level, every segment ``(a, b)`` becomes
``(1 - r) a + r b`` and ``r a + (1 - r) b``; open curves keep their end points when asked
(``p0``, the cut points, ``p_last``: n -> 2n) or lose them (n -> 2n - 2); closed curves double.

One level in nodes: each point stores (as temporary named attributes, removed at the end of
the level) the position of its next point in the curve (Offset Point in Curve, wrapping on
cyclic curves) and of the curve's first point; Duplicate Elements makes two copies of every
point, which become the two cut points of the point's outgoing
segment with sort weights ``2 i`` and ``2 i + 1`` (i = index in curve). The last point of an
open curve has no outgoing segment: its copies become ``p0`` (weight -1, first) and ``p_last``
(weight ``2 i + 1``, last), or are deleted without kept end points. Points to Curves rebuilds
the curves by curve index and weight, and Set Spline Cyclic restores the cyclic flags.

Curve radii are interpolated with the same weights. The result is made of poly splines: the
control points of NURBS and Bezier input are refined as the operator does, but the spline type
and handles are not kept (the operator is the path for that).
"""

from __future__ import annotations

from ._build import ensure_group

NAME = "AG Chaikin Curve"
VERSION = 1
TEMP = "ag_chaikin_"  # prefix of the per-level point attributes


def _populate(t):
    t.input("Curve", "NodeSocketGeometry", description="Curves to refine")
    t.input("Iterations", "NodeSocketInt", 2, 0, 12, "Number of corner-cutting levels")
    t.input("Ratio", "NodeSocketFloat", 0.25, 0.001, 0.5,
            "Cut ratio; 1/4 converges to the quadratic B-spline", subtype="FACTOR")
    t.input("Keep End Points", "NodeSocketBool", True, description="Open curves keep their first and last points")
    t.output("Curve", "NodeSocketGeometry")
    gi = t.group_input

    rep_in = t.node("GeometryNodeRepeatInput")
    rep_out = t.node("GeometryNodeRepeatOutput")
    rep_in.pair_with_output(rep_out)
    rep_out.repeat_items.clear()
    rep_out.repeat_items.new("GEOMETRY", "Curve")
    # the loop works on control points: NURBS and Bezier splines become poly splines first
    poly = t.node("GeometryNodeCurveSplineType", {"Curve": t.out(gi, "Curve")}, spline_type="POLY")
    t.link(t.out(poly), rep_in.inputs["Curve"])
    t.link(t.out(gi, "Iterations"), rep_in.inputs["Iterations"])

    # -- per point, before duplication: next point, first point, curve index, ...
    position = t.out(t.node("GeometryNodeInputPosition"))
    radius = t.out(t.node("GeometryNodeInputRadius"))
    offset = t.node("GeometryNodeOffsetPointInCurve", {"Offset": 1})
    curve_of = t.node("GeometryNodeCurveOfPoint")
    first = t.node("GeometryNodePointsOfCurve", {"Curve Index": t.out(curve_of, "Curve Index"), "Sort Index": 0})

    def at_index(value, index, data_type):
        return t.out(t.node("GeometryNodeFieldAtIndex", {"Value": value, "Index": index},
                            domain="POINT", data_type=data_type))

    # stored under named attributes rather than captured: anonymous attributes would ride along
    # to the output (one per level and field), named ones are removed at the end of each level
    fields = {
        "next": ("FLOAT_VECTOR", at_index(position, t.out(offset, "Point Index"), "FLOAT_VECTOR")),
        "first": ("FLOAT_VECTOR", at_index(position, t.out(first, "Point Index"), "FLOAT_VECTOR")),
        "next_radius": ("FLOAT", at_index(radius, t.out(offset, "Point Index"), "FLOAT")),
        "first_radius": ("FLOAT", at_index(radius, t.out(first, "Point Index"), "FLOAT")),
        "curve": ("INT", t.out(curve_of, "Curve Index")),
        "local": ("INT", t.out(curve_of, "Index in Curve")),
        "last": ("BOOLEAN", t.boolean("NOT", t.out(offset, "Is Valid Offset"))),
        "cyclic": ("BOOLEAN", t.out(t.node("GeometryNodeInputSplineCyclic"))),
    }
    geometry = rep_in.outputs["Curve"]
    for name, (data_type, field) in fields.items():
        geometry = t.out(t.node("GeometryNodeStoreNamedAttribute",
                                {"Geometry": geometry, "Name": TEMP + name, "Value": field},
                                data_type=data_type, domain="POINT"))
    cap = {name: t.out(t.node("GeometryNodeInputNamedAttribute", {"Name": TEMP + name}, data_type=data_type),
                       "Attribute")
           for name, (data_type, _) in fields.items()}

    # -- two copies of every point (of a point cloud: Points to Curves wants one; the evaluated
    # points of a poly spline are its control points)
    points = t.node("GeometryNodeCurveToPoints", {"Curve": geometry}, mode="EVALUATED")
    dup = t.node("GeometryNodeDuplicateElements", {"Geometry": t.out(points, "Points"), "Amount": 2},
                 domain="POINT")
    # Duplicate Elements puts the copies of a point next to each other, so the copy number is
    # the index mod 2 (its Duplicate Index output would be kept to the output as an anonymous
    # attribute)
    k = t.math("MODULO", t.out(t.node("GeometryNodeInputIndex")), 2.0)
    second = t.compare("EQUAL", k, 1)
    ratio = t.out(gi, "Ratio")
    factor = t.switch("FLOAT", second, ratio, t.math("SUBTRACT", 1.0, ratio))

    def cut(a, b, data_type):
        # Mix computes a (1 - f) + b f, the operator's row (1 - r, r)
        if data_type == "VECTOR":
            node = t.node("ShaderNodeMix", {"Factor_Float": factor, "A_Vector": a, "B_Vector": b},
                          data_type="VECTOR", factor_mode="UNIFORM", clamp_factor=False)
            return t.out(node, "Result_Vector")
        node = t.node("ShaderNodeMix", {"Factor_Float": factor, "A_Float": a, "B_Float": b},
                      data_type="FLOAT", clamp_factor=False)
        return t.out(node, "Result_Float")

    # the last point of an open curve: copy 0 -> p0, copy 1 -> itself
    last = cap["last"]
    new_pos = t.switch("VECTOR", last, cut(position, cap["next"], "VECTOR"),
                       t.switch("VECTOR", second, cap["first"], position))
    new_radius = t.switch("FLOAT", last, cut(radius, cap["next_radius"], "FLOAT"),
                          t.switch("FLOAT", second, cap["first_radius"], radius))
    moved = t.node("GeometryNodeSetPosition", {"Geometry": t.out(dup, "Geometry"), "Position": new_pos})
    radii = t.node("GeometryNodeStoreNamedAttribute",
                   {"Geometry": t.out(moved), "Name": "radius", "Value": new_radius},
                   data_type="FLOAT", domain="POINT")

    weight = t.math("ADD", t.math("MULTIPLY", cap["local"], 2.0), k)
    weight = t.switch("FLOAT", t.boolean("AND", last, t.boolean("NOT", second)), weight, -1.0)
    drop = t.boolean("AND", last, t.boolean("NOT", t.out(gi, "Keep End Points")))
    kept = t.node("GeometryNodeDeleteGeometry", {"Geometry": t.out(radii), "Selection": drop},
                  domain="POINT", mode="ALL")
    curves = t.node("GeometryNodePointsToCurves",
                    {"Points": t.out(kept), "Curve Group ID": cap["curve"], "Weight": weight})
    cyclic = t.node("GeometryNodeSetSplineCyclic", {"Curve": t.out(curves), "Cyclic": cap["cyclic"]})
    clean = t.node("GeometryNodeRemoveAttribute", {"Geometry": t.out(cyclic), "Name": TEMP + "*"})
    t.menu(clean, "Pattern Mode", "Wildcard")
    t.link(t.out(clean), rep_out.inputs["Curve"])
    t.link(rep_out.outputs["Curve"], t.group_output.inputs["Curve"])


def build():
    """The "AG Chaikin Curve" group (created, reused or rebuilt; see :mod:`._build`)."""
    return ensure_group(NAME, VERSION, _populate, builder=__name__.rsplit(".", 1)[-1])
