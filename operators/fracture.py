"""``advgfx.voronoi_fracture``: exact Voronoi fracture of a closed mesh into closed shards.

The kernel (:mod:`addon.geometry.fracture.voronoi`) computes the cells and intersects them with the mesh
in float64 with ``manifold3d``; this layer only picks the seeds, writes one object per shard in
a new collection (origin at the shard's centre of mass, the source's materials plus an interior
material on the cut faces) and hides the original. Nothing is written before the computation
has succeeded.
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from ..addon import bridge, reports
from ..addon.geometry import fracture as voronoi
from ..addon.geometry.fracture import cells as _cells
from ._common import editable_collection, is_editable, poll_selected_meshes, run_on_objects, selected_meshes

OP = "fracture"
INTERIOR = "Fracture Interior"


def _seeds(obj, arrays, triangles, source, count, seed, source_object=None, center=None,
           radius=0.5, falloff=2.0):
    """Seed points in ``obj``'s local space."""
    V = arrays.positions
    if source == "RANDOM":
        return voronoi.random_seeds(V, triangles, count, seed=seed)
    to_local = obj.matrix_world.inverted()
    if source == "CURSOR":
        c = np.array(to_local @ (center if center is not None else bpy.context.scene.cursor.location))
        return voronoi.impact_seeds(V, triangles, count, c, radius, falloff, seed=seed)
    other = bpy.data.objects.get(source_object or "")
    if other is None:
        raise ValueError(f"no seed object named '{source_object}'")
    if source == "PARTICLES":
        depsgraph = bpy.context.evaluated_depsgraph_get()
        points = []
        for system in other.evaluated_get(depsgraph).particle_systems:
            buf = np.empty(3 * len(system.particles), dtype=np.float32)
            system.particles.foreach_get("location", buf)
            points.append(buf.reshape(-1, 3).astype(np.float64))  # already in world space
        world = np.concatenate(points) if points else np.zeros((0, 3))
    else:  # OBJECT: its vertices
        if other.type != "MESH":
            raise ValueError(f"seed object '{other.name}' is not a mesh")
        world = bridge.read_object(other).positions
        M = np.array(other.matrix_world)
        world = world @ M[:3, :3].T + M[:3, 3]
    L = np.array(to_local)
    return world @ L[:3, :3].T + L[:3, 3]


def _repaired(obj, voxel_fraction=0.01):
    """``obj``'s mesh made closed by Blender's voxel remesh (UVs are lost)."""
    arrays = bridge.read_object(obj)
    diag = float(np.linalg.norm(np.ptp(arrays.positions, axis=0)))
    mod = obj.modifiers.new("advgfx_repair", "REMESH")
    try:
        mod.mode = "VOXEL"
        mod.voxel_size = max(diag * voxel_fraction, 1e-6)
        return bridge.read_object(obj, evaluated=True)
    finally:
        obj.modifiers.remove(mod)


def _interior_material(obj, name):
    """Index of the interior material among ``obj``'s slots (appended after them if new)."""
    if not name:
        return None
    names = [m.name if m else "" for m in obj.data.materials]
    if name in names:
        return names.index(name)
    return max(len(names), 1)  # slot 0 stays the outer surface's, even when it is empty


