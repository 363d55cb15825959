"""``advgfx.bake_radiosity``: global illumination (radiosity with colour bleeding) of the selected meshes.

The selected meshes are the receivers; every other visible mesh of the scene takes part as a
reflector (solved, not written) or an occluder (absorbs, still emits), as chosen. Light comes
from emissive materials (Principled BSDF Emission, Emission shader) and the scene's point,
spot, sun and area lights; the world is black. The outgoing radiance (scene-linear RGB, what
Cycles bakes as Combined for a diffuse surface) goes to the colour attribute ``radiosity``
(point domain, active and rendered) with ``radiosity_stderr``, or with target IMAGE to a float
image ``<object>_radiosity`` through the UV map (islands dilated as the AO bake's), saved as
OpenEXR next to the .blend (packed when never saved). In the UI the bake is modal with a
progress bar; Esc cancels and writes nothing (everything is computed first).
"""

from __future__ import annotations

import os
import sys
import uuid

import bpy
import numpy as np

from ..addon import bridge, bridge_shading, reports
from ..addon.geometry.mesh.arrays import Attribute
from ..addon.geometry.occlusion.ao import drive
from ..addon.geometry.occlusion.texels import dilate
from ..addon.geometry.radiosity.bake import RadiositySettings
from ..addon.geometry.radiosity.scene import Surface, SurfaceMaterial, scene_steps
from ._common import (check_editable, data_groups, data_users, poll_selected_meshes, run_on_objects,
                      selected_meshes, shared_report, sharing_note, start_modal, stop_modal)

OP = "bake_radiosity"
RUN_KEY = "_advgfx_radiosity_run"  # CLI: which solve an object was baked in
TARGETS = (("VERTEX", "Vertex", "Colour attributes radiosity and radiosity_stderr"),
           ("IMAGE", "Image", "A float image through the active UV map, saved as OpenEXR"))
OTHERS = (("REFLECTORS", "Reflectors", "The other visible meshes reflect and emit light"),
          ("OCCLUDERS", "Occluders", "The other visible meshes only block (and emit) light"),
          ("NONE", "None", "Only the selected meshes"))


def _surface(obj, role, depsgraph, evaluated):
    """``(Surface, counts, unsupported material names)`` of ``obj`` in world space, or the
    reason (a str naming the object) why it cannot take part: no faces (a receiver; another
    faceless mesh is None, it takes part in nothing), or what :meth:`MeshArrays.validate` refuses
    (NaN or infinite coordinates...)."""
    # the surface alone: not the colour attributes (its own earlier bakes), keys or flags
    arrays = bridge.read_object(obj, evaluated=evaluated, depsgraph=depsgraph, only=("material_index", "sharp_face"))
    if arrays.n_faces == 0:
        return f"mesh '{obj.name}' has no faces: radiosity needs surfaces" if role == "RECEIVER" else None
    try:
        arrays.validate()
    except ValueError as err:
        return f"{'the evaluated ' if evaluated else ''}{err}"
    M = np.array(obj.matrix_world, dtype=np.float64)
    if abs(np.linalg.det(M[:3, :3])) < 1e-300:
        raise ValueError(f"'{obj.name}': its transform is degenerate (zero scale on some axis)")
    mats = bridge_shading.read_materials(obj)
    uv_name = next((m.uv_name for m in mats if m.uv_name), None) or arrays.active_uv
    uv = arrays.attributes[uv_name].values if uv_name in arrays.attributes else None
    mi = arrays.attributes.get("material_index")
    sharp = arrays.attributes.get("sharp_face")
    return Surface(V=arrays.positions @ M[:3, :3].T + M[:3, 3], offsets=arrays.offsets, corners=arrays.corners,
                   material_index=mi.values.astype(np.int64) if mi is not None else np.zeros(arrays.n_faces,
                                                                                              np.int64),
                   materials=[SurfaceMaterial(m.rho, m.emission, m.texture) for m in mats], uv=uv, role=role,
                   name=obj.name, sharp_faces=None if sharp is None else sharp.values.astype(bool)), (
        arrays.n_verts, len(arrays.edges), arrays.n_faces), [m.name for m in mats if not m.supported]


