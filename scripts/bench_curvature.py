#!/usr/bin/env python3
"""Benchmark: discrete Gaussian curvature on ~1M-face meshes, beside libigl and pymeshlab in one run.

Speed (triangle torus, quad torus): ours = angle deficit + mixed-area K from positions and
faces, cold (topology built inside) and warm (``Topology`` reused, as an operator that already
has it would); igl = ``gaussian_curvature`` + ``massmatrix(MASSMATRIX_TYPE_VORONOI)`` (+ the
division); pymeshlab = its Gaussian-curvature filter, with the cost of building its mesh
listed apart.

Accuracy (icosphere, exact K = 1 / r^2): max relative error of each route.

    python scripts/bench_curvature.py [--size 1000] [--level 8] [--repeat 3]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

try:  # bpy before pymeshlab (both ship Embree); neither is needed by our kernel
    import bpy  # noqa: F401
except ImportError:
    pass

import meshes  # noqa: E402
from addon.geometry.curvature import curvature  # noqa: E402
from addon.geometry.mesh.topology import Topology  # noqa: E402


def best(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def igl_K(igl, V, F):
    ad = igl.gaussian_curvature(V, F)
    return ad / igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()


def meshlab_K(pymeshlab, V, F):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F))
    ms.compute_scalar_by_discrete_curvature_per_vertex(curvaturetype="Gaussian Curvature")
    return ms.current_mesh().vertex_scalar_array()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=1000, help="torus grid is size x size/2")
    parser.add_argument("--level", type=int, default=8, help="icosphere subdivision level")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    try:
        import igl
    except ImportError:
        igl = None
    try:
        import pymeshlab
    except ImportError:
        pymeshlab = None
    n, rep = args.size, args.repeat
    nan = float("nan")

    print("| mesh | faces | ours cold (s) | ours warm (s) | igl (s) | pymeshlab (s) "
          "| pymeshlab mesh build (s) | cold / igl | warm / igl | cold / pymeshlab |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for triangles in (True, False):
        V, o, c = meshes.torus(n, n // 2, triangles=triangles)
        cold, _ = best(lambda: curvature(V, o, c), rep)
        topo = Topology(len(V), o, c)
        curvature(V, o, c, topo=topo)
        warm, _ = best(lambda: curvature(V, o, c, topo=topo), rep)
        t_igl = t_ml = t_build = nan
        if triangles:
            F = c.reshape(-1, 3)
            if igl is not None:
                t_igl, _ = best(lambda: igl_K(igl, V, F), rep)
            if pymeshlab is not None:
                t_build, _ = best(lambda: pymeshlab.Mesh(V, F), rep)
                ms = pymeshlab.MeshSet()
                ms.add_mesh(pymeshlab.Mesh(V, F))
                t_ml, _ = best(lambda: ms.compute_scalar_by_discrete_curvature_per_vertex(
                    curvaturetype="Gaussian Curvature"), rep)
        kind = "triangle torus" if triangles else "quad torus"
        print(f"| {kind} | {len(o) - 1:,} | {cold:.3f} | {warm:.3f} | {t_igl:.3f} | {t_ml:.3f} "
              f"| {t_build:.3f} | {cold / t_igl:.2f} | {warm / t_igl:.2f} | {cold / t_ml:.2f} |")

    V, o, c = meshes.icosphere(args.level, radius=1.0)
    F = c.reshape(-1, 3)
    print(f"\nicosphere level {args.level} ({len(F):,} faces), exact K = 1: max |K - 1|\n")
    print("| route | max relative error | Gauss-Bonnet residual |")
    print("|---|---:|---:|")
    res = curvature(V, o, c)
    print(f"| ours (mixed) | {np.abs(res.gaussian_curvature - 1).max():.6e} "
          f"| {res.gauss_bonnet_residual:.1e} |")
    if igl is not None:
        K = igl_K(igl, V, F)
        print(f"| igl defect / igl Voronoi mass | {np.abs(K - 1).max():.6e} "
              f"| {igl.gaussian_curvature(V, F).sum() - 4 * np.pi:.1e} |")
    if pymeshlab is not None:
        print(f"| pymeshlab Gaussian | {np.abs(meshlab_K(pymeshlab, V, F) - 1).max():.2e} | n/a |")


if __name__ == "__main__":
    main()
