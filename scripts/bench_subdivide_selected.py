"""Benchmark: ``advgfx.subdivide(selected_only=True)`` end to end, beside Blender's own Subdivide.

On a grid of k x k quads in Edit Mode with the faces of one half selected, in one run (best of
3 each, a fresh object every time; other processes share the CPU), the time of the operator call
as the user gets it (leave Edit Mode, read, refine, write back, report, enter Edit Mode again):

- ours, Catmull-Clark on the selected faces (``selected_only=True``), levels 1 and 2;
- ours on the whole mesh (the same call without ``selected_only``);
- Blender's Subdivide (``mesh.subdivide``, smoothness 1, ``2**levels - 1`` cuts: the same number
  of faces from each selected quad; not Catmull-Clark, the artist's tool for the selection).

Prints a markdown table with the ratios to Blender's Subdivide.

Run:  PYTHONPATH=. .venv/bin/python scripts/bench_subdivide_selected.py [k ...]
"""

import sys
import time
from pathlib import Path

import bpy  # noqa: F401  (first, before anything that may load pymeshlab)
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _loader  # noqa: E402

REPEATS = 3


def _grid(k):
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for mesh in list(bpy.data.meshes):
        bpy.data.meshes.remove(mesh)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=k, y_subdivisions=k, size=2)
    obj = bpy.context.object
    mesh = obj.data
    centre = np.zeros(len(mesh.polygons) * 3, np.float32)
    mesh.polygons.foreach_get("center", centre)
    chosen = centre.reshape(-1, 3)[:, 0] > 0
    bpy.ops.object.mode_set(mode="EDIT")
    import bmesh

    bm = bmesh.from_edit_mesh(mesh)
    bm.select_mode = {"FACE"}
    for elem in (*bm.verts, *bm.edges, *bm.faces):
        elem.select = False
    bm.faces.ensure_lookup_table()
    for i in np.flatnonzero(chosen):
        bm.faces[i].select = True
    bm.select_flush(True)
    bmesh.update_edit_mesh(mesh)
    return obj, int(chosen.sum())


def _best(k, call):
    best = np.inf
    for _ in range(REPEATS):
        obj, _ = _grid(k)
        t0 = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - t0)
        bpy.ops.object.mode_set(mode="OBJECT")
        faces = len(obj.data.polygons)
    return best, faces


def main(ks):
    _loader.load_package().register()
    rows = []
    for k in ks:
        for levels in (1, 2):
            obj, n_sel = _grid(k)
            n_faces = len(obj.data.polygons)
            ours, f_ours = _best(k, lambda: bpy.ops.advgfx.subdivide(levels=levels, selected_only=True))
            whole, _ = _best(k, lambda: bpy.ops.advgfx.subdivide(levels=levels))
            blender, f_bl = _best(k, lambda: bpy.ops.mesh.subdivide(number_cuts=2 ** levels - 1, smoothness=1.0))
            rows.append((n_faces, n_sel, levels, ours, whole, blender, f_ours, f_bl))
    print("| faces | selected | levels | faces out (ours / Blender) | ours, selected (s) | ours, whole mesh (s) "
          "| Blender Subdivide (s) | ours selected / Blender | ours selected / ours whole |")
    print("|---|---|---|---|---|---|---|---|---|")
    for F, n_sel, levels, ours, whole, blender, f_ours, f_bl in rows:
        print(f"| {F} | {n_sel} | {levels} | {f_ours} / {f_bl} | {ours:.3f} | {whole:.3f} | {blender:.3f} "
              f"| {ours / blender:.2f} | {ours / whole:.2f} |")
    _loader.leave(0)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [64, 160])
