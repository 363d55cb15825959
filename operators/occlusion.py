"""``advgfx.bake_ao``: ambient occlusion with its Monte Carlo error, per vertex or per texel.

Target VERTEX writes, on each selected mesh, the float attributes ``ao`` and ``ao_stderr``
(point domain) and the colour attribute ``ao_color`` (grey, made active and rendered).
Target IMAGE bakes the texels of the active UV map of the evaluated mesh (what renders) into an
image ``<object>_AO`` (8-bit or float, Non-Color), extends the islands by a margin so seams do
not show the background, saves it as PNG (next to the .blend, or to the given path; packed into
the .blend when it has never been saved) and optionally adds it to the object's material as an
image texture node. Occluders are the object itself, the selected objects, a collection, or
every visible mesh of the scene, in world space. In the UI the bake is modal with a progress
bar; Esc cancels and leaves every mesh and image untouched (everything is computed before
anything is written).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass

import bpy
import numpy as np

from ..addon import bridge, bridge_shading, reports
from ..addon.geometry.mesh.arrays import Attribute
from ..addon.geometry.occlusion.ao import IMAGE_SIZES, AOSettings, drive
from ..addon.geometry.occlusion.surface import fan_triangles
from ..addon.geometry.occlusion.targets import ao_image, texel_ambient_occlusion, vertex_ambient_occlusion
from ._common import (check_editable, data_groups, poll_selected_meshes, run_on_objects, selected_meshes,
                      shared_report, sharing_note, start_modal, stop_modal)

OP = "bake_ao"
OCCLUDERS = (("SELF", "Self", "Only the object itself"),
             ("SELECTED", "Selected", "The selected mesh objects"),
             ("COLLECTION", "Collection", "The mesh objects of a collection (and the object itself)"),
             ("SCENE", "Scene", "Every visible mesh object of the scene"))
TARGETS = (("VERTEX", "Vertex", "Per-vertex attributes ao, ao_stderr and the colour ao_color"),
           ("IMAGE", "Image", "An image texture through the active UV map, saved as PNG"))
NODE = "advgfx_ao"  # the image texture node added to the material (and its UV Map node + "_uv")


@dataclass
class ImageSettings:
    """The IMAGE target's options.

    Attributes
    ----------
    size : int
        Width and height in texels.
    margin : int
        Texels the UV islands are extended by (seams, mip-maps).
    float_buffer : bool
        32-bit float image (a 16-bit PNG on disk) instead of 8-bit.
    path : str
        PNG file or directory; '' puts ``<object>_AO.png`` next to the .blend (``//``).
    use_material : bool
        Add the image to the object's material as an image texture node (made active; a new
        material is created, with the image as its base colour, when the object has none).
    smoothing : bool
        A texel's value from a local quadratic fit of its 7 x 7 neighbourhood on the same surface
        where that has less noise and fits (``occlusion.smoothing``); else the texel alone.
    """

    size: int = 512
    margin: int = 8
    float_buffer: bool = False
    path: str = ""
    use_material: bool = True
    smoothing: bool = True

    def validate(self):
        lo, hi = IMAGE_SIZES
        if isinstance(self.size, bool) or not float(self.size).is_integer() or not lo <= int(self.size) <= hi:
            raise ValueError(f"image size must be a whole number of texels from {lo} to {hi} (got {self.size})")
        if int(self.margin) < 0:
            raise ValueError(f"margin must be >= 0 texels (got {self.margin})")
        self.size, self.margin = int(self.size), int(self.margin)
        return self


def _occluder_objects(obj, mode, collection=None, selected=()):
    if mode == "SELF":
        return []
    if mode == "SELECTED":
        pool = selected
    elif mode == "COLLECTION":
        coll = bpy.data.collections.get(collection or "")
        if coll is None:
            raise ValueError(f"no collection named '{collection}' for the occluders")
        pool = coll.all_objects
    elif mode == "SCENE":
        pool = [o for o in bpy.context.scene.objects if o.visible_get()]
    else:
        raise ValueError(f"unknown occluder set '{mode}' (use SELF, SELECTED, COLLECTION, SCENE)")
    return [o for o in pool if o.type == "MESH" and o != obj]


def _world_triangles(objects):
    """(V, T) world-space triangles of the objects' evaluated meshes (what renders)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    out = []
    for o in objects:
        arrays = bridge.read_object(o, evaluated=True, depsgraph=depsgraph)
        if not arrays.n_verts or not np.isfinite(arrays.positions).all():
            continue
        M = np.array(o.matrix_world, dtype=np.float64)
        out.append((arrays.positions @ M[:3, :3].T + M[:3, 3], fan_triangles(arrays.offsets, arrays.corners)))
    return out


