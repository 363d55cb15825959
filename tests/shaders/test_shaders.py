"""Viewport shaders in background bpy on the GPU (Mesa llvmpipe): compile, draw offscreen, read
back and compare with numpy evaluations of the same equations."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import shader_oracle as oracle
from addon.geometry.colormap import diverging_colors, symmetric_limit

pytestmark = pytest.mark.bpy

TOL = 2 / 255
CLI = Path(__file__).resolve().parents[2] / "scripts" / "advgfx.py"


@pytest.fixture
def gpu_scene(blender):
    oracle.init_gpu()
    from advanced_graphics_toolkit.addon.shaders import draw, library, params, render

    yield blender, draw, library, params, render


def _sphere(bpy, subdivisions=3):
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=subdivisions, radius=1.0)
    obj = bpy.context.object
    obj.data.shade_smooth()
    return obj


def _view(params, w=80, h=72):
    eye = np.array([0.4, -3.0, 1.0])
    return params.View(oracle.look_at(eye, (0, 0, 0)), oracle.perspective(0.75, w / h, 0.1, 50), w, h), eye


def _mesh_oracle(pkg, obj, view):
    import bpy

    from advanced_graphics_toolkit.addon import bridge

    data = bridge.read_triangles(obj, bpy.context.evaluated_depsgraph_get())
    tris = data["pos"][data["tris"]].astype(np.float64)
    origins, dirs = oracle.pixel_rays(view)
    t, idx, bary = oracle.ray_triangles(origins, dirs, tris)
    return data, t.reshape(view.height, view.width), idx, bary


def test_every_shader_compiles_and_links(gpu_scene):
    _, _, library, _, _ = gpu_scene
    from advanced_graphics_toolkit.addon.shaders import sdf

    for name in (*library.MESH_SHADERS, "OUTLINE"):
        assert library.get_shader(name) is not None
    every_node = ("union",
                  ("smooth_difference", 0.2,
                   ("smooth_union", 0.3, ("sphere", (0, 0, 0), 1), ("box", (1, 0, 0), (.5, .5, .5)),
                    ("torus", (0, 0, 1), 1, .2), ("capsule", (0, 0, 0), (1, 1, 1), .1)),
                   ("smooth_intersection", 0.1, ("plane", (0, 0, 1), 2),
                    ("round_box", (0, 0, 0), (1, 1, 1), .1))),
                  ("difference", ("intersection", ("sphere", (0, 0, 0), 2), ("sphere", (1, 0, 0), 2)),
                   ("union", ("sphere", (0, 0, 3), .5), ("sphere", (0, 0, -3), .5))))
    assert library.get_sdf_shader(sdf.glsl(every_node)) is not None
    with pytest.raises(ValueError, match="unknown shader"):
        library.get_shader("TOON")


@pytest.mark.parametrize("shader", ["PHONG", "GOURAUD"])
def test_sphere_pixels_match_numpy_lighting(gpu_scene, shader):
    import bpy

    pkg, draw, _, params, render = gpu_scene
    obj = _sphere(bpy)
    view, eye = _view(params)
    style = params.MeshStyle(shader=shader, color=(0.9, 0.45, 0.2), light=(3.0, -4.0, 5.0),
                             ambient=0.1, diffuse=0.7, specular=0.5, shininess=24.0)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    rgba = render.render_view(view, lambda: draw.draw_meshes([(obj, style)], view, depsgraph))
    data, t, idx, bary = _mesh_oracle(pkg, obj, view)
    hit = np.isfinite(t)
    inner = oracle.interior(hit, 1).ravel()
    corners = data["tris"][idx[inner]]  # (m, 3) corner indices of the hit triangles
    w = bary[inner][:, :, None]
    lit = dict(eye=eye, light=np.array(style.light), color=style.color, kA=style.ambient,
               kD=style.diffuse, kS=style.specular, n=style.shininess)
    P, N = data["pos"].astype(np.float64), data["nor"].astype(np.float64)
    if shader == "PHONG":
        expected = oracle.phong((w * P[corners]).sum(1), (w * N[corners]).sum(1), **lit)
    else:
        per_corner = oracle.phong(P, N, **lit)
        expected = (w * per_corner[corners]).sum(1)
    got = rgba.reshape(-1, 4)[inner]
    assert inner.sum() > 0.8 * hit.sum() and inner.sum() > 1500
    assert np.abs(got[:, :3] - expected).max() < TOL
    # and so in the 8-bit sRGB picture the user sees
    enc = np.round(render.linear_to_srgb(got[:, :3]) * 255) - np.round(render.linear_to_srgb(expected) * 255)
    assert np.abs(enc).max() <= 2
    # the background stays the clear colour, the sphere is opaque
    assert np.all(rgba.reshape(-1, 4)[~hit.ravel()] == 0) and np.all(got[:, 3] == 1)


def test_gouraud_differs_from_phong_inside_the_highlight(gpu_scene):
    # the two oracles agree with the GPU (above); here: the test can tell them apart
    import bpy

    _, draw, _, params, render = gpu_scene
    obj = _sphere(bpy, subdivisions=2)
    view, _ = _view(params)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    images = [render.render_view(view, lambda s=s: draw.draw_meshes(
        [(obj, params.MeshStyle(shader=s, specular=0.8, shininess=64))], view, depsgraph))
        for s in ("PHONG", "GOURAUD")]
    assert np.abs(images[0] - images[1]).max() > 10 * TOL


def test_gooch_silhouette_is_black(gpu_scene):
    import bpy
    from scipy.ndimage import distance_transform_edt

    pkg, draw, _, params, render = gpu_scene
    obj = _sphere(bpy)
    view, _ = _view(params, 96, 80)
    width = 4.0
    style = params.MeshStyle(shader="GOOCH", color=(0.8, 0.8, 0.8), outline_width=width)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    grey = (0.5, 0.5, 0.5, 1.0)
    rgba = render.render_view(view, lambda: draw.draw_meshes([(obj, style)], view, depsgraph), background=grey)
    _, t, _, _ = _mesh_oracle(pkg, obj, view)
    hit = np.isfinite(t)
    outside = distance_transform_edt(~hit)  # pixels from the mesh's silhouette
    ring = (outside >= 1) & (outside <= width - 1)
    far = outside > width + 2
    assert ring.sum() > 100
    assert np.all(rgba[ring][:, :3] == 0) and np.all(rgba[ring][:, 3] == 1)
    assert np.all(rgba[far] == grey)
    inner = oracle.interior(hit, 2)
    assert rgba[inner][:, :3].min(axis=1).min() > 0.05  # the shaded body is not black
    # warm towards the light, cool away from it: red exceeds blue on the lit side and vice versa
    rb = rgba[..., 0] - rgba[..., 2]
    assert rb[inner].max() > 0.2 and rb[inner].min() < -0.05


def test_heat_map_reproduces_cpu_colour_map(gpu_scene):
    import bpy

    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.mesh.arrays import Attribute

    pkg, draw, _, params, render = gpu_scene
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=17, y_subdivisions=9, size=2.0)
    obj = bpy.context.object
    x = np.array([v.co.x for v in obj.data.vertices])
    ramp = 3.0 * x ** 3  # the 98th percentile range clips the ends: clipping is tested too
    bridge.set_attributes(obj.data, {"ramp": Attribute("POINT", "FLOAT", ramp)})
    limit = symmetric_limit(ramp, 80.0)
    assert limit < 3.0
    w, h = 80, 60
    view = params.View(oracle.look_at((0, 0, 3.0), (0, 0, 0), up=(0, 1, 0)),
                       oracle.perspective(0.9, w / h, 0.1, 20), w, h)
    style = params.MeshStyle(shader="HEATMAP", attribute="ramp", percentile=80.0)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    rgba = render.render_view(view, lambda: draw.draw_meshes([(obj, style)], view, depsgraph))
    origins, dirs = oracle.pixel_rays(view)
    t = -origins[..., 2] / dirs[..., 2]
    P = origins + t[..., None] * dirs
    inside = (np.abs(P[..., 0]) < 0.98) & (np.abs(P[..., 1]) < 0.98)
    # value = 3 x^3 at the grid's columns, linear in between (as the rasteriser interpolates)
    columns = np.unique(np.round(x, 6))
    expected = diverging_colors(np.interp(P[..., 0][inside], columns, 3.0 * columns ** 3), limit)[:, :3]
    assert inside.sum() > 1000
    assert np.abs(rgba[inside][:, :3] - expected).max() < TOL
    # both ends of the map are reached
    assert np.isclose(rgba[inside][:, 2].min(), 0, atol=TOL) and np.isclose(rgba[inside][:, 0].min(), 0, atol=TOL)


def test_procedural_shaders_vary_over_the_surface(gpu_scene):
    import bpy

    _, draw, _, params, render = gpu_scene
    obj = _sphere(bpy)
    view, _ = _view(params)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    flat = params.MeshStyle(shader="PHONG", specular=0.0)
    base = render.render_view(view, lambda: draw.draw_meshes([(obj, flat)], view, depsgraph))
    for shader in ("WOOD", "BRICK"):
        style = params.MeshStyle(shader=shader, specular=0.0)
        img = render.render_view(view, lambda: draw.draw_meshes([(obj, style)], view, depsgraph))
        mask = img[..., 3] > 0
        ratio = img[mask][:, 0] / np.maximum(base[mask][:, 0], 1e-6)
        assert ratio.std() > 0.05, shader  # a pattern, not a uniform tint


def test_batches_are_cached_and_rebuilt_on_geometry_change(gpu_scene):
    import bpy

    from advanced_graphics_toolkit.addon.shaders import batches

    _, draw, _, params, render = gpu_scene
    obj = _sphere(bpy, subdivisions=1)
    view, _ = _view(params, 16, 16)
    style = params.MeshStyle(shader="PHONG")

    def paint():
        draw.draw_meshes([(obj, style)], view, bpy.context.evaluated_depsgraph_get())

    start = batches.builds["count"]
    render.render_view(view, paint)
    render.render_view(view, paint)
    assert batches.builds["count"] == start + 1
    obj.location.x += 1.0  # a transform is not a geometry change
    bpy.context.view_layer.update()
    render.render_view(view, paint)
    assert batches.builds["count"] == start + 1
    obj.data.vertices[0].co.x += 0.1
    obj.data.update()
    bpy.context.view_layer.update()
    render.render_view(view, paint)
    assert batches.builds["count"] == start + 2
    # a shader without normals gets a batch without them
    from advanced_graphics_toolkit.addon import bridge

    data = bridge.read_triangles(obj, bpy.context.evaluated_depsgraph_get(), normals=False)
    assert set(data) == {"pos", "tris", "counts"}


def test_handler_added_by_register_and_gone_after_unregister():
    import bpy

    import _loader

    bpy.ops.wm.read_factory_settings(use_empty=True)
    pkg = _loader.load_package()
    from advanced_graphics_toolkit.addon.shaders import batches, draw, library

    for _ in range(2):  # twice: registration is repeatable
        pkg.register()
        assert draw.enabled()
        handle = draw._state["draw"]
        assert batches.on_depsgraph_update in bpy.app.handlers.depsgraph_update_post
        assert hasattr(bpy.types.Object, "advgfx_shader")
        pkg.unregister()
        assert not draw.enabled()
        with pytest.raises(ValueError):  # Blender no longer knows the handle: it was removed
            bpy.types.SpaceView3D.draw_handler_remove(handle, "WINDOW")
        assert batches.on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post
        assert not any(getattr(f, "__module__", "").startswith("advanced_graphics_toolkit")
                       for hs in (bpy.app.handlers.depsgraph_update_post, bpy.app.handlers.load_pre)
                       for f in hs)
        assert not hasattr(bpy.types.Object, "advgfx_shader")
        assert not hasattr(bpy.types.Scene, "advgfx_shaders")
        assert batches.cached() == {} and library.compiled() == []


def _camera_scene(bpy):
    import math

    obj = _sphere(bpy)
    obj.advgfx_shader.shader = "GOOCH"
    bpy.ops.object.camera_add(location=(0, -5, 1.5), rotation=(math.radians(75), 0, 0))
    bpy.context.scene.camera = bpy.context.object
    return obj


def test_operator_writes_the_png_it_rendered(gpu_scene, tmp_path):
    import bpy

    pkg, draw, _, params, render = gpu_scene
    _camera_scene(bpy)
    path = tmp_path / "gooch.png"
    assert bpy.ops.advgfx.render_shader_image(shader="ASSIGNED", width=64, height=48,
                                              filepath=str(path)) == {"FINISHED"}
    img = bpy.data.images.load(str(path))
    assert tuple(img.size) == (64, 48)
    pixels = np.array(img.pixels[:]).reshape(48, 64, 4)[::-1]  # Blender's row 0 is the bottom
    view = render.camera_view(bpy.context.scene, 64, 48)
    items = [(o, draw.object_style(o)) for o in bpy.context.scene.objects if o.type == "MESH"]
    rgba = render.render_view(view, lambda: draw.draw_meshes(items, view, bpy.context.evaluated_depsgraph_get()),
                              background=(0.05, 0.05, 0.05, 1.0))
    # Blender decodes an 8-bit PNG to the stored byte / 255 (sRGB-encoded, as written)
    assert np.abs(pixels[..., :3] - np.round(render.linear_to_srgb(rgba[..., :3]) * 255) / 255).max() < 1e-6
    with pytest.raises(RuntimeError, match="png"):
        bpy.ops.advgfx.render_shader_image(shader="PHONG", filepath=str(tmp_path / "x.jpg"))
    assert not (tmp_path / "x.jpg").exists()


def test_cli_render_scene(gpu_scene, tmp_path):
    import bpy

    _camera_scene(bpy)
    scene_path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(scene_path))
    out = tmp_path / "out.png"
    proc = subprocess.run([sys.executable, str(CLI), "render", "--shader", "phong", "--width", "40",
                           "--height", "30", "-o", str(out), str(scene_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (line,) = [json.loads(x) for x in proc.stdout.splitlines() if x.strip()]
    assert line["op"] == "render" and line["shader"] == "PHONG" and line["objects"] == 1
    assert {"time_s", "V", "E", "F", "euler"} <= set(line)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # without -o: bad usage, exit 2, nothing written
    proc = subprocess.run([sys.executable, str(CLI), "render", str(scene_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "-o" in proc.stderr
