#!/usr/bin/env python3
"""Metaball polygonization, true distance from the surface against run time, in one run.

Ours (marching cubes with face-centre decisions, vertices at the edge roots: in C through the
advgfx_native library, and the numpy fallback, which is the code before the C path; and the
older six-tetrahedra split) against Blender's own metaball mesh (timed as its depsgraph
evaluation), on the 100-ball benchmark (radius 2, stiffness 2, threshold 0.6, centres uniform in
a 10-unit cube) and on the catalogue's 60-ball scene with six negative elements (radius 1.5),
Blender's field. Every mesh, Blender's included, is measured the same way
(:func:`addon.geometry.implicit.distance.mesh_distance`: face centroids and edge midpoints, each
one's distance from F = T bracketed: the first-order estimate checked by one evaluation, else
the gradient line's root, a path along the gradient curve and foot-point steps; no root within a
cell counts as the cell), in scene units, with its Euler characteristic. Times are the best of 5 runs (3 above 0.5 s, 1 above 2 s); ours on a fresh field,
without the measurement; "with error (s)" is ours end to end with the distance
measurement the operator and the CLI report (best of the same rounds; Blender reports none);
"operator (s)" is ``advgfx.polygonize``'s whole call on the metaball object (reading it, the
kernel, the measurement, the mesh object built and linked, its topology report), the fair
counterpart of Blender's depsgraph evaluation, which builds its mesh too. At
equal error, our time (without and with the error figure) is interpolated log-log between our
runs at the peer's mean and at its max distance. "ours adaptive" rows: the target error
(adaptive refinement of a base mesh, addon/geometry/implicit/refine.py) set 3 % under Blender's
maximum distance at one of its cells, beside Blender's time and mean there.

    python scripts/bench_metaballs.py [--quick]

Prints markdown tables; writes ``docs/metaballs_bench.md`` and ``docs/metaballs_error_vs_time.png``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import bpy  # noqa: F401  (first, see tests/conftest.py)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from addon.geometry import native  # noqa: E402
from addon.geometry.implicit.distance import mesh_distance  # noqa: E402
from addon.geometry.implicit.polygonize import polygonize  # noqa: E402
from addon.geometry.mesh.invariants import invariants  # noqa: E402
from metaball_catalogue import blender_object, evaluate, field_of, scenes  # noqa: E402

SCENES = ("100 balls (benchmark)", "60 balls, 6 negative")
BLENDER = (0.2, 0.1, 0.05)
OURS = {"ours cubes": ("cubes", True, (0.4, 0.28, 0.2, 0.14, 0.1, 0.07, 0.05, 0.035)),
        "ours cubes, numpy fallback": ("cubes", False, (0.28, 0.2)),
        "ours tetrahedra": ("tetrahedra", True, (0.2,))}
SERIES = ("ours cubes",)  # compared at Blender's error
# the adaptive target error: (base cell, the Blender cell whose max distance is the target)
ADAPTIVE = ((0.28, 0.2), (0.2, 0.1), (0.2, 0.05))
_OPS = None  # operators.metaballs, loaded in main


def _best(run, repeats=5):
    best = None
    for i in range(repeats):
        t, out = run()
        if best is None or t < best[0]:
            best = (t, out)
        if t > 2.0 or (i >= 2 and t > 0.5):
            break
    return best


def _triangles(offsets, corners):
    counts = np.diff(offsets)
    first = np.repeat(offsets[:-1], counts - 2)
    k = np.arange(len(first)) - np.repeat(np.cumsum(counts - 2) - (counts - 2), counts - 2)
    return np.column_stack([corners[first], corners[first + k + 1], corners[first + k + 2]])


def _measure(field, mesh, h):
    V, offsets, corners = mesh
    d = mesh_distance(field, V, _triangles(offsets, corners), h)
    return d["mean_abs"], d["max_abs"], invariants(V, offsets, corners).euler


def _runs(name, quick):
    spec = scenes()[name]
    field = field_of(spec)
    rows = []
    obj = blender_object(spec, BLENDER[0])
    for res in BLENDER[:2] if quick else BLENDER:
        obj.data.resolution = res
        t, mesh = _best(lambda: evaluate(obj))
        rows.append(("Blender", res, len(mesh[0]), t, *_measure(field, mesh, res), None, None))
    for series, (method, fast, cells) in OURS.items():
        old = native.use_native(fast)
        try:
            for h in cells[:3] if quick else cells:
                def run():
                    p = polygonize(field_of(spec), h, method=method, measure=False)  # cold hashes
                    return p.time_s, p
                def run_measured():
                    p = polygonize(field_of(spec), h, method=method)  # as the operator runs it
                    return p.time_s + p.measure_time_s, p
                t, p = _best(run)
                e2e, full = _best(run_measured)
                op = _best(lambda: _operator(obj, h))[0] if series in SERIES else None
                rows.append((series, h, len(p.positions), t,
                             *_measure(field, (p.positions, p.offsets, p.corners), h), e2e, op))
        finally:
            native.use_native(old)
    theirs = {r[1]: r for r in rows if r[0] == "Blender"}
    for base, cell in ADAPTIVE:
        if cell not in theirs:
            continue
        V = polygonize(field, base, measure=False).positions
        # relative to the diagonal, as target_error is; 3 % under Blender's max
        target = 0.97 * theirs[cell][5] / float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))

        def run_adaptive():
            p = polygonize(field_of(spec), base, target_error=target)  # measures: it must
            return p.time_s + p.measure_time_s, p
        e2e, p = _best(run_adaptive)
        op = _best(lambda: _operator(obj, base, target))[0]
        rows.append((f"ours adaptive, to Blender {cell:g}'s max", base, len(p.positions), p.time_s,
                     *_measure(field, (p.positions, p.offsets, p.corners), base), e2e, op))
    return rows


def _operator(obj, h, target_error=None):
    """``advgfx.polygonize``'s own call on the metaball object (read the elements, polygonize,
    measure, build and link the mesh object, its topology report): its ``time_s``; the new
    object removed again."""
    report = _OPS.polygonize_report(obj, resolution=h, target_error=target_error)
    out = bpy.data.objects[report["output_object"]]
    mesh = out.data
    bpy.data.objects.remove(out)
    bpy.data.meshes.remove(mesh)
    return report["time_s"], report


def _time_at(rows, series, col, error, tcol=3):
    """Our time (column ``tcol``: 3 polygonization, 7 with the error figure, 8 the operator) at ``error`` in
    column ``col`` (4 mean, 5 max): log-log between our runs."""
    pts = sorted((r[col], r[tcol]) for r in rows if r[0] == series)
    e, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    if not pts or np.log(error) < e.min() or np.log(error) > e.max():
        return None
    order = np.argsort(e)
    return float(np.exp(np.interp(np.log(error), e[order], t[order])))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer resolutions")
    args = ap.parse_args(argv)
    global _OPS
    import _loader
    pkg = _loader.load_package()
    _OPS = importlib.import_module(pkg.__name__ + ".operators.metaballs")
    lines, all_rows = [], {}
    for name in SCENES:
        rows = _runs(name, args.quick)
        all_rows[name] = rows
        lines += [f"### {name}", "", "| method | cell | V | time (s) | mean distance | "
                  "max distance | chi | with error (s) | operator (s) |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        lines += [f"| {s} | {h:g} | {n:,} | {t:.3f} | {mean:.2e} | {mx:.2e} | {chi} | "
                  + " | ".join("–" if x is None else f"{x:.3f}" for x in (e2e, op)) + " |"
                  for s, h, n, t, mean, mx, chi, e2e, op in rows]
        for series in SERIES:
            lines += ["", f"At Blender's error, {series} interpolated (log-log between its runs): "
                      "Blender's time (its depsgraph evaluation, which builds its mesh) / ours "
                      "(> 1: ours faster); ours: the kernel without, then with the error figure "
                      "(no mesh object), then the whole operator (reads the metaball, "
                      "polygonizes, measures, builds and links the mesh object).", "",
                      "| Blender cell | Blender time (s) | ours at its mean (s) | ratio | "
                      "with error (s) | ratio | operator (s) | ratio | ours at its max (s) | "
                      "ratio | with error (s) | ratio | operator (s) | ratio |",
                      "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
            for r in rows:
                if r[0] != "Blender":
                    continue
                cells = []
                for col in (4, 5):
                    for tcol in (3, 7, 8):
                        t = _time_at(rows, series, col, r[col], tcol)
                        cells += ["–", "–"] if t is None else [f"{t:.3f}", f"{r[3] / t:.2f}x"]
                lines.append(f"| {r[1]:g} | {r[3]:.3f} | " + " | ".join(cells) + " |")
        theirs = {r[1]: r for r in rows if r[0] == "Blender"}
        adaptive = [r for r in rows if r[0].startswith("ours adaptive")]
        if adaptive:
            lines += ["", "Adaptive target error (`polygonize(base, target_error=E)`, E 3 % under "
                      "Blender's max at its cell, relative to the diagonal): Blender's time / "
                      "ours with its error figure (the refinement measures as it goes) and the "
                      "whole operator; ours / Blender's mean and max distance (< 1: ours nearer).",
                      "", "| Blender cell | Blender time (s) | base cell | V (Blender) | "
                      "with error (s) | ratio | operator (s) | ratio | mean / Blender's | "
                      "max / Blender's |", "|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
            for r in adaptive:
                b = theirs[float(r[0].split("Blender ")[1].split("'")[0])]
                lines.append(f"| {b[1]:g} | {b[3]:.3f} | {r[1]:g} | {r[2]:,} ({b[2]:,}) | "
                             f"{r[7]:.3f} | {b[3] / r[7]:.2f}x | {r[8]:.3f} | {b[3] / r[8]:.2f}x | "
                             f"{r[4] / b[4]:.2f} | {r[5] / b[5]:.2f} |")
        lines.append("")
    table = "\n".join(lines)
    print(table)
    docs = ROOT / "docs"
    (docs / "metaballs_bench.md").write_text(table + "\n")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return 0
    fig, axes = plt.subplots(2, len(SCENES), figsize=(6 * len(SCENES), 8), squeeze=False)
    for j, name in enumerate(SCENES):
        for i, (col, what) in enumerate(((4, "mean"), (5, "max"))):
            ax = axes[i, j]
            for series in dict.fromkeys(r[0] for r in all_rows[name]):
                for tcol, label in ((3, series), (7, f"{series}, with the error figure"),
                                    (8, f"{series}, the operator")):
                    pts = sorted((r[tcol], r[col]) for r in all_rows[name]
                                 if r[0] == series and r[tcol] is not None)
                    if pts and (tcol == 3 or series in SERIES):
                        ax.loglog(*zip(*pts), {3: "o-", 7: "s--", 8: "^:"}[tcol], label=label)
            ax.set_title(f"{name}: {what} distance")
            ax.set_xlabel("run time (s)")
            ax.set_ylabel(f"{what} distance from the surface (scene units)")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(docs / "metaballs_error_vs_time.png", dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())
