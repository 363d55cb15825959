"""``advgfx.chaikin``: Chaikin corner cutting of curve objects, Curves and loose mesh edges."""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..addon import bridge, bridge_curves, reports
from ..addon.geometry.mesh.arrays import Attribute
from ..addon.geometry.subdivision.polylines import (chaikin_limit_error, chaikin_polylines_operator,
                                                    refine_loose_chains, refine_point_flags)
from ._common import dropped_note, refuse_dropped, run_on_selected

OP = "chaikin"
TYPES = ("CURVE", "CURVES", "MESH")


@dataclass(frozen=True)
class ChaikinSettings:
    iterations: int = 1
    ratio: float = 0.25
    keep_endpoints: bool = True
    drop_attributes: bool = False

    def check(self):
        if not 0 <= int(self.iterations) <= 12:
            raise ValueError(f"iterations must be between 0 and 12, got {self.iterations}")
        if not 0.0 < float(self.ratio) <= 0.5:
            raise ValueError(f"ratio must lie in (0, 0.5], got {self.ratio}")
        return self


def _limit_error(settings, points, offsets, cyclic):
    # the quadratic B-spline is the limit only for the classic ratio 1/4
    return chaikin_limit_error(points, offsets, cyclic) if settings.ratio == 0.25 else None


def _refine_splines(curve, s):
    splines = bridge.read_splines(curve)
    if not splines:
        raise ValueError(f"curve '{curve.name}' has no splines")
    sizes = np.array([len(r["co"]) for r in splines])
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    cyclic = np.array([r["cyclic"] for r in splines])
    # one operator for all splines; x, y, z, w and the point floats go through it together
    names = ("radius", "tilt", "weight_softbody")
    columns = np.zeros((int(offsets[-1]), 4 + len(names)))
    for r, a in zip(splines, offsets[:-1]):
        k = len(r["co"])
        columns[a:a + k, :r["co"].shape[1]] = r["co"]
        if r["co"].shape[1] == 3:
            columns[a:a + k, 3] = 1.0
        for j, name in enumerate(names):
            if name in r:
                columns[a:a + k, 4 + j] = r[name]
    S, new_offsets = chaikin_polylines_operator(offsets, cyclic, s.iterations, s.ratio, s.keep_endpoints)
    out = S @ columns
    # Edit Mode flags: a new point is selected (hidden) when every point it is cut from is
    flags = {key: refine_point_flags(S, np.concatenate([r[key] for r in splines])) for key in ("select", "hide")}
    refined = []
    for r, a, b in zip(splines, new_offsets[:-1], new_offsets[1:]):
        record = dict(r, co=out[a:b, :r["co"].shape[1]], **{key: f[a:b] for key, f in flags.items()})
        for j, name in enumerate(names):
            if name in r:
                record[name] = out[a:b, 4 + j]
        refined.append(record)
    return refined, new_offsets, cyclic, out[:, :3]


def chaikin_report(obj, settings=ChaikinSettings()):
    """Refine ``obj`` (curve, Curves or a mesh's loose edges) in place and return the report."""
    settings.check()
    if obj.type not in TYPES:
        raise ValueError(f"object '{obj.name}' is a {obj.type.lower()}: Chaikin works on curve, "
                         "curves and mesh objects")
    keys = getattr(obj.data, "shape_keys", None)
    if keys is not None:
        # the cut points have no shape key values to carry: refuse rather than drop them
        raise ValueError(f"{obj.type.lower()} '{obj.name}' has shape keys ({', '.join(keys.key_blocks.keys())}), "
                         "which Chaikin cannot carry: apply or remove them first (Object Data > Shape Keys)")
    with reports.stopwatch() as elapsed:
        dropped = []
        if obj.type == "CURVE":
            refined, offsets, cyclic, points = _refine_splines(obj.data, settings)
            if not np.isfinite(points).all():
                raise ValueError(f"curve '{obj.name}' has NaN or infinite coordinates")
            bridge.write_splines(obj.data, refined)
            counts = (len(points), int(np.sum(np.diff(offsets) - ~cyclic)), 0)
        elif obj.type == "CURVES":
            positions, offsets, cyclic, attributes = bridge.read_curves(obj.data)
            if not len(positions):
                raise ValueError(f"curves '{obj.name}' are empty")
            if not np.isfinite(positions).all():
                raise ValueError(f"curves '{obj.name}' have NaN or infinite coordinates")
            S, offsets = chaikin_polylines_operator(offsets, cyclic, settings.iterations, settings.ratio,
                                                    settings.keep_endpoints)
            points = S @ positions
            for attr in attributes.values():
                if attr.data_type in ("FLOAT", "FLOAT_VECTOR", "FLOAT2", "FLOAT_COLOR"):
                    attr.values = (S @ attr.values.reshape(len(positions), -1)).reshape((-1,) + attr.values.shape[1:])
            keep = {n: a for n, a in attributes.items() if a.data_type in ("FLOAT", "FLOAT_VECTOR", "FLOAT2", "FLOAT_COLOR")}
            refuse_dropped(obj, bridge_curves.point_attributes_left_out(obj.data, keep), settings.drop_attributes)
            # Edit Mode's selection: Blender would only pad the points' with unselected points
            # (and Blender 4.2's new data has none)
            selection = bridge_curves.read_selection(obj.data)
            for name, attr in selection.items():
                if attr.domain == "POINT":
                    values = refine_point_flags(S, attr.values) if attr.data_type == "BOOLEAN" else S @ attr.values
                    selection[name] = Attribute("POINT", attr.data_type, values)
            dropped = bridge.write_curves(obj.data, points, offsets, keep, owner=obj)
            bridge_curves.write_selection(obj.data, selection)
            counts = (len(points), int(np.sum(np.diff(offsets) - ~cyclic)), 0)
        else:
            arrays = bridge.read_object(obj).validate()
            mesh, dropped, (offsets, cyclic, points) = refine_loose_chains(
                arrays, settings.iterations, settings.ratio, settings.keep_endpoints)
            refuse_dropped(obj, dropped, settings.drop_attributes)
            bridge.replace_object_mesh(obj, mesh)
            counts = (mesh.n_verts, len(mesh.edges), mesh.n_faces)
    report = reports.base_report(OP, obj.name, counts, elapsed())
    report.update({
        "type": obj.type, "iterations": int(settings.iterations), "ratio": float(settings.ratio),
        "curves": len(cyclic), "closed_curves": int(np.sum(cyclic)), "curve_points": len(points),
        "limit_error": _limit_error(settings, points, offsets, cyclic),
        "dropped_attributes": dropped,
    })
    reports.store(obj, report)
    return report


