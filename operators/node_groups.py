"""``advgfx.add_node_group``: the toolkit's geometry-node groups as live modifiers.

The groups (built by :mod:`node_groups`) are the non-destructive side of four families: Chaikin
curves, the curvature / AO heat map, Voronoi fracture shards and metaballs. The Python
operators remain the exact, reported path; these are for tweaking and stacking live.
"""

from __future__ import annotations

import bpy
import numpy as np

from .. import node_groups
from ..addon import reports
from ..node_groups import _build, _compat
from ._common import check_editable, data_users, object_mode, sharing_note, undo_holds_the_file

OP = "add_node_group"

# key -> (menu text, description, object types it goes on, icon)
GROUPS = {
    "CHAIKIN": ("Chaikin Curve", "Chaikin corner cutting in a Repeat zone (curve and Curves objects)",
                ("CURVE", "CURVES"), "CURVE_DATA"),
    "HEAT_MAP": ("Attribute Heat Map", "Colour a mesh by a float attribute with the diverging map",
                 ("MESH",), "COLOR"),
    "SHATTER": ("Shatter", "Exploded view of the selected shards' collection (a new object)",
                ("MESH",), "MOD_EXPLODE"),
    "BLOBS": ("Blobs", "Points to volume to mesh: live preview of a metaball field (mesh vertices "
              "or point clouds)", ("MESH", "POINTCLOUD"), "META_BALL"),
}


def _evaluated_counts(obj, depsgraph):
    """(V, E, F) of ``obj``'s evaluated geometry: mesh counts, or (points, segments, 0) of curves."""
    with _compat.evaluated_geometry(obj, depsgraph) as geometry:
        return _counts(geometry)


def _counts(geometry):
    mesh, curves = geometry.mesh, geometry.curves
    if mesh is not None:
        return len(mesh.vertices), len(mesh.edges), len(mesh.polygons)
    if curves is not None:
        cyclic = curves.attributes.get("cyclic")
        n_cyclic = 0
        if cyclic is not None and len(curves.curves):
            flags = np.zeros(len(curves.curves), dtype=bool)
            cyclic.data.foreach_get("value", flags)
            n_cyclic = int(flags.sum())
        return len(curves.points), len(curves.points) - len(curves.curves) + n_cyclic, 0
    if geometry.pointcloud is not None:
        return len(geometry.pointcloud.points), 0, 0
    return 0, 0, 0


def _existing(obj, group):
    return next((m for m in obj.modifiers if m.type == "NODES" and m.node_group == group), None)


def _add_modifier(obj, group, values):
    modifier = _existing(obj, group)
    if modifier is None:
        modifier = obj.modifiers.new(group.name, "NODES")
        modifier.node_group = group
    _build.set_modifier_inputs(modifier, values)
    return modifier


def _heat_map_values(obj, attribute):
    """Inputs for the heat map: the attribute and a symmetric range from its values when present."""
    from ..addon.geometry.colormap import symmetric_limit
    from ..node_groups.heat_map import COLOR_ATTRIBUTE

    mesh = obj.data
    values = {"Attribute": attribute, "Center": 0.0}
    attr = mesh.attributes.get(attribute)
    if attr is not None and attr.data_type == "FLOAT":
        size = {"POINT": len(mesh.vertices), "EDGE": len(mesh.edges), "FACE": len(mesh.polygons),
                "CORNER": len(mesh.loops)}[attr.domain]
        data = np.zeros(size, dtype=np.float32)
        if size:
            attr.data.foreach_get("value", data)
        values["Limit"] = symmetric_limit(data)
    # Solid view's "Attribute" colour shows the active colour attribute: a white placeholder of
    # the group's output name and type makes the live colours the active ones
    if COLOR_ATTRIBUTE not in mesh.color_attributes:
        placeholder = mesh.color_attributes.new(COLOR_ATTRIBUTE, "FLOAT_COLOR", "POINT")
        white = np.ones(4 * len(mesh.vertices), dtype=np.float32)
        if len(white):
            placeholder.data.foreach_set("color", white)
    mesh.color_attributes.active_color_name = COLOR_ATTRIBUTE
    mesh.color_attributes.render_color_index = mesh.color_attributes.find(COLOR_ATTRIBUTE)
    return values


def _shards_collection(objects):
    """The one collection (not the scene's own) holding every shard."""
    common = None
    for obj in objects:
        owners = {c for c in obj.users_collection if isinstance(c, bpy.types.Collection)
                  and c.name in bpy.data.collections and bpy.data.collections[c.name] == c}
        common = owners if common is None else common & owners
    if not common:
        raise ValueError("put the shards in one collection (not the scene collection), e.g. "
                         "the fracture operator's output collection, and select them")
    return sorted(common, key=lambda c: c.name)[0]


