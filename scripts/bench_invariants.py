#!/usr/bin/env python3
"""Benchmark: the invariants kernel on ~1M-face meshes, beside libigl in the same run.

igl has no single call for all of it; the peer column adds up the calls that cover the same
ground on a triangle mesh (edge topology, boundary loops, connected components, angle defect).

    python scripts/bench_invariants.py [--size 1000] [--repeat 3]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import meshes  # noqa: E402
from addon.geometry.mesh.invariants import invariants  # noqa: E402


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=1000, help="torus grid is size x size/2")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    try:
        import igl
    except ImportError:
        igl = None
    n = args.size
    print("| mesh | faces | ours (s) | igl (s) | ours / igl |")
    print("|---|---:|---:|---:|---:|")
    for triangles in (False, True):
        V, o, c = meshes.torus(n, n // 2, triangles=triangles)
        ours = best(lambda: invariants(V, o, c), args.repeat)
        peer = float("nan")
        if igl is not None and triangles:
            F = c.reshape(-1, 3)

            def igl_all():
                igl.edge_topology(V, F)
                igl.boundary_loop(F)
                igl.facet_components(F)
                igl.gaussian_curvature(V, F)
                igl.euler_characteristic(F)

            peer = best(igl_all, args.repeat)
        kind = "triangle torus" if triangles else "quad torus"
        print(f"| {kind} | {len(o) - 1:,} | {ours:.3f} | {peer:.3f} | {ours / peer:.2f} |")


if __name__ == "__main__":
    main()