def summary(r):
    err = f", limit error {r['limit_error']:.1e}" if r["limit_error"] is not None else ""
    return (f"{r['object']}: Chaikin x{r['iterations']} (ratio {r['ratio']:g}): {r['curves']} curves, "
            f"{r['curve_points']} points{err}{dropped_note(r)}, {reports.format_time(r['time_s'])}")


class ADVGFX_OT_chaikin(bpy.types.Operator):
    """Chaikin corner cutting of the selected curves (poly, NURBS and Bezier splines, Curves
    objects) and of meshes' loose edge chains; converges to the quadratic B-spline"""

    bl_idname = "advgfx.chaikin"
    bl_label = "Chaikin Curve"
    bl_options = {"REGISTER", "UNDO"}

    iterations: bpy.props.IntProperty(name="Iterations", default=2, min=0, max=12, soft_max=6)
    ratio: bpy.props.FloatProperty(name="Ratio", default=0.25, min=0.01, max=0.5,
                                   description="Cut ratio; 1/4 converges to the quadratic B-spline")
    keep_endpoints: bpy.props.BoolProperty(name="Keep End Points", default=True,
                                           description="Open curves keep their first and last points")
    drop_attributes: bpy.props.BoolProperty(
        name="Drop Attributes", default=False,
        description="Go on when point attributes can't be carried (integer or boolean data; a mesh's "
                    "edge data): they are removed and named in the report; off, such objects are refused")

    @classmethod
    def poll(cls, context):
        if not any(o.type in TYPES for o in context.selected_objects):
            cls.poll_message_set("Select a curve, curves or mesh object")
            return False
        return True

    def execute(self, context):
        settings = ChaikinSettings(self.iterations, self.ratio, self.keep_endpoints, self.drop_attributes)
        return run_on_selected(self, context, lambda obj: chaikin_report(obj, settings), summary, TYPES)


PANEL = {
    "label": "Chaikin Curves",
    "order": 15,
    "operators": (("advgfx.chaikin", "Chaikin", "CURVE_DATA"),
                  ("advgfx.add_node_group", "Live Node Group (modifier)", "NODETREE", {"group": "CHAIKIN"})),
    "report_op": OP,
    "report_fields": (("iterations", "Iterations"), ("curves", "Curves"), ("curve_points", "Points"),
                      ("limit_error", "Limit error")),
}

CLI_OBJECT_TYPES = TYPES


def cli_family():
    def add_arguments(parser):
        parser.add_argument("--iterations", type=int, default=2)
        parser.add_argument("--ratio", type=float, default=0.25)
        parser.add_argument("--no-endpoints", action="store_true",
                            help="open curves lose their end points (Chaikin's original rule)")
        parser.add_argument("--drop-attributes", action="store_true",
                            help="go on when attributes can't be carried: they are removed and listed in "
                                 "dropped_attributes (default: refused)")

    def run(obj, args):
        return chaikin_report(obj, ChaikinSettings(args.iterations, args.ratio, not args.no_endpoints,
                                                   args.drop_attributes))

    return OP, "Chaikin corner cutting of curves and loose edge chains", add_arguments, run


def demo(objects):
    """A zig-zag poly curve above the demo objects, cut twice."""
    curve = bpy.data.curves.new("Zigzag", "CURVE")
    curve.dimensions = "3D"
    curve.bevel_depth = 0.05
    spline = curve.splines.new("POLY")
    x = np.linspace(-6, 6, 9)
    points = np.stack([x, np.zeros_like(x), 2.6 + 0.6 * (np.arange(9) % 2), np.ones_like(x)], 1)
    spline.points.add(len(points) - 1)
    spline.points.foreach_set("co", points.astype(np.float32).ravel())
    obj = bpy.data.objects.new("Zigzag", curve)
    bpy.context.scene.collection.objects.link(obj)
    return [chaikin_report(obj, ChaikinSettings(iterations=3))]


classes = (ADVGFX_OT_chaikin,)
register, unregister = bpy.utils.register_classes_factory(classes)
