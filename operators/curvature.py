"""``advgfx.curvature``: angle deficit and Gaussian curvature as attributes and colours."""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..addon import bridge, reports
from ..addon.geometry.colormap import diverging_colors, symmetric_limit
from ..addon.geometry.curvature import curvature, value_stats
from ..addon.geometry.mesh.arrays import Attribute
from ._common import poll_selected_meshes, run_on_selected

OP = "curvature"
COLOR = "curvature_color"
MEASURES = {"ANGLE_DEFICIT": "angle_deficit", "GAUSSIAN": "gaussian_curvature"}


@dataclass(frozen=True)
class CurvatureSettings:
    """``measure`` picks what the colours and figures show; both attributes are always written.

    ``range_mode`` AUTO takes ``percentile`` of |value| over interior vertices as the
    symmetric colour range; FIXED uses ``range``.
    """

    measure: str = "GAUSSIAN"
    area: str = "MIXED"
    range_mode: str = "AUTO"
    range: float = 1.0
    percentile: float = 98.0

    def check(self):
        if self.measure not in MEASURES:
            raise ValueError(f"measure must be one of {', '.join(MEASURES)}, got {self.measure!r}")
        if self.range_mode not in ("AUTO", "FIXED"):
            raise ValueError(f"range mode must be AUTO or FIXED, got {self.range_mode!r}")
        if self.range_mode == "FIXED" and not (np.isfinite(self.range) and self.range > 0):
            raise ValueError(f"a fixed colour range must be a positive number, got {self.range}")
        return self


def curvature_report(obj, settings=CurvatureSettings()):
    """Compute curvature of ``obj``'s mesh, then write ``angle_deficit``, ``gaussian_curvature``
    and ``curvature_color`` (point domain, scene-linear colours) and return the report.

    Boundary and zero-area vertices are coloured white: their value is not a curvature (see
    :class:`~addon.geometry.curvature.Curvature`).
    """
    settings.check()
    with reports.stopwatch() as elapsed:
        arrays = bridge.read_object(obj).validate()
        res = curvature(arrays.positions, arrays.offsets, arrays.corners, area=settings.area,
                        topo=arrays.topology())
        values = getattr(res, MEASURES[settings.measure])
        interior = res.interior
        limit = (symmetric_limit(values, settings.percentile, mask=interior)
                 if settings.range_mode == "AUTO" else float(settings.range))
        colors = diverging_colors(np.where(interior, values, 0.0), limit)
        bridge.set_attributes(obj.data, {
            "angle_deficit": Attribute("POINT", "FLOAT", res.angle_deficit),
            "gaussian_curvature": Attribute("POINT", "FLOAT", res.gaussian_curvature),
            COLOR: Attribute("POINT", "FLOAT_COLOR", colors),
        }, colors=[COLOR], active_color=COLOR)
    report = reports.base_report(OP, obj.name, (arrays.n_verts, len(arrays.edges), arrays.n_faces), elapsed())
    report.update({
        "measure": settings.measure, "area": res.area_kind,
        "gauss_bonnet_residual": res.gauss_bonnet_residual,
        **value_stats(values, interior),
        "range": limit,
        "degenerate_vertices": res.degenerate_vertices,
        "boundary_vertices": int(res.boundary.sum()),
        "angle_deficit_sum": res.angle_deficit_sum,
        "boundary_turning_sum": res.boundary_turning_sum,
    })
    reports.store(obj, report)
    return report


def summary(report):
    name = "Gaussian curvature" if report["measure"] == "GAUSSIAN" else "Angle deficit"
    return (f"{report['object']}: {name} {report['min']:.3g} .. {report['max']:.3g} "
            f"(p05 {report['p05']:.3g}, p95 {report['p95']:.3g}), colours \u00b1{report['range']:.3g}, "
            f"Gauss-Bonnet residual {report['gauss_bonnet_residual']:.1e}, "
            f"{report['degenerate_vertices']} degenerate vertices, {reports.format_time(report['time_s'])}")