def receivers_of(objects, active=None):
    """``(receivers, refused)``: one receiver per mesh data block among ``objects`` (linked
    duplicates share one bake, by the active object if it is one of them), and ``[(obj,
    ValueError)]`` for those whose data comes from a library (they still take part as others)."""
    receivers, refused = [], []
    for obj, _others in data_groups(objects, active):
        try:
            check_editable(obj)
        except ValueError as err:
            refused.append((obj, err))
            continue
        receivers.append(obj)
    return receivers, refused


class _Job:
    """The whole scene's bake (one solve for all receivers): steps, then ``write()``.

    Objects sharing a receiver's mesh (linked duplicates) are solved where they stand as
    reflectors (whatever ``others`` says: the light they bounce is there) and not written: the
    shared mesh holds the receiver's bake. ``use_modifiers`` bakes the receivers' evaluated
    surfaces (modifiers, shape key mix) into their vertices, which needs modifiers that keep
    the vertices (the image target always bakes the evaluated mesh)."""

    def __init__(self, receivers, settings, others="REFLECTORS", target="VERTEX", image_size=512, margin=8,
                 image_dir=None, scene=None, use_modifiers=False):
        scene = scene or bpy.context.scene
        depsgraph = bpy.context.evaluated_depsgraph_get()
        self.receivers, self.target, self.margin, self.image_dir = [], target, int(margin), image_dir
        self.counts, self.unsupported, self.left_out, surfaces = {}, set(), {}, []
        evaluated = target == "IMAGE" or use_modifiers
        for obj in receivers:
            got = _surface(obj, "RECEIVER", depsgraph, evaluated=evaluated)
            if isinstance(got, str):
                raise ValueError(got)
            if target == "VERTEX" and got[1][0] != len(obj.data.vertices):
                raise ValueError(f"the modifiers of '{obj.name}' change its vertex count ({len(obj.data.vertices)} "
                                 f"-> {got[1][0]}), so its vertices cannot hold the radiosity of the evaluated mesh: "
                                 "apply them, bake without modifiers, or bake to an image (target IMAGE)")
            surfaces.append(got[0])
            self.receivers.append(obj)
            self.counts[obj.name] = got[1]
            self.unsupported.update(got[2])
        role = {"REFLECTORS": "REFLECTOR", "OCCLUDERS": "OCCLUDER"}.get(others)
        for obj in scene.objects:
            if obj.type != "MESH" or not obj.visible_get() or obj in receivers:
                continue
            duplicate = any(obj.data == r.data for r in receivers)
            if duplicate or role is not None:
                got = _surface(obj, "REFLECTOR" if duplicate else role, depsgraph, evaluated=True)
                if isinstance(got, str):   # left out, and the reports say so
                    self.left_out[obj.name] = got
                elif got is not None:
                    surfaces.append(got[0])
                    self.unsupported.update(got[2])
        if target == "IMAGE" and not 1 <= int(image_size) <= 16384:
            raise ValueError(f"image size must be 1 to 16384 texels (got {image_size})")
        self.settings, self.use_modifiers = settings.validate(), bool(use_modifiers)
        self.steps = scene_steps(surfaces, self.settings, bridge_shading.read_lights(scene), target, int(image_size))
        self.result = None

    def write(self):
        """Store every receiver's output; returns one report per receiver."""
        result, outputs = self.result
        out = []
        solved = result.summary()  # the scene's figures, the same in every receiver's report
        for obj, (L, err, texels, smoothed) in zip(self.receivers, outputs):
            extra = self._write_vertex(obj, L, err) if texels is None else self._write_image(obj, L, err, texels)
            # points (vertices or texels) where some channel took its neighbours' fit
            extra[f"{'vertices' if texels is None else 'texels'}_smoothed"] = (
                0 if smoothed is None else int(smoothed.any(axis=1).sum()))
            report = reports.base_report(OP, obj.name, self.counts[obj.name], result.time_s)
            report.update(solved)
            report.update({"target": self.target.lower(), "samples": self.settings.samples,
                           "patch_samples": self.settings.patch_rays(),
                           "use_modifiers": self.use_modifiers,
                           "patch_size": self.settings.patch_size, "tolerance": self.settings.tolerance,
                           "smoothing": self.settings.smoothing,
                           "receivers": len(self.receivers), "unsupported_materials": sorted(self.unsupported),
                           "left_out": dict(self.left_out),
                           "object_stderr_mean": float(err.mean()), "object_radiance_mean": float(L.mean())})
            report.update(extra)
            reports.store(obj, report)
            out.append(report)
        return out

    @staticmethod
    def _write_vertex(obj, L, err):
        rgba = lambda X: np.concatenate([X, np.ones((len(X), 1))], axis=1)  # noqa: E731
        bridge.set_attributes(obj.data, {"radiosity": Attribute("POINT", "FLOAT_COLOR", rgba(L)),
                                         "radiosity_stderr": Attribute("POINT", "FLOAT_COLOR", rgba(err))},
                              colors=("radiosity", "radiosity_stderr"), active_color="radiosity")
        return {}

    def _write_image(self, obj, L, err, texels):
        covered = texels.mask()
        values, filled = dilate(texels.image(np.concatenate([L, err], axis=1)), covered, self.margin)
        extra = {"texels": int(covered.sum()), "texels_margin": int((filled & ~covered).sum()),
                 "image_size": texels.size}
        for suffix, cols in (("radiosity", slice(0, 3)), ("radiosity_stderr", slice(3, 6))):
            pixels = np.ones(values.shape[:2] + (4,), dtype=np.float32)
            pixels[..., :3] = np.where(filled[..., None], values[..., cols], 0.0)
            img = bridge.write_image(f"{obj.name}_{suffix}", pixels, float_buffer=True,
                                     colorspace="Linear Rec.709")
            folder = self.image_dir or (os.path.dirname(bpy.path.abspath("//")) if bpy.data.filepath else None)
            if folder:
                path = os.path.join(folder, bpy.path.clean_name(img.name) + ".exr")
                img.filepath_raw, img.file_format = path, "OPEN_EXR"
                img.save()
            else:
                img.pack()
                path = None
            extra[f"{suffix}_image"] = img.name
            extra[f"{suffix}_path"] = path
        return extra


