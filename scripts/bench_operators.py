"""Benchmark: every operator family end to end, as the user runs it, beside its kernel and peers.

``bpy.ops.advgfx.*`` is timed in one background Blender process (read the mesh, compute, error
figures, write back, report), best of ``--repeat``, each try on a fresh copy of the object and
with the refinement cache cleared (a first click, not a re-run). Beside it, in the same run:

- **kernel**: the family's bpy-free mathematics on the same arrays (read untimed): for the
  subdivision schemes the fresh topology step and one application to the positions; for the
  others the function the operator calls (curvature, invariants, Voronoi fracture and its
  shard meshes, vertex AO, metaball polygonization);
- **kernel + UVs** (subdivision): the operator's own bpy-free mathematics less its error
  figures: both topology steps (the surface's and its UV map's, which is refined on its own
  topology so seams stay seams) and every attribute carried, as ``refine`` + ``refine_mesh``
  of operators/subdivide.py run them;
- **peer**: Blender's own way to the same result where one exists (Subdivision Surface
  modifier added and applied, ``use_limit_surface=False``, creases on; ``object.convert`` of
  the metaball), else igl / pymeshlab through their Python APIs on the same arrays;
- **time_s**: the ``time_s`` of the operator's report, which is what the CLI prints for the
  same family (the CLI calls the same ``*_report`` function): the operator's time less
  Blender's operator dispatch and Edit Mode handling.

Meshes: a subdivided default cube with its UV map (64 and 128 quads along each side: 24,576
and 98,304 quads), with and without semi-sharp creases (0.7) on the cube's twelve edges;
icospheres of 81,920 triangles for Loop and Butterfly, with their UV map and without (the
arrays igl and pymeshlab get); a 104,544-quad cube for
curvature, invariants and AO; a 20,480-triangle icosphere for fracture; eight metaballs.

Prints one markdown table (ratios: ``op / kernel`` and ``op / peer``; below 1.0 the operator
is faster) and optionally writes it to ``--out``.

    python scripts/bench_operators.py [--quick] [--repeat 3] [--out table.md] [--only cc ...]
        [--cc-sizes 64 128] [--cc-levels 1 2 3]

``--quick``: the 24,576-quad cube at levels 1-2 and smaller meshes elsewhere, one try each.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

import bpy  # before anything that might load pymeshlab
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))
import _loader  # noqa: E402

from addon import bridge  # noqa: E402
from addon.geometry.curvature import curvature  # noqa: E402
from addon.geometry.mesh.invariants import invariants  # noqa: E402
from addon.geometry.subdivision import butterfly, catmull_clark, doo_sabin, loop  # noqa: E402


# -- scene helpers ----------------------------------------------------------------------------
def clear_scene():
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for data in (bpy.data.meshes, bpy.data.metaballs, bpy.data.collections, bpy.data.materials):
        for block in list(data):
            if block.users == 0 or data is bpy.data.collections:
                data.remove(block)
    bpy.context.view_layer.update()
    # the operators' own cache (the package loaded by _loader is not the ``addon`` imported above)
    sys.modules[f"{_loader.PACKAGE}.addon.geometry.subdivision.refine"].clear_cache()
    gc.collect()


def select_only(obj):
    for o in bpy.context.scene.objects:
        if o != obj:
            o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def template_cube(per_side, creases):
    """A default cube subdivided to ``per_side`` quads along each side (its UV map refined
    with it), creased 0.7 on the cube's twelve edges when ``creases``; kept as a fake-user
    mesh to copy from."""
    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.active_object
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.subdivide(number_cuts=63)
    if per_side == 128:
        bpy.ops.mesh.subdivide(number_cuts=1)
    bpy.ops.object.mode_set(mode="OBJECT")
    mesh = obj.data
    if creases:
        a = bridge.read_mesh(mesh)
        on_edge = (np.abs(np.abs(a.positions) - 1.0) < 1e-6).sum(axis=1) >= 2
        crease = (on_edge[a.edges[:, 0]] & on_edge[a.edges[:, 1]]).astype(np.float32) * 0.7
        mesh.attributes.new("crease_edge", "FLOAT", "EDGE").data.foreach_set("value", crease)
    mesh.use_fake_user = True
    bpy.data.objects.remove(obj)
    return mesh


def template_icosphere(subdivisions, uvs=True):
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=subdivisions, calc_uvs=uvs)
    obj = bpy.context.active_object
    mesh = obj.data
    mesh.use_fake_user = True
    bpy.data.objects.remove(obj)
    return mesh


def template_grid_cube(k):
    """Closed cube of 6 k^2 quads (no UVs) through the bridge."""
    from bench_subdivide import cube

    V, off, cor = cube(k)
    obj = bridge.new_object(bridge.MeshArrays(V, off, cor, name="Cube"))
    mesh = obj.data
    mesh.use_fake_user = True
    bpy.data.objects.remove(obj)
    return mesh


def instance(mesh, name="Object"):
    """A fresh object on a copy of ``mesh``, selected and active."""
    obj = bpy.data.objects.new(name, mesh.copy())
    bpy.context.scene.collection.objects.link(obj)
    select_only(obj)
    return obj


def best(run, setup, repeat):
    """Best wall time of ``run(setup())`` over ``repeat`` tries (setup untimed), and what
    ``run`` returned in that try."""
    tries = []
    for _ in range(repeat):
        state = setup()
        gc.collect()
        t0 = time.perf_counter()
        value = run(state)
        tries.append((time.perf_counter() - t0, value))
    return min(tries, key=lambda t: t[0])


# -- rows ---------------------------------------------------------------------------------------
class Table:
    def __init__(self):
        self.rows, self.phases = [], []

    def add(self, family, case, faces, op_s, time_s=None, kernel_s=None, peer=None, peer_s=None, phases=None,
            full_s=None):
        self.rows.append((family, case, faces, op_s, time_s, kernel_s, full_s, peer, peer_s))
        print("  ", self.format_row(self.rows[-1]), flush=True)
        if phases:
            self.phases.append((case, faces, phases))

    @staticmethod
    def format_row(r):
        family, case, faces, op_s, time_s, kernel_s, full_s, peer, peer_s = r
        f = lambda x: "" if x is None else f"{x:.3f}"  # noqa: E731
        ratio = lambda a, b: "" if a is None or b is None or b <= 0 else f"{a / b:.2f}"  # noqa: E731
        return (f"| {family} | {case} | {faces} | {f(op_s)} | {f(time_s)} | {f(kernel_s)} | {ratio(op_s, kernel_s)} "
                f"| {f(full_s)} | {ratio(op_s, full_s)} | {peer or ''} | {f(peer_s)} | {ratio(op_s, peer_s)} |")

    def markdown(self):
        head = ("| operator | case | faces in -> out | advgfx op (s) | report time_s (s) | kernel (s) "
                "| op / kernel | kernel + UVs (s) | op / (kernel + UVs) | peer | peer (s) | op / peer |\n"
                "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|")
        lines = [head] + [self.format_row(r) for r in self.rows]
        if self.phases:
            names = list(self.phases[0][2])
            lines += ["", "Where the subdivide operator's time goes (its report's ``phase_s``, the fastest try, s):", "",
                      "| case | faces | " + " | ".join(names) + " |", "|---|---:|" + "---:|" * len(names)]
            lines += [f"| {case} | {faces} | " + " | ".join(f"{p.get(k, 0):.3f}" for k in names) + " |"
                      for case, faces, p in self.phases]
        return "\n".join(lines)


def report_time(obj, op):
    report = last_report(obj, op)
    return report["time_s"] if report else None


def last_report(obj, op):
    return sys.modules[_loader.PACKAGE].addon.reports.get(obj, op)


# -- subdivision --------------------------------------------------------------------------------
def kernel_refinement(scheme, arrays, levels, use_creases=True):
    """Fresh topology step + one application to the positions (cache off), as the operator
    would call it (creases mapped onto the topology's edges)."""
    n, off, cor = arrays.n_verts, arrays.offsets, arrays.corners
    if scheme == "CATMULL_CLARK":
        ec = None
        crease = arrays.attributes.get("crease_edge")
        if use_creases and crease is not None:
            topo = arrays.topology()
            ec = np.zeros(topo.n_edges)
            ec[topo.edge_index(arrays.edges[:, 0], arrays.edges[:, 1])] = crease.values
        return lambda: catmull_clark.catmull_clark_refinement(n, off, cor, levels, ec, cache=False).apply(
            arrays.positions)
    if scheme == "LOOP":
        return lambda: loop.loop_refinement(n, off, cor, levels, "WARREN", cache=False).apply(arrays.positions)
    if scheme == "BUTTERFLY":
        return lambda: butterfly.butterfly_refinement(n, off, cor, levels, cache=False).apply(arrays.positions)
    return lambda: doo_sabin.doo_sabin_refinement(n, off, cor, levels, cache=False).apply(arrays.positions)


def kernel_with_corner_data(arrays, **settings):
    """The operator's own bpy-free mathematics without its error figures: the topology steps
    of the surface and of its UV map, and every attribute carried (``refine`` and
    ``refine_mesh`` of operators/subdivide.py; the cache is cleared by the caller's setup)."""
    ops = sys.modules[f"{_loader.PACKAGE}.operators.subdivide"]
    s = ops.SubdivideSettings(**settings)

    def run():
        ref, corner = ops.refine(arrays, s)
        return ops.refine_mesh(arrays, ref, corner, exclude=ops.CREASES, split_fans=s.scheme in ops.SPLIT_FANS)

    return run


def subsurf_apply(obj, levels):
    mod = obj.modifiers.new("Subdivision", "SUBSURF")
    mod.levels = mod.render_levels = levels
    mod.use_limit_surface = False
    with bpy.context.temp_override(object=obj, active_object=obj):
        bpy.ops.object.modifier_apply(modifier=mod.name)
    return len(obj.data.polygons)


def advgfx_subdivide(obj, **kw):
    bpy.ops.advgfx.subdivide(**kw)
    return len(obj.data.polygons), last_report(obj, "subdivide")


def bench_catmull_clark(table, sizes, levels_of, repeat):
    for per_side in sizes:
        for creases in (False, True):
            mesh = template_cube(per_side, creases)
            arrays = bridge.read_mesh(mesh)
            for levels in levels_of(per_side):
                reps = 1 if len(arrays.corners) * 4 ** levels > 10_000_000 else repeat
                t_ours, (faces, report) = best(
                    lambda o: advgfx_subdivide(o, scheme="CATMULL_CLARK", levels=levels),
                    lambda: (clear_scene(), instance(mesh, "Cube"))[1], reps)
                time_s = report["time_s"]
                assert report["limit_error"] is not None
                clear_scene()
                t_blender, faces_b = best(lambda o: subsurf_apply(o, levels),
                                          lambda: (clear_scene(), instance(mesh, "Cube"))[1], reps)
                assert faces_b == faces, (faces_b, faces)
                clear_scene()
                t_kernel, _ = best(lambda k: k(), lambda: (clear_scene(), kernel_refinement(
                    "CATMULL_CLARK", arrays, levels))[1], reps)
                t_full, _ = best(lambda k: k(), lambda: (clear_scene(), kernel_with_corner_data(
                    arrays, levels=levels))[1], reps)
                case = f"Catmull-Clark L{levels}{', creases' if creases else ''}"
                table.add("subdivide", case, f"{arrays.n_faces:,} -> {faces:,}", t_ours, time_s, t_kernel,
                          "Subsurf add + apply", t_blender, report.get("phase_s"), full_s=t_full)
            bpy.data.meshes.remove(mesh)
            clear_scene()


def bench_triangle_schemes(table, subdivisions, levels_list, repeat, uvs=True):
    """Loop and Butterfly on an icosphere, with its UV map (as Blender makes it) or without
    (``uvs=False``: the same arrays igl and pymeshlab are given, positions only)."""
    import igl
    import pymeshlab

    mesh = template_icosphere(subdivisions, uvs)
    arrays = bridge.read_mesh(mesh)
    V, F = arrays.positions, arrays.corners.reshape(-1, 3)

    def pml(filt, levels):
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(V, F))
        getattr(ms, filt)(iterations=levels, threshold=pymeshlab.PercentageValue(0))
        return ms.current_mesh().vertex_matrix()

    for scheme, kw, peers in (
            ("LOOP", {"loop_beta": "WARREN"}, (("igl.loop", lambda lv: igl.loop(V, F, lv)),
                                               ("pymeshlab loop", lambda lv: pml("meshing_surface_subdivision_loop", lv)))),
            ("BUTTERFLY", {}, (("pymeshlab butterfly",
                                lambda lv: pml("meshing_surface_subdivision_butterfly", lv)),))):
        for levels in levels_list:
            t_ours, (faces, report) = best(lambda o: advgfx_subdivide(o, scheme=scheme, levels=levels, **kw),
                                           lambda: (clear_scene(), instance(mesh, "Icosphere"))[1], repeat)
            time_s = report["time_s"]
            clear_scene()
            t_kernel, _ = best(lambda k: k(), lambda: (clear_scene(), kernel_refinement(scheme, arrays, levels))[1],
                               repeat)
            t_full = None
            if uvs:
                t_full, _ = best(lambda k: k(), lambda: (clear_scene(), kernel_with_corner_data(
                    arrays, scheme=scheme, levels=levels, **kw))[1], repeat)
            name = scheme.title() + ("" if uvs else ", no UVs")
            for i, (peer, fn) in enumerate(peers):
                t_peer, _ = best(lambda _: fn(levels), lambda: None, repeat)
                table.add("subdivide", f"{name} L{levels}" if i == 0 else f"{name} L{levels} (same run)",
                          f"{arrays.n_faces:,} -> {faces:,}", t_ours, time_s, t_kernel, peer, t_peer,
                          report.get("phase_s") if i == 0 else None, full_s=t_full)
    bpy.data.meshes.remove(mesh)
    clear_scene()


