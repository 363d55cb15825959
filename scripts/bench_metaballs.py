#!/usr/bin/env python3
"""Metaball polygonization, error against run time, in one run:

ours (adaptive octree and uniform grid; vertices by the lecture's linear interpolation, by linear
interpolation + 3 gradient Newton steps, or by the root of F - T on each vertex's edge) vs
Blender's own metaball mesh (depsgraph-evaluated) and ``skimage.measure.marching_cubes`` on a
dense grid of the same field, for 10 and 100 balls (radius 2, stiffness 2, threshold 0.6, centres
uniform in a 10-unit cube, Blender's field). Errors are the max / mean first-order distance
``|F - T| / |grad F|`` over the output vertices, in scene units (the issue's figure), and the same
at the face centroids (how far the flat faces stray between their vertices: it falls with the
cell, not with the vertex placement). Times are the best of 3 runs (1 when a run takes > 2 s),
each of ours on a fresh field (its spatial hashes built inside the timing). Prints a markdown
table and a summary; writes ``docs/metaballs_error_vs_time.png`` (log-log) and
``docs/metaballs_bench.md``.

    python scripts/bench_metaballs.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import bpy  # noqa: F401  (first, see tests/conftest.py)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from addon.geometry.implicit.error import surface_error  # noqa: E402
from addon.geometry.implicit.metaballs import metaball_field  # noqa: E402
from addon.geometry.implicit.polygonize import polygonize  # noqa: E402


def _best(run, repeats=3):
    """``run() -> (seconds, result)``: the fastest of ``repeats`` runs (1 if a run takes > 2 s)."""
    best = None
    for _ in range(repeats):
        t, out = run()
        if best is None or t < best[0]:
            best = (t, out)
        if t > 2.0:
            break
    return best


def _blender_runs(centers, resolutions):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mb = bpy.data.metaballs.new("Bench")
    mb.threshold = 0.6
    for c in centers:
        el = mb.elements.new()
        el.co, el.radius, el.stiffness = c, 2.0, 2.0
    obj = bpy.data.objects.new("Bench", mb)
    bpy.context.scene.collection.objects.link(obj)
    out = []
    for res in resolutions:
        mb.resolution = res

        def run():
            mb.update_tag()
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
            offsets = np.append(starts, len(corners)).astype(np.int64)
            return elapsed, (V.reshape(n, 3).astype(np.float64), offsets, corners.astype(np.int64))

        t, mesh = _best(run)
        out.append((f"Blender mesh res {res:g}", t, mesh))
    return out


def _skimage_runs(field, sizes):
    from skimage.measure import marching_cubes

    lo, hi = field.bounds()
    out = []
    for n in sizes:
        def run():
            start = time.perf_counter()
            axes = [np.linspace(lo[a], hi[a], n) for a in range(3)]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            vol = field.values(grid).reshape(n, n, n)
            sample = time.perf_counter() - start
            verts, faces, _, _ = marching_cubes(vol, level=field.threshold,
                                                spacing=tuple((hi - lo) / (n - 1)))
            elapsed = time.perf_counter() - start
            offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
            return elapsed, (sample, (verts + lo, offsets, faces.ravel().astype(np.int64)))

        t, (sample, mesh) = _best(run)
        out.append((f"skimage {n}^3 (sampling {sample:.2f} s)", t, mesh))
    return out


def _ours(centers, h, adaptive, newton_steps, edge_steps):
    def run():
        field = metaball_field(centers, radius=2.0, stiffness=2.0, threshold=0.6)  # cold hashes
        p = polygonize(field, h, adaptive=adaptive, newton_steps=newton_steps,
                       edge_steps=edge_steps)
        return p.time_s, (p.positions, p.offsets, p.corners)

    return _best(run)


# (series name, row label, adaptive, newton_steps, edge_steps, cell sizes)
OURS = (
    ("ours, linear t (lecture)", "ours adaptive, linear t", True, 0, 0, (0.4, 0.2, 0.1)),
    ("ours, linear + 3 gradient Newton (before)", "ours adaptive, linear + 3 gradient Newton",
     True, 3, 0, (0.4, 0.2, 0.1)),
    ("ours adaptive, edge roots", "ours adaptive, edge roots", True, 1, None,
     (0.8, 0.4, 0.2, 0.1)),
    ("ours uniform, edge roots", "ours uniform, edge roots", False, 1, None, (0.8, 0.4, 0.2)),
    ("ours uniform, linear t", "ours uniform, linear t", False, 0, 0, (0.4, 0.2)),
)


def _errors(field, mesh):
    V, offsets, corners = mesh
    e = surface_error(field, V)
    counts = np.diff(offsets)
    centroids = np.add.reduceat(V[corners], offsets[:-1], axis=0) / counts[:, None]
    c = surface_error(field, centroids)
    return e["max_abs"], e["mean_abs"], c["max_abs"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="10 balls only, fewer resolutions")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(1)
    rows, series = [], {}
    for k in ((10,) if args.quick else (10, 100)):
        centers = rng.uniform(0, 10, (k, 3))
        field = metaball_field(centers, radius=2.0, stiffness=2.0, threshold=0.6)
        runs = []
        for label, t, mesh in _blender_runs(centers, (0.2, 0.1, 0.05)):
            runs.append(("Blender", label, t, mesh))
        for label, t, mesh in _skimage_runs(field, (64, 128) if args.quick else (64, 128, 256)):
            runs.append(("skimage", label, t, mesh))
        for series_name, label, adaptive, steps, edge, cells in OURS:
            for h in cells:
                t, mesh = _ours(centers, h, adaptive, steps, edge)
                runs.append((series_name, f"{label}, h {h:g}", t, mesh))
        for method, label, t, mesh in runs:
            emax, emean, cmax = _errors(field, mesh)
            rows.append((k, method, label, len(mesh[0]), t, emax, emean, cmax))
            series.setdefault((k, method), []).append((t, emax))
    ks = sorted({r[0] for r in rows})
    best_blender = {k: min(r[5] for r in rows if r[0] == k and r[1] == "Blender" and r[4] <= 1.0)
                    for k in ks}
    lines = ["| balls | method | V | time (s) | max error | mean error | max error / Blender's "
             "best in 1 s | max error at face centroids |",
             "|---:|---|---:|---:|---:|---:|---:|---:|"]
    for k, _, label, n, t, emax, emean, cmax in rows:
        lines.append(f"| {k} | {label} | {n:,} | {t:.3f} | {emax:.2e} | {emean:.2e} | "
                     f"{emax / best_blender[k]:.2g} | {cmax:.2e} |")
    lines += ["", "| balls | method | best max error in 1 s | vs Blender's best in 1 s |",
              "|---:|---|---:|---:|"]
    for k in ks:
        for method in dict.fromkeys(r[1] for r in rows if r[0] == k):
            within = [r[5] for r in rows if r[0] == k and r[1] == method and r[4] <= 1.0]
            if within:
                lines.append(f"| {k} | {method} | {min(within):.2e} | "
                             f"{best_blender[k] / min(within):.3g}x lower |")
    lines += ["", "At equal max error: the fastest run of ours (edge roots, adaptive or uniform) "
              "whose max error is at most the peer's, against the peer's time.", "",
              "| balls | peer run | peer time (s) | peer max error | our fastest run at that error | "
              "our time (s) | speed-up |", "|---:|---|---:|---:|---|---:|---:|"]
    for k in ks:
        ours = [r for r in rows if r[0] == k and "edge roots" in r[1]]
        for r in rows:
            if r[0] != k or r[1] not in ("Blender", "skimage"):
                continue
            ok = [o for o in ours if o[5] <= r[5]]
            if ok:
                o = min(ok, key=lambda o: o[4])
                lines.append(f"| {k} | {r[2]} | {r[4]:.3f} | {r[5]:.2e} | {o[2]} | {o[4]:.3f} | "
                             f"{r[4] / o[4]:.3g}x |")
    lines += ["", "The same at equal max error at the face centroids (the flat faces' distance from the "
              "surface between vertices: set by the cell, not by the vertex placement).", "",
              "| balls | peer run | peer time (s) | peer centroid error | our fastest run at that "
              "error | our time (s) | speed-up |", "|---:|---|---:|---:|---|---:|---:|"]
    for k in ks:
        ours = [r for r in rows if r[0] == k and "edge roots" in r[1]]
        for r in rows:
            if r[0] != k or r[1] not in ("Blender", "skimage"):
                continue
            ok = [o for o in ours if o[7] <= r[7]]
            if ok:
                o = min(ok, key=lambda o: o[4])
                lines.append(f"| {k} | {r[2]} | {r[4]:.3f} | {r[7]:.2e} | {o[2]} | {o[4]:.3f} | "
                             f"{r[4] / o[4]:.3g}x |")
            else:
                lines.append(f"| {k} | {r[2]} | {r[4]:.3f} | {r[7]:.2e} | none of ours | | |")
    table = "\n".join(lines)
    print(table)
    docs = ROOT / "docs"
    docs.mkdir(exist_ok=True)
    (docs / "metaballs_bench.md").write_text(table + "\n")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing: no plot", file=sys.stderr)
        return 0
    fig, axes = plt.subplots(1, len(ks), figsize=(6 * len(ks), 4.5), squeeze=False)
    for ax, k in zip(axes[0], ks):
        for (kk, method), pts in sorted(series.items()):
            if kk != k:
                continue
            pts = sorted(pts)
            ax.loglog([p[0] for p in pts], [max(p[1], 1e-16) for p in pts], "o-", label=method)
        ax.set_title(f"{k} balls (Blender's field)")
        ax.set_xlabel("run time (s)")
        ax.set_ylabel("max first-order surface error (scene units)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(docs / "metaballs_error_vs_time.png", dpi=110)
    print(f"wrote {docs / 'metaballs_error_vs_time.png'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