def fracture_report(obj, count=20, seed=0, source="RANDOM", source_object=None, margin=0.0,
                    interior_material=INTERIOR, split_islands=False, recursion=0, repair=False,
                    center=None, radius=0.5, falloff=2.0):
    """Fracture ``obj`` into shard objects (in a new collection) and return the report dict.

    Raises
    ------
    ValueError
        Open or non-manifold mesh (unless ``repair``), no seed inside, manifold3d missing.
    """
    if not voronoi.have_manifold():
        raise ValueError("Voronoi fracture needs the 'manifold3d' package: install it into "
                         "Blender's Python (pip install manifold3d)")
    with reports.stopwatch() as elapsed:
        arrays = bridge.read_object(obj).validate()
        repaired = False
        try:
            voronoi.check_closed(arrays.positions, arrays.offsets, arrays.corners)
        except ValueError:
            if not repair:
                raise
            arrays = _repaired(obj).validate()
            repaired = True
        tri_corner, _ = _cells._triangulate(arrays.offsets, arrays.corners)
        triangles = arrays.corners[tri_corner]
        seeds = _seeds(obj, arrays, triangles, source, count, seed, source_object, center, radius,
                       falloff)
        settings = voronoi.FractureSettings(margin=margin, split_islands=split_islands,
                                            recursion=recursion, recursion_cells=max(2, count // 4),
                                            seed=seed)
        result = voronoi.fracture(arrays.positions, arrays.offsets, arrays.corners, seeds, settings)
        interior = _interior_material(obj, interior_material)
        meshes, corner_edges = voronoi.shard_meshes(
            result.shards, arrays, result.tri_corner, result.tri_face, interior,
            [f"{obj.name}_shard_{i:03d}" for i in range(len(result.shards))], with_corner_edge=True)
        closed = int(voronoi.closed_shards(result.shards).sum())
        compute_s = elapsed()
        objects = _write(obj, result, meshes, corner_edges, interior_material, interior)
        write_s = elapsed() - compute_s
    V = sum(m.n_verts for m in meshes)
    E = sum(len(m.edges) for m in meshes)
    F = sum(m.n_faces for m in meshes)
    report = reports.base_report(OP, obj.name, (V, E, F), elapsed())
    report.update({
        "shards": len(objects), "volume": result.volume,
        "volume_error": result.volume_error, "closed_shards": closed,
        "cells": len(result.seeds), "seeds_outside": result.seeds_outside,
        "seeds_merged": result.seeds_merged, "empty_cells": result.empty_cells,
        "repaired": repaired, "collection": objects[0].users_collection[0].name if objects else "",
        "compute_s": round(compute_s, 6), "write_s": round(write_s, 6),
        "interior_cells": result.interior_cells,
    })
    report.update({k: round(v, 6) for k, v in result.timings.items()})
    reports.store(obj, report)
    return report


def _write(obj, result, meshes, corner_edges, interior_name, interior_index):
    """The shard objects in a new collection beside the original (in its first collection this
    file can change, else the scene's), which is hidden in the view layer, and in renders when
    the object is this file's (a linked object's setting is the library's: written here it would
    be lost on saving).

    One mesh per shard (bulk ``foreach_set`` of precomputed arrays, no per-vertex Python)."""
    collection = bpy.data.collections.new(f"{obj.name}_shards")
    (editable_collection(obj) or bpy.context.scene.collection).children.link(collection)
    material = None
    if interior_index is not None and interior_index >= len(obj.data.materials):
        material = bpy.data.materials.get(interior_name) or bpy.data.materials.new(interior_name)
        material.diffuse_color = (0.8, 0.25, 0.15, 1.0)
    objects = []
    for shard, arrays, corner_edge in zip(result.shards, meshes, corner_edges):
        new = bridge.new_object(arrays, name=arrays.name, collection=collection, like=obj,
                                corner_edge=corner_edge)
        new.matrix_world = obj.matrix_world @ Matrix.Translation(tuple(shard.centroid))
        if material is not None:
            if not new.data.materials:
                new.data.materials.append(None)  # the outer surface's (empty) slot
            new.data.materials.append(material)
        objects.append(new)
    obj.hide_set(True)
    if is_editable(obj):
        obj.hide_render = True
    return objects


def summary(report):
    return (f"{report['object']}: {report['shards']} shards ({report['closed_shards']} closed), "
            f"volume error {report['volume_error']:.1e}, {report['seeds_outside']} seeds outside, "
            f"{reports.format_time(report['time_s'])}")


class ADVGFX_OT_voronoi_fracture(bpy.types.Operator):
    """Fracture the selected closed meshes into Voronoi shards whose volumes add up to the whole
    (each shard a closed object in a new collection; the original is hidden, not deleted)"""

    bl_idname = "advgfx.voronoi_fracture"
    bl_label = "Voronoi Fracture"
    bl_options = {"REGISTER", "UNDO"}

    source: bpy.props.EnumProperty(
        name="Seeds", default="RANDOM",
        items=(("RANDOM", "Random", "Uniform random points inside the mesh"),
               ("OBJECT", "Object Vertices", "The vertices of another object"),
               ("PARTICLES", "Particles", "The particles of another object"),
               ("CURSOR", "Impact at Cursor", "Points clustered around the 3D cursor")))
    source_object: bpy.props.StringProperty(
        name="Seed Object", description="Object whose vertices or particles are the seeds")
    count: bpy.props.IntProperty(name="Cells", default=20, min=1, soft_max=5000,
                                 description="Number of seed points (random and impact modes)")
    seed: bpy.props.IntProperty(name="Random Seed", default=0, min=0,
                                description="Same seed, same shards")
    radius: bpy.props.FloatProperty(name="Impact Radius", default=0.5, min=1e-6, subtype="DISTANCE",
                                    description="Radius of the impact cluster around the cursor")
    falloff: bpy.props.FloatProperty(name="Falloff", default=2.0, min=0.05, max=10.0,
                                     description="Higher packs the impact seeds closer to the cursor "
                                                 "(1/3 is uniform in the ball)")
    margin: bpy.props.FloatProperty(name="Margin", default=0.0, min=0.0, subtype="DISTANCE",
                                    description="Gap between shards (0 keeps the volume exactly)")
    interior_material: bpy.props.StringProperty(
        name="Interior Material", default=INTERIOR,
        description="Material of the cut faces (created if missing; empty keeps the source's)")
    split_islands: bpy.props.BoolProperty(
        name="Split Islands", default=False,
        description="Make every disconnected piece of a cell its own shard")
    recursion: bpy.props.IntProperty(
        name="Recursion", default=0, min=0, max=3,
        description="Fracture the largest quarter of the shards again, this many times")
    repair: bpy.props.BoolProperty(
        name="Repair Open Mesh", default=False,
        description="Close an open or non-manifold mesh by voxel remeshing first (loses UVs); "
                    "otherwise such meshes are refused")

    poll = classmethod(poll_selected_meshes)

    def execute(self, context):
        def run(obj):
            return fracture_report(
                obj, self.count, self.seed, self.source, self.source_object, self.margin,
                self.interior_material, self.split_islands, self.recursion, self.repair,
                radius=self.radius, falloff=self.falloff)

        # the mesh is only read; every object is fractured where it stands, linked or not
        return run_on_objects(self, selected_meshes(context), run, summary, writes=False, shared=False)


PANEL = {
    "label": "Voronoi Fracture",
    "order": 40,
    "operators": (("advgfx.voronoi_fracture", "Voronoi Fracture", "MOD_EXPLODE"),
                  ("advgfx.add_node_group", "Live Node Group (modifier)", "NODETREE", {"group": "SHATTER"})),
    "report_op": OP,
    "report_fields": (
        ("shards", "Shards"), ("closed_shards", "Closed shards"), ("volume_error", "Volume error"),
        ("seeds_outside", "Seeds outside"), ("cells_s", "Cells (s)"), ("boolean_s", "Boolean (s)"),
    ),
}


def cli_family():
    def add_arguments(parser):
        parser.add_argument("--cells", type=int, default=20, help="number of random seeds")
        parser.add_argument("--seed", type=int, default=0, help="random seed (same seed, same shards)")
        parser.add_argument("--source-object", help="use this object's vertices as the seeds")
        parser.add_argument("--margin", type=float, default=0.0, help="gap between shards")
        parser.add_argument("--split-islands", action="store_true")
        parser.add_argument("--recursion", type=int, default=0)
        parser.add_argument("--repair", action="store_true",
                            help="voxel-remesh an open mesh first instead of refusing it")

    def run(obj, args):
        return fracture_report(obj, args.cells, args.seed,
                               "OBJECT" if args.source_object else "RANDOM", args.source_object,
                               args.margin, INTERIOR, args.split_islands, args.recursion, args.repair)

    run.each_options = lambda args: {"writes": False, "shared": False}

    return "fracture", "Voronoi fracture into closed shards that add up to the whole", add_arguments, run


def demo(objects):
    """Fracture a copy of the demo torus (placed behind the row) into 24 shards with a small gap;
    the demo objects themselves are left as they are for the other families."""
    torus = next((o for o in objects if o.name == "Torus"), None)
    if torus is None or not voronoi.have_manifold():
        return []
    copy = torus.copy()
    copy.data = torus.data.copy()
    copy.name = "Torus_fractured"
    copy.location = (torus.location.x, torus.location.y + 3.5, torus.location.z)
    torus.users_collection[0].objects.link(copy)
    bpy.context.view_layer.update()
    return [fracture_report(copy, count=24, seed=7, margin=0.02)]


classes = (ADVGFX_OT_voronoi_fracture,)
register, unregister = bpy.utils.register_classes_factory(classes)
