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
from ._compat import GEOMETRY, SELECTION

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
    poly = t.node("GeometryNodeCurveSplineType", {GEOMETRY: t.out(gi, "Curve")}, spline_type="POLY")
    t.link(t.out(poly), t.inp(rep_in, GEOMETRY))
    t.link(t.out(gi, "Iterations"), t.inp(rep_in, ("INT", 0)))

    # -- per point, before duplication: next point, first point, curve index, ...
    position = t.out(t.node("GeometryNodeInputPosition"))
    radius = t.out(t.node("GeometryNodeInputRadius"))
    # Offset Point in Curve: (Point Index, Offset) in; (Is Valid Offset,) (Point Index,) out
    offset = t.node("GeometryNodeOffsetPointInCurve", {("INT", 1): 1})
    next_index, has_next = t.out(offset, ("INT", 0)), t.out(offset, ("BOOLEAN", 0))
    # Curve of Point: (Curve Index, Index in Curve) out
    curve_of = t.node("GeometryNodeCurveOfPoint")
    curve_index, index_in_curve = t.out(curve_of, ("INT", 0)), t.out(curve_of, ("INT", 1))
    # Points of Curve: (Curve Index, Sort Index) in; (Point Index, Total) out
    first = t.out(t.node("GeometryNodePointsOfCurve", {("INT", 0): curve_index, ("INT", 1): 0}), ("INT", 0))

    # stored under named attributes rather than captured: anonymous attributes would ride along
    # to the output (one per level and field), named ones are removed at the end of each level
    fields = {
        "next": ("FLOAT_VECTOR", t.at_index(position, next_index, "FLOAT_VECTOR")),
        "first": ("FLOAT_VECTOR", t.at_index(position, first, "FLOAT_VECTOR")),
        "next_radius": ("FLOAT", t.at_index(radius, next_index, "FLOAT")),
        "first_radius": ("FLOAT", t.at_index(radius, first, "FLOAT")),
        "curve": ("INT", curve_index),
        "local": ("INT", index_in_curve),
        "last": ("BOOLEAN", t.boolean("NOT", has_next)),
        "cyclic": ("BOOLEAN", t.out(t.node("GeometryNodeInputSplineCyclic"))),
    }
    geometry = t.out(rep_in, GEOMETRY)
    for name, (data_type, field) in fields.items():
        geometry = t.store(geometry, TEMP + name, field, data_type)
    cap = {name: t.named_attribute(TEMP + name, data_type)[0] for name, (data_type, _) in fields.items()}

    # -- two copies of every point (of a point cloud: Points to Curves wants one; the evaluated
    # points of a poly spline are its control points)
    points = t.node("GeometryNodeCurveToPoints", {GEOMETRY: geometry}, mode="EVALUATED")
    dup = t.node("GeometryNodeDuplicateElements", {GEOMETRY: t.out(points, GEOMETRY), ("INT", 0): 2},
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
        return t.mix(data_type, factor, a, b)

    # the last point of an open curve: copy 0 -> p0, copy 1 -> itself
    last = cap["last"]
    new_pos = t.switch("VECTOR", last, cut(position, cap["next"], "VECTOR"),
                       t.switch("VECTOR", second, cap["first"], position))
    new_radius = t.switch("FLOAT", last, cut(radius, cap["next_radius"], "FLOAT"),
                          t.switch("FLOAT", second, cap["first_radius"], radius))
    # Set Position: (Geometry) (Selection) (Position, Offset)
    moved = t.node("GeometryNodeSetPosition", {GEOMETRY: t.out(dup, GEOMETRY), ("VECTOR", 0): new_pos})
    radii = t.store(t.out(moved), "radius", new_radius, "FLOAT")

    weight = t.math("ADD", t.math("MULTIPLY", cap["local"], 2.0), k)
    weight = t.switch("FLOAT", t.boolean("AND", last, t.boolean("NOT", second)), weight, -1.0)
    drop = t.boolean("AND", last, t.boolean("NOT", t.out(gi, "Keep End Points")))
    kept = t.node("GeometryNodeDeleteGeometry", {GEOMETRY: radii, SELECTION: drop},
                  domain="POINT", mode="ALL")
    # Points to Curves: (Points) (Curve Group ID) (Weight)
    curves = t.node("GeometryNodePointsToCurves",
                    {GEOMETRY: t.out(kept), ("INT", 0): cap["curve"], ("VALUE", 0): weight})
    # Set Spline Cyclic: (Curve) (Selection, Cyclic)
    cyclic = t.node("GeometryNodeSetSplineCyclic", {GEOMETRY: t.out(curves), ("BOOLEAN", 1): cap["cyclic"]})
    clean = t.node("GeometryNodeRemoveAttribute", {GEOMETRY: t.out(cyclic), ("STRING", 0): TEMP + "*"},
                   menus=[("pattern_mode", "WILDCARD", "Wildcard")])
    t.link(t.out(clean), t.inp(rep_out, GEOMETRY))
    t.link(t.out(rep_out, GEOMETRY), t.group_output.inputs["Curve"])


def build():
    """The "AG Chaikin Curve" group (created, reused or rebuilt; see :mod:`._build`)."""
    return ensure_group(NAME, VERSION, _populate, builder=__name__.rsplit(".", 1)[-1])