def bench_doo_sabin(table, levels_list, repeat):
    mesh = template_cube(64, False)
    arrays = bridge.read_mesh(mesh)
    for levels in levels_list:
        t_ours, (faces, report) = best(lambda o: advgfx_subdivide(o, scheme="DOO_SABIN", levels=levels),
                                       lambda: (clear_scene(), instance(mesh, "Cube"))[1], repeat)
        time_s = report["time_s"]
        clear_scene()
        t_kernel, _ = best(lambda k: k(), lambda: (clear_scene(), kernel_refinement("DOO_SABIN", arrays, levels))[1],
                           repeat)
        t_full, _ = best(lambda k: k(), lambda: (clear_scene(), kernel_with_corner_data(
            arrays, scheme="DOO_SABIN", levels=levels))[1], repeat)
        table.add("subdivide", f"Doo-Sabin L{levels}", f"{arrays.n_faces:,} -> {faces:,}", t_ours, time_s, t_kernel,
                  phases=report.get("phase_s"), full_s=t_full)
    bpy.data.meshes.remove(mesh)
    clear_scene()


# -- the other families -------------------------------------------------------------------------
def bench_attributes_families(table, k, repeat, ao_samples):
    """Curvature, invariants and vertex AO on one quad cube: operator vs kernel."""
    from addon.geometry.occlusion.ao import AOSettings
    from addon.geometry.occlusion.targets import vertex_ambient_occlusion

    mesh = template_grid_cube(k)
    arrays = bridge.read_mesh(mesh)
    V, off, cor = arrays.positions, arrays.offsets, arrays.corners
    faces = f"{arrays.n_faces:,}"
    cases = (
        ("curvature", "Gaussian, mixed area", "curvature", lambda: bpy.ops.advgfx.curvature(),
         lambda: curvature(V, off, cor, area="MIXED")),
        ("check_invariants", "V, E, F, genus, ...", "invariants", lambda: bpy.ops.advgfx.check_invariants(),
         lambda: invariants(V, off, cor)),
        ("bake_ao", f"vertex, {ao_samples} rays", "bake_ao", lambda: bpy.ops.advgfx.bake_ao(samples=ao_samples),
         lambda: vertex_ambient_occlusion(V, off, cor, settings=AOSettings(samples=ao_samples).validate(),
                                          matrix=np.eye(4))),
    )
    for family, case, op, run_op, run_kernel in cases:
        # (time_s of the fastest try, as the op column)
        t_ours, time_s = best(lambda o: (run_op(), report_time(o, op))[1],
                              lambda: (clear_scene(), instance(mesh, "Cube"))[1], repeat)
        clear_scene()
        t_kernel, _ = best(lambda _: run_kernel(), lambda: None, repeat)
        table.add(family, case, faces, t_ours, time_s, t_kernel)
    bpy.data.meshes.remove(mesh)
    clear_scene()


