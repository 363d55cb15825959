"""Viewport shaders: per-object shader settings, ``advgfx.assign_shader`` and
``advgfx.render_shader_image`` (the camera's view through a shader, offscreen, to PNG).

Registering this module adds the one POST_VIEW draw handler; unregistering removes it, the
depsgraph handler, the property groups, every cached batch and every compiled shader.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy

from ..addon import reports
from ..addon.shaders import batches, draw, library, render, scene_sdf
from ._common import check_editable, poll_selected_meshes, selected_meshes, undo_holds_the_file

OP = "render"
SHADER_ITEMS = tuple((name, spec.label, spec.description) for name, spec in library.SHADERS.items())
RENDER_ITEMS = (("ASSIGNED", "Assigned", "Each object with the shader assigned to it (as the viewport shows)"),
                *SHADER_ITEMS,
                ("SDF", "SDF Ray March", "Sphere-trace the scene's SDF (metaballs), with the assigned meshes"))
RENDER_NAMES = tuple(item[0] for item in RENDER_ITEMS)


def _redraw(self, context):
    for window in getattr(context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _lighting_props(ambient, diffuse, specular):
    """The lighting equation's properties, shared by the object and the SDF settings."""
    return {
        "light": bpy.props.FloatVectorProperty(
            name="Light", size=3, subtype="XYZ", default=(4.0, -4.0, 6.0), update=_redraw,
            description="World-space position of the point light"),
        "ambient": bpy.props.FloatProperty(name="kA", min=0, soft_max=1, default=ambient, update=_redraw,
                                           description="Ambient coefficient"),
        "diffuse": bpy.props.FloatProperty(name="kD", min=0, soft_max=1, default=diffuse, update=_redraw,
                                           description="Diffuse coefficient: kD (N\u00b7L)"),
        "specular": bpy.props.FloatProperty(name="kS", min=0, soft_max=1, default=specular, update=_redraw,
                                            description="Specular coefficient: kS (R\u00b7E)^n"),
        "shininess": bpy.props.FloatProperty(name="Shininess", min=1, soft_max=256, default=32.0,
                                             update=_redraw, description="Specular exponent n"),
    }