def settings_from(samples=64, tolerance=0.0, max_distance=0.0, seed=0, engine="auto"):
    """The kernel settings; ``max_distance <= 0`` means no limit (as the UI shows it)."""
    return AOSettings(samples=int(samples), tolerance=float(tolerance),
                      max_distance=float(max_distance) if max_distance > 0 else math.inf,
                      seed=int(seed), engine=engine).validate()


def prepare(obj, settings, occluders="SCENE", collection=None, selected=(), selected_only=False,
            use_modifiers=False):
    """Validate ``obj`` and return ``(steps, counts, only, arrays)``: the kernel's step generator,
    and with ``selected_only`` the mask of the selected vertices it bakes (else None); nothing
    is written. ``use_modifiers`` bakes the evaluated surface (modifiers, shape key mix, what
    renders) into the mesh's vertices, which needs modifiers that keep the vertices."""
    arrays = bridge.read_object(obj).validate()
    surface = bridge.read_object(obj, evaluated=True).validate() if use_modifiers else arrays
    if surface.n_verts != arrays.n_verts:
        raise ValueError(f"the modifiers of '{obj.name}' change its vertex count ({arrays.n_verts} -> "
                         f"{surface.n_verts}), so its vertices cannot hold the AO of the evaluated mesh: "
                         "apply them, bake without modifiers, or bake to an image (target IMAGE)")
    if surface.n_faces == 0:
        raise ValueError(f"mesh '{obj.name}' has no faces: ambient occlusion needs surfaces")
    only = arrays.flags["select_vert"] & ~arrays.flags["hide_vert"] if selected_only else None
    if only is not None and not only.any():
        raise ValueError(f"mesh '{obj.name}' has no selected vertices to bake (select some in Edit Mode, "
                         "or bake the whole mesh)")
    others = _world_triangles(_occluder_objects(obj, occluders, collection, selected))
    steps = vertex_ambient_occlusion(surface.positions, surface.offsets, surface.corners, others,
                                     settings=settings, steps=True,
                                     matrix=np.array(obj.matrix_world, dtype=np.float64), only=only)
    counts = (arrays.n_verts, len(arrays.edges), arrays.n_faces)
    return steps, counts, only, arrays


def prepare_image(obj, settings, image, occluders="SCENE", collection=None, selected=()):
    """Validate ``obj`` and its UV map; return ``(texels, steps, counts, uv_name)`` (nothing written)."""
    image.validate()
    arrays = bridge.read_object(obj, evaluated=True).validate()
    if arrays.n_faces == 0:
        raise ValueError(f"mesh '{obj.name}' has no faces: ambient occlusion needs surfaces")
    uv_name = arrays.active_uv
    if uv_name is None or uv_name not in arrays.attributes:
        raise ValueError(f"mesh '{obj.name}' has no UV map: unwrap it (UV > Smart UV Project) or bake "
                         f"to vertices (target VERTEX)")
    sharp = arrays.attributes.get("sharp_face")
    others = _world_triangles(_occluder_objects(obj, occluders, collection, selected))
    texels, steps = texel_ambient_occlusion(
        arrays.positions, arrays.offsets, arrays.corners, arrays.attributes[uv_name].values, image.size,
        others, settings=settings, sharp_faces=None if sharp is None else sharp.values.astype(bool),
        matrix=np.array(obj.matrix_world, dtype=np.float64), steps=True, smoothing=image.smoothing)
    counts = (arrays.n_verts, len(arrays.edges), arrays.n_faces)
    return texels, steps, counts, uv_name


