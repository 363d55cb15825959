"""The 3D View sidebar tab "Adv Graphics" and the drawing its panels share.

Each operator family declares its panel as a ``PANEL`` spec (see :func:`panel_class`); the
extension's ``register()`` hands the families to :func:`register`, so this shell never imports
the operators it serves. Each panel draws its operator buttons and the last run's report of
the active object (figures and time).
"""

from __future__ import annotations

import bpy

from . import reports

TAB = "Adv Graphics"


class _FamilyPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = TAB
    operators: tuple = ()  # (bl_idname, button text, icon[, {operator property: value}])
    report_op: str = ""
    report_fields: tuple = ()  # (key, label)

    def draw(self, context):
        layout = self.layout
        col = layout.column(align=True)
        for idname, text, icon, *props in self.operators:
            op = col.operator(idname, text=text, icon=icon)
            for key, value in (props[0] if props else {}).items():
                setattr(op, key, value)
        self.draw_settings(layout, context)
        report = reports.get(context.active_object, self.report_op)
        if not report:
            layout.label(text="No run yet for the active object", icon="INFO")
            return
        box = layout.box()
        box.label(text=f"Last run: {report['object']}", icon="OBJECT_DATA")
        grid = box.grid_flow(columns=2, even_columns=True, align=True)
        for key, label in (("V", "V"), ("E", "E"), ("F", "F"), ("euler", "Euler")) + self.report_fields:
            value = report.get(key)
            if value is None:
                continue
            grid.label(text=label)
            grid.label(text=_fmt(value))
        grid.label(text="Time")
        grid.label(text=reports.format_time(report["time_s"]))
        self.draw_extra(box, context, report)

    @staticmethod
    def draw_extra(layout, context, report):
        """Family-specific lines under the figures (e.g. a colour legend)."""

    @staticmethod
    def draw_settings(layout, context):
        """Family-specific settings between the buttons and the report (e.g. per-object ones)."""


def _fmt(value):
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3e}" if value and (abs(value) < 1e-3 or abs(value) >= 1e4) else f"{value:.4f}"
    if isinstance(value, (list, tuple)):
        return ", ".join(map(str, value)) or "-"
    return str(value)


def panel_class(module):
    """A panel class from a family module's ``PANEL`` spec.

    ``PANEL`` keys: ``label``, ``operators`` ((bl_idname, text, icon), ...), ``report_op``,
    ``report_fields`` ((key, label), ...), optional ``draw_extra(layout, context, report)``,
    ``draw_settings(layout, context)`` and ``order`` (position in the tab).
    """
    spec = module.PANEL
    name = module.__name__.rsplit(".", 1)[-1]
    attrs = {
        "bl_label": spec["label"],
        "bl_idname": f"ADVGFX_PT_{name}",
        "bl_order": spec.get("order", 0),
        "operators": tuple(spec["operators"]),
        "report_op": spec["report_op"],
        "report_fields": tuple(spec.get("report_fields", ())),
    }
    if "draw_extra" in spec:
        attrs["draw_extra"] = staticmethod(spec["draw_extra"])
    if "draw_settings" in spec:
        attrs["draw_settings"] = staticmethod(spec["draw_settings"])
    return type(f"ADVGFX_PT_{name}", (_FamilyPanel, bpy.types.Panel), attrs)


classes = []


def register(families=()):
    """Register the panels of the family modules ``families`` that declare a ``PANEL``."""
    classes[:] = [panel_class(m) for m in families if hasattr(m, "PANEL")]
    classes.sort(key=lambda c: c.bl_order)
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    classes.clear()