class ADVGFX_PG_shader(bpy.types.PropertyGroup):
    """The viewport shader of one object and its parameters."""

    __slots__ = ()  # Blender 5 warns about property groups without it

    shader: bpy.props.EnumProperty(
        name="Shader", items=(("NONE", "None", "Blender's own shading"), *SHADER_ITEMS), default="NONE",
        update=_redraw, description="Viewport shader drawn over this object")
    use_object_color: bpy.props.BoolProperty(
        name="Object Colour", default=True, update=_redraw,
        description="Use the object's colour (Object > Viewport Display > Color) as the material colour")
    color: bpy.props.FloatVectorProperty(
        name="Colour", size=3, subtype="COLOR", min=0, max=1, default=(0.8, 0.8, 0.8), update=_redraw,
        description="Material colour (scene-linear) when the object colour is not used")
    __annotations__.update(_lighting_props(0.1, 0.7, 0.4))
    warm: bpy.props.FloatVectorProperty(name="Warm", size=3, subtype="COLOR", min=0, max=1,
                                        default=(0.4, 0.4, 0.0), update=_redraw,
                                        description="Gooch k_yellow, added to beta * colour")
    cool: bpy.props.FloatVectorProperty(name="Cool", size=3, subtype="COLOR", min=0, max=1,
                                        default=(0.0, 0.0, 0.4), update=_redraw,
                                        description="Gooch k_blue, added to alpha * colour")
    alpha: bpy.props.FloatProperty(name="Alpha", min=0, max=1, default=0.2, update=_redraw,
                                   description="Gooch: share of the colour in the cool tone")
    beta: bpy.props.FloatProperty(name="Beta", min=0, max=1, default=0.6, update=_redraw,
                                  description="Gooch: share of the colour in the warm tone")
    outline_width: bpy.props.FloatProperty(name="Outline", min=0, soft_max=10, default=3.0, subtype="PIXEL",
                                           update=_redraw, description="Silhouette width in pixels")
    ring_scale: bpy.props.FloatProperty(name="Ring Scale", min=0, soft_max=50, default=2.0, update=_redraw,
                                        description="Wood: scale of P before (x\u00b2 + z\u00b2)")
    noise_scale: bpy.props.FloatProperty(name="Noise Scale", min=0, soft_max=50, default=3.0, update=_redraw,
                                         description="Frequency of the Perlin noise")
    noise_amount: bpy.props.FloatProperty(name="Noise Amount", min=0, soft_max=4, default=0.6, update=_redraw,
                                          description="Wood: weight of noise(P) in the ring function")
    brick_size: bpy.props.FloatVectorProperty(name="Brick Size", size=2, min=1e-4, default=(0.5, 0.2),
                                              update=_redraw, description="Brick width and height")
    mortar_width: bpy.props.FloatProperty(name="Mortar", min=0, soft_max=0.2, default=0.02, update=_redraw,
                                          description="Width of the mortar lines")
    mortar_color: bpy.props.FloatVectorProperty(name="Mortar Colour", size=3, subtype="COLOR", min=0, max=1,
                                                default=(0.6, 0.6, 0.55), update=_redraw)
    attribute: bpy.props.StringProperty(
        name="Attribute", default="", update=_redraw,
        description="Heat map: a float attribute on points, corners or faces (e.g. gaussian_curvature)")
    percentile: bpy.props.FloatProperty(
        name="Range Percentile", min=1, max=100, default=98.0, update=_redraw,
        description="Heat map range: this percentile of |value|, as the CPU colours use")
    limit: bpy.props.FloatProperty(name="Fixed Range", min=0, default=0.0, update=_redraw,
                                   description="Heat map: a fixed half-range instead of the percentile (0: off)")


class ADVGFX_PG_view_shaders(bpy.types.PropertyGroup):
    """Scene-wide shader settings: a shader for the whole view and the SDF pass."""

    __slots__ = ()

    view_shader: bpy.props.EnumProperty(
        name="Whole View", items=(("NONE", "Per Object", "Each object's own shader"), *SHADER_ITEMS),
        default="NONE", update=_redraw, description="Draw every visible mesh with this shader")
    use_sdf: bpy.props.BoolProperty(name="SDF Ray March", default=False, update=_redraw,
                                    description="Sphere-trace the scene's metaballs as an SDF")
    sdf_blend: bpy.props.FloatProperty(name="Blend k", min=1e-4, soft_max=2, default=0.3, update=_redraw,
                                       description="Smooth-union blend width of the metaball elements")
    color: bpy.props.FloatVectorProperty(name="Colour", size=3, subtype="COLOR", min=0, max=1,
                                         default=(0.8, 0.5, 0.3), update=_redraw)
    __annotations__.update(_lighting_props(0.2, 0.7, 0.3))
    steps: bpy.props.IntProperty(name="Steps", min=1, soft_max=1024, default=128, update=_redraw,
                                 description="Maximum sphere-tracing steps per pixel")
    max_distance: bpy.props.FloatProperty(name="Max Distance", min=0.01, default=100.0, update=_redraw)
    epsilon: bpy.props.FloatProperty(name="Epsilon", min=1e-7, max=0.1, default=1e-4, precision=6,
                                     update=_redraw, description="Hit when distance < epsilon (1 + t)")
    shadows: bpy.props.BoolProperty(name="Soft Shadows", default=True, update=_redraw)
    shadow_k: bpy.props.FloatProperty(name="Shadow k", min=0.1, soft_max=64, default=8.0, update=_redraw,
                                      description="Penumbra sharpness (larger: harder shadows)")
    ao: bpy.props.BoolProperty(name="Ambient Occlusion", default=True, update=_redraw)
    ao_distance: bpy.props.FloatProperty(name="AO Distance", min=1e-4, default=0.3, update=_redraw)