def image_filepath(obj, path="", several=False):
    """Where the PNG of ``obj`` goes (absolute), or None when there is nowhere to save it."""
    name = bpy.path.clean_name(f"{obj.name}_AO") + ".png"
    if not path:
        if not bpy.data.filepath:
            return None  # an unsaved .blend has no "next to"
        return os.path.join(os.path.dirname(bpy.path.abspath("//")), name)
    path = bpy.path.abspath(path)
    if path.endswith(("/", os.sep)) or os.path.isdir(path):
        return os.path.join(path, name)
    stem, ext = os.path.splitext(path)
    if several:  # one file path for several objects: keep them apart
        stem = f"{stem}_{bpy.path.clean_name(obj.name)}"
    return stem + (ext if ext.lower() in IMAGE_FORMATS else ext + ".png" if ext else ".png")


IMAGE_FORMATS = {".png": "PNG", ".exr": "OPEN_EXR"}  # by the file's extension


def write_image(obj, texels, result, image, uv_name, several=False):
    """Create/overwrite the image, save (or pack) it, wire the material. Returns report fields."""
    ao, _stderr, covered, filled = ao_image(texels, result, image.margin)
    path = image_filepath(obj, image.path, several)
    if path is not None and not os.path.isdir(os.path.dirname(path) or "."):
        raise ValueError(f"cannot save the AO image: directory {os.path.dirname(path)} does not exist")
    fmt = IMAGE_FORMATS[os.path.splitext(path)[1].lower()] if path is not None else "PNG"
    float_buffer = image.float_buffer or fmt == "OPEN_EXR"  # an EXR holds floats
    if fmt == "PNG" and path is not None:  # grey, written directly (Image.save's RGBA is ~10x slower)
        bridge_shading.save_png(path, ao, bits=16 if float_buffer else 8)
        img = bridge_shading.load_image(f"{obj.name}_AO", path)
    else:
        pixels = np.ones(ao.shape + (4,), dtype=np.float32)
        pixels[..., :3] = ao[..., None]
        img = bridge.write_image(f"{obj.name}_AO", pixels, float_buffer=float_buffer)
        if path is not None:
            img.filepath_raw = path
            img.file_format = fmt
            img.save()
        else:
            img.pack()
    if image.use_material:
        _wire_material(obj, img, uv_name)
    return {"image": img.name, "image_path": path, "image_size": image.size, "margin": image.margin,
            "texels": int(covered.sum()), "texels_margin": int((filled & ~covered).sum()),
            "texels_overlapping": int(texels.overlapping), "float_buffer": bool(float_buffer),
            "texels_smoothed": 0 if result.smoothed is None else int(result.smoothed.sum())}


def _wire_material(obj, img, uv_name):
    """An image texture node with ``img`` (and a UV Map node for ``uv_name``) in the active
    material, made the active node; a new material shows it as base colour."""
    mat = obj.active_material
    created = mat is None
    if created:
        mat = bpy.data.materials.new(f"{obj.name}_AO")
        obj.data.materials.append(mat)
        obj.active_material_index = len(obj.data.materials) - 1
    if mat.node_tree is None:
        mat.use_nodes = True  # Blender < 5.0: materials may start without nodes
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    tex = nodes.get(NODE) or nodes.new("ShaderNodeTexImage")
    tex.name, tex.label = NODE, "Baked AO"
    tex.image = img
    uv = nodes.get(NODE + "_uv") or nodes.new("ShaderNodeUVMap")
    uv.name, uv.label = NODE + "_uv", "Baked AO UV"
    uv.uv_map = uv_name
    uv.location = (tex.location.x - 220, tex.location.y)
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    nodes.active = tex
    if created:
        bsdf = next((n for n in nodes if n.type == "BSDF_PRINCIPLED"), None)
        if bsdf is not None:
            tex.location = (bsdf.location.x - 320, bsdf.location.y)
            uv.location = (tex.location.x - 220, tex.location.y)
            links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])


