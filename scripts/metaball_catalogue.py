#!/usr/bin/env python3
"""Topology of metaball meshes on a catalogue of hard scenes, against a fine reference.

Each scene (Blender's field, threshold 0.6) is polygonized by Blender's own metaball mesh
(depsgraph-evaluated), by our marching cubes and by our older marching tetrahedra at the same
cell size, and compared with ``skimage.measure.marching_cubes`` (Lewiner's topologically
consistent tables) on a grid 8x finer: components and Euler characteristic. Prints a markdown
table.

    python scripts/metaball_catalogue.py [--cell 0.2] [--ref-cell 0.025]

With ``--target-error E [E ...]`` it prints instead, per scene and target: ``polygonize``'s
adaptive refinement (base cell, vertices, measured max / mean distance, splits, time) beside
the largest uniform cell that meets the same target (``refine=False``), and the topology of
both against the reference.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import bpy  # noqa: F401  (first, see tests/conftest.py)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from addon.geometry.implicit.metaballs import metaball_field  # noqa: E402
from addon.geometry.implicit.polygonize import polygonize  # noqa: E402
from addon.geometry.mesh.invariants import invariants  # noqa: E402


def _ring(k, R, r, stiffness=2.0):
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return dict(centers=np.column_stack([R * np.cos(a), R * np.sin(a), 0 * a]), radius=r,
                stiffness=stiffness)


def scenes():
    """name -> keyword arguments of ``metaball_field`` (threshold 0.6, Blender's field)."""
    rng = np.random.default_rng(1)
    sixty = rng.uniform(0, 8, (60, 3))
    neg = np.zeros(60, bool)
    neg[:6] = True
    square = np.array([[0, 0, 0], [2.0, 0, 0], [0, 2.0, 0], [2.0, 2.0, 0.0]])
    corners = np.array([[x, y, z] for x in (0, 2.0) for y in (0, 2.0) for z in (0, 2.0)], float)
    slab = np.array([[x, y, 0] for x in np.arange(-2, 2.1, 1.0) for y in np.arange(-2, 2.1, 1.0)])
    return {
        "60 balls, 6 negative": dict(centers=sixty, radius=1.5, stiffness=2.0, negative=neg),
        "100 balls (benchmark)": dict(centers=np.random.default_rng(1).uniform(0, 10, (100, 3)),
                                      radius=2.0, stiffness=2.0),
        "thin neck (d 2.04)": dict(centers=[[0, 0, 0], [2.04, 0, 0]], radius=1.5, stiffness=2.0),
        "near-tangent apart (d 2.07)": dict(centers=[[0, 0, 0], [2.07, 0, 0]], radius=1.5,
                                            stiffness=2.0),
        "square of 4 (saddles)": dict(centers=square, radius=1.5, stiffness=2.0),
        "cube of 8 (face saddles)": dict(centers=corners, radius=1.5, stiffness=2.0),
        "ring of 8": _ring(8, 2.0, 1.5),
        "slab with a negative hole": dict(
            centers=np.vstack([slab, [[0, 0, 0]]]), radius=np.r_[np.full(len(slab), 1.2), 1.6],
            stiffness=np.r_[np.full(len(slab), 2.0), 3.0],
            negative=np.r_[np.zeros(len(slab), bool), True]),
    }


def field_of(spec):
    return metaball_field(threshold=0.6, force="blender", **spec)


def reference(field, h):
    """Components and Euler characteristic of skimage's Lewiner marching cubes at cell ``h``."""
    from skimage.measure import marching_cubes

    lo, hi = (np.asarray(b) for b in field.bounds())
    lo, hi = lo - 2 * h, hi + 2 * h
    n = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[a] + h * np.arange(n[a]) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    vol = np.concatenate([field.values(g) for g in np.array_split(grid, 64)]).reshape(tuple(n))
    verts, faces, _, _ = marching_cubes(vol, level=field.threshold, spacing=(h, h, h),
                                        method="lewiner")
    inv = invariants(verts + lo, np.arange(0, 3 * len(faces) + 1, 3), faces.ravel())
    return inv.components, inv.euler


def blender_object(spec, cell):
    """A fresh scene holding the metaball object of ``spec`` at resolution ``cell``."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mb = bpy.data.metaballs.new("Catalogue")
    mb.threshold, mb.resolution = 0.6, cell
    centers = np.asarray(spec["centers"], float)
    k = len(centers)
    radius = np.broadcast_to(spec["radius"], k)
    stiff = np.broadcast_to(spec["stiffness"], k)
    neg = np.broadcast_to(spec.get("negative", False), k)
    for c, r, s, ng in zip(centers, radius, stiff, neg):
        el = mb.elements.new()
        el.co, el.radius, el.stiffness, el.use_negative = c, float(r), float(s), bool(ng)
    obj = bpy.data.objects.new("Catalogue", mb)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def evaluate(obj):
    """Blender's metaball mesh of ``obj``: ``(seconds, (positions, offsets, corners))``, timed as
    its depsgraph evaluation (and the mesh handed out), not the read-back."""
    import time

    obj.data.update_tag()
    start = time.perf_counter()
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    elapsed = time.perf_counter() - start
    n = len(mesh.vertices)
    V = np.empty(3 * n, np.float32)
    mesh.vertices.foreach_get("co", V)
    starts = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    corners = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    ev.to_mesh_clear()
    return elapsed, (V.reshape(n, 3).astype(np.float64),
                     np.append(starts, len(corners)).astype(np.int64), corners.astype(np.int64))


def blender_mesh(spec, cell):
    """Blender's own metaball mesh of the scene at resolution ``cell``."""
    return evaluate(blender_object(spec, cell))[1]


def _inv(mesh):
    inv = invariants(*mesh)
    ok = inv.manifold and inv.oriented and inv.boundary_loops == 0
    return inv.components, inv.euler, ok


def target_table(targets, ref_cell):
    """Markdown table: adaptive refinement against the uniform cell search at each target."""
    import time

    print("| scene | target | reference | adaptive: base cell | V | max | mean | splits | time (s) "
          "| chi | uniform: cell | V | max | mean | time (s) | chi | V adaptive / uniform |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---|---:|")
    for name, spec in scenes().items():
        field = field_of(spec)
        ref = reference(field, ref_cell)
        for target in targets:
            runs = []
            for refine in (True, False):
                polygonize(field, target_error=target, refine=refine)  # warm
                start = time.perf_counter()
                p = polygonize(field, target_error=target, refine=refine)
                wall = time.perf_counter() - start
                comp, chi, ok = _inv((p.positions, p.offsets, p.corners))
                mark = "" if (comp, chi) == ref and ok else " **x**"
                runs.append((p, wall, f"{comp} / {chi}{mark}"))
            (a, ta, ia), (u, tu, iu) = runs
            capped = a.refine["capped"]
            print(f"| {name} | {target:g} | {ref[0]} / {ref[1]} | {a.cell_size:.3g}"
                  f"{' (' + str(a.refine['bases']) + ' bases)' if a.refine['bases'] > 1 else ''} | "
                  f"{len(a.positions):,} | {a.error['max']:.2e}{' (capped: ' + capped + ')' if capped else ''}"
                  f" | {a.error['mean']:.2e} | {a.refine['splits']:,} | {ta:.3f} | {ia} | "
                  f"{u.cell_size:.3g} | {len(u.positions):,} | {u.error['max']:.2e} | "
                  f"{u.error['mean']:.2e} | {tu:.3f} | {iu} | "
                  f"{len(a.positions) / len(u.positions):.2f} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell", type=float, default=0.2)
    ap.add_argument("--ref-cell", type=float, default=0.025)
    ap.add_argument("--target-error", type=float, nargs="+",
                    help="print the adaptive refinement against the uniform grid at these targets")
    args = ap.parse_args(argv)
    if args.target_error:
        return target_table(args.target_error, args.ref_cell)
    print(f"| scene | reference (skimage, cell {args.ref_cell:g}) | Blender {args.cell:g} | "
          f"ours cubes {args.cell:g} | ours tetrahedra {args.cell:g} |")
    print("|---|---|---|---|---|")
    fmt = lambda c, e, ok=True: f"{c} comp., chi {e}" + ("" if ok else " (not closed manifold)")
    for name, spec in scenes().items():
        field = field_of(spec)
        ref = reference(field, args.ref_cell)
        theirs = _inv(blender_mesh(spec, args.cell))
        row = [fmt(*ref), fmt(*theirs)]
        for method in ("cubes", "tetrahedra"):
            p = polygonize(field, args.cell, method=method, measure=False)
            row.append(fmt(*_inv((p.positions, p.offsets, p.corners))))
        marks = ["" if r.split(" (")[0] == row[0] else " **x**" for r in row]
        print(f"| {name} | " + " | ".join(r + m for r, m in zip(row, marks)) + " |", flush=True)


if __name__ == "__main__":
    main()