# -- the report function shared by the operator, the CLI and the demo ------------------------
def render_report(scene, shader, width, height, filepath, background=(0.05, 0.05, 0.05, 1.0), camera=None):
    """Render ``scene``'s camera view through ``shader`` to a PNG and return the report dict.

    Parameters
    ----------
    shader : str
        ``"ASSIGNED"`` (each object's own shader), a name of :data:`library.SHADERS`, or
        ``"SDF"`` (the scene's SDF tree plus the assigned meshes).
    width, height : int
        Pixels; 0 takes the scene's render resolution.
    filepath : str
        PNG path (Blender's ``//`` prefix is relative to the .blend file).

    Raises
    ------
    ValueError
        No camera, unknown shader, nothing to draw, a heat map without an attribute, a bad path.
    """
    shader = shader.upper()
    if shader not in RENDER_NAMES:
        raise ValueError(f"unknown shader '{shader}' (one of {', '.join(n.lower() for n in RENDER_NAMES)})")
    r = scene.render
    width = width or r.resolution_x * r.resolution_percentage // 100
    height = height or r.resolution_y * r.resolution_percentage // 100
    if not filepath:
        raise ValueError("choose an output file path (.png)")
    path = Path(bpy.path.abspath(filepath))
    if path.suffix.lower() != ".png":
        raise ValueError(f"{filepath}: the output must be a .png file")
    if str(path).startswith("//"):
        raise ValueError(f"{filepath}: a '//' path needs a saved .blend file")
    if not path.parent.is_dir():
        raise ValueError(f"{filepath}: directory {path.parent} does not exist")
    with reports.stopwatch() as elapsed:
        render.ensure_gpu(scene)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        view = render.camera_view(scene, width, height, camera=camera, depsgraph=depsgraph)
        forced = shader if shader in library.SHADERS else None
        items, skipped = [], []
        for obj in scene.objects:
            if obj.type != "MESH" or not obj.visible_get():
                continue
            style = draw.object_style(obj, forced)
            if style is None:
                continue
            if style.shader == "HEATMAP" and not (style.attribute and obj.data.attributes.get(style.attribute)):
                skipped.append(obj.name)
                continue
            items.append((obj, style))
        tree = None
        if shader == "SDF" or (shader == "ASSIGNED" and scene.advgfx_shaders.use_sdf):
            tree = draw.scene_tree(scene)
            if tree is None and shader == "SDF":
                raise ValueError("the scene has no SDF to ray-march (add a metaball)")
        if not items and tree is None:
            hint = (f" (heat map: set an existing attribute; skipped {', '.join(skipped)})" if skipped
                    else " (assign a shader to an object, or pick one)")
            raise ValueError(f"nothing to draw{hint}")
        triangles = [0]

        def paint():
            triangles[0] = draw.draw_meshes(items, view, depsgraph)
            if tree is not None:
                draw.draw_sdf(tree, draw.scene_style(scene), view)

        rgba = render.render_view(view, paint, background=background)
        render.write_png(path, rgba)  # the only write, after everything succeeded
    counts = [batches.get(obj, depsgraph, library.SHADERS[style.shader].attributes, style.attribute or None,
                          style.percentile).counts for obj, style in items]
    V, E, F = (sum(c[i] for c in counts) for i in range(3))
    camera = camera or scene.camera
    report = reports.base_report(OP, camera.name, (V, E, F), elapsed())
    report.update({"shader": shader, "width": width, "height": height, "objects": len(items),
                   "triangles": triangles[0], "sdf": tree is not None, "skipped": skipped,
                   "filepath": str(path)})
    for obj in [camera] + [obj for obj, _ in items]:
        reports.store(obj, report)
    return report