def write(obj, result, only=None, previous=None):
    """Store the result on ``obj``'s mesh: ``ao``, ``ao_stderr`` and the colour ``ao_color``.

    With ``only`` (the vertices baked) the others keep their values of ``previous`` (the mesh's
    MeshArrays before the bake) where it has float point attributes ``ao``/``ao_stderr``, else
    get 0."""
    ao, stderr = result.ao, result.stderr
    if only is not None:
        ao, stderr = (_merged(previous, name, only, values) for name, values in (("ao", ao), ("ao_stderr", stderr)))
    color = np.ones((len(ao), 4))
    color[:, :3] = ao[:, None]
    bridge.set_attributes(obj.data, {
        "ao": Attribute("POINT", "FLOAT", ao),
        "ao_stderr": Attribute("POINT", "FLOAT", stderr),
        "ao_color": Attribute("POINT", "FLOAT_COLOR", color),
    }, colors=("ao_color",), active_color="ao_color")


def _merged(previous, name, only, values):
    old = previous.attributes.get(name) if previous is not None else None
    out = (np.array(old.values, dtype=np.float64) if old is not None and old.domain == "POINT"
           and old.data_type == "FLOAT" else np.zeros(len(only)))
    out[only] = values
    return out


def make_report(obj, counts, result, time_s, occluders, target="VERTEX"):
    report = reports.base_report(OP, obj.name, counts, time_s)
    report.update(result.summary())
    s = result.settings
    report.update({"target": target.lower(), "samples": s.samples, "tolerance": s.tolerance,
                   "max_distance": s.max_distance if math.isfinite(s.max_distance) else None,
                   "occluders": occluders.lower(),
                   "stderr_p95": float(np.percentile(result.stderr[result.samples > 0], 95))
                   if (result.samples > 0).any() else 0.0})
    return report


class _Job:
    """One object's bake: the kernel's step generator, then ``finish(result) -> report``."""

    def __init__(self, obj, settings, occluders, collection=None, selected=(), target="VERTEX", image=None,
                 several=False, selected_only=False, use_modifiers=False):
        self.obj, self.occluders, self.target, self.image = obj, occluders, target, image
        self.several, self.only, self.use_modifiers = several, None, use_modifiers
        if (selected_only or use_modifiers) and target != "VERTEX":
            # the image target always bakes the evaluated mesh, every texel of it
            raise ValueError("selected vertices only and modifiers apply to the VERTEX target")
        if target == "VERTEX":
            self.steps, self.counts, self.only, self.arrays = prepare(obj, settings, occluders, collection,
                                                                      selected, selected_only, use_modifiers)
            self.texels = self.uv_name = None
        elif target == "IMAGE":
            self.texels, self.steps, self.counts, self.uv_name = prepare_image(
                obj, settings, image or ImageSettings(), occluders, collection, selected)
        else:
            raise ValueError(f"unknown target '{target}' (use VERTEX or IMAGE)")
        self.result = None

    def write(self):
        """Store the result; returns the target's extra report fields."""
        if self.target == "VERTEX":
            write(self.obj, self.result, self.only, self.arrays)
            extra = {"use_modifiers": self.use_modifiers}
            if self.only is not None:
                extra.update(scope=f"{int(self.only.sum())} selected vertices of {len(self.only)}",
                             baked_vertices=int(self.only.sum()))
            return extra
        return write_image(self.obj, self.texels, self.result, self.image or ImageSettings(), self.uv_name,
                           self.several)

    def report(self, time_s, extra):
        report = make_report(self.obj, self.counts, self.result, time_s, self.occluders, self.target)
        report.update(extra)
        reports.store(self.obj, report)
        return report


def bake_ao_report(obj, settings=None, occluders="SCENE", collection=None, selected=(), progress=None,
                   target="VERTEX", image=None, several=False, selected_only=False, use_modifiers=False):
    """Bake AO on ``obj`` (compute first, write last) and return the report dict.

    ``target`` VERTEX writes attributes; IMAGE bakes through the active UV map with ``image``
    (:class:`ImageSettings`) and adds ``image``, ``image_path``, ``texels``... to the report (its
    AO figures are then per texel). ``progress(fraction) -> bool`` may stop the bake by
    returning False (BakeCancelled; nothing is then changed).

    Raises
    ------
    ValueError
        Not a mesh, no faces, no UV map (IMAGE), NaN coordinates, bad settings or image size,
        unknown collection, missing output directory.
    """
    settings = settings or AOSettings()
    with reports.stopwatch() as elapsed:
        job = _Job(obj, settings, occluders, collection, selected, target, image, several, selected_only,
                   use_modifiers)
        job.result = drive(job.steps, progress)
        extra = job.write()
    return job.report(elapsed(), extra)


