"""``advgfx.bake_ao`` in background Blender: attributes, agreement with Cycles, CLI, untouched on failure."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy

CLI = Path(__file__).resolve().parents[2] / "scripts" / "advgfx.py"


def _values(mesh, name):
    attr = mesh.attributes[name]
    buf = np.empty(len(attr.data), dtype=np.float32)
    attr.data.foreach_get("value", buf)
    return buf.astype(np.float64)


def _sphere_on_plane(bpy):
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=3, radius=1, location=(0, 0, 1.1))
    sphere = bpy.context.object
    bpy.ops.object.shade_smooth()
    bpy.ops.mesh.primitive_plane_add(size=6)
    plane = bpy.context.object
    bpy.ops.object.select_all(action="DESELECT")
    sphere.select_set(True)
    bpy.context.view_layer.objects.active = sphere
    return sphere, plane


def test_operator_writes_attributes_and_report(blender):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    sphere, plane = _sphere_on_plane(bpy)
    before = [tuple(v.co) for v in sphere.data.vertices]
    assert bpy.ops.advgfx.bake_ao(samples=64, occluders="SCENE") == {"FINISHED"}
    mesh = sphere.data
    ao, se = _values(mesh, "ao"), _values(mesh, "ao_stderr")
    assert ao.shape == (len(mesh.vertices),) and np.all((0 <= ao) & (ao <= 1)) and np.all(se >= 0)
    assert mesh.color_attributes.active_color_name == "ao_color"
    color = np.empty(4 * len(mesh.vertices), dtype=np.float32)
    mesh.color_attributes["ao_color"].data.foreach_get("color", color)
    assert np.allclose(color.reshape(-1, 4)[:, 0], ao, atol=1e-6)
    # the plane occludes the lower half only
    z = np.array([v.co.z for v in mesh.vertices])
    assert ao[z < -0.8].max() < ao[z > 0.8].min() == 1.0
    report = reports.get(sphere, "bake_ao")
    assert report["rays"] == 64 * len(mesh.vertices) and report["engine"] in ("embree", "bvhtree", "numpy")
    assert report["stderr_max"] >= report["stderr_mean"] > 0
    assert [tuple(v.co) for v in mesh.vertices] == before
    assert "ao" not in plane.data.attributes
    # SELF: nothing but the convex sphere itself, so fully open
    assert bpy.ops.advgfx.bake_ao(samples=16, occluders="SELF") == {"FINISHED"}
    assert np.all(_values(mesh, "ao") == 1.0)


def test_agrees_with_cycles_ao_bake_within_the_combined_error(blender):
    import addon_utils
    import bpy
    from advanced_graphics_toolkit.operators.occlusion import bake_ao_report, settings_from

    addon_utils.enable("cycles")
    sphere, _ = _sphere_on_plane(bpy)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1024
    scene.cycles.use_adaptive_sampling = False
    scene.world = bpy.data.worlds.new("World")
    mesh = sphere.data
    mesh.color_attributes.new("cycles", "FLOAT_COLOR", "POINT")
    for D in (0.5, 3.0):
        scene.world.light_settings.distance = D
        bakes = []
        for seed in (1, 2):
            mesh.color_attributes.active_color_name = "cycles"
            scene.cycles.seed = seed
            bpy.ops.object.bake(type="AO", target="VERTEX_COLORS")
            buf = np.empty(4 * len(mesh.vertices), dtype=np.float32)
            mesh.color_attributes["cycles"].data.foreach_get("color", buf)
            bakes.append(buf.reshape(-1, 4)[:, 0].astype(np.float64))
        var_cycles = np.mean((bakes[0] - bakes[1]) ** 2) / 2  # Cycles reports no error: measure it
        bake_ao_report(sphere, settings_from(samples=2048, max_distance=D), "SCENE")
        ao, se = _values(mesh, "ao"), _values(mesh, "ao_stderr")
        z = (ao - bakes[0]) / np.sqrt(se ** 2 + var_cycles + 1e-12)
        assert np.mean(z ** 2) < 2.0, (D, np.mean(z ** 2))
        assert np.abs(z).max() < 5, (D, np.abs(z).max())
        assert abs(np.mean(ao - bakes[0])) < 3 * np.sqrt(np.mean(se ** 2) + var_cycles) / np.sqrt(len(ao)) + 1e-4
        assert ao.min() < 0.9  # the plane really occludes at this distance


def test_bad_input_and_cancel_leave_the_mesh_untouched(blender):
    import bpy
    from advanced_graphics_toolkit.addon.geometry.occlusion.ao import BakeCancelled
    from advanced_graphics_toolkit.operators.occlusion import bake_ao_report, settings_from

    sphere, _ = _sphere_on_plane(bpy)
    with pytest.raises(BakeCancelled):
        bake_ao_report(sphere, settings_from(samples=64), progress=lambda f: False)
    assert "ao" not in sphere.data.attributes and "ao_color" not in sphere.data.color_attributes
    wire = bpy.data.objects.new("wire", bpy.data.meshes.new("wire"))
    wire.data.from_pydata([(0, 0, 0), (1, 0, 0)], [(0, 1)], [])
    bpy.context.scene.collection.objects.link(wire)
    bpy.ops.object.select_all(action="DESELECT")
    wire.select_set(True)
    bpy.context.view_layer.objects.active = wire
    with pytest.raises(RuntimeError, match="no faces"):
        bpy.ops.advgfx.bake_ao()
    with pytest.raises(RuntimeError, match="collection"):
        sphere.select_set(True)
        bpy.ops.advgfx.bake_ao(occluders="COLLECTION", collection="nope")
    assert "ao" not in sphere.data.attributes and "ao" not in wire.data.attributes


def test_cli_bake_ao_json(tmp_path):
    obj = tmp_path / "quad.obj"
    # a floor and a square roof above it
    obj.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n"
                   "f 1 2 3 4\nf 5 6 7 8\n")
    out = tmp_path / "baked.blend"
    proc = subprocess.run([sys.executable, str(CLI), "bake-ao", str(obj), "--samples", "128",
                           "--max-distance", "5", "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("ao_mean", "stderr_mean", "stderr_max", "rays", "engine", "time_s", "V"):
        assert key in report
    assert report["op"] == "bake_ao" and report["rays"] == 128 * 8 and 0 < report["ao_mean"] < 1
    assert "bake-ao:" in proc.stderr and out.is_file()
    bad = subprocess.run([sys.executable, str(CLI), "bake-ao", str(obj), "--samples", "0"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "samples" in bad.stderr
