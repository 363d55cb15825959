"""Radiosity vs Cycles' Combined bake on a Cornell box (vertex colours), in one run.

    python scripts/bench_radiosity.py [--quick] [--grid 12] [--reference-samples 4096] [--rounds 5]

The box (1 m, open front): white floor, ceiling and back wall, red left and green right
walls (Principled BSDF, Specular IOR Level 0: diffuse), the middle third of the ceiling emissive
(strength 10, a second material on those faces), each wall a grid of quads (``--grid``). The
reference is Cycles' own bake at high samples (adaptive sampling off, clamps 0, 64 bounces);
error = mean over vertices and channels of |value - reference|. Cycles is baked at fewer samples
and ours at several sample counts and patch sizes; the ratio is Cycles' time at our error
(log-log interpolation along Cycles' rows that are monotone: time up and error down with the
samples; a row that is not is left out and named, a row slowed by the machine is named) over
ours. Ours is timed as the user clicks it (``bpy.ops.advgfx.bake_radiosity`` on the selected
walls), warm (the session's first call, which pays the ray engine's imports, is timed apart), as
Cycles' rows are after its reference bake. Every row is the best of N calls (``calls_for``: N =
``--rounds``, at least 3, for a row under 2 s, 2 under 10 s, else 1), ours and Cycles alternating
call by call in each round so that a change of the machine's load hits both; the load average
at each round's start and the run's total time are printed (~4 min at load ~3).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

WHITE, RED, GREEN = (0.73, 0.73, 0.73), (0.63, 0.065, 0.05), (0.14, 0.45, 0.091)


def _material(bpy, name, colour, emission=None):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:
        mat.use_nodes = True
    p = mat.node_tree.nodes["Principled BSDF"]
    p.inputs["Base Color"].default_value = colour + (1.0,)
    p.inputs["Specular IOR Level"].default_value = 0.0
    p.inputs["Roughness"].default_value = 1.0
    if emission is not None:
        p.inputs["Emission Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        p.inputs["Emission Strength"].default_value = emission
    return mat


def _grid(bpy, name, origin, u, v, n, mat, lamp=None):
    o, u, v = (np.asarray(x, dtype=np.float64) for x in (origin, u, v))
    s = np.linspace(0, 1, n + 1)
    V = (o + s[:, None, None] * u + s[None, :, None] * v).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    faces = np.stack([a, a + n + 1, a + n + 2, a + 1], axis=1)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(V.tolist(), [], faces.tolist())
    mesh.materials.append(mat)
    if lamp is not None:  # the middle third of the grid emits: material 1
        mesh.materials.append(lamp)
        mid = ((i >= n // 3) & (i < n - n // 3) & (j >= n // 3) & (j < n - n // 3)).ravel()
        mesh.polygons.foreach_set("material_index", mid.astype(np.int32))
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def cornell_box(bpy, n=12, strength=10.0):
    """The box's wall objects (normals inwards); the middle third of the ceiling is the lamp
    (its own material on those faces of the ceiling mesh: flush, as in the real box)."""
    white, red, green = _material(bpy, "white", WHITE), _material(bpy, "red", RED), _material(bpy, "green", GREEN)
    lamp = _material(bpy, "lamp", WHITE, strength)
    x, y, z = np.eye(3)
    return [_grid(bpy, "floor", (0, 0, 0), x, y, n, white),
            _grid(bpy, "ceiling", (0, 0, 1), y, x, n, white, lamp),
            _grid(bpy, "back", (0, 1, 0), x, z, n, white),
            _grid(bpy, "left", (0, 0, 0), y, z, n, red),
            _grid(bpy, "right", (1, 0, 0), z, y, n, green)]


def _world_black(bpy):
    scene = bpy.context.scene
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    world = scene.world
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0


def cycles_bake(bpy, objects, samples, bounces=64):
    """Cycles' Combined bake into each object's colour attribute ``cycles``; (seconds, values)."""
    import addon_utils

    addon_utils.enable("cycles")
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device, c.samples, c.use_adaptive_sampling, c.use_denoising = "CPU", samples, False, False
    c.max_bounces = c.diffuse_bounces = bounces
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    c.use_light_tree = True
    bpy.ops.object.select_all(action="DESELECT")
    for o in objects:
        if "cycles" not in o.data.color_attributes:
            o.data.color_attributes.new("cycles", "FLOAT_COLOR", "POINT")
        o.data.color_attributes.active_color_name = "cycles"
        o.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]
    t = time.perf_counter()
    bpy.ops.object.bake(type="COMBINED", target="VERTEX_COLORS")
    dt = time.perf_counter() - t
    return dt, _colours(objects, "cycles")


def _colours(objects, name):
    out = []
    for o in objects:
        attr = o.data.color_attributes[name]
        buf = np.empty(4 * len(attr.data), dtype=np.float32)
        attr.data.foreach_get("color", buf)
        out.append(buf.reshape(-1, 4)[:, :3].astype(np.float64))
    return np.concatenate(out)


def ours(bpy, pkg, objects, samples, patch_size, smoothing=True):
    """What the user clicks: ``bpy.ops.advgfx.bake_radiosity`` on the selected walls (the
    package registered); (seconds, values, stderr, the first wall's report)."""
    import importlib

    reports = importlib.import_module(pkg + ".addon.reports")
    bpy.ops.object.select_all(action="DESELECT")
    for o in objects:
        o.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]
    t = time.perf_counter()
    got = bpy.ops.advgfx.bake_radiosity(samples=samples, patch_size=patch_size, tolerance=1e-4, smoothing=smoothing)
    dt = time.perf_counter() - t
    if got != {"FINISHED"}:
        raise RuntimeError(f"bake_radiosity returned {got}")
    return (dt, _colours(objects, "radiosity"), _colours(objects, "radiosity_stderr"),
            reports.get(objects[0], "bake_radiosity"))


