"""``advgfx.check_invariants``: Euler characteristic, genus, boundaries, Gauss-Bonnet."""

from __future__ import annotations

import math

import bpy

from ..addon import bridge, reports
from ..addon.geometry.mesh.invariants import invariants
from ._common import poll_selected_meshes, run_on_selected

OP = "invariants"


def invariants_report(obj, evaluated=False):
    """Read ``obj``, compute its invariants and return the report dict (also stored for the panel).

    Raises
    ------
    ValueError
        Empty mesh, NaN coordinates, not a mesh.
    """
    with reports.stopwatch() as elapsed:
        arrays = bridge.read_object(obj, evaluated=evaluated).validate()
        inv = invariants(arrays.positions, arrays.offsets, arrays.corners, topo=arrays.topology())
    report = reports.base_report(OP, obj.name, (inv.V, inv.E, inv.F), elapsed())
    fields = inv.as_dict()
    for key in ("V", "E", "F", "euler"):
        fields.pop(key)
    report.update(fields)
    reports.store(obj, report)
    return report


def summary(report):
    genus = ",".join(map(str, report["genus"])) or "-"
    return (f"{report['object']}: V{report['V']} E{report['E']} F{report['F']}, "
            f"euler {report['euler']}, genus {genus}, {report['boundary_loops']} boundary loops, "
            f"{'manifold' if report['manifold'] else 'NON-MANIFOLD'}, "
            f"Gauss-Bonnet residual {report['gauss_bonnet_residual']:.1e} "
            f"(angle deficit {report['angle_deficit_sum'] / math.pi:.4g}\u03c0), "
            f"{reports.format_time(report['time_s'])}")


class ADVGFX_OT_check_invariants(bpy.types.Operator):
    """Report V, E, F, Euler characteristic, genus, boundary loops, manifoldness, orientation
    and the Gauss-Bonnet residual of the selected mesh objects"""

    bl_idname = "advgfx.check_invariants"
    bl_label = "Check Invariants"
    bl_options = {"REGISTER"}

    use_modifiers: bpy.props.BoolProperty(
        name="With Modifiers", default=False,
        description="Check the evaluated mesh (modifiers applied) instead of the mesh data")

    poll = classmethod(poll_selected_meshes)

    def execute(self, context):
        # read only; with modifiers, linked duplicates differ by their own modifier stacks
        return run_on_selected(self, context, lambda obj: invariants_report(obj, self.use_modifiers), summary,
                               writes=False, shared=not self.use_modifiers)


PANEL = {
    "label": "Mesh Invariants",
    "order": 0,
    "operators": (("advgfx.check_invariants", "Check Invariants", "CHECKMARK"),),
    "report_op": OP,
    "report_fields": (
        ("components", "Components"), ("boundary_loops", "Boundary loops"), ("genus", "Genus"),
        ("manifold", "Manifold"), ("oriented", "Oriented"),
        ("angle_deficit_sum", "Angle deficit sum"),
        ("gauss_bonnet_residual", "Gauss-Bonnet residual"),
    ),
}


def cli_family():
    def add_arguments(parser):
        parser.add_argument("--modifiers", action="store_true",
                            help="check the evaluated mesh (modifiers applied)")

    def run(obj, args):
        return invariants_report(obj, evaluated=args.modifiers)

    run.each_options = lambda args: {"writes": False, "shared": not args.modifiers}

    return "invariants", "Euler characteristic, genus, boundaries, Gauss-Bonnet", add_arguments, run


def demo(objects):
    return [invariants_report(obj) for obj in objects if obj.type == "MESH"]


classes = (ADVGFX_OT_check_invariants,)
register, unregister = bpy.utils.register_classes_factory(classes)
