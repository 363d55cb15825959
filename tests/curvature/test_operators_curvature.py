"""``advgfx.curvature`` and ``advgfx.py curvature`` in background Blender."""

import numpy as np
import pytest

import meshes
from test_cli import COMMON, run

pytestmark = pytest.mark.bpy

FIELDS = {"gauss_bonnet_residual", "min", "max", "p05", "p95", "degenerate_vertices"}


def point_values(mesh, name, k=1):
    attr = mesh.attributes[name]
    prop = "value" if k == 1 else "color"
    out = np.zeros(len(mesh.vertices) * k, np.float32)
    attr.data.foreach_get(prop, out)
    return out.reshape(-1, k) if k > 1 else out


def test_sphere_attributes_match_kernel_and_analytic(blender):
    import bpy
    from advanced_graphics_toolkit.addon import bridge, reports
    from advanced_graphics_toolkit.addon.geometry.colormap import diverging_colors
    from advanced_graphics_toolkit.addon.geometry.curvature import curvature

    bpy.ops.mesh.primitive_ico_sphere_add(radius=2.0, subdivisions=5)
    obj = bpy.context.object
    assert bpy.ops.advgfx.curvature() == {"FINISHED"}
    m = obj.data
    K = point_values(m, "gaussian_curvature")
    assert np.abs(K * 4 - 1).max() < 0.05  # 1/r^2 with r = 2, at this resolution
    arrays = bridge.read_mesh(m)
    ref = curvature(arrays.positions, arrays.offsets, arrays.corners)
    np.testing.assert_allclose(K, ref.gaussian_curvature.astype(np.float32), rtol=1e-6)
    np.testing.assert_allclose(point_values(m, "angle_deficit"), ref.angle_deficit, rtol=1e-5, atol=1e-9)
    report = reports.get(obj, "curvature")
    colors = point_values(m, "curvature_color", 4)
    np.testing.assert_allclose(colors, diverging_colors(ref.gaussian_curvature, report["range"]), atol=1e-6)
    assert m.color_attributes.active_color_name == "curvature_color"
    assert abs(report["gauss_bonnet_residual"]) < 1e-9 and FIELDS <= set(report)


def test_torus_has_both_signs_and_fixed_range(blender):
    import bpy

    bpy.ops.mesh.primitive_torus_add(major_segments=96, minor_segments=48)
    obj = bpy.context.object
    bpy.ops.advgfx.curvature(range_mode="FIXED", range=0.5)
    K = point_values(obj.data, "gaussian_curvature")
    colors = point_values(obj.data, "curvature_color", 4)
    assert K.min() < 0 < K.max()
    outer, inner = np.argmax(K), np.argmin(K)
    assert colors[outer, 0] == 1 and colors[outer, 2] < 1   # red side
    assert colors[inner, 2] == 1 and colors[inner, 0] < 1   # blue side


def test_bad_input_leaves_mesh_untouched(blender):
    import bpy

    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.object
    obj.data.vertices[0].co.x = float("nan")
    names = sorted(a.name for a in obj.data.attributes)
    with pytest.raises(RuntimeError, match="NaN"):
        bpy.ops.advgfx.curvature()
    assert sorted(a.name for a in obj.data.attributes) == names


def test_cli_curvature_json_and_blend_output(tmp_path):
    import bpy

    torus = meshes.OPENSUBDIV / "catmark_torus.obj"
    code, lines, err = run("curvature", torus, "--area", "barycentric")
    assert code == 0, err
    (line,) = lines
    assert COMMON | FIELDS <= set(line) and line["op"] == "curvature"
    assert abs(line["gauss_bonnet_residual"]) < 1e-9 and line["min"] < 0 < line["max"]
    out = tmp_path / "curv.blend"
    code, lines, err = run("curvature", torus, "--measure", "angle-deficit", "--range", "0.3", "-o", out)
    assert code == 0, err
    assert lines[0]["measure"] == "ANGLE_DEFICIT" and lines[0]["range"] == 0.3
    bpy.ops.wm.open_mainfile(filepath=str(out))
    mesh = bpy.data.objects["catmark_torus"].data
    assert {"angle_deficit", "gaussian_curvature", "curvature_color"} <= set(mesh.attributes.keys())
    code, _, err = run("curvature", torus, "--range", "-1")
    assert code == 2 and "positive" in err
