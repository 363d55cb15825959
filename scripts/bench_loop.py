"""Benchmark: our Loop and Butterfly vs igl.loop and pymeshlab's Loop and Butterfly filters.

Icospheres of 20,480 and 81,920 triangles, levels 1 and 2, in one run. "fresh" builds the
topology and operators from scratch (cache off) and applies them, numpy only (as inside
Blender); "cached" re-applies a built refinement to new positions (animation, shape keys):
through its numpy stencils (``Refinement.apply``, what runs inside Blender) and, for reference,
through the CSR operators with the numpy and the scipy product (``apply_operators``). Ratios are
peer time / ours (> 1: we are faster). Best of ``--repeat`` runs.

Usage: python scripts/bench_loop.py [--repeat 3] [--sizes 5 6]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

try:  # bpy before pymeshlab in one process
    import bpy  # noqa: F401
except ImportError:
    pass

import numpy as np  # noqa: E402

from addon.geometry.subdivision import sparse  # noqa: E402
from addon.geometry.subdivision.butterfly import butterfly_refinement  # noqa: E402
from addon.geometry.subdivision.loop import loop_refinement  # noqa: E402
from tests.meshes import icosphere  # noqa: E402


def best(fn, repeat):
    t = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t = min(t, time.perf_counter() - t0)
    return t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 6], help="icosphere levels")
    args = ap.parse_args(argv)
    import igl
    import pymeshlab

    def pml(V, F, filt, levels):
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(V, F))
        getattr(ms, filt)(iterations=levels, threshold=pymeshlab.PercentageValue(0))
        return ms.current_mesh().vertex_matrix()

    rows = []
    for size in args.sizes:
        V, o, c = icosphere(size)
        F = c.reshape(-1, 3)
        W = V * 1.01
        for levels in (1, 2):
            r = {"tris": len(F), "levels": levels}
            r["igl"] = best(lambda: igl.loop(V, F, levels), args.repeat)
            r["pml_loop"] = best(lambda: pml(V, F, "meshing_surface_subdivision_loop", levels), args.repeat)
            r["pml_bfly"] = best(lambda: pml(V, F, "meshing_surface_subdivision_butterfly", levels), args.repeat)
            old = sparse.use_scipy(False)
            try:
                r["loop_fresh"] = best(lambda: loop_refinement(
                    len(V), o, c, levels, beta="WARREN", cache=False).apply(V), args.repeat)
                r["bfly_fresh"] = best(lambda: butterfly_refinement(
                    len(V), o, c, levels, cache=False).apply(V), args.repeat)
                ref = loop_refinement(len(V), o, c, levels, beta="WARREN", cache=False)
                bref = butterfly_refinement(len(V), o, c, levels, cache=False)
                for name, R in (("loop", ref), ("bfly", bref)):
                    R.apply(W)
                    r[f"{name}_cached"] = best(lambda: R.apply(W), max(args.repeat, 5))
                    for mode, flag in (("np", False), ("sp", True)):
                        sparse.use_scipy(flag)
                        R.apply_operators(W)
                        r[f"{name}_csr_{mode}"] = best(lambda: R.apply_operators(W), max(args.repeat, 5))
                    sparse.use_scipy(False)
            finally:
                sparse.use_scipy(old)
            rows.append(r)

    def ms(t):
        return f"{1000 * t:.1f}"

    print("\n### Loop (Warren's beta, as igl.loop)\n")
    print("| triangles | levels | igl.loop ms | pymeshlab Loop ms | ours fresh ms | igl / ours fresh "
          "| pymeshlab / ours fresh | ours cached ms (stencils) | igl / ours cached "
          "| CSR cached ms (numpy / scipy) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['tris']:,} | {r['levels']} | {ms(r['igl'])} | {ms(r['pml_loop'])} "
              f"| {ms(r['loop_fresh'])} | {r['igl'] / r['loop_fresh']:.2f} "
              f"| {r['pml_loop'] / r['loop_fresh']:.2f} | {ms(r['loop_cached'])} "
              f"| {r['igl'] / r['loop_cached']:.1f} "
              f"| {ms(r['loop_csr_np'])} / {ms(r['loop_csr_sp'])} |")
    print("\n### Butterfly (modified rules)\n")
    print("| triangles | levels | pymeshlab Butterfly ms | ours fresh ms | pymeshlab / ours fresh "
          "| ours cached ms (stencils) | pymeshlab / ours cached | CSR cached ms (numpy / scipy) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['tris']:,} | {r['levels']} | {ms(r['pml_bfly'])} | {ms(r['bfly_fresh'])} "
              f"| {r['pml_bfly'] / r['bfly_fresh']:.2f} | {ms(r['bfly_cached'])} "
              f"| {r['pml_bfly'] / r['bfly_cached']:.1f} "
              f"| {ms(r['bfly_csr_np'])} / {ms(r['bfly_csr_sp'])} |")

if __name__ == "__main__":
    main()
