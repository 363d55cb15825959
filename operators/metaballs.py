"""``advgfx.polygonize``: metaballs (or point sources) -> a watertight mesh with error figures."""

from __future__ import annotations

import bpy
import numpy as np

from ..addon import bridge, bridge_meta, reports
from ..addon.geometry.implicit.forces import FORCES
from ..addon.geometry.implicit.metaballs import metaball_field
from ..addon.geometry.mesh.arrays import MeshArrays
from ..addon.geometry.implicit.polygonize import polygonize
from ..addon.geometry.mesh.topology import Topology
from ._common import editable_collection, run_on_objects

OP = "polygonize"
SOURCE_TYPES = ("META", "POINTCLOUD")
CLI_OBJECT_TYPES = ("META",)


def _is_family_member(obj):
    """A metaball ``Name.001`` whose basis ``Name`` exists: Blender polygonizes it with the basis."""
    base = bridge_meta._base_name(obj.name)
    return base != obj.name and base in bpy.data.objects and bpy.data.objects[base].type == "META"


def field_of(obj, force="blender", stiffness=2.0, threshold=0.6, radius=1.0,
             radius_attribute="radius"):
    """The implicit field of a metaball (its family included) or of a point source object.

    Returns ``(field, default_cell_size)``; the cell size is the metaball's viewport resolution.
    """
    if obj.type == "META":
        src = bridge_meta.read_metaball(obj)
        resolution = src.pop("resolution")
        src.pop("render_resolution")
        return metaball_field(force=force, **src), resolution
    centers, radii = bridge_meta.read_point_sources(obj, radius_attribute, radius)
    return metaball_field(centers, radius=radii, stiffness=stiffness, threshold=threshold,
                          force=force), None


def polygonize_report(obj, force="blender", resolution=None, target_error=None, adaptive=True,
                      newton_steps=2, collection=None, **point_options):
    """Polygonize ``obj``'s field into a new mesh object next to it; return the report dict.

    Parameters
    ----------
    obj : metaball, point cloud or mesh object (vertices as point sources)
    force : {'blender', 'blinn', 'metaball', 'soft'}
        'blender' reproduces Blender's own metaball field.
    resolution : float, optional
        Cell size in the object's space (default: the metaball's viewport resolution).
    target_error : float, optional
        The largest distance of the mesh from the surface relative to the bounding-box
        diagonal: adaptive refinement of a base mesh (at ``resolution`` when given, else the
        kernel's base cell) until the measured maximum meets it (``polygonize``'s
        ``target_error``); the report adds ``splits``, ``refined_faces``, ``refine_rounds``,
        ``refine_capped`` (why it stopped short, else None) and ``base_vertices``.

    Raises
    ------
    ValueError
        Bad input (NaN transforms, zero radius, threshold <= 0) or an empty result; nothing is
        created then.
    """
    with reports.stopwatch() as elapsed:
        field, default_cell = field_of(obj, force, **point_options)
        cell = resolution or (None if target_error else default_cell)
        # the polygonizer's meshes are closed and oriented: verified in linear time (the general
        # topology, three times over, took 3-4x the polygonization; with two threads beside
        # the distance measurement); else the general one
        result = polygonize(field, cell, target_error=target_error or None, adaptive=adaptive,
                            newton_steps=newton_steps, topology=True)
        topo = result.closed_topology()
        arrays = MeshArrays(result.positions, result.offsets, result.corners,
                            name=f"{obj.name}_polygonized",
                            edges=None if topo is None else topo.edges,
                            corner_edge=None if topo is None else topo.corner_edge)
        if topo is None:
            topo = Topology(arrays.n_verts, arrays.offsets, arrays.corners)
        out = bridge.new_object(arrays, name=arrays.name, like=obj, corner_edge=arrays.corner_edge,
                                collection=collection or editable_collection(obj))
    report = reports.base_report(OP, obj.name, (arrays.n_verts, topo.n_edges, arrays.n_faces),
                                 elapsed())
    # Blender's metaball family: 'Name.001' (a linked duplicate too) is polygonized with 'Name'
    family = sorted(o.name for o in bpy.data.objects if obj.type == "META" and o != obj and o.type == "META"
                    and bridge_meta._base_name(o.name) == obj.name)
    report.update(
        output_object=out.name, family=family, force=force, cell_size=result.cell_size,
        adaptive=bool(adaptive), newton_steps=int(newton_steps),
        # the distance of the faces from the surface (between vertices); the vertex residual
        # on its own
        surface_error_max=result.error["max"], surface_error_mean=result.error["mean"],
        surface_error_max_abs=result.error["max_abs"],
        surface_error_mean_abs=result.error["mean_abs"],
        surface_error_samples=result.error["samples"],
        surface_error_unbracketed=result.error["unbracketed"],
        vertex_error_max=result.vertex_error["max"],
        vertex_error_max_abs=result.vertex_error["max_abs"],
        target_error=float(target_error) if target_error else None,
        measure_time_s=round(result.measure_time_s, 6), cells=result.cells, flips=result.flips,
        # narrow critical points of the field the uniform lattice got wrong, laid through
        critical_points=int(result.critical_points),
        components=int(topo.n_components), manifold=bool(topo.is_manifold),
        oriented=bool(topo.is_oriented),
        closed=bool(getattr(topo, "is_closed", False) or not topo.boundary_edge_mask.any()),
        polygonize_time_s=round(result.time_s, 6))
    if result.refine:  # target_error: the adaptive refinement of the base mesh
        r = result.refine
        report.update(splits=int(r["splits"]), refined_faces=int(r["refined_faces"]),
                      refine_rounds=int(r["rounds"]), refine_capped=r["capped"],
                      base_vertices=int(r["base_vertices"]), bases=int(r["bases"]))
    reports.store(obj, report)
    reports.store(out, report)
    return report


