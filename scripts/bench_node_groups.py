"""Benchmark: the live node groups against the toolkit's Python operators, side by side.

- "AG Chaikin Curve" (first evaluation: modifier added, depsgraph evaluated, curves read; and
  re-evaluation after a ratio change) against ``chaikin_report`` (the ``advgfx.chaikin``
  operator: read, sparse operator, write) on the same curves, with the largest point
  difference between the two;
- "AG Blobs" (OpenVDB points to volume to mesh) against ``polygonize_report`` (our
  polygonizer, Blender's metaball force) on the same ball centres at the same cell size; the
  surfaces differ (union of balls vs a summed field), so the table gives sizes and times.

Best of 3 each, in one run (other processes share the CPU: the ratios are what counts).

Run:  PYTHONPATH=. .venv/bin/python scripts/bench_node_groups.py
"""

import sys
import time
from pathlib import Path

import bpy  # noqa: F401  (first, before anything that may load pymeshlab)
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _loader  # noqa: E402

REPEATS = 3


def _curve(name, P, sizes, cyclic):
    curve = bpy.data.curves.new(name, "CURVE")
    curve.dimensions = "3D"
    start = 0
    for k, c in zip(sizes, cyclic):
        spline = curve.splines.new("POLY")
        spline.points.add(k - 1)
        spline.points.foreach_set("co", np.c_[P[start:start + k], np.ones(k)].astype(np.float32).ravel())
        spline.use_cyclic_u = bool(c)
        start += k
    obj = bpy.data.objects.new(name, curve)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _evaluated_curve_points(obj):
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.node_groups._compat import evaluated_geometry

    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    with evaluated_geometry(obj, depsgraph) as geometry:
        return bridge.read_curves(geometry.curves)[0]


def bench_chaikin(m, n, levels):
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.node_groups import _build, chaikin_curve
    from advanced_graphics_toolkit.operators.chaikin import ChaikinSettings, chaikin_report

    rng = np.random.default_rng(0)
    P = rng.normal(size=(m * n, 3))
    sizes, cyclic = [n] * m, np.arange(m) % 2 == 0
    first, again, ours = [], [], []
    for _ in range(REPEATS):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        live = _curve("Live", P, sizes, cyclic)
        baked = _curve("Baked", P, sizes, cyclic)
        t = time.perf_counter()
        modifier = live.modifiers.new("Chaikin", "NODES")
        modifier.node_group = chaikin_curve.build()
        _build.set_modifier_inputs(modifier, {"Iterations": levels})
        Q = _evaluated_curve_points(live)
        first.append(time.perf_counter() - t)
        _build.set_modifier_inputs(modifier, {"Ratio": 0.3})
        t = time.perf_counter()
        _evaluated_curve_points(live)
        again.append(time.perf_counter() - t)
        _build.set_modifier_inputs(modifier, {"Ratio": 0.25})
        Q = _evaluated_curve_points(live)
        t = time.perf_counter()
        chaikin_report(baked, ChaikinSettings(levels, 0.25, True))
        ours.append(time.perf_counter() - t)
        R = np.concatenate([s["co"][:, :3] for s in bridge.read_splines(baked.data)])
    return len(Q), min(first), min(again), min(ours), float(np.abs(Q - R).max())


def bench_blobs(k, cell):
    from advanced_graphics_toolkit.node_groups import _build, blobs
    from advanced_graphics_toolkit.operators.metaballs import polygonize_report

    rng = np.random.default_rng(1)
    centers = rng.uniform(-4, 4, size=(k, 3))
    live_t, ours_t = [], []
    for _ in range(REPEATS):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        mesh = bpy.data.meshes.new("Balls")
        mesh.vertices.add(k)
        mesh.vertices.foreach_set("co", centers.astype(np.float32).ravel())
        obj = bpy.data.objects.new("Balls", mesh)
        bpy.context.scene.collection.objects.link(obj)
        t = time.perf_counter()
        modifier = obj.modifiers.new("Blobs", "NODES")
        modifier.node_group = blobs.build()
        _build.set_modifier_inputs(modifier, {"Radius": 1.0, "Voxel Size": cell})
        depsgraph = bpy.context.evaluated_depsgraph_get()
        depsgraph.update()
        evaluated = obj.evaluated_get(depsgraph)
        faces = len(evaluated.data.polygons)
        live_t.append(time.perf_counter() - t)
        obj.modifiers.remove(modifier)
        t = time.perf_counter()
        report = polygonize_report(obj, "blender", cell, radius=1.0)
        ours_t.append(time.perf_counter() - t)
    return faces, min(live_t), report["F"], min(ours_t)


def main():
    _loader.load_package().register()
    print("| curves x points | levels | result points | node group first (s) | node group re-eval (s) "
          "| operator (s) | group / operator | max difference |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for m, n, levels in ((100, 100, 3), (1000, 100, 4)):
        points, first, again, ours, diff = bench_chaikin(m, n, levels)
        print(f"| {m} x {n} | {levels} | {points:,} | {first:.3f} | {again:.3f} | {ours:.3f} | "
              f"{first / ours:.2f} | {diff:.1e} |")
    print()
    print("| balls | cell | Blobs faces | Blobs (s) | polygonize faces | polygonize (s) | Blobs / polygonize |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for k, cell in ((10, 0.1), (50, 0.05)):
        faces, live, our_faces, ours = bench_blobs(k, cell)
        print(f"| {k} | {cell} | {faces:,} | {live:.3f} | {our_faces:,} | {ours:.3f} | {live / ours:.2f} |")


if __name__ == "__main__":
    main()