def calls_for(seconds, rounds):
    """How many calls a row gets from the time of its first: ``rounds`` (at least 3) under 2 s
    (a shared machine's load swings a short bake by 2x), 2 under 10 s, else 1."""
    return max(rounds, 3) if seconds < 2.0 else 2 if seconds < 10.0 else 1


def interleaved(ours_jobs, cycles_jobs, rounds):
    """Best of N for every row, ours and Cycles alternating within each round (so a change of
    the machine's load hits both sides): ``*_jobs`` are ``[(key, run)]`` with ``run()`` ->
    (seconds, ...). Round 0 calls every row once and fixes its N (``calls_for``); the later
    rounds call the rows that still need calls. Returns ``{key: (best result, all seconds)}``
    and the load averages (1 min) seen at the start of each round."""
    got, calls, loads = {}, {}, []
    for r in range(max(rounds, 3)):
        a = [(k, f) for k, f in ours_jobs if r == 0 or calls[k] > r]
        b = [(k, f) for k, f in cycles_jobs if r == 0 or calls[k] > r]
        if not a and not b:
            break
        loads.append(os.getloadavg()[0])
        order = [job for pair in zip(a, b) for job in pair] + a[len(b):] + b[len(a):]
        for key, run in order:
            res = run()
            if r == 0:
                calls[key] = calls_for(res[0], rounds)
                got[key] = (res, [res[0]])
            else:
                best, times = got[key]
                got[key] = (res if res[0] < best[0] else best, times + [res[0]])
    return got, loads


def monotone_rows(rows):
    """Cycles' rows fit to interpolate along: sorted by samples, each kept row must take longer
    and reach a lower error than the last kept one; the others are returned apart (flagged).
    Also flags (but keeps) a row whose cost per added sample from the row before is over 2x that
    to the row after: a row slowed by the machine, which bends the interpolation towards it."""
    kept, dropped, slowed = [], [], []
    for r in sorted(rows, key=lambda r: r["samples"]):
        if kept and not (r["time"] > kept[-1]["time"] and r["error"] < kept[-1]["error"]):
            dropped.append(r)
        else:
            kept.append(r)
    for a, b, c in zip(kept, kept[1:], kept[2:]):
        before = (b["time"] - a["time"]) / (b["samples"] - a["samples"])
        after = (c["time"] - b["time"]) / (c["samples"] - b["samples"])
        if before > 2 * after:
            slowed.append(b)
    return kept, dropped, slowed