def summary(report):
    return (f"{report['object']} -> {report['output_object']}: V{report['V']} F{report['F']}, "
            f"{report['components']} components, euler {report['euler']}, "
            f"{'closed manifold' if report['closed'] and report['manifold'] else 'NOT closed manifold'}, "
            f"distance from the surface max {report['surface_error_max']:.2e} mean "
            f"{report['surface_error_mean']:.2e} (of the diagonal), {report['cells']} cells, "
            + (f"{report['splits']} splits{' (capped: ' + report['refine_capped'] + ')' if report['refine_capped'] else ''}, "
               if "splits" in report else "")
            + f"{reports.format_time(report['time_s'])}")


_FORCE_ITEMS = (
    ("blender", "Blender", "Blender's own metaball field (1 - r^2/R^2)^3, to compare with its mesh"),
    ("blinn", "Blinn blobby", "Blinn's blobby molecules exp(-3 r^2/R^2), truncated at 1e-6"),
    ("metaball", "Metaball", "Blinn's piecewise quadratic metaballs (Nishimura et al.)"),
    ("soft", "Soft objects", "Wyvill's soft objects"),
)
assert tuple(i[0] for i in _FORCE_ITEMS) == FORCES


def _sources(context, source, use_mesh_points):
    if source:
        obj = bpy.data.objects.get(source)
        return [obj] if obj is not None else []
    types = SOURCE_TYPES + (("MESH",) if use_mesh_points else ())
    return [o for o in context.selected_objects if o.type in types and not
            (o.type == "META" and _is_family_member(o))]


class ADVGFX_OT_polygonize(bpy.types.Operator):
    """Polygonize the selected metaballs (or point clouds) into new closed, oriented meshes,
    reporting the surface error against the run time"""

    bl_idname = "advgfx.polygonize"
    bl_label = "Polygonize"
    bl_options = {"REGISTER", "UNDO"}

    source: bpy.props.StringProperty(
        name="Source", default="",
        description="Object to polygonize (default: the selected metaballs and point clouds)")
    force: bpy.props.EnumProperty(name="Force", items=_FORCE_ITEMS, default="blender",
                                  description="Force function of the sources")
    resolution: bpy.props.FloatProperty(
        name="Resolution", default=0.0, min=0.0, precision=4,
        description="Cell size in object space (0: the metaball's viewport resolution)")
    target_error: bpy.props.FloatProperty(
        name="Target Error", default=0.0, min=0.0, precision=8,
        description="Largest distance of the mesh from the surface relative to the "
                    "bounding-box diagonal, measured: the mesh is refined where it is farther "
                    "(the resolution, when set, is the base mesh's; 0: off)")
    adaptive: bpy.props.BoolProperty(
        name="Adaptive", default=True,
        description="Octree that only subdivides cells the surface can cross")
    newton_steps: bpy.props.IntProperty(
        name="Newton Steps", default=2, min=0, max=10,
        description="Newton steps per vertex onto the true surface")
    use_mesh_points: bpy.props.BoolProperty(
        name="Mesh Vertices as Sources", default=False,
        description="Also polygonize selected meshes, one ball per vertex")
    point_radius: bpy.props.FloatProperty(
        name="Point Radius", default=1.0, min=1e-9,
        description="Radius of point sources without a 'radius' attribute")

    @classmethod
    def poll(cls, context):
        if not any(o.type in SOURCE_TYPES for o in context.selected_objects):
            cls.poll_message_set("Select a metaball or point cloud object")
            return False
        return True

    def execute(self, context):
        objects = _sources(context, self.source, self.use_mesh_points)
        if not objects:
            self.report({"ERROR"}, "No metaball, point cloud or mesh to polygonize")
            return {"CANCELLED"}
        def run(obj):
            return polygonize_report(obj, self.force, self.resolution or None, self.target_error or None,
                                     self.adaptive, self.newton_steps, radius=self.point_radius)

        # the source is only read; every object gives its own mesh where it stands
        return run_on_objects(self, objects, run, summary, writes=False, shared=False)