def bench_fracture(table, subdivisions, count, repeat):
    pkg = sys.modules[_loader.PACKAGE]
    ops = pkg.operators.fracture
    voronoi = ops.voronoi
    mesh = template_icosphere(subdivisions)
    arrays = bridge.read_mesh(mesh)

    def kernel(obj):
        tri_corner, _ = ops._cells._triangulate(arrays.offsets, arrays.corners)
        seeds = ops._seeds(obj, arrays, arrays.corners[tri_corner], "RANDOM", count, 0)
        settings = voronoi.FractureSettings(recursion_cells=max(2, count // 4), seed=0)
        result = voronoi.fracture(arrays.positions, arrays.offsets, arrays.corners, seeds, settings)
        voronoi.shard_meshes(result.shards, arrays, result.tri_corner, result.tri_face, None,
                             [f"s{i}" for i in range(len(result.shards))], with_corner_edge=True)

    t_ours, r = best(lambda o: (bpy.ops.advgfx.voronoi_fracture(count=count), last_report(o, "fracture"))[1],
                     lambda: (clear_scene(), instance(mesh, "Icosphere"))[1], repeat)
    t_kernel, _ = best(kernel, lambda: (clear_scene(), instance(mesh, "Icosphere"))[1], repeat)
    table.add("voronoi_fracture", f"{count} cells", f"{arrays.n_faces:,} -> {r['F']:,}", t_ours, r["time_s"],
              t_kernel)
    bpy.data.meshes.remove(mesh)
    clear_scene()


def metaball_object(resolution):
    mb = bpy.data.metaballs.new("Blobs")
    mb.resolution = resolution
    rng = np.random.default_rng(3)
    for p in rng.uniform(-1.2, 1.2, (8, 3)):
        e = mb.elements.new()
        e.co = tuple(p)
        e.radius = 1.0
    obj = bpy.data.objects.new("Blobs", mb)
    bpy.context.scene.collection.objects.link(obj)
    select_only(obj)
    return obj


def bench_metaballs(table, resolution, repeat):
    pkg = sys.modules[_loader.PACKAGE]
    ops = pkg.operators.metaballs

    def convert(obj):
        with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj],
                                       selected_editable_objects=[obj]):
            bpy.ops.object.convert(target="MESH", keep_original=True)
        return sum(len(o.data.polygons) for o in bpy.data.objects if o.type == "MESH")

    def kernel(obj):
        field, cell = ops.field_of(obj)
        return ops.polygonize(field, cell, newton_steps=2)

    fresh = lambda: (clear_scene(), metaball_object(resolution))[1]  # noqa: E731
    # ours on a metaball Blender has evaluated, as one shown in the viewport is (any operator
    # call on a never-evaluated scene first makes Blender tessellate it: ~30 ms here, not ours);
    # the peer on a fresh one, so its time holds that tessellation, which is how Blender gets
    # the mesh
    shown = lambda: (fresh(), bpy.context.view_layer.update())[0]  # noqa: E731
    t_ours, r = best(lambda o: (bpy.ops.advgfx.polygonize(), last_report(o, "polygonize"))[1], shown, repeat)
    t_kernel, _ = best(kernel, shown, repeat)
    t_blender, faces_b = best(convert, fresh, repeat)
    table.add("polygonize", f"8 balls, resolution {resolution}", f"-> {r['F']:,} (Blender {faces_b:,})", t_ours,
              r["time_s"], t_kernel, "object.convert(MESH)", t_blender)
    clear_scene()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small meshes, one try each")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", help="also write the table to this file")
    ap.add_argument("--only", nargs="+", help="families: cc triangles doo_sabin attributes fracture metaballs")
    ap.add_argument("--cc-sizes", type=int, nargs="+", choices=(64, 128),
                    help="Catmull-Clark: quads along each cube side (default 64 128; --quick 64)")
    ap.add_argument("--cc-levels", type=int, nargs="+", choices=(1, 2, 3),
                    help="Catmull-Clark: levels (default 1 2 3; --quick 1 2)")
    args = ap.parse_args(argv)
    repeat = 1 if args.quick else args.repeat
    bpy.ops.wm.read_factory_settings(use_empty=True)
    pkg = _loader.load_package()
    pkg.register()
    print(f"Blender {bpy.app.version_string}, numpy {np.__version__}", flush=True)
    table = Table()
    only = set(args.only or ("cc", "triangles", "doo_sabin", "attributes", "fracture", "metaballs"))
    if "cc" in only:
        sizes = tuple(args.cc_sizes or ((64,) if args.quick else (64, 128)))
        levels = tuple(args.cc_levels or ((1, 2) if args.quick else (1, 2, 3)))
        bench_catmull_clark(table, sizes, lambda k: levels, repeat)
    if "triangles" in only:
        # (Blender's subdivisions=7: 81,920 triangles; 5: 5,120)
        for uvs in (True, False):
            bench_triangle_schemes(table, 5 if args.quick else 7, (1,) if args.quick else (1, 2), repeat, uvs)
    if "doo_sabin" in only:
        bench_doo_sabin(table, (1,) if args.quick else (1, 2), repeat)
    if "attributes" in only:
        bench_attributes_families(table, 40 if args.quick else 132, repeat, 16)
    if "fracture" in only:
        bench_fracture(table, 4 if args.quick else 6, 20, repeat)
    if "metaballs" in only:
        bench_metaballs(table, 0.1 if args.quick else 0.03, repeat)
    text = table.markdown()
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    pkg.unregister()
    _loader.leave(0)


if __name__ == "__main__":
    main()