def add_node_group_report(group_key, objects, context, attribute="gaussian_curvature"):
    """Add group ``group_key`` as a modifier to ``objects`` (shatter: to one new object).

    Returns a list of report dicts, one per object that got the modifier.

    Raises
    ------
    ValueError
        No object of the group's types, shards outside a collection, an object linked from a
        library (it can't take a modifier), or a heat map on a mesh linked from a library;
        nothing is changed then.
    """
    text, _, types, _ = GROUPS[group_key]
    targets = [o for o in objects if o.type in types]
    if not targets:
        raise ValueError(f"{text} goes on {' / '.join(t.lower() for t in types)} objects: select one")
    if group_key != "SHATTER":  # (shatter reads the shards: its modifier goes on a new object)
        for obj in targets:
            # a modifier changes the object: a linked one can't take it. The heat map also gives
            # the mesh its colour attribute: library meshes can't take one
            check_editable(obj, data=group_key == "HEAT_MAP")
    with reports.stopwatch() as elapsed:
        if group_key == "SHATTER":
            collection = _shards_collection(targets)
            group = node_groups.build(group_key)
            host = bpy.data.objects.new(f"{collection.name} Shatter", bpy.data.meshes.new(f"{collection.name} Shatter"))
            context.scene.collection.objects.link(host)
            centres = np.array([o.matrix_world.translation[:] for o in collection.all_objects
                                if o.type == "MESH"] or [[0.0, 0.0, 0.0]])
            _add_modifier(host, group, {"Shards": collection, "Impact": tuple(centres.mean(axis=0))})
            targets = [host]
            for obj in context.selected_objects:
                obj.select_set(False)
            host.select_set(True)
            context.view_layer.objects.active = host
        else:
            group = node_groups.build(group_key)
            for obj in targets:
                values = _heat_map_values(obj, attribute) if group_key == "HEAT_MAP" else {}
                _add_modifier(obj, group, values)
        depsgraph = context.evaluated_depsgraph_get()
        depsgraph.update()
        counts = [_evaluated_counts(obj, depsgraph) for obj in targets]
    out = []
    for obj, c in zip(targets, counts):
        report = reports.base_report(OP, obj.name, c, elapsed() / len(targets))
        report.update(group=group.name, version=_build.version_of(group), modifier=_existing(obj, group).name)
        if group_key == "HEAT_MAP":  # the mesh got the colour attribute: say who else sees it
            others = [o.name for o in data_users(obj.data) if o != obj]
            if others:
                report.update(shared_with=others, data=obj.data.name)
        reports.store(obj, report)
        out.append(report)
    return out


class ADVGFX_OT_add_node_group(bpy.types.Operator):
    """Add one of the toolkit's geometry-node groups as a live modifier on the selected objects"""

    bl_idname = "advgfx.add_node_group"
    bl_label = "Add Node Group"
    bl_options = {"REGISTER", "UNDO"}

    group: bpy.props.EnumProperty(
        name="Group", items=[(k, v[0], v[1]) for k, v in GROUPS.items()],
        description="Which group to add")
    attribute: bpy.props.StringProperty(
        name="Attribute", default="gaussian_curvature",
        description="Heat map: the float attribute to colour by (its range sets the limit)")

    solid_view: bpy.props.BoolProperty(
        name="Show in Solid View", default=True,
        description="Heat map: switch the Solid view's colour to Attribute (the active colour "
                    "attribute, which is the live heat map)")

    @classmethod
    def poll(cls, context):
        if not context.selected_objects:
            cls.poll_message_set("Select the objects to add the group to")
            return False
        return True

    def execute(self, context):
        undo_holds_the_file(context)  # (a group used before adds no data block)
        try:
            with object_mode() as editing:  # the heat map reads the mesh's attributes
                done = add_node_group_report(self.group, list(context.selected_objects), context, self.attribute)
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        edited = {o.name for o in editing}
        for report in done:  # a modifier acts on the whole object, whatever is selected in it
            if report["object"] in edited:
                report.update(edit_mode=True, scope="the whole object")
        if self.group == "HEAT_MAP" and self.solid_view:
            _show_attribute_colors(context)
        names = ", ".join(r["object"] + sharing_note({k: r[k] for k in ("shared_with", "data") if k in r})
                          for r in done)
        note = " (Edit Mode: the whole object used)" if edited & {r["object"] for r in done} else ""
        self.report({"INFO"}, f"{done[0]['group']} (v{done[0]['version']}) on {names}, "
                              f"{reports.format_time(sum(r['time_s'] for r in done))}{note}")
        return {"FINISHED"}


def _show_attribute_colors(context):
    """Solid shading of the screen's 3D views shows the active colour attribute."""
    screen = context.screen
    for area in (screen.areas if screen is not None else ()):
        for space in area.spaces:
            if space.type == "VIEW_3D" and space.shading.type == "SOLID":
                space.shading.color_type = "VERTEX"  # shown as "Attribute"


def _draw_buttons(layout, context):
    col = layout.column(align=True)
    for key, (text, _, _, icon) in GROUPS.items():
        col.operator(ADVGFX_OT_add_node_group.bl_idname, text=text, icon=icon).group = key


PANEL = {
    "label": "Node Groups (live)",
    "order": 95,
    "operators": (),
    "report_op": OP,
    "report_fields": (("group", "Group"), ("version", "Version"), ("modifier", "Modifier")),
    "draw_settings": _draw_buttons,
}

classes = (ADVGFX_OT_add_node_group,)
register, unregister = bpy.utils.register_classes_factory(classes)