def settings_from(samples=64, patch_size=0.0, tolerance=1e-4, max_iterations=1000, bounces=0, seed=0,
                  engine="auto", two_sided=True, patch_samples=0, smoothing=True):
    return RadiositySettings(patch_size=float(patch_size), samples=int(samples), tolerance=float(tolerance),
                             max_iterations=int(max_iterations), bounces=int(bounces), seed=int(seed),
                             engine=engine, two_sided=bool(two_sided), patch_samples=int(patch_samples),
                             smoothing=bool(smoothing)).validate()


def bake_radiosity_reports(receivers, settings=None, others="REFLECTORS", target="VERTEX", image_size=512,
                           margin=8, image_dir=None, progress=None, use_modifiers=False):
    """Bake the scene once for all ``receivers`` (compute first, write last); one report each.

    ``progress(fraction) -> False`` stops the bake (BakeCancelled; nothing is written).
    """
    job = _Job(receivers, settings or RadiositySettings(), others, target, image_size, margin, image_dir,
               use_modifiers=use_modifiers)
    job.result = drive(job.steps, progress)
    return job.write()


def summary(report):
    lost = report["lost_on_backs"] / report["emitted"] if report["emitted"] > 0 else 0.0
    backs = (f", {report['back_patches']:,} of them back sides" if report.get("back_patches") else "")
    kind = "vertices" if "vertices_smoothed" in report else "texels"
    smoothed = (f", {report[kind + '_smoothed']:,} {kind} smoothed" if report.get("smoothing") else "")
    warn = (f"; {lost:.0%} of the light met back faces that are not solved (two-sided off, or "
            f"reached only by back sides): they are black there, Cycles shades them" if lost > 0.01 else "")
    return (f"{report['object']}: radiance mean {report['object_radiance_mean']:.4g} (stderr "
            f"{report['object_stderr_mean']:.2g}), {report['patches']:,} patches{backs}, {report['rays']:,} rays, "
            f"{report['iterations']} iterations, residual {report['residual']:.1e}, energy balance "
            f"{report['energy_balance']:.1e} ({report['engine']}){smoothed}, {reports.format_time(report['time_s'])}{warn}"
            f"{left_out_note(report)}")