def picture(bpy, objects, attribute, path, size=(480, 480)):
    """A Workbench render of the box from its open front showing ``attribute`` (flat light)."""
    scene = bpy.context.scene
    for o in objects:
        o.data.color_attributes.active_color_name = attribute
        o.data.color_attributes.render_color_index = o.data.color_attributes.active_color_index
    cam = bpy.data.objects.get("bench_camera")
    if cam is None:
        cam = bpy.data.objects.new("bench_camera", bpy.data.cameras.new("bench_camera"))
        scene.collection.objects.link(cam)
    cam.location = (0.5, -1.35, 0.5)
    cam.rotation_euler = (np.pi / 2, 0, 0)
    cam.data.lens = 30
    scene.camera = cam
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "FLAT"
    scene.display.shading.color_type = "VERTEX"
    scene.view_settings.view_transform = "Standard"
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


def split_study(bpy, pkg, samples=256, size=64, sizes=(0.0, 0.5, 0.1, 0.05)):
    """Whether a finer (or adaptive) patch split would pay where the light changes fast: a 4 m
    floor of 2 triangles with a red cube on it in a small lamp's sharp shadow, a ceiling
    reflector, baked to ``size``² images at each patch size; printed: each one's mean difference
    from the finest, relative to the finest's mean."""
    import importlib
    import math

    radiosity = importlib.import_module(pkg + ".operators.radiosity")
    _world_black(bpy)
    white, red = _material(bpy, "white", (0.8, 0.8, 0.8)), _material(bpy, "red", (0.8, 0.1, 0.1))
    bpy.ops.mesh.primitive_plane_add(size=4)
    floor = bpy.context.object
    floor.data.materials.append(white)
    bpy.ops.mesh.primitive_cube_add(size=0.8, location=(0.3, 0, 0.4))
    cube = bpy.context.object
    cube.data.materials.append(red)
    bpy.ops.mesh.primitive_plane_add(size=2, location=(0, 0, 4), rotation=(math.pi, 0, 0))
    bpy.context.object.data.materials.append(white)
    bpy.ops.mesh.primitive_plane_add(size=0.3, location=(-0.6, 0, 2), rotation=(math.pi, 0, 0))
    bpy.context.object.data.materials.append(_material(bpy, "lamp", (0.8, 0.8, 0.8), emission=40.0))

    def pixels(obj):
        image = bpy.data.images[obj.name + "_radiosity"]
        buf = np.empty(4 * size * size, np.float32)
        image.pixels.foreach_get(buf)
        return buf.reshape(size, size, 4)[..., :3].astype(np.float64)

    got = {}
    for patch in sizes:
        settings = radiosity.settings_from(samples=samples, patch_size=patch)
        t = time.perf_counter()
        rep = radiosity.bake_radiosity_reports([floor, cube], settings, target="IMAGE", image_size=size)[0]
        got[patch] = (time.perf_counter() - t, rep["patches"], pixels(floor), pixels(cube))
    finest = got[sizes[-1]]
    for patch in sizes[:-1]:
        dt, count, a, b = got[patch]
        print(f"patch size {patch}: {count:,} patches, {dt:.2f} s; mean difference from {sizes[-1]} "
              f"({finest[1]:,} patches): floor {np.abs(a - finest[2]).mean() / finest[2].mean():.2%}, "
              f"cube {np.abs(b - finest[3]).mean() / finest[3].mean():.2%}")


BASELINE = """
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1] + "/scripts")
import bpy
import _loader
import bench_radiosity as b
bpy.ops.wm.read_factory_settings(use_empty=True)
package = _loader.load_package()
if hasattr(b, "best_of") or hasattr(b, "interleaved"):  # a checkout whose ours() calls the operator
    package.register()
pkg = package.__name__
walls = b.cornell_box(bpy, int(sys.argv[2]))
b._world_black(bpy)
out = []
for s in json.loads(sys.argv[3]):
    dt, values, err, rep = b.ours(bpy, pkg, walls, s, 0.0)
    out.append(dict(samples=s, time=dt, values=values.tolist(), stderr=float(err.mean()), phases=rep["phases_s"]))
with open(sys.argv[4], "w") as f:
    json.dump(out, f)
"""


