#!/usr/bin/env python3
"""Benchmark: Voronoi fracture, ours vs a naive all-pairs bisector version and vs Cell Fracture.

    python scripts/bench_fracture.py [--counts 20,100,500,1000,2000,5000] [--naive-max 1000]

One run, same seeded points for every method, on a 320-triangle icosphere and a 10,368-triangle
torus (non-convex). Columns: our cells (grid neighbour search), the same lock-step clipper with
every other seed's bisector (naive, O(n^2)), our whole fracture (seeds inside + cells + interior
test + grouped manifold3d booleans + shard arrays; best of ``--repeat``), how many cells were
wholly inside (their own shard, no boolean), Blender's Boolean modifier (Manifold solver) on our
cells, and the Cell Fracture add-on when it is installed (it is a Blender extension, not on PyPI:
skipped with a message when absent; the issue measured it at 3.9 s for 500 cells of this
icosphere, and the table gives our ratio to that figure). A second table times the Blender side
of the operator: one mesh object per shard, bulk ``foreach_set``. Prints markdown tables.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import bpy  # first: see tests/conftest.py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import meshes  # noqa: E402
from addon.geometry import fracture as vo  # noqa: E402
from addon.geometry.fracture import cells as _cells  # noqa: E402


def _time(fn, repeat=1):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _blender_boolean(V, offsets, corners, cells):
    """Each cell as an object with a Boolean (INTERSECT, MANIFOLD) modifier against the mesh."""
    import manifold3d

    bpy.ops.wm.read_factory_settings(use_empty=True)
    mesh = bpy.data.meshes.new("src")
    faces = [corners[offsets[f]:offsets[f + 1]].tolist() for f in range(len(offsets) - 1)]
    mesh.from_pydata(V.tolist(), [], faces)
    src = bpy.data.objects.new("src", mesh)
    bpy.context.scene.collection.objects.link(src)
    objs = []
    for i in range(len(cells)):
        hull = manifold3d.Manifold.hull_points(cells.cell_points(i)).to_mesh64()  # noqa
        m = bpy.data.meshes.new(f"c{i}")
        m.from_pydata(np.asarray(hull.vert_properties)[:, :3].tolist(), [],
                      np.asarray(hull.tri_verts).tolist())
        o = bpy.data.objects.new(f"c{i}", m)
        bpy.context.scene.collection.objects.link(o)
        mod = o.modifiers.new("b", "BOOLEAN")
        mod.operation, mod.solver, mod.object = "INTERSECT", "MANIFOLD", src
        objs.append(o)
    t = time.perf_counter()
    dg = bpy.context.evaluated_depsgraph_get()
    total = 0.0
    for o in objs:
        ev = o.evaluated_get(dg)
        me = ev.to_mesh()
        n = len(me.vertices)
        co = np.empty(3 * n, np.float32)
        me.vertices.foreach_get("co", co)
        total += n
        ev.to_mesh_clear()
    return time.perf_counter() - t


def _write_objects(V, o, c, res):
    """Seconds to turn the shards into Blender objects (the operator's write step)."""
    from addon import bridge
    from addon.geometry.mesh.arrays import MeshArrays

    bpy.ops.wm.read_factory_settings(use_empty=True)
    src = MeshArrays(V, o, c)
    t = time.perf_counter()
    meshes_, corner_edges = vo.shard_meshes(res.shards, src, res.tri_corner, res.tri_face, 1,
                                            with_corner_edge=True)
    t_arrays = time.perf_counter() - t
    t = time.perf_counter()
    collection = bpy.data.collections.new("shards")
    bpy.context.scene.collection.children.link(collection)
    for m, ce in zip(meshes_, corner_edges):
        bridge.new_object(m, collection=collection, corner_edge=ce)
    return t_arrays, time.perf_counter() - t


ISSUE_CELL_FRACTURE_S = {("icosphere", 500): 3.9}  # the issue's measurement (not installed here)


def _cell_fracture_available():
    import addon_utils

    for mod in addon_utils.modules():
        if "cell" in mod.__name__ and "fracture" in mod.__name__:
            return mod.__name__
    return None


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--counts", default="20,100,500,1000,2000,5000")
    p.add_argument("--naive-max", type=int, default=1000)
    p.add_argument("--blender-max", type=int, default=500)
    p.add_argument("--repeat", type=int, default=3, help="best of this many fracture runs")
    args = p.parse_args(argv)
    counts = [int(c) for c in args.counts.split(",")]
    cf = _cell_fracture_available()
    if cf is None:
        print("Cell Fracture add-on not installed here: its column is skipped (the ratio column "
              "uses the issue's figure)", file=sys.stderr)
    rows, writes = [], []
    cases = [("icosphere", meshes.icosphere(2)), ("torus", meshes.torus(144, 36, triangles=True))]
    for name, (V, o, c) in cases:
        tc, _ = _cells._triangulate(o, c)
        T = c[tc]
        normals, offs = vo.bounding_planes(V)
        for n in counts:
            seeds = vo.random_seeds(V, T, n, seed=1)
            t_cells, cells = _time(lambda: vo.voronoi_cells(seeds, normals, offs), args.repeat)
            t_naive = (_time(lambda: vo.voronoi_cells(seeds, normals, offs, neighbours="all"))[0]
                       if n <= args.naive_max else None)
            t_all, res = _time(lambda: vo.fracture(V, o, c, seeds), args.repeat)
            t_bl = _blender_boolean(V, o, c, cells) if n <= args.blender_max else None
            rows.append((name, len(T), n, t_cells, t_naive, t_all, res.timings["boolean_s"],
                         res.interior_cells, t_bl, res.volume_error))
            print(rows[-1], file=sys.stderr, flush=True)
            if n == 500:
                writes.append((name, len(res.shards), *_write_objects(V, o, c, res)))
    f = lambda t: "–" if t is None else f"{t:.3f}"  # noqa: E731
    print("| mesh | triangles | cells | our cells (s) | naive cells (s) | naive / ours | "
          "our fracture (s) | of which booleans (s) | interior cells (no boolean) | "
          "Cell Fracture (issue's figure, s) / ours | Blender Boolean modifier (s) | volume error |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, nt, n, tc_, tn, ta, tb, inner, tbl, err in rows:
        ratio = "–" if tn is None else f"{tn / tc_:.1f}"
        issue = ISSUE_CELL_FRACTURE_S.get((name, n))
        cf_ratio = "–" if issue is None else f"{issue:.1f} / {ta:.3f} = {issue / ta:.0f}×"
        print(f"| {name} | {nt:,} | {n:,} | {f(tc_)} | {f(tn)} | {ratio} | {f(ta)} | {f(tb)} | "
              f"{inner:,} | {cf_ratio} | {f(tbl)} | {err:.1e} |")
    if writes:
        print()
        print("| mesh | shards | shard arrays (s) | Blender objects (s) |")
        print("|---|---:|---:|---:|")
        for name, k, ta, tw in writes:
            print(f"| {name} | {k:,} | {ta:.3f} | {tw:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
