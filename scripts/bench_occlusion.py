#!/usr/bin/env python3
"""Ambient occlusion: ours vs Cycles' AO bake (vertex colours, or an image) vs pymeshlab's Embree AO.

Scene: Suzanne with a Subdivision Surface modifier (level 3) applied, 31,658 vertices, smooth
shaded, on an 8 m ground plane. Error: mean absolute difference to a 4,096-ray cosine-weighted
reference (ours, another seed) on every 50th vertex. Prints a markdown table and writes a
log-log plot of error against time (``docs/occlusion_bench.png``).

    python scripts/bench_occlusion.py [--quick] [--samples 16,64,256,1024] [--numpy]
    python scripts/bench_occlusion.py --image 512 [--image 2048]   (the image target, below)

``--image S``: the AO *map* of issue 21, end to end, ``bpy.ops.advgfx.bake_ao(target='IMAGE')``
against ``bpy.ops.object.bake(type='AO')`` into an S x S float image (its setup included: the
image, the material's active image node). Scene: Suzanne subdivided twice (7,872 faces, smooth
shaded), Smart UV Project (island margin 0.02), on a 10 x 10 plane; AO distance 10, margin 0.
Error = mean |AO - Cycles at ``--reference-samples``| over the texels both bake (the reference
is cached in the temporary directory: minutes to make). Cycles' adaptive sampling is off.

pymeshlab runs in a subprocess (pymeshlab and bpy each ship Embree and cannot share a process
in the wrong import order; a subprocess also keeps its threads off our timings), waiting while
ours runs: each of our default rows and pymeshlab's row of the same ray count are timed in
alternation, best of ``--repeat``, so that other jobs on a shared machine slow both alike.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bpy  # before anything that might load pymeshlab
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import _loader  # noqa: E402

PYMESHLAB = r"""
import json, sys, time
import numpy as np
import pymeshlab
z = np.load(sys.argv[1])
for line in sys.stdin:  # one ray count per line, one JSON answer per line
    rays = int(line)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=z["V"], face_matrix=z["T"]))
    t = time.perf_counter()
    ms.apply_filter("compute_scalar_ambient_occlusion", rays=rays)
    dt = time.perf_counter() - t
    # MeshLab sums max(0, n . d) over visible directions spread over the whole sphere; an open
    # vertex collects rays * E[max(0, cos)] = rays / 4, so this is the cosine-weighted AO
    q = ms.current_mesh().vertex_scalar_array()[: int(z["n"])] / (rays / 4)
    print(json.dumps([dt, q.tolist()]), flush=True)
"""


def _suzanne(levels):
    """A factory-empty scene with Suzanne at (0, 0, 1), subdivided ``levels`` times, smooth."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add(size=2, location=(0, 0, 1))
    suzanne = bpy.context.object
    mod = suzanne.modifiers.new("subsurf", "SUBSURF")
    mod.levels = levels
    bpy.ops.object.modifier_apply(modifier=mod.name)
    bpy.ops.object.shade_smooth()
    return suzanne


def build_scene():
    suzanne = _suzanne(3)
    bpy.ops.mesh.primitive_plane_add(size=8)
    plane = bpy.context.object
    return suzanne, plane


def world_arrays(objs):
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.occlusion.surface import fan_triangles

    Vs, Ts, base = [], [], 0
    for o in objs:
        a = bridge.read_object(o)
        M = np.array(o.matrix_world)
        Vs.append(a.positions @ M[:3, :3].T + M[:3, 3])
        Ts.append(fan_triangles(a.offsets, a.corners) + base)
        base += a.n_verts
    return np.vstack(Vs), np.vstack(Ts)


def _cycles_scene(samples, distance):
    """Cycles on the CPU at ``samples`` (adaptive sampling and denoising off), AO ``distance``."""
    import addon_utils

    addon_utils.enable("cycles")
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    scene.world.light_settings.distance = distance
    return scene


def cycles_bake(obj, samples):
    _cycles_scene(samples, 1e4)  # no limit, as ours
    mesh = obj.data
    if "cycles_ao" not in mesh.color_attributes:
        mesh.color_attributes.new("cycles_ao", "FLOAT_COLOR", "POINT")
    mesh.color_attributes.active_color_name = "cycles_ao"
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    t = time.perf_counter()
    bpy.ops.object.bake(type="AO", target="VERTEX_COLORS")
    dt = time.perf_counter() - t
    buf = np.empty(4 * len(mesh.vertices), dtype=np.float32)
    mesh.color_attributes["cycles_ao"].data.foreach_get("color", buf)
    return dt, buf.reshape(-1, 4)[:, 0].astype(np.float64)