def baseline_rows(folder, grid, counts, ref):
    """Rows of another checkout's radiosity (e.g. the main branch before a change) on the same box,
    in a child process with the environment's own packages (its native wheel, not this one's)."""
    import os
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "rows.json")
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        subprocess.run([sys.executable, "-c", BASELINE, str(folder), str(grid), json.dumps(list(counts)), path],
                       check=True, env=env, stdout=subprocess.DEVNULL)
        with open(path) as f:
            got = json.load(f)
    return [dict(method="before", samples=g["samples"], patch=0.0, time=g["time"],
                 error=float(np.abs(np.asarray(g["values"]) - ref).mean()), stderr=g["stderr"], phases=g["phases"])
            for g in got]


def at_error(rows, error, extrapolate=False):
    """Time at ``error`` by log-log interpolation along the rows (sorted by time); None outside
    (``extrapolate``: along the log-log line of the two nearest rows, marked by a negative time)."""
    rows = sorted(rows, key=lambda r: r["time"])
    for a, b in zip(rows, rows[1:]):
        if (a["error"] - error) * (b["error"] - error) <= 0 and a["error"] != b["error"]:
            f = np.log(error / a["error"]) / np.log(b["error"] / a["error"])
            return float(np.exp(np.log(a["time"]) + f * np.log(b["time"] / a["time"])))
    if not extrapolate or len(rows) < 2:
        return None
    a, b = (rows[-2], rows[-1]) if error < rows[-1]["error"] else (rows[0], rows[1])
    f = np.log(error / a["error"]) / np.log(b["error"] / a["error"])
    return -float(np.exp(np.log(a["time"]) + f * np.log(b["time"] / a["time"])))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--grid", type=int, default=12)
    parser.add_argument("--reference-samples", type=int, default=4096)
    parser.add_argument("--picture", default=str(ROOT / "docs" / "radiosity_cornell.png"))
    parser.add_argument("--baseline", default=None,
                        help="another checkout (e.g. /work/main) whose radiosity is timed too, rows 'before'")
    parser.add_argument("--rounds", type=int, default=5, help="best of this many calls (at least 3) for rows under 2 s, 2 under 10 s, else 1; both sides, alternating")
    parser.add_argument("--split-study", action="store_true",
                        help="only: would a finer or adaptive patch split pay (a sharp shadow on big faces)")
    parser.add_argument("--scale", type=int, default=0,
                        help="only time ours on a box of this many wall quads (e.g. 100000), per phase")
    args = parser.parse_args()
    import bpy
    import _loader

    bpy.ops.wm.read_factory_settings(use_empty=True)
    package = _loader.load_package()
    package.register()
    pkg = package.__name__
    if args.split_study:
        split_study(bpy, pkg)
        return
    if args.scale:
        grid = int(round((args.scale / 5) ** 0.5 / 3)) * 3
        walls = cornell_box(bpy, grid)
        for s in (16, 64):
            dt, values, err, rep = ours(bpy, pkg, walls, s, 0.0)
            print(f"{sum(len(w.data.polygons) for w in walls):,} faces, {rep['patches']:,} patches, {s} rays: "
                  f"{dt:.1f} s (bake {rep['time_s']:.1f} s: {rep['phases_s']}), {rep['rays']:,} rays, "
                  f"{rep['iterations']} iterations, stderr mean {rep['stderr_mean']:.4f}")
        return
    t_start = time.perf_counter()
    walls = cornell_box(bpy, args.grid)
    _world_black(bpy)
    objects = walls
    # the first call in the session pays the ray engine's imports and Embree's device (timed
    # apart); every timed row is warm, as Cycles' rows are after its reference bake
    cold = ours(bpy, pkg, objects, 16, 0.0)[0]
    print(f"ours: first call in the session (16 rays) {cold:.3f} s", file=sys.stderr)
    ref_samples = 256 if args.quick else args.reference_samples
    t_ref, ref = cycles_bake(bpy, objects, ref_samples)
    for o in objects:  # keep the reference for the picture
        attr = o.data.color_attributes["cycles"]
        buf = np.empty(4 * len(attr.data), dtype=np.float32)
        attr.data.foreach_get("color", buf)
        o.data.color_attributes.new("cycles_reference", "FLOAT_COLOR", "POINT").data.foreach_set("color", buf)
    print(f"reference: Cycles {ref_samples} samples, {t_ref:.1f} s, mean {ref.mean():.4f}", file=sys.stderr)
    cycles_counts = (16, 64) if args.quick else (16, 32, 64, 128, 256, 1024)
    # smoothing on (the default) at every row; off beside it at 16 and 64 rays (what it buys)
    ours_rows = [(patch, s, True) for patch, counts in ((0.0, (16, 32, 64, 256, 1024)), (0.04, (16, 64, 256)))
                 for s in ((16, 64) if args.quick else counts)] + [(0.0, 16, False), (0.0, 64, False)]
    got, loads = interleaved(
        [(("ours", p, s, sm), lambda p=p, s=s, sm=sm: ours(bpy, pkg, objects, s, p, sm)) for p, s, sm in ours_rows],
        [(("cycles", None, s), lambda s=s: cycles_bake(bpy, objects, s)) for s in cycles_counts], args.rounds)
    loads.append(os.getloadavg()[0])
    rows = []
    for s in cycles_counts:
        (dt, values), times = got[("cycles", None, s)]
        rows.append(dict(method="cycles", samples=s, patch=None, time=dt, error=float(np.abs(values - ref).mean()),
                         stderr=None, times=times))
    cycles_rows = list(rows)
    for patch, s, sm in ours_rows:
        (dt, values, err, rep), times = got[("ours", patch, s, sm)]
        rows.append(dict(method="ours" if sm else "ours, no smoothing", samples=s, patch=patch, time=dt, error=float(np.abs(values - ref).mean()),
                         stderr=float(err.mean()), patches=rep["patches"], rays=rep["rays"],
                         iterations=rep["iterations"], residual=rep["residual"],
                         energy_balance=rep["energy_balance"], phases=rep["phases_s"], times=times))
    # pictures: the finest of ours, and the reference, side by side in two files
    ours(bpy, pkg, objects, 1024 if not args.quick else 64, 0.0)
    picture(bpy, objects, "radiosity", args.picture)
    picture(bpy, objects, "cycles_reference", args.picture.replace(".png", "_cycles.png"))
    print(f"| method | samples | patch size | patches | time (s), best | calls | median (s) | error (mean abs) "
          f"| reported stderr (mean) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        times = r.get("times", [r["time"]])
        print(f"| {r['method']} | {r['samples']} | {r['patch'] if r['patch'] is not None else '-'} | "
              f"{r.get('patches', '-')} | {r['time']:.3f} | {len(times)} | {float(np.median(times)):.3f} | "
              f"{r['error']:.4f} | {r['stderr'] if r['stderr'] is not None else float('nan'):.4f} |")
    kept, dropped, slowed = monotone_rows(cycles_rows)
    print(f"\nCycles' rows interpolated along (time up, error down with samples): "
          f"{', '.join(str(r['samples']) for r in kept)}"
          + (f"; NOT monotone, left out: {', '.join(str(r['samples']) for r in dropped)}" if dropped else
             "; every row monotone")
          + (f"; slowed (cost per sample before it over 2x after it), kept: "
             f"{', '.join(str(r['samples']) for r in slowed)}" if slowed else ""))
    print("\n| ours | time (s) | error | Cycles time at that error (s) | Cycles / ours |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        if r["method"] == "cycles":
            continue
        tc = at_error(kept, r["error"], extrapolate=True)
        ratio = f"{abs(tc) / r['time']:.1f}x" + (" (extrapolated)" if tc < 0 else "")
        print(f"| {r['method']}: {r['samples']} rays, patch {r['patch']} | {r['time']:.3f} | {r['error']:.4f} | "
              f"{abs(tc):.2f}{' (extrapolated)' if tc < 0 else ''} | {ratio} |")
    print(f"\nload average (1 min) at each round's start and at the end: {', '.join(f'{x:.1f}' for x in loads)}; "
          f"whole run {time.perf_counter() - t_start:.0f} s")
    print(f"\nours, first call in the session (16 rays, faces): {cold:.3f} s", file=sys.stderr)
    print(json.dumps({"reference_time": t_ref, "first_call_time": cold, "reference_samples": ref_samples,
                      "loads": loads, "rows": rows}), file=sys.stderr)


if __name__ == "__main__":
    main()