def left_out_note(report):
    """The summary's tail naming the scene's meshes that were left out of the bake, and why."""
    left = report.get("left_out") or {}
    return f"; left out: {'; '.join(left.values())}" if left else ""


class ADVGFX_OT_bake_radiosity(bpy.types.Operator):
    """Bake global illumination (radiosity with colour bleeding) of the selected meshes into the
    colour attribute radiosity or an image through the UV map (Esc cancels)"""

    bl_idname = "advgfx.bake_radiosity"
    bl_label = "Bake Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    target: bpy.props.EnumProperty(name="Target", items=TARGETS, default="VERTEX")
    patch_size: bpy.props.FloatProperty(name="Patch Size", default=0.0, min=0.0, subtype="DISTANCE",
                                        description="Largest patch edge (0: the faces as they are)")
    samples: bpy.props.IntProperty(name="Samples", default=64, min=1, soft_max=4096,
                                   description="Rays per vertex or texel (the final gather)")
    patch_samples: bpy.props.IntProperty(name="Patch Samples", default=0, min=0, soft_max=4096,
                                         description="Rays per patch (form factors); 0: a quarter of the "
                                                     "samples, at least 8")
    tolerance: bpy.props.FloatProperty(name="Tolerance", default=1e-4, min=0.0, precision=6,
                                       description="Stop when the unshot power is below this share of the emitted")
    max_iterations: bpy.props.IntProperty(name="Max Iterations", default=1000, min=1)
    bounces: bpy.props.IntProperty(name="Bounces", default=0, min=0,
                                   description="Indirect bounces at most (0: until the tolerance)")
    others: bpy.props.EnumProperty(name="Other Meshes", items=OTHERS, default="REFLECTORS")
    image_size: bpy.props.IntProperty(name="Image Size", default=512, soft_min=16, soft_max=8192)
    margin: bpy.props.IntProperty(name="Margin", default=8, min=0, soft_max=64, subtype="PIXEL")
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)
    two_sided: bpy.props.BoolProperty(name="Two-Sided", default=True,
                                      description="Solve the back sides the light reaches (as Cycles shades both "
                                                  "sides); off: they are black and their light is reported lost")
    smoothing: bpy.props.BoolProperty(
        name="Smoothing", default=True,
        description="Each vertex (texel) from a local quadratic fit of its neighbours on the same sheet (2 face "
                    "rings; a 7 x 7 window of the same UV patch) where that has less noise and the residuals pass a "
                    "chi-square check (shadow edges and corners keep their own values); off: each on its own rays")
    use_modifiers: bpy.props.BoolProperty(
        name="With Modifiers", default=False,
        description="Bake the receivers' evaluated surfaces (modifiers, shape key mix) into their vertices; "
                    "needs modifiers that keep the vertex count (Vertex target; the image target always does)")

    poll = classmethod(poll_selected_meshes)

    def _settings(self):
        return settings_from(self.samples, self.patch_size, self.tolerance, self.max_iterations, self.bounces,
                             self.seed, two_sided=self.two_sided, patch_samples=self.patch_samples,
                             smoothing=self.smoothing)

    def _job(self, context, receivers):
        return _Job(receivers, self._settings(), self.others, self.target, self.image_size, self.margin,
                    use_modifiers=self.use_modifiers and self.target == "VERTEX")

    def _finish(self):
        """Write the modal bake; linked duplicates get the report of the object baked for them."""
        try:
            written = self._job_obj.write()
        except (ValueError, RuntimeError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        for obj, report in zip(self._job_obj.receivers, written):
            others = [o for o in data_users(obj.data) if o != obj]
            if others:
                report.update(shared_with=[o.name for o in others], data=obj.data.name)
            for shown in [obj] + [o for o in others if o in self._selected]:
                copy = report if shown == obj else shared_report(report, shown, obj, others)
                reports.store(shown, copy)
                self.report({"INFO"}, summary(copy) + sharing_note(copy))
        return {"FINISHED"}

    def execute(self, context):
        """One solve for every receiver, out of Edit Mode, once per shared mesh, library data
        refused (see :mod:`._common`); each receiver's report (a copy for its duplicates)."""
        try:
            self._settings()
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        objects, active = selected_meshes(context), context.view_layer.objects.active
        baked = {}

        def run(obj):
            if not baked:
                try:  # refused (library) receivers are reported by run_on_objects before they run
                    job = self._job(context, receivers_of(objects, active)[0])
                    job.result = drive(job.steps)
                    baked.update((r["object"], r) for r in job.write())
                except ValueError as err:
                    baked["error"] = err
            if "error" in baked:
                raise baked["error"]  # nothing was written: the solve failed for every receiver
            return baked[obj.name]

        return run_on_objects(self, objects, run, summary, active=active)

    def invoke(self, context, event):
        # the modal bake reads now and writes later: in Edit Mode it runs at once instead
        if bpy.app.background or context.window is None or context.mode != "OBJECT":
            return self.execute(context)
        self._selected = selected_meshes(context)
        receivers, refused = receivers_of(self._selected, context.view_layer.objects.active)
        for obj, err in refused:
            self.report({"ERROR"}, str(err))
        try:
            if not receivers:
                return {"CANCELLED"}
            self._job_obj = self._job(context, receivers)
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        return start_modal(self, context)

    def _stop(self, context):
        stop_modal(self, context)

    def modal(self, context, event):
        if event.type == "ESC":
            self._job_obj.steps.close()
            self._stop(context)
            self.report({"WARNING"}, "Radiosity bake cancelled: nothing was changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            fraction = next(self._job_obj.steps)
        except StopIteration as stop:
            self._job_obj.result = stop.value
            self._stop(context)
            return self._finish()
        except ValueError as err:
            self._stop(context)
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        context.window_manager.progress_update(int(100 * fraction))
        return {"RUNNING_MODAL"}


PANEL = {
    "label": "Radiosity",
    "order": 45,
    "operators": (("advgfx.bake_radiosity", "Bake Radiosity", "LIGHT_SUN"),),
    "report_op": OP,
    "report_fields": (("patches", "Patches"), ("back_patches", "Back patches"), ("rays", "Rays"), ("iterations", "Iterations"),
                      ("residual", "Residual"), ("energy_balance", "Energy balance"),
                      ("stderr_mean", "Std. error mean"), ("vertices_smoothed", "Vertices smoothed"),
                      ("texels_smoothed", "Texels smoothed"), ("engine", "Engine")),
}


def cli_family():
    def add_arguments(parser):
        parser.add_argument("--target", choices=("vertex", "image"), default="vertex")
        parser.add_argument("--patch-size", type=float, default=0.0, help="largest patch edge (0: the faces)")
        parser.add_argument("--samples", type=int, default=64, help="rays per output point (the final gather)")
        parser.add_argument("--patch-samples", type=int, default=0,
                            help="rays per patch (0: a quarter of --samples, at least 8)")
        parser.add_argument("--tolerance", type=float, default=1e-4, help="residual (unshot / emitted) to stop at")
        parser.add_argument("--max-iterations", type=int, default=1000)
        parser.add_argument("--bounces", type=int, default=0, help="indirect bounces at most (0: no limit)")
        parser.add_argument("--image-size", type=int, default=512, help="image target: texels per side")
        parser.add_argument("--margin", type=int, default=8, help="image target: island margin in texels")
        parser.add_argument("--others", choices=("reflectors", "occluders", "none"), default="reflectors",
                            help="what the meshes not baked (with --object) are")
        parser.add_argument("--seed", type=int, default=0)
        parser.add_argument("--engine", choices=("auto", "embree", "bvhtree", "numpy"), default="auto")
        parser.add_argument("--one-sided", action="store_true",
                            help="do not solve back sides (their light is reported as lost_on_backs)")
        parser.add_argument("--modifiers", action="store_true",
                            help="vertex target: bake the evaluated surface (modifiers, shape key mix)")
        parser.add_argument("--no-smoothing", action="store_true",
                            help="each vertex or texel on its own rays (no fit of its neighbours)")

    done = {}

    def run(obj, args):
        # one solve per input file for every mesh the CLI bakes; each object writes its share
        # (the objects of a solve carry its id: a new input's objects never match an old one)
        key = obj.get(RUN_KEY)
        if key not in done:
            names = [args.object] if args.object else None
            # one receiver per mesh, the first by name as each_report runs them (linked duplicates
            # share its bake)
            receivers = receivers_of(sorted((o for o in bpy.context.scene.objects if o.type == "MESH"
                                             and (names is None or o.name in names)), key=lambda o: o.name))[0]
            marks = []

            def progress(fraction):
                if int(fraction * 10) > len(marks):
                    marks.append(None)
                    print(f"bake-radiosity: {int(fraction * 100)}%", file=sys.stderr, flush=True)
                return True

            from pathlib import Path

            folder = str(Path(args.output or args.inputs[0]).resolve().parent)
            settings = settings_from(args.samples, args.patch_size, args.tolerance, args.max_iterations,
                                     args.bounces, args.seed, args.engine, not args.one_sided, args.patch_samples,
                                     not args.no_smoothing)
            done.clear()
            key = uuid.uuid4().hex
            done[key] = {r["object"]: r for r in bake_radiosity_reports(
                receivers, settings, args.others.upper(), args.target.upper(), args.image_size, args.margin,
                folder, progress, args.modifiers)}
            for o in receivers:
                o[RUN_KEY] = key
        report = done[key][obj.name]
        del obj[RUN_KEY]
        return report

    return ("bake-radiosity", "bake global illumination (radiosity) into the colour attribute radiosity or an image",
            add_arguments, run)


def demo(objects):
    """A small bake of the demo objects under the scene's sun (16 rays; the other meshes, the
    fractured torus, reflect): each gets the colour attribute ``radiosity``, while the active
    and rendered colour attribute stays the one the demo picture shows (the AO bake's)."""
    meshes = [o for o in objects if o.type == "MESH"]
    if not meshes:
        return []
    shown = {o.data.name: (o.data.color_attributes.active_color_name, o.data.color_attributes.render_color_index)
             for o in meshes}
    reports = bake_radiosity_reports(meshes, settings_from(samples=16, seed=0))
    for o in meshes:
        name, render = shown[o.data.name]
        colours = o.data.color_attributes
        if name and name in colours:
            colours.active_color_name = name
            colours.render_color_index = render
    return reports


classes = (ADVGFX_OT_bake_radiosity,)
register, unregister = bpy.utils.register_classes_factory(classes)