def plot(rows, path):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("bench: matplotlib not installed, no plot", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    series = {}
    for r in rows:
        series.setdefault(r["method"], []).append(r)
    for name, rs in series.items():
        rs = sorted(rs, key=lambda r: r["time"])
        ax.loglog([r["time"] for r in rs], [r["error"] for r in rs], "o-", label=name)
        for r in rs:
            ax.annotate(r["label"], (r["time"], r["error"]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean |AO - reference|")
    ax.set_title("Per-vertex AO, Suzanne (31,658 vertices) on a plane")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    print(f"bench: wrote {path}", file=sys.stderr)



def build_image_scene():
    """Suzanne subdivided twice (7,872 faces, smooth), Smart UV Project (margin 0.02), on a 10 x 10
    plane; the Suzanne object selected and active."""
    suzanne = _suzanne(2)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.uv.smart_project(island_margin=0.02)
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.ops.mesh.primitive_plane_add(size=10)
    plane = bpy.context.object
    _select_only(suzanne)
    return suzanne, plane


def _select_only(obj):
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def _image_pixels(img, size):
    buf = np.empty(size * size * 4, dtype=np.float32)
    img.pixels.foreach_get(buf)
    return buf.reshape(size, size, 4)[..., 0].astype(np.float64)


def cycles_image_bake(obj, samples, size, distance):
    """(seconds, (size, size) AO) of Cycles' AO bake into a float image, timed with its setup
    (the image, the material's active image texture node) as a user does it."""
    _cycles_scene(samples, distance)
    _select_only(obj)
    t = time.perf_counter()
    old = bpy.data.images.get("cycles_ao")
    if old is not None:
        bpy.data.images.remove(old)
    img = bpy.data.images.new("cycles_ao", size, size, float_buffer=True, alpha=False)
    img.colorspace_settings.name = "Non-Color"
    mat = obj.active_material
    if mat is None:
        mat = bpy.data.materials.new("bake")
        obj.data.materials.append(mat)
    if mat.node_tree is None:
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    node = nodes.get("cycles_ao") or nodes.new("ShaderNodeTexImage")
    node.name, node.image = "cycles_ao", img
    nodes.active = node
    bpy.ops.object.bake(type="AO", margin=0, use_clear=True)
    ao = _image_pixels(img, size)
    return time.perf_counter() - t, ao


def ours_image_bake(obj, size, distance, path, **kw):
    """(seconds, (size, size) AO, report) of ``bpy.ops.advgfx.bake_ao(target='IMAGE')``."""
    from advanced_graphics_toolkit.addon import reports
    from advanced_graphics_toolkit.addon.geometry.occlusion.raycast import clear_engine_cache

    _select_only(obj)
    clear_engine_cache()
    t = time.perf_counter()
    bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=size, margin=0, max_distance=distance, float_buffer=True,
                           image_path=path, use_material=False, **kw)
    dt = time.perf_counter() - t
    report = reports.get(obj, "bake_ao")
    return dt, _image_pixels(bpy.data.images[report["image"]], size), report


def _cached_reference(obj, samples, size, distance, fresh=False, wait=0.0):
    cache = Path(tempfile.gettempdir()) / "advgfx_bench"
    cache.mkdir(exist_ok=True)
    v = ".".join(map(str, bpy.app.version))
    f = cache / f"cycles_ao_suzanne_{size}_{samples}_d{distance:g}_b{v}.npy"
    deadline = time.perf_counter() + wait  # another process may be baking it (--wait-reference)
    while not f.exists() and time.perf_counter() < deadline:
        time.sleep(5)
    if f.exists() and not fresh:
        return np.load(f)
    t = time.perf_counter()
    _, ao = cycles_image_bake(obj, samples, size, distance)
    print(f"bench: Cycles reference {samples} samples at {size}: {time.perf_counter() - t:.0f} s", file=sys.stderr)
    np.save(f, ao)
    return ao


def _time_at(points, error):
    """Time at ``error`` interpolated log-log along (error, time) points, or None out of range."""
    pts = sorted(points)
    if len(pts) < 2 or not pts[0][0] <= error <= pts[-1][0]:
        return None
    e, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.exp(np.interp(np.log(error), e, t)))


def image_bench(args, size):
    """The image target against Cycles' image bake at one size: rows, then the equal-error ratios.
    The timed runs come first, the reference (cached, or baked now: minutes) after them."""
    distance = 10.0
    suzanne, _plane = build_image_scene()
    tmp = tempfile.TemporaryDirectory()
    path = str(Path(tmp.name) / "ao.exr")
    rows = []

    ours_specs = ([dict(samples=s) for s in args.image_samples]
                  + [dict(samples=args.image_cap, tolerance=t) for t in args.image_tolerances]
                  + [dict(samples=s, smoothing=False) for s in args.image_raw_samples])
    cycles_samples = args.image_cycles or [s for s in (16, 64, 256) if size <= 512 or s <= 64]
    runs = []
    for spec in ours_specs:
        best = None
        for _ in range(max(1, args.repeat)):
            dt, ao, report = ours_image_bake(suzanne, size, distance, path, **spec)
            best = (dt, ao, report) if best is None or dt < best[0] else best
        runs.append((spec, best))
        print(f"bench: ours {spec}: {best[0]:.2f} s", file=sys.stderr)
    cycles = []
    for s in cycles_samples:
        cycles.append((s, cycles_image_bake(suzanne, s, size, distance)))
        print(f"bench: Cycles {s}: {cycles[-1][1][0]:.2f} s", file=sys.stderr)
    tmp.cleanup()
    ref = _cached_reference(suzanne, args.reference_samples, size, distance, args.fresh_reference,
                            args.wait_reference)
    # the texels both bake: ours (margin 0: the others stay exactly 1) and Cycles' (> 0)
    both = np.any([ao < 1.0 for _, (_, ao, _) in runs], axis=0) & (ref > 0)

    def error(ao):
        return float(np.abs(ao - ref)[both].mean())

    for spec, (dt, ao, report) in runs:
        label = f"tol {spec['tolerance']} (cap {spec['samples']})" if "tolerance" in spec else str(spec["samples"])
        method = ("ours (no smoothing)" if spec.get("smoothing") is False
                  else "ours adaptive" if "tolerance" in spec else "ours")
        rows.append(dict(method=method, label=label, rays=report["rays"], time=dt, error=error(ao),
                         stderr=report["stderr_mean"], smoothed=report["texels_smoothed"] / report["texels"]))
    for s, (dt, ao) in cycles:
        rows.append(dict(method="Cycles", label=str(s), rays=s * int(both.sum()), time=dt, error=error(ao),
                         stderr=float("nan"), smoothed=0.0))
    return rows, int(both.sum())


def image_honesty(size=128, pick_every=1, seeds=16, samples=(16, 64, 256), smoothing=True):
    """Reported / actual per-texel standard error on every ``pick_every``-th texel of the bench
    scene at ``size`` (coarse: the texel footprints are wide), over ``seeds`` independent bakes (root mean square of the reported error over the
    spread of the estimate), through the kernel with the operator's arrays."""
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.occlusion.ao import AOSettings
    from advanced_graphics_toolkit.addon.geometry.occlusion.targets import texel_ambient_occlusion

    suzanne, plane = build_image_scene()
    a = bridge.read_object(suzanne, evaluated=True)
    others = [world_arrays([plane])]
    out = {}
    for s in samples:
        runs = [texel_ambient_occlusion(a.positions, a.offsets, a.corners, a.attributes[a.active_uv].values, size,
                                        others, AOSettings(samples=s, seed=500 + k, max_distance=10.0),
                                        matrix=np.array(suzanne.matrix_world), smoothing=smoothing)[1]
                for k in range(seeds)]
        ao = np.array([r.ao[::pick_every] for r in runs])
        reported = np.array([r.stderr[::pick_every] for r in runs]) ** 2
        out[s] = float(np.sqrt(reported.mean(axis=0).sum() / ao.var(axis=0, ddof=1).sum()))
    return out


def image_main(args):
    pkg = _loader.load_package()
    pkg.register()
    for size in args.image:
        rows, n = image_bench(args, size)
        print(f"\n{size} x {size} image, {n:,} texels both bake; error = mean |AO - Cycles at "
              f"{args.reference_samples} samples|\n")
        print("| method | samples | rays | time (s) | error | reported stderr (mean) | texels smoothed |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            print(f"| {r['method']} | {r['label']} | {r['rays']:,} | {r['time']:.2f} | {r['error']:.4f} | "
                  f"{r['stderr']:.4f} | {100 * r['smoothed']:.0f}% |")
        # the reference's own noise: Cycles' error extrapolated log-log along its last two rows
        # to the reference's samples (its stratified error falls faster than 1 / sqrt(samples))
        cyc = sorted((int(r["label"]), r["error"]) for r in rows if r["method"] == "Cycles")
        if len(cyc) >= 2:
            (s1, e1), (s2, e2) = cyc[-2:]
            slope = np.log(e1 / e2) / np.log(s2 / s1)
            print(f"\nCycles' error falls as samples^-{slope:.2f} (its last two rows); at the reference's "
                  f"{args.reference_samples} samples that is {e2 * (s2 / args.reference_samples) ** slope:.4f}: "
                  "the reference's own noise, part of every error above")
        methods = [m for m in dict.fromkeys(r["method"] for r in rows) if m != "Cycles"]
        print("\n| Cycles samples | Cycles time (s) | Cycles error | "
              + " | ".join(f"{m} at that error (s) | Cycles / {m}" for m in methods) + " |")
        print("|---:|---:|---:|" + "---:|---:|" * len(methods))
        for c in [r for r in rows if r["method"] == "Cycles"]:
            cells = [c["label"], f"{c['time']:.2f}", f"{c['error']:.4f}"]
            for method in methods:
                t = _time_at([(r["error"], r["time"]) for r in rows if r["method"] == method], c["error"])
                cells += ["out of range", "-"] if t is None else [f"{t:.3f}", f"{c['time'] / t:.2f}x"]
            print("| " + " | ".join(cells) + " |")
    if args.honesty:
        for smoothing in (True, False):
            h = image_honesty(smoothing=smoothing)
            print(f"\nReported / actual per-texel standard error (every texel of the scene at 128 x 128, 16 seeds"
                  f"{'' if smoothing else ', no smoothing'}): " + ", ".join(f"{s} rays {v:.2f}" for s, v in h.items()))
    pkg.unregister()
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", default="16,64,256,1024")
    parser.add_argument("--quick", action="store_true", help="16 and 64 samples only, no plot")
    parser.add_argument("--numpy", action="store_true", help="add the (slow) pure-numpy engine at 16 samples")
    parser.add_argument("--plot", default=str(ROOT / "docs" / "occlusion_bench.png"))
    parser.add_argument("--repeat", type=int, default=3,
                        help="ours and pymeshlab: best of this many runs (Cycles: one run)")
    parser.add_argument("--image", type=int, action="append", default=[],
                        help="the image target at this size (repeatable: --image 512 --image 2048)")
    parser.add_argument("--reference-samples", type=int, default=4096, help="image: Cycles' reference samples")
    parser.add_argument("--fresh-reference", action="store_true", help="image: bake the reference again")
    parser.add_argument("--wait-reference", type=float, default=0.0,
                        help="image: wait up to this many seconds for another process's reference first")
    parser.add_argument("--image-samples", default="16,64,256", help="image: our fixed sample counts")
    parser.add_argument("--image-raw-samples", default="",
                        help="image: our fixed sample counts without the neighbourhood fit")
    parser.add_argument("--image-tolerances", default="", help="image: our adaptive tolerances (with --image-cap)")
    parser.add_argument("--image-cycles", default="",
                        help="image: Cycles' sample counts (default 16,64,256; 16,64 above 512 x 512)")
    parser.add_argument("--image-cap", type=int, default=1024, help="image: the adaptive runs' sample cap")
    parser.add_argument("--honesty", action="store_true", help="image: reported / actual standard error")
    args = parser.parse_args(argv)
    if args.image:
        args.image_samples = [int(s) for s in args.image_samples.split(",") if s]
        args.image_tolerances = [float(t) for t in args.image_tolerances.split(",") if t]
        args.image_raw_samples = [int(s) for s in args.image_raw_samples.split(",") if s]
        args.image_cycles = [int(s) for s in args.image_cycles.split(",") if s]
        args.repeat = min(args.repeat, 2)
        return image_main(args)
    samples = [16, 64] if args.quick else [int(s) for s in args.samples.split(",")]

    pkg = _loader.load_package()
    pkg.register()
    from advanced_graphics_toolkit.addon.geometry.occlusion.raycast import available_engines, clear_engine_cache
    from advanced_graphics_toolkit.addon.geometry.occlusion.ao import AOSettings, ambient_occlusion
    from advanced_graphics_toolkit.addon.geometry.occlusion.targets import vertex_ambient_occlusion

    suzanne, plane = build_scene()
    from advanced_graphics_toolkit.addon import bridge

    a = bridge.read_object(suzanne)
    n = a.n_verts
    V, T = world_arrays([suzanne, plane])
    others = [world_arrays([plane])]
    M = np.array(suzanne.matrix_world)
    subset = np.arange(0, n, 50)
    print(f"bench: {n} vertices, {len(T)} triangles, engines {available_engines()}", file=sys.stderr)

    def ours(settings, cached=False, repeat=None):
        # timed as a whole (normals, spacing, BVH build, tracing), as pymeshlab's filter call is;
        # cold (the scene cache emptied first) unless ``cached``: a re-bake of the same scene
        best = None
        for _ in range(max(1, args.repeat if repeat is None else repeat)):
            if not cached:
                clear_engine_cache()
            t = time.perf_counter()
            res = vertex_ambient_occlusion(a.positions, a.offsets, a.corners, others, settings=settings, matrix=M)
            res.time_s = time.perf_counter() - t
            best = res if best is None or res.time_s < best.time_s else best
        return best

    t = time.perf_counter()
    # the reference on the subset: same points, normals and offsets as the full runs
    from advanced_graphics_toolkit.addon.geometry.occlusion.surface import corner_spacing, vertex_normals

    P = a.positions @ M[:3, :3].T + M[:3, 3]
    N = vertex_normals(a.positions, a.offsets, a.corners) @ np.linalg.inv(M[:3, :3])
    spacing = corner_spacing(P, a.offsets, a.corners)   # world space, as vertex_ambient_occlusion
    ref = ambient_occlusion(P[subset], N[subset], V, T, AOSettings(samples=4096, seed=987654), spacing=spacing[subset])
    print(f"bench: reference {len(subset)} vertices x 4096 rays in {time.perf_counter() - t:.1f} s, "
          f"its own mean standard error {ref.stderr.mean():.4f}", file=sys.stderr)

    def error(values):
        return float(np.abs(values[subset] - ref.ao).mean())

    from advanced_graphics_toolkit.addon.geometry.occlusion.raycast import default_threads

    threads = default_threads()
    rows = []
    tmp = tempfile.TemporaryDirectory()
    npz = Path(tmp.name) / "scene.npz"
    np.savez(npz, V=V, T=T.astype(np.int32), n=n)
    meshlab = subprocess.Popen([sys.executable, "-c", PYMESHLAB, str(npz)], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)

    def pymeshlab_run(rays):
        try:
            meshlab.stdin.write(f"{rays}\n")
            meshlab.stdin.flush()
            return json.loads(meshlab.stdout.readline())
        except (BrokenPipeError, ValueError):
            return None

    for s in samples:
        res, peer = None, None
        for _ in range(max(1, args.repeat)):  # alternating, best of each
            r = ours(AOSettings(samples=s), repeat=1)
            res = r if res is None or r.time_s < res.time_s else res
            got = pymeshlab_run(s)
            if got is not None and (peer is None or got[0] < peer[0]):
                peer = got
        rows.append(dict(method="ours", label=str(s), rays=res.rays, time=res.time_s, error=error(res.ao),
                         engine=f"{res.engine} x{threads if res.engine == 'embree' else 1}",
                         stderr=float(res.stderr.mean())))
        if peer is not None:
            rows.append(dict(method="pymeshlab", label=str(s), rays=s * n, time=peer[0],
                             error=error(np.asarray(peer[1])), engine="embree (MeshLab)"))
        else:
            print("bench: pymeshlab failed", file=sys.stderr)
        print(f"bench: ours {s}: {res.time_s:.2f} s, pymeshlab {peer[0] if peer else float('nan'):.2f} s",
              file=sys.stderr)
        jit = ours(AOSettings(samples=s, sampler="jitter"))  # the jittered strata, as before the Sobol net
        rows.append(dict(method="ours (jitter)", label=str(s), rays=jit.rays, time=jit.time_s, error=error(jit.ao),
                         engine=f"{jit.engine} x{threads if jit.engine == 'embree' else 1}",
                         stderr=float(jit.stderr.mean())))
        if res.engine == "embree" and threads > 1:  # what the threads bring, same rays
            one = ours(AOSettings(samples=s, threads=1))
            rows.append(dict(method="ours (1 thread)", label=str(s), rays=one.rays, time=one.time_s,
                             error=error(one.ao), engine="embree x1", stderr=float(one.stderr.mean())))
    for s in samples[:2]:  # a re-bake: the Embree scene of the previous call is reused
        res = ours(AOSettings(samples=s), cached=True)
        rows.append(dict(method="ours (re-bake)", label=str(s), rays=res.rays, time=res.time_s,
                         error=error(res.ao), engine=f"{res.engine} x{threads if res.engine == 'embree' else 1}",
                         stderr=float(res.stderr.mean())))
    for tol in ((0.02, 0.01) if not args.quick else ()):
        res = ours(AOSettings(samples=1024, tolerance=tol))
        rows.append(dict(method="ours adaptive", label=f"tol {tol}", rays=res.rays, time=res.time_s,
                         error=error(res.ao), engine=res.engine, stderr=float(res.stderr.mean()),
                         stderr_max=float(res.stderr.max())))
    if "bvhtree" in available_engines():
        for s in samples[:2]:
            res = ours(AOSettings(samples=s, engine="bvhtree"), repeat=1)
            rows.append(dict(method="ours (BVHTree)", label=str(s), rays=res.rays, time=res.time_s,
                             error=error(res.ao), engine=res.engine, stderr=float(res.stderr.mean())))
    if args.numpy:
        res = ours(AOSettings(samples=16, engine="numpy"))
        rows.append(dict(method="ours (numpy)", label="16", rays=res.rays, time=res.time_s,
                         error=error(res.ao), engine=res.engine, stderr=float(res.stderr.mean())))
    # honesty of the reported error on the benchmark's own vertices: the spread of the estimate
    # over independent seeds against the reported standard error (root mean square)
    honest = {}
    pick = np.arange(0, n, 200)
    for sampler in ("sobol", "jitter"):
        for s in [s for s in samples if s <= 256]:
            runs = [ambient_occlusion(P[pick], N[pick], V, T, AOSettings(samples=s, seed=1000 + k, sampler=sampler),
                                      spacing=spacing[pick]) for k in range(16)]
            ao = np.array([r.ao for r in runs])
            reported = np.array([r.stderr for r in runs]) ** 2
            honest[sampler, s] = float(np.sqrt(reported.mean(axis=0).sum() / ao.var(axis=0, ddof=1).sum()))
    for s in samples:
        dt, values = cycles_bake(suzanne, s)
        rows.append(dict(method="Cycles", label=str(s), rays=s * len(a.corners), time=dt, error=error(values),
                         engine="cycles"))
        print(f"bench: Cycles {s}: {dt:.2f} s", file=sys.stderr)
    meshlab.stdin.close()
    meshlab.wait()
    tmp.cleanup()
    pkg.unregister()

    print(f"\n{n:,} vertices; error = mean |AO - 4,096-ray reference| on {len(subset)} vertices "
          f"(reference's own standard error {ref.stderr.mean():.4f})\n")
    print("| method | samples | engine | rays | time (s) | error | reported stderr (mean) |")
    print("|---|---:|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['method']} | {r['label']} | {r['engine']} | {r['rays']:,} | {r['time']:.2f} | "
              f"{r['error']:.4f} | {r.get('stderr', float('nan')):.4f} |")
    # at equal error: interpolate each peer's time at our error (log-log), as a ratio
    print("\n| ours samples | ours time (s) | error | Cycles time at that error (s) | Cycles / ours "
          "| pymeshlab time at that error (s) | pymeshlab / ours |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for r in [r for r in rows if r["method"] == "ours"]:
        cells = [r["label"], f"{r['time']:.3f}", f"{r['error']:.4f}"]
        for peer in ("Cycles", "pymeshlab"):
            pts = sorted((p["error"], p["time"]) for p in rows if p["method"] == peer)
            if len(pts) >= 2 and pts[0][0] <= r["error"] <= pts[-1][0]:
                e, t_ = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
                tp = float(np.exp(np.interp(np.log(r["error"]), e, t_)))
                cells += [f"{tp:.3f}", f"{tp / r['time']:.2f}x"]
            else:
                cells += ["out of range", "-"]
        print("| " + " | ".join(cells) + " |")
    counts = sorted({s for _, s in honest})
    print(f"\nReported / actual standard error on {len(pick)} vertices (every 200th), 16 seeds "
          "(root mean square of the reported error over the spread of the estimate):\n")
    print("| sampler | " + " | ".join(f"{s} rays" for s in counts) + " |")
    print("|---|" + "---:|" * len(counts))
    for sampler in ("sobol", "jitter"):
        print(f"| {sampler} | " + " | ".join(f"{honest[sampler, s]:.2f}" for s in counts) + " |")
    if not args.quick:
        plot(rows, Path(args.plot))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else None))