PANEL = {
    "label": "Metaballs / Implicit Surfaces",
    "order": 60,
    "operators": (("advgfx.polygonize", "Polygonize", "META_BALL"),
                  ("advgfx.add_node_group", "Live Node Group (modifier)", "NODETREE", {"group": "BLOBS"})),
    "report_op": OP,
    "report_fields": (
        ("surface_error_max", "Distance max (rel.)"), ("surface_error_mean", "Distance mean (rel.)"),
        ("surface_error_max_abs", "Distance max"), ("surface_error_mean_abs", "Distance mean"),
        ("vertex_error_max", "Vertex residual (rel.)"), ("time_s", "Time (s)"),
        ("polygonize_time_s", "Polygonize time (s)"), ("measure_time_s", "Measure time (s)"),
        ("cells", "Cells"), ("target_error", "Target error"), ("splits", "Splits"),
        ("refine_capped", "Refinement capped"), ("components", "Components"),
        ("manifold", "Manifold"), ("cell_size", "Cell size"),
    ),
}


def cli_family():
    def add_arguments(parser):
        group = parser.add_mutually_exclusive_group()
        group.add_argument("--resolution", type=float,
                           help="cell size in object space (default: the metaball's resolution)")
        group.add_argument("--target-error", type=float,
                           help="largest distance of the mesh from the surface, relative to the "
                                "bounding-box diagonal (measured; the base mesh is refined "
                                "adaptively until met)")
        parser.add_argument("--force", choices=FORCES, default="blender",
                            help="force function (default: blender, Blender's own field)")
        parser.add_argument("--uniform", action="store_true",
                            help="uniform grid instead of the adaptive octree")
        parser.add_argument("--newton-steps", type=int, default=2,
                            help="Newton steps per vertex onto the surface (default 2)")

    def run(obj, args):
        if _is_family_member(obj):
            report = reports.base_report(OP, obj.name, (0, 0, 0), 0.0)
            report["part_of"] = bridge_meta._base_name(obj.name)
            return report
        return polygonize_report(obj, args.force, args.resolution, args.target_error,
                                 not args.uniform, args.newton_steps)

    run.each_options = lambda args: {"writes": False, "shared": False}

    return "metaballs", "metaballs -> closed meshes with surface error figures", add_arguments, run


def demo(objects):
    """Add a small metaball (a ring of balls and a capsule) above the demo row; polygonize it."""
    mb = bpy.data.metaballs.new("DemoMetaballs")
    mb.resolution = 0.1
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    for a in angles:
        el = mb.elements.new()
        el.co = (1.2 * np.cos(a), 1.2 * np.sin(a), 0.0)
        el.radius = 0.7
    cap = mb.elements.new(type="CAPSULE")
    cap.size_x, cap.radius = 1.0, 0.6
    obj = bpy.data.objects.new("DemoMetaballs", mb)
    obj.location = (0.0, 3.5, 1.0)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()
    report = polygonize_report(obj, resolution=0.1, newton_steps=2)
    obj.hide_render = True  # the polygonized mesh stands in its place
    return [report]


classes = (ADVGFX_OT_polygonize,)
register, unregister = bpy.utils.register_classes_factory(classes)