class ADVGFX_OT_curvature(bpy.types.Operator):
    """Store per-vertex angle deficit and Gaussian curvature as attributes and show them as a
    blue (negative) / white / red (positive) colour attribute"""

    bl_idname = "advgfx.curvature"
    bl_label = "Discrete Curvature"
    bl_options = {"REGISTER", "UNDO"}

    measure: bpy.props.EnumProperty(
        name="Measure", default="GAUSSIAN",
        items=(("GAUSSIAN", "Gaussian Curvature", "Angle deficit divided by the vertex area"),
               ("ANGLE_DEFICIT", "Angle Deficit", "2\u03c0 minus the sum of face angles (integrated curvature)")))
    area: bpy.props.EnumProperty(
        name="Vertex Area", default="MIXED",
        items=(("MIXED", "Mixed Voronoi", "Meyer et al. 2003: Voronoi area, obtuse triangles split by halves"),
               ("BARYCENTRIC", "Barycentric", "One third of the incident triangle areas")))
    range_mode: bpy.props.EnumProperty(
        name="Colour Range", default="AUTO",
        items=(("AUTO", "Automatic", "A high percentile of |value|, so single spikes do not wash out the rest"),
               ("FIXED", "Fixed", "The range given below")))
    range: bpy.props.FloatProperty(name="Range", default=1.0, min=1e-30, soft_min=1e-6,
                                   description="Values at \u00b1range and beyond are fully red/blue")
    percentile: bpy.props.FloatProperty(name="Percentile", default=98.0, min=1.0, max=100.0,
                                        description="Percentile of |value| used as the automatic range")

    poll = classmethod(poll_selected_meshes)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "measure")
        layout.prop(self, "area")
        layout.prop(self, "range_mode")
        layout.prop(self, "range" if self.range_mode == "FIXED" else "percentile")

    def execute(self, context):
        settings = CurvatureSettings(self.measure, self.area, self.range_mode, self.range, self.percentile)
        return run_on_selected(self, context, lambda obj: curvature_report(obj, settings), summary)


def _legend(layout, context, report):
    row = layout.row(align=True)
    row.label(text=f"-{report['range']:.3g}", icon="COLORSET_04_VEC")
    row.label(text="0", icon="SNAP_FACE")
    row.label(text=f"+{report['range']:.3g}", icon="COLORSET_01_VEC")
    layout.label(text="blue negative, white zero, red positive")


PANEL = {
    "label": "Discrete Curvature",
    "order": 20,
    "operators": (("advgfx.curvature", "Curvature", "SHADING_RENDERED"),
                  ("advgfx.add_node_group", "Live Node Group (modifier)", "NODETREE", {"group": "HEAT_MAP"})),
    "report_op": OP,
    "report_fields": (("measure", "Measure"), ("min", "Min"), ("max", "Max"), ("p05", "p05"),
                      ("p95", "p95"), ("range", "Colour range"),
                      ("gauss_bonnet_residual", "Gauss-Bonnet residual"),
                      ("degenerate_vertices", "Degenerate vertices")),
    "draw_extra": _legend,
}


def cli_family():
    def add_arguments(parser):
        parser.add_argument("--measure", choices=("gaussian", "angle-deficit"), default="gaussian")
        parser.add_argument("--area", choices=("mixed", "barycentric"), default="mixed")
        parser.add_argument("--range", type=float, help="fixed symmetric colour range (default: automatic)")
        parser.add_argument("--percentile", type=float, default=98.0,
                            help="percentile of |value| for the automatic colour range")

    def run(obj, args):
        settings = CurvatureSettings(
            measure=args.measure.upper().replace("-", "_"), area=args.area.upper(),
            range_mode="FIXED" if args.range is not None else "AUTO",
            range=args.range if args.range is not None else 1.0, percentile=args.percentile)
        return curvature_report(obj, settings)

    return OP, "angle deficit and Gaussian curvature as attributes and colours", add_arguments, run


def demo(objects):
    return [curvature_report(obj) for obj in objects if obj.type == "MESH"]


classes = (ADVGFX_OT_curvature,)
register, unregister = bpy.utils.register_classes_factory(classes)