def summary(report):
    where = ""
    if report.get("target") == "image":
        where = (f" in {report['texels']:,} texels -> {report['image_path'] or 'image ' + report['image'] + ' (packed: save the .blend or set a path)'}")
    elif report.get("baked_vertices") is not None:
        where = f" on {report['scope']}"
    return (f"{report['object']}: AO mean {report['ao_mean']:.3f}, standard error mean "
            f"{report['stderr_mean']:.4f} / max {report['stderr_max']:.4f}, {report['rays']:,} rays "
            f"({report['engine']}){where}, {reports.format_time(report['time_s'])}")


class ADVGFX_OT_bake_ao(bpy.types.Operator):
    """Bake ambient occlusion of the selected meshes, with a Monte Carlo error estimate, into
    vertex attributes (ao, ao_stderr, colour ao_color) or an image through the UV map (Esc cancels)"""

    bl_idname = "advgfx.bake_ao"
    bl_label = "Bake Ambient Occlusion"
    bl_options = {"REGISTER", "UNDO"}

    target: bpy.props.EnumProperty(name="Target", items=TARGETS, default="VERTEX",
                                   description="Where the occlusion goes")
    samples: bpy.props.IntProperty(
        name="Samples", default=64, min=1, soft_max=4096,
        description="Rays per vertex or texel (the cap when a tolerance is set)")
    tolerance: bpy.props.FloatProperty(
        name="Tolerance", default=0.0, min=0.0, soft_max=0.1, precision=4,
        description="Keep sampling a vertex or texel until its standard error is below this (0: off)")
    max_distance: bpy.props.FloatProperty(
        name="Max Distance", default=0.0, min=0.0, subtype="DISTANCE",
        description="Occluders farther than this do not count (0: no limit)")
    occluders: bpy.props.EnumProperty(name="Occluders", items=OCCLUDERS, default="SCENE",
                                      description="What casts occlusion")
    collection: bpy.props.StringProperty(name="Collection", default="",
                                         description="Occluder collection (Occluders: Collection)")
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)
    # no min/max here: a bad size is refused with a message (also from scripts), not clamped
    image_size: bpy.props.IntProperty(
        name="Image Size", default=512, soft_min=64, soft_max=8192,
        description=f"Width and height of the AO image in texels ({IMAGE_SIZES[0]} to {IMAGE_SIZES[1]})")
    margin: bpy.props.IntProperty(
        name="Margin", default=8, min=0, soft_max=64, subtype="PIXEL",
        description="Extend the UV islands by this many texels so seams don't show the background")
    float_buffer: bpy.props.BoolProperty(
        name="32-bit Float", default=False,
        description="Float image (saved as a 16-bit PNG) instead of 8-bit")
    image_path: bpy.props.StringProperty(
        name="Image Path", default="", subtype="FILE_PATH",
        description="PNG or OpenEXR (.exr) file, or directory, for the image (empty: <object>_AO.png "
                    "next to the .blend)")
    use_material: bpy.props.BoolProperty(
        name="Add to Material", default=True,
        description="Add the image to the object's material as an image texture node")
    smoothing: bpy.props.BoolProperty(
        name="Smoothing", default=True,
        description="Fit each texel's AO over its 7x7 neighbours on the same surface where the fit has "
                    "less noise and matches the noise (not across creases, steps or islands)")
    selected_only: bpy.props.BoolProperty(
        name="Selected Vertices Only", default=False,
        description="Bake only the selected (visible) vertices; the others keep their previous AO "
                    "(Vertex target; the whole mesh still occludes)")
    use_modifiers: bpy.props.BoolProperty(
        name="With Modifiers", default=False,
        description="Bake the evaluated surface (modifiers, shape key mix) into the vertices; needs "
                    "modifiers that keep the vertex count (Vertex target; the image target always does)")

    poll = classmethod(poll_selected_meshes)

    def _settings(self):
        return settings_from(self.samples, self.tolerance, self.max_distance, self.seed)

    def _image(self):
        return ImageSettings(size=self.image_size, margin=self.margin, float_buffer=self.float_buffer,
                             path=self.image_path, use_material=self.use_material,
                             smoothing=self.smoothing).validate()

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        for name in ("target", "samples", "tolerance", "max_distance", "occluders"):
            layout.prop(self, name)
        if self.target == "VERTEX":
            layout.prop(self, "selected_only")
            layout.prop(self, "use_modifiers")
        if self.occluders == "COLLECTION":
            layout.prop_search(self, "collection", bpy.data, "collections")
        if self.target == "IMAGE":
            for name in ("image_size", "margin", "float_buffer", "image_path", "use_material", "smoothing"):
                layout.prop(self, name)
        layout.prop(self, "seed")

    def _jobs(self, context):
        """One job per mesh data block (linked duplicates share one bake, by the active object
        if it is one of them: the AO of its placement), library data refused."""
        jobs, selected = [], selected_meshes(context)
        settings = self._settings()
        image = self._image() if self.target == "IMAGE" else None
        for obj, others in data_groups(selected, context.view_layer.objects.active):
            try:
                check_editable(obj)
                job = _Job(obj, settings, self.occluders, self.collection, selected, self.target, image,
                           several=len(selected) > 1, selected_only=self.selected_only,
                           use_modifiers=self.use_modifiers)
            except ValueError as err:
                self.report({"ERROR"}, f"{obj.name}: {err}")
                continue
            job.others = [o for o in others if o in selected], others
            jobs.append(job)
        return jobs

    def _finish(self):
        done = 0
        for job in self._jobs_list:
            try:
                extra = job.write()
            except (ValueError, RuntimeError) as err:  # e.g. the PNG could not be written
                self.report({"ERROR"}, f"{job.obj.name}: {err}")
                continue
            report = job.report(job.result.time_s, extra)
            shown, others = job.others
            if others:
                report.update(shared_with=[o.name for o in others], data=job.obj.data.name)
            self.report({"INFO"}, summary(report) + sharing_note(report))
            for obj in shown:
                copy = shared_report(report, obj, job.obj, others)
                reports.store(obj, copy)
                self.report({"INFO"}, summary(copy) + sharing_note(copy))
            done += 1
        return {"FINISHED"} if done else {"CANCELLED"}

    def execute(self, context):
        """Object by object (out of Edit Mode, once per shared mesh: see :mod:`._common`),
        with a progress bar in the UI."""
        try:
            settings, image = self._settings(), self._image() if self.target == "IMAGE" else None
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        objects = selected_meshes(context)
        wm = context.window_manager
        use_bar = not bpy.app.background and wm is not None
        done = []

        def run(obj):
            progress = None
            if use_bar:
                def progress(f, i=len(done)):
                    wm.progress_update(int((i + f) * 100 / len(objects)))
                    return True
            done.append(obj)
            return bake_ao_report(obj, settings, self.occluders, self.collection, objects, progress,
                                  self.target, image, len(objects) > 1, self.selected_only, self.use_modifiers)

        if use_bar:
            wm.progress_begin(0, 100)
        try:
            return run_on_objects(self, objects, run, summary, active=context.view_layer.objects.active)
        finally:
            if use_bar:
                wm.progress_end()

    def invoke(self, context, event):
        # the modal bake reads now and writes later: in Edit Mode it runs at once instead
        if bpy.app.background or context.window is None or context.mode != "OBJECT":
            return self.execute(context)
        try:
            self._jobs_list = self._jobs(context)
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        if not self._jobs_list:
            return {"CANCELLED"}
        self._current = 0
        return start_modal(self, context)

    def _stop(self, context):
        stop_modal(self, context)

    def modal(self, context, event):
        if event.type == "ESC":
            for job in self._jobs_list:
                job.steps.close()
            self._stop(context)
            self.report({"WARNING"}, "Ambient occlusion bake cancelled: nothing was changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        import time

        deadline = time.perf_counter() + 0.08  # keep the UI responsive between batches
        job = self._jobs_list[self._current]
        while time.perf_counter() < deadline:
            try:
                fraction = next(job.steps)
            except StopIteration as stop:
                job.result = stop.value
                self._current += 1
                if self._current == len(self._jobs_list):
                    self._stop(context)
                    return self._finish()
                job, fraction = self._jobs_list[self._current], 0.0
            share = 100 / len(self._jobs_list)
            context.window_manager.progress_update(int((self._current + fraction) * share))
        return {"RUNNING_MODAL"}


PANEL = {
    "label": "Ambient Occlusion",
    "order": 40,
    "operators": (("advgfx.bake_ao", "Bake AO", "SHADING_RENDERED"),),
    "report_op": OP,
    "report_fields": (
        ("ao_mean", "AO mean"), ("stderr_mean", "Std. error mean"), ("stderr_max", "Std. error max"),
        ("rays", "Rays"), ("engine", "Engine"),
    ),
}


def cli_family():
    def add_arguments(parser):
        parser.add_argument("--samples", type=int, default=64, help="rays per vertex (the cap with --tolerance)")
        parser.add_argument("--tolerance", type=float, default=0.0,
                            help="adaptive: sample until each vertex's standard error is below T")
        parser.add_argument("--max-distance", type=float, default=0.0,
                            help="occluders farther than D do not count (0: no limit)")
        parser.add_argument("--target", choices=("vertex", "image"), default="vertex",
                            help="vertex: attributes ao, ao_stderr, colour ao_color; image: a PNG "
                                 "through the active UV map")
        parser.add_argument("--image-size", type=int, default=512,
                            help=f"image target: width and height in texels ({IMAGE_SIZES[0]}-{IMAGE_SIZES[1]})")
        parser.add_argument("--margin", type=int, default=8, help="image target: island margin in texels")
        parser.add_argument("--float", action="store_true",
                            help="image target: float image, saved as 16-bit PNG (default 8-bit)")
        parser.add_argument("--image-path", default="",
                            help="image target: PNG or OpenEXR (.exr) file, or directory (default: "
                                 "<object>_AO.png next to the -o output, else next to the input)")
        parser.add_argument("--no-smoothing", action="store_true",
                            help="image target: every texel from its own rays only (no neighbourhood fit)")
        parser.add_argument("--occluders", choices=("self", "scene"), default="scene",
                            help="what casts occlusion (default: every mesh of the file)")
        parser.add_argument("--seed", type=int, default=0)
        parser.add_argument("--engine", choices=("auto", "embree", "bvhtree", "numpy"), default="auto")
        parser.add_argument("--modifiers", action="store_true",
                            help="vertex target: bake the evaluated surface (modifiers, shape key mix)")

    def run(obj, args):
        settings = settings_from(args.samples, args.tolerance, args.max_distance, args.seed, args.engine)
        marks = []

        def progress(fraction):  # one line per 10 % on stderr
            tenth = int(fraction * 10)
            if tenth > len(marks):
                marks.extend([None] * (tenth - len(marks)))
                print(f"bake-ao: {obj.name} {tenth * 10}%", file=sys.stderr, flush=True)
            return True

        image = None
        if args.target == "image":
            path = args.image_path
            if not path:  # next to what the user gets back: the output file, else the input
                from pathlib import Path

                path = str(Path(args.output or args.inputs[0]).resolve().parent) + os.sep
            image = ImageSettings(size=args.image_size, margin=args.margin, float_buffer=args.float,
                                  path=path, smoothing=not args.no_smoothing).validate()
        return bake_ao_report(obj, settings, args.occluders.upper(), progress=progress,
                              target=args.target.upper(), image=image, use_modifiers=args.modifiers)

    return ("bake-ao", "bake ambient occlusion per vertex (ao, ao_stderr, ao_color) or into a UV image",
            add_arguments, run)


def demo(objects):
    meshes = [o for o in objects if o.type == "MESH"]
    settings = settings_from(samples=32, seed=0)
    return [bake_ao_report(obj, settings, "SELECTED", selected=meshes) for obj in meshes]


classes = (ADVGFX_OT_bake_ao,)
register, unregister = bpy.utils.register_classes_factory(classes)
