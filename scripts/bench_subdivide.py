"""Benchmark: our Catmull-Clark against Blender's Subdivision Surface modifier.

For quad-sphere cubes of 6 * k**2 quads (k = 64: 24,576 quads; k = 128: 98,304) and levels 1-3,
in one run (best of 3 each, other processes share the CPU):

- Blender's first evaluation (modifier added, depsgraph evaluated, evaluated mesh read) and its
  re-evaluation (vertices moved, evaluated again);
- our fresh topology step (topology and stencils built; the CSR operators are assembled only
  when asked, which the numpy-CSR and scipy columns do, untimed) plus one application;
- our cached re-application to new positions: ``Refinement.apply`` without scipy (what runs
  inside Blender: the bundled native kernels where the advgfx_native wheel exists, Linux
  x86_64, else the numpy stencils, also timed), the CSR chain through scipy, and the CSR chain
  in plain numpy.

Prints a markdown table with the ratios, the memory the cached refinement holds for
re-application (stencils and their scratch buffers) and that of the CSR operators.

Run:  PYTHONPATH=. .venv/bin/python scripts/bench_subdivide.py [k ...]
(PYTHONPATH pointing at an older checkout first benchmarks that version the same way.)
"""

import sys
import time

import bpy  # noqa: F401  (first, before anything that may load pymeshlab)
import numpy as np

from addon.geometry import native
from addon.geometry.subdivision import sparse
from addon.geometry.subdivision.catmull_clark import catmull_clark_refinement
from addon.geometry.subdivision.refine import clear_cache

REPEATS = 3
CACHED_REPEATS = 7  # re-applications are cheap: take the best of more


def cube(k):
    """Closed cube of 6 k^2 quads, vertices welded."""
    t = np.linspace(-1.0, 1.0, k + 1)
    a, b = np.meshgrid(t, t, indexing="ij")
    pts, quads = [], []
    base = 0
    i = np.arange(k)[:, None] * (k + 1) + np.arange(k)[None, :]
    q = np.stack([i, i + k + 1, i + k + 2, i + 1], -1).reshape(-1, 4)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            p = np.zeros((k + 1, k + 1, 3))
            p[..., axis] = sign
            p[..., (axis + 1) % 3] = a
            p[..., (axis + 2) % 3] = b
            pts.append(p.reshape(-1, 3))
            quads.append((q if sign > 0 else q[:, ::-1]) + base)
            base += (k + 1) ** 2
    P = np.concatenate(pts)
    keys = np.round(P * 4 * k).astype(np.int64)
    _, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    V = P[first]
    F = inv.reshape(-1)[np.concatenate(quads)]
    return V, np.arange(0, 4 * len(F) + 1, 4), F.ravel()


def blender_times(V, faces, levels, repeats=REPEATS):
    """(best first evaluation, best re-evaluation, vertex count) of the SUBSURF modifier."""
    first, again = [], []
    for _ in range(repeats):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        mesh = bpy.data.meshes.new("m")
        mesh.from_pydata(V.tolist(), [], faces.reshape(-1, 4).tolist())
        ob = bpy.data.objects.new("o", mesh)
        bpy.context.scene.collection.objects.link(ob)
        dg = bpy.context.evaluated_depsgraph_get()
        dg.update()
        t0 = time.perf_counter()
        mod = ob.modifiers.new("s", "SUBSURF")
        mod.levels = mod.render_levels = levels
        mod.use_limit_surface = False
        dg = bpy.context.evaluated_depsgraph_get()
        dg.update()
        n = len(ob.evaluated_get(dg).data.vertices)
        first.append(time.perf_counter() - t0)
        co = V.astype(np.float32).ravel()
        for r in range(repeats):
            co_r = co * (1.0 + 0.01 * (r + 1))
            t0 = time.perf_counter()
            mesh.vertices.foreach_set("co", co_r)
            mesh.update()
            dg.update()
            n = len(ob.evaluated_get(dg).data.vertices)
            again.append(time.perf_counter() - t0)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return min(first), min(again), n


def best_of(f, repeats=REPEATS, setup=None):
    times = []
    for r in range(repeats):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        f(r)
        times.append(time.perf_counter() - t0)
    return min(times)


def ours(V, off, cor, levels):
    """Fresh build + one application, and the cached applications by each path."""
    def fresh(_):
        catmull_clark_refinement(len(V), off, cor, levels).apply(V)

    # (freeing the previous result is not part of a build, as Blender's scene reset is not)
    t_fresh = best_of(fresh, setup=clear_cache)
    ref = catmull_clark_refinement(len(V), off, cor, levels)
    csr = getattr(ref, "apply_operators", ref.apply)   # (older versions: apply is the CSR chain)
    moved = [V * (1.0 + 0.01 * (r + 1)) for r in range(CACHED_REPEATS)]
    old = sparse.use_scipy(False)
    t_native = (best_of(lambda r: ref.apply(moved[r]), CACHED_REPEATS)  # inside Blender: no scipy
                if native.available() else float("nan"))
    was = native.use_native(False)
    t_numpy = best_of(lambda r: ref.apply(moved[r]), CACHED_REPEATS)   # other platforms
    native.use_native(was)
    held = getattr(ref, "held_nbytes", ref.nbytes)     # what the cache keeps for re-application
    ref.ops.ops                                        # the CSR levels (lazy), outside the timings
    t_numpy_csr = best_of(lambda r: csr(moved[r]), 1)
    sparse.use_scipy(True)
    t_scipy = (best_of(lambda r: csr(moved[r]), CACHED_REPEATS) if sparse._sp is not None
               else float("nan"))
    sparse.use_scipy(old)
    return t_fresh, t_native, t_numpy, t_scipy, t_numpy_csr, ref.n_verts, held, ref.nbytes


def main(ks):
    print("| quads | level | Blender first (s) | ours fresh (s) | fresh / Blender | Blender re-eval (s) "
          "| ours cached, native (s) | Blender / native | ours cached, numpy stencils (s) "
          "| Blender / numpy | ours cached, scipy CSR (s) | Blender / scipy "
          "| ours cached, numpy CSR (s) | held for re-application (MiB) | CSR operators (MiB) |")
    print("|" + "---:|" * 15)
    for k in ks:
        V, off, cor = cube(k)
        for levels in (1, 2, 3):
            bf, ba, nb = blender_times(V, cor, levels)
            of, o_nat, o_st, o_sp, o_np, no, held, nbytes = ours(V, off, cor, levels)
            assert nb == no, (nb, no)
            print(f"| {len(cor) // 4:,} | {levels} | {bf:.3f} | {of:.3f} | {of / bf:.2f} | {ba:.3f} "
                  f"| {o_nat:.4f} | {ba / o_nat:.1f}x | {o_st:.4f} | {ba / o_st:.1f}x | {o_sp:.4f} | {ba / o_sp:.1f}x | {o_np:.4f} "
                  f"| {held / 2**20:.1f} | {nbytes / 2**20:.1f} |", flush=True)
            clear_cache()


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [64, 128])
