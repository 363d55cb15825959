"""``advgfx.bake_radiosity`` in background Blender: against Cycles on a Cornell box, lights,
textured reflectance, the image target, cancelling, the CLI."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy

ROOT = Path(__file__).resolve().parents[2]
CLI = ROOT / "scripts" / "advgfx.py"
sys.path.insert(0, str(ROOT / "scripts"))


def _colours(objects, name):
    from bench_radiosity import _colours as read

    return read(objects, name)


def _box(bpy, n=6):
    from bench_radiosity import _world_black, cornell_box

    walls = cornell_box(bpy, n)
    _world_black(bpy)
    return walls


def _bake_selected(bpy, walls, **options):
    """What the user clicks: ``advgfx.bake_radiosity`` on the selected walls."""
    bpy.ops.object.select_all(action="DESELECT")
    for w in walls:
        w.select_set(True)
    bpy.context.view_layer.objects.active = walls[0]
    assert bpy.ops.advgfx.bake_radiosity(**options) == {"FINISHED"}


def _mod(blender):
    import importlib

    return importlib.import_module(blender.__name__ + ".operators.radiosity")


@pytest.mark.parametrize("smoothing", [True, False])
def test_reported_stderr_on_the_cornell_box_against_the_spread_over_seeds(blender, smoothing):
    # the bench's box (845 vertices, a lamp of 32 triangles) at 64 rays, 16 seeds through the
    # operator: the reported error (gather and light samples) against the spread of the runs,
    # per vertex and channel: mean 1.43x, median 1.47x, 0.60-3.35x measured; with the light
    # samples' plane fitted in the net's (u1, u2) the walls under the ceiling (lit at grazing
    # angles) were reported up to 5.4x (mean 1.59x). Smoothed (the fit's own spread where it
    # is kept, Birge-scaled): mean 1.36x, median 1.44x, 0.60-3.35x (at 16 rays 1.28x, 0.47-2.90x)
    import bpy

    walls = _box(bpy, 12)
    runs, reported = [], []
    for seed in range(16):
        _bake_selected(bpy, walls, samples=64, seed=seed, smoothing=smoothing)
        runs.append(_colours(walls, "radiosity"))
        reported.append(_colours(walls, "radiosity_stderr"))
    spread, reported = np.std(runs, axis=0, ddof=1), np.mean(reported, axis=0)
    ratio = reported / spread
    assert 0.6 < reported.mean() / spread.mean() < 2.0, (reported.mean(), spread.mean())
    assert 0.6 < np.median(ratio) < 2.0 and 0.4 < ratio.min() and ratio.max() < 4.0, (ratio.min(), ratio.max())


def test_cornell_box_agrees_with_cycles(blender):
    import bpy

    from bench_radiosity import cycles_bake

    walls = _box(bpy, 6)
    _, ref = cycles_bake(bpy, walls, 64)
    _bake_selected(bpy, walls, samples=128)
    ours, err = _colours(walls, "radiosity"), _colours(walls, "radiosity_stderr")
    report = blender.addon.reports.get(walls[0], "bake_radiosity")
    for key in ("patches", "rays", "iterations", "residual", "energy_balance", "stderr_mean", "time_s", "phases_s"):
        assert key in report
    assert report["residual"] <= 1e-4 and abs(report["energy_balance"]) < 0.02
    # wall by wall, the means agree to Cycles' 64-sample noise and our error (~1-2%)
    k = 0
    for w in walls:
        n = len(w.data.vertices)
        a, b = ours[k:k + n].mean(axis=0), ref[k:k + n].mean(axis=0)
        assert np.all(np.abs(a - b) <= 0.04 * b + 3 * err[k:k + n].mean(axis=0) / math.sqrt(n) + 1e-3), (w.name, a, b)
        k += n
    assert np.abs(ours - ref).mean() < 0.05 * ref.mean() + 2 * err.mean()
    # the vertices on the box's creases (each wall's border, front edge left out: it is open):
    # re-lighting the gather's near hits takes out the flat patches' bias there (Cycles shades
    # every corner where it is); without it (near=0) they come out too bright
    n = 7
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    first, last = (i == 0) | (j == 0), (i == n - 1) | (j == n - 1)
    # grid axes of floor (x, y), ceiling (y, x), back (x, z), left (y, z), right (z, y); y = 0 open
    edges = [(i == 0) | (i == n - 1) | (j == n - 1), (i == n - 1) | (j == 0) | (j == n - 1), first | last,
             (i == n - 1) | (j == 0) | (j == n - 1), (i == 0) | (i == n - 1) | (j == n - 1)]
    crease = np.concatenate([e.ravel() for e in edges])
    bias = (ours - ref)[crease].mean()
    from importlib import import_module

    settings = import_module(blender.__name__ + ".addon.geometry.radiosity.bake").RadiositySettings(samples=128, near=0)
    _mod(blender).bake_radiosity_reports(walls, settings)
    flat = (_colours(walls, "radiosity") - ref)[crease].mean()
    assert abs(bias) < 0.5 * flat, (bias, flat)


def test_cornell_box_within_the_reported_error_of_cycles(blender):
    # the oracle vertex by vertex: ours against Cycles (two 256-sample bakes of its own,
    # seeds 0 and 1: their mean is the reference, their difference its noise, pooled per wall
    # and channel), each difference in units of the combined error sqrt(ours² + Cycles'²):
    # the mean square comes to ~1 for an honest error and no bias (above 1 if ours were biased
    # or its reported error too small; below if too large). Measured: 0.92 (1% of them over 3
    # errors); the flat patches' bias left in (near=0) 7.3 on the faces, 2.8 at half their
    # size; our reported error halved 2.4. Smoothed (the default): 1.11 (1.1% over 9);
    # smoothing the wall's border vertices too (one-sided windows) gave 1.51 (3%)
    import bpy

    from bench_radiosity import cycles_bake

    walls = _box(bpy, 6)
    scene = bpy.context.scene
    bakes = []
    for seed in (0, 1):
        scene.cycles.seed = seed
        bakes.append(cycles_bake(bpy, walls, 256)[1])
    ref = (bakes[0] + bakes[1]) / 2
    noise = (bakes[0] - bakes[1]) ** 2 / 4  # the variance of their mean, one vertex's estimate
    k = 0
    for w in walls:  # pooled over each wall, per channel
        n = len(w.data.vertices)
        noise[k:k + n] = noise[k:k + n].mean(axis=0)
        k += n
    _bake_selected(bpy, walls, samples=64)
    ours, err = _colours(walls, "radiosity"), _colours(walls, "radiosity_stderr")
    z2 = (ours - ref) ** 2 / (err**2 + noise)
    assert 0.2 < z2.mean() < 1.5 and np.mean(z2 > 9) < 0.02, (z2.mean(), np.mean(z2 > 9))


def test_point_light_over_a_plane(blender):
    import bpy

    bpy.ops.mesh.primitive_grid_add(x_subdivisions=5, y_subdivisions=5, size=2)
    plane = bpy.context.object
    mat = bpy.data.materials.new("grey")
    if mat.node_tree is None:
        mat.use_nodes = True
    mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.5, 0.5, 0.5, 1)
    plane.data.materials.append(mat)
    light = bpy.data.objects.new("lamp", bpy.data.lights.new("lamp", "POINT"))
    light.data.energy, light.data.shadow_soft_size = 100.0, 0.0
    light.location = (0, 0, 1)
    bpy.context.scene.collection.objects.link(light)
    reports = _mod(blender).bake_radiosity_reports([plane])
    V = np.array([v.co for v in plane.data.vertices])
    r2 = (V**2).sum(axis=1) - V[:, 2] ** 2 + 1
    exact = 0.5 * 100 / (4 * math.pi) / r2**1.5 / math.pi  # rho E / pi, E = I cos / r^2
    got = _colours([plane], "radiosity")
    assert np.allclose(got, exact[:, None], rtol=5e-4)  # the gather point is 1e-4 inside the faces
    assert reports[0]["patches"] == 2 * len(plane.data.polygons)


def test_texture_reflectance_equals_its_constant(blender):
    import bpy

    walls = _box(bpy, 3)
    mod = _mod(blender)
    settings = mod.settings_from(samples=16, seed=4)
    mod.bake_radiosity_reports(walls, settings)
    plain = _colours(walls, "radiosity")
    img = bpy.data.images.new("flat", 4, 4, float_buffer=True)
    img.pixels.foreach_set(np.tile(np.array([0.73, 0.73, 0.73, 1.0], np.float32), 16))
    nodes = bpy.data.materials["white"].node_tree.nodes
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = img
    bpy.data.materials["white"].node_tree.links.new(tex.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])
    for w in walls:  # a UV map to read it through
        w.data.uv_layers.new(name="UVMap")
    mod.bake_radiosity_reports(walls, settings)
    assert np.allclose(_colours(walls, "radiosity"), plain, rtol=1e-5, atol=1e-6)


def test_image_target_and_cancel(blender):
    import bpy

    from advanced_graphics_toolkit.addon.geometry.occlusion.ao import BakeCancelled

    bpy.ops.mesh.primitive_plane_add(size=2)
    floor = bpy.context.object
    bpy.ops.mesh.primitive_plane_add(size=0.5, location=(0, 0, 1), rotation=(math.pi, 0, 0))
    lamp = bpy.context.object
    mat = bpy.data.materials.new("lamp")
    if mat.node_tree is None:
        mat.use_nodes = True
    mat.node_tree.nodes["Principled BSDF"].inputs["Emission Strength"].default_value = 5.0
    mat.node_tree.nodes["Principled BSDF"].inputs["Emission Color"].default_value = (1, 1, 1, 1)
    lamp.data.materials.append(mat)
    mod = _mod(blender)
    with pytest.raises(BakeCancelled):
        mod.bake_radiosity_reports([floor], mod.settings_from(samples=8), progress=lambda f: f < 0.5)
    assert "radiosity" not in floor.data.color_attributes
    assert floor.name + "_radiosity" not in bpy.data.images
    rep = mod.bake_radiosity_reports([floor], mod.settings_from(samples=16), target="IMAGE", image_size=32)[0]
    img = bpy.data.images[floor.name + "_radiosity"]
    assert rep["texels"] > 900 and img.is_float and tuple(img.size) == (32, 32)
    assert rep["smoothing"] and rep["texels_smoothed"] > 0 and "vertices_smoothed" not in rep
    px = np.empty(32 * 32 * 4, np.float32)
    img.pixels.foreach_get(px)
    centre = px.reshape(32, 32, 4)[16, 16, :3]
    assert 0.05 < centre.mean() < 5


def test_cli_bake_radiosity(tmp_path, blender):
    import bpy

    _box(bpy, 3)
    src = tmp_path / "box.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    out = tmp_path / "baked.blend"
    proc = subprocess.run([sys.executable, str(CLI), "bake-radiosity", str(src), "--samples", "16",
                           "--patch-size", "0.2", "--patch-samples", "8", "--tolerance", "0.01", "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(s) for s in proc.stdout.strip().splitlines()]
    assert sorted(r["object"] for r in lines) == ["back", "ceiling", "floor", "left", "right"]
    for key in ("patches", "rays", "iterations", "residual", "energy_balance", "stderr_mean", "time_s"):
        assert key in lines[0]
    assert lines[0]["patch_size"] == 0.2 and out.is_file() and lines[0]["residual"] <= 0.01
    assert lines[0]["samples"] == 16 and lines[0]["patch_samples"] == 8
    assert lines[0]["rays"] >= lines[0]["patches"] * 8 + sum(r["V"] for r in lines) * 16
    assert lines[0]["smoothing"] and sum(r["vertices_smoothed"] for r in lines) > 0
    plain = subprocess.run([sys.executable, str(CLI), "bake-radiosity", str(src), "--samples", "16", "--no-smoothing",
                            "-o", str(tmp_path / "plain.blend")], capture_output=True, text=True, timeout=120)
    assert plain.returncode == 0, plain.stderr
    lines = [json.loads(s) for s in plain.stdout.strip().splitlines()]
    assert all(not r["smoothing"] and r["vertices_smoothed"] == 0 and "smoothing" not in r["phases_s"] for r in lines)
    bad = subprocess.run([sys.executable, str(CLI), "bake-radiosity", str(src), "--samples", "0"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "samples" in bad.stderr


def test_cli_options_take_effect(tmp_path, blender):
    # every option the issue names, each seen in the JSON: a plane (UVs squeezed to the middle
    # half) on the floor of the box, baked alone (--object) to a 16² image with a 2-texel
    # margin: its texels 4..11 each way covered, 2..13 filled; 3 sweeps at tolerance 0 (the
    # residual still over 0.01, the tolerance the run above stopped at); --bounces 2 stops at 2
    import bpy

    _box(bpy, 3)
    bpy.ops.mesh.primitive_plane_add(size=0.4, location=(0.5, 0.5, 0.01))
    plane = bpy.context.object
    uv = plane.data.uv_layers.active.data
    flat = np.empty(2 * len(uv), np.float32)
    uv.foreach_get("uv", flat)
    uv.foreach_set("uv", (0.25 + 0.5 * flat).astype(np.float32))
    src = tmp_path / "box_plane.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))

    def run(*options):
        proc = subprocess.run([sys.executable, str(CLI), "bake-radiosity", str(src), "--object", plane.name,
                               "--samples", "8", *options], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        (line,) = [json.loads(s) for s in proc.stdout.strip().splitlines()]
        return line

    a = run("--target", "image", "--image-size", "16", "--margin", "2", "--tolerance", "0", "--max-iterations", "3",
            "-o", str(tmp_path / "a.blend"))
    assert a["object"] == plane.name and a["image_size"] == 16
    assert a["texels"] == 8 * 8 and a["texels_margin"] == 12 * 12 - 8 * 8, a
    assert Path(a["radiosity_path"]).is_file() and a["radiosity_path"].endswith(".exr")
    assert a["iterations"] == 3 and a["residual"] > 0.01 and a["tolerance"] == 0
    b = run("--bounces", "2", "--tolerance", "0", "-o", str(tmp_path / "b.blend"))
    assert b["iterations"] == 2 and "texels" not in b


def test_lamp_under_the_ceiling_lights_it_from_its_back(blender):
    # a lamp quad 10 cm under the ceiling, facing down: light bounces between the lamp's back
    # and the ceiling (Cycles shades both sides). With the back sides solved the ceiling agrees
    # with Cycles' (0.890 against 0.887 at 128 / 64 samples); one-sided it was 0.70
    import bpy

    from bench_radiosity import WHITE, _grid, _material, cycles_bake

    walls = _box(bpy, 6)
    for mat in bpy.data.materials:  # the flush lamp of the box off
        if mat.name.startswith("lamp"):
            mat.node_tree.nodes["Principled BSDF"].inputs["Emission Strength"].default_value = 0.0
    lamp = _grid(bpy, "hanging_lamp", (1 / 3, 1 / 3, 0.9), (0, 1 / 3, 0), (1 / 3, 0, 0), 2,
                 _material(bpy, "hanging", WHITE, 10.0))
    try:
        _, ref = cycles_bake(bpy, walls, 64)
        mod = _mod(blender)
        n = len(walls[0].data.vertices)
        ceiling = slice(n, 2 * n)
        got = {}
        for two_sided in (True, False):
            settings = mod.settings_from(samples=128)
            settings.two_sided = two_sided
            report = mod.bake_radiosity_reports(walls, settings)[0]
            got[two_sided] = _colours(walls, "radiosity")[ceiling].mean(), report
        b = ref[ceiling].mean()
        (a, rep), (flat, one) = got[True], got[False]
        assert rep["back_patches"] > 0 and rep["lost_on_backs"] == 0
        assert abs(a - b) < 0.05 * b, (a, b)
        assert flat < 0.85 * b and one["back_patches"] == 0 and one["lost_on_backs"] > 0, (flat, b)
    finally:
        bpy.data.objects.remove(lamp)