def summary(report):
    return (f"{report['shader'].title()}: {report['objects']} objects, {report['triangles']} triangles"
            f"{' + SDF' if report['sdf'] else ''} -> {report['filepath']} "
            f"({report['width']}x{report['height']}, {reports.format_time(report['time_s'])})")


class ADVGFX_OT_render_shader_image(bpy.types.Operator):
    """Draw the active camera's view with a viewport shader into an offscreen buffer and save
    it as a PNG (works in background mode)"""

    bl_idname = "advgfx.render_shader_image"
    bl_label = "Render Shader Image"
    bl_options = {"REGISTER"}

    shader: bpy.props.EnumProperty(name="Shader", items=RENDER_ITEMS, default="ASSIGNED",
                                   description="Shader to draw every visible mesh with")
    width: bpy.props.IntProperty(name="Width", min=0, max=16384, default=0, subtype="PIXEL",
                                 description="Image width (0: the scene's render resolution)")
    height: bpy.props.IntProperty(name="Height", min=0, max=16384, default=0, subtype="PIXEL",
                                  description="Image height (0: the scene's render resolution)")
    filepath: bpy.props.StringProperty(name="File Path", subtype="FILE_PATH", default="",
                                       description="PNG file to write")
    background: bpy.props.FloatVectorProperty(name="Background", size=4, subtype="COLOR", min=0, max=1,
                                              default=(0.05, 0.05, 0.05, 1.0),
                                              description="Background colour (scene-linear) and alpha")
    filter_glob: bpy.props.StringProperty(default="*.png", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        if context.scene is None or context.scene.camera is None:
            cls.poll_message_set("The scene needs an active camera")
            return False
        return True

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = "//shader.png"
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        try:
            report = render_report(context.scene, self.shader, self.width, self.height, self.filepath,
                                   background=tuple(self.background))
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        self.report({"INFO"}, summary(report))
        return {"FINISHED"}


class ADVGFX_OT_assign_shader(bpy.types.Operator):
    """Assign a viewport shader to the selected mesh objects"""

    bl_idname = "advgfx.assign_shader"
    bl_label = "Assign Shader"
    bl_options = {"REGISTER", "UNDO"}

    shader: bpy.props.EnumProperty(name="Shader", items=(("NONE", "None", "Remove the viewport shader"),
                                                         *SHADER_ITEMS), default="PHONG")
    attribute: bpy.props.StringProperty(name="Attribute", default="",
                                        description="Heat map: the float attribute to show")

    poll = classmethod(poll_selected_meshes)

    def execute(self, context):
        objects = selected_meshes(context)
        if self.shader == "HEATMAP" and self.attribute:
            missing = [o.name for o in objects if o.data.attributes.get(self.attribute) is None]
            if missing:
                self.report({"ERROR"}, f"no attribute '{self.attribute}' on {', '.join(missing)}")
                return {"CANCELLED"}
        try:
            for obj in objects:  # a setting of the object: a linked one can't keep it
                check_editable(obj, data=False)
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        undo_holds_the_file(context)
        for obj in objects:
            obj.advgfx_shader.shader = self.shader
            if self.attribute:
                obj.advgfx_shader.attribute = self.attribute
        self.report({"INFO"}, f"{self.shader.title()} on {len(objects)} objects")
        return {"FINISHED"}


# -- panel ------------------------------------------------------------------------------------
_SHOWN = {
    "GOURAUD": ("light", "ambient", "diffuse", "specular", "shininess"),
    "PHONG": ("light", "ambient", "diffuse", "specular", "shininess"),
    "GOOCH": ("light", "warm", "cool", "alpha", "beta", "specular", "shininess", "outline_width"),
    "WOOD": ("light", "ring_scale", "noise_scale", "noise_amount", "ambient", "diffuse", "specular",
             "shininess"),
    "BRICK": ("light", "brick_size", "mortar_width", "mortar_color", "noise_scale", "ambient", "diffuse"),
    "HEATMAP": ("percentile", "limit"),
}


def draw_settings(layout, context):
    obj = context.active_object
    scene_settings = context.scene.advgfx_shaders
    box = layout.box()
    box.prop(scene_settings, "view_shader")
    if obj is not None and obj.type == "MESH":
        settings = obj.advgfx_shader
        box.prop(settings, "shader", text=f"{obj.name}")
        shader = scene_settings.view_shader if scene_settings.view_shader != "NONE" else settings.shader
        if shader != "NONE":
            col = box.column(align=True)
            if shader == "HEATMAP":
                col.prop_search(settings, "attribute", obj.data, "attributes")
            elif shader != "HEATMAP":
                col.prop(settings, "use_object_color")
                if not settings.use_object_color:
                    col.prop(settings, "color")
            for name in _SHOWN[shader]:
                col.prop(settings, name)
    box = layout.box()
    box.prop(scene_settings, "use_sdf")
    if scene_settings.use_sdf:
        col = box.column(align=True)
        for name in ("sdf_blend", "color", "light", "steps", "max_distance", "epsilon", "shadows",
                     "shadow_k", "ao", "ao_distance"):
            col.prop(scene_settings, name)


PANEL = {
    "label": "Viewport Shaders",
    "order": 90,
    "operators": (("advgfx.assign_shader", "Assign Shader", "SHADING_RENDERED"),
                  ("advgfx.render_shader_image", "Render Shader Image", "RENDER_STILL")),
    "report_op": OP,
    "report_fields": (("shader", "Shader"), ("width", "Width"), ("height", "Height"),
                      ("triangles", "Triangles")),
    "draw_settings": draw_settings,
}


# -- CLI and demo -----------------------------------------------------------------------------
def cli_family():
    def add_arguments(parser):
        parser.add_argument("--shader", default="assigned", type=str.upper, choices=RENDER_NAMES,
                            metavar="NAME", help=f"one of {', '.join(n.lower() for n in RENDER_NAMES)}")
        parser.add_argument("--width", type=int, default=0, help="pixels (default: the scene's resolution)")
        parser.add_argument("--height", type=int, default=0, help="pixels (default: the scene's resolution)")

    def run(scene, args):
        if not args.output:
            raise ValueError("render needs -o out.png")
        return render_report(scene, args.shader, args.width, args.height, str(Path(args.output).resolve()))

    run.scene_outputs = (".png",)  # scene-level: run once per input file, it writes -o itself
    return "render", "the active camera's view through a viewport shader, to PNG", add_arguments, run


DEMO_OUT = "ADVGFX_DEMO_OUT"


DEMO_ORDER = 90  # after the families that change the demo objects


def demo(objects):
    """Gooch and Phong pictures of the demo scene into ``$ADVGFX_DEMO_OUT`` (skipped if unset)."""
    out = os.environ.get(DEMO_OUT)
    if not out:
        return []
    scene = bpy.context.scene
    return [render_report(scene, shader, 960, 540, str(Path(out) / f"shader_{shader.lower()}.png"))
            for shader in ("GOOCH", "PHONG")]


classes = (ADVGFX_PG_shader, ADVGFX_PG_view_shaders, ADVGFX_OT_render_shader_image, ADVGFX_OT_assign_shader)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.advgfx_shader = bpy.props.PointerProperty(type=ADVGFX_PG_shader)
    bpy.types.Scene.advgfx_shaders = bpy.props.PointerProperty(type=ADVGFX_PG_view_shaders)
    if scene_sdf.metaball_tree not in draw.tree_sources:
        draw.tree_sources.append(scene_sdf.metaball_tree)
    draw.enable()


def unregister():
    draw.disable()
    if scene_sdf.metaball_tree in draw.tree_sources:
        draw.tree_sources.remove(scene_sdf.metaball_tree)
    del bpy.types.Scene.advgfx_shaders
    del bpy.types.Object.advgfx_shader
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
