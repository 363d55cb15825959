"""What ``advgfx.bake_radiosity`` reads from a scene, each against an independent answer:
Blender's four light types against Cycles' own bake, an image texture through the UV map and
the Emission shader against closed forms, Esc in the modal run, and the patch-size bias
falling with the patch size."""

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytestmark = pytest.mark.bpy

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))


def _mod(blender):
    import importlib

    return importlib.import_module(blender.__name__ + ".operators.radiosity")


def _colours(objects, name):
    from bench_radiosity import _colours as read

    return read(objects, name)


def _grey_plane(bpy, n=4, size=2.0, grey=0.5):
    from bench_radiosity import _material, _world_black

    _world_black(bpy)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=n + 1, y_subdivisions=n + 1, size=size)
    plane = bpy.context.object
    plane.data.materials.append(_material(bpy, "grey", (grey, grey, grey)))  # Specular IOR Level 0: diffuse
    return plane


def _light(bpy, kind, energy, location=(0, 0, 1), rotation=(0, 0, 0), **props):
    data = bpy.data.lights.new(kind.lower(), kind)
    data.energy = energy
    for key, value in props.items():
        setattr(data, key, value)
    obj = bpy.data.objects.new(kind.lower(), data)
    obj.location, obj.rotation_euler = location, rotation
    bpy.context.scene.collection.objects.link(obj)
    return obj


@pytest.mark.parametrize("kind, energy, props", [
    ("POINT", 100.0, {"shadow_soft_size": 0.0}),
    ("SPOT", 100.0, {"shadow_soft_size": 0.0, "spot_size": math.radians(100), "spot_blend": 0.3}),
    ("SUN", 2.0, {"angle": 0.0}),
    ("AREA", 100.0, {"shape": "RECTANGLE", "size": 0.5, "size_y": 0.25}),
])
def test_lights_against_cycles(blender, kind, energy, props):
    # a 0.5 grey diffuse plane 1 m under each light, bounces 0: Cycles' Combined bake per vertex
    # (the spot's cone edge, 50 degrees off its axis, crosses the plane: its blend is compared too)
    import bpy

    from bench_radiosity import cycles_bake

    plane = _grey_plane(bpy)
    _light(bpy, kind, energy, **props)
    _, ref = cycles_bake(bpy, [plane], 256 if kind == "AREA" else 16, bounces=0)
    rep = _mod(blender).bake_radiosity_reports([plane], _mod(blender).settings_from(samples=16))[0]
    got = _colours([plane], "radiosity")
    assert ref.mean() > 0.01
    # per vertex within 2% of the brightest (Cycles' area-light noise at 256 samples ~0.5%)
    assert np.abs(got - ref).max() < 0.02 * ref.max(), (kind, np.abs(got - ref).max(), ref.max())
    assert abs(got.mean() / ref.mean() - 1) < 0.01, (kind, got.mean(), ref.mean())
    if kind != "AREA":  # exact: no samples, no error to report
        assert rep["stderr_mean"] == 0.0


def test_area_light_stderr_against_the_spread_of_independent_runs(blender):
    # an area light is sampled (16 stratified points per point): its part of radiosity_stderr
    # against the spread of the bake over seeds
    import bpy

    plane = _grey_plane(bpy, n=6)
    _light(bpy, "AREA", 100.0, location=(0.3, 0, 0.6), rotation=(0.4, 0, 0), shape="SQUARE", size=0.8)
    mod = _mod(blender)
    runs, reported = [], []
    for seed in range(8):
        mod.bake_radiosity_reports([plane], mod.settings_from(samples=16, seed=seed))
        runs.append(_colours([plane], "radiosity"))
        reported.append(_colours([plane], "radiosity_stderr"))
    actual = np.std(runs, axis=0, ddof=1).mean()
    ratio = np.mean(reported) / actual
    assert actual > 0 and 0.5 < ratio < 2.0, (np.mean(reported), actual)


def test_image_texture_is_read_through_the_uv_map(blender):
    # reflectance from an image texture on the Base Color, read through the object's UV map:
    # under a sun straight down (E = S everywhere, nothing else to reflect) every vertex bakes
    # to ρ(uv) S / π, with ρ the texture at that vertex's UV; the texture varies linearly
    # across its pixel centres, so its bilinear value is known in closed form
    import bpy

    plane = _grey_plane(bpy, n=6)
    _light(bpy, "SUN", 3.0, angle=0.0)
    w, h = 16, 8
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    red = lambda u, v: 0.2 + 0.6 * u + 0 * v  # noqa: E731
    green = lambda u, v: 0.7 - 0.5 * v + 0 * u  # noqa: E731
    U, Vv = np.meshgrid(u, v)  # rows are v
    pixels = np.stack([red(U, Vv), green(U, Vv), np.full_like(U, 0.4), np.ones_like(U)], axis=2)
    img = bpy.data.images.new("ramp", w, h, float_buffer=True)
    img.pixels.foreach_set(pixels.astype(np.float32).ravel())
    mat = plane.data.materials[0]
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = img
    mat.node_tree.links.new(tex.outputs["Color"], mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
    # the grid's UVs squeezed into the texture's inside (no wrap-around between opposite edges),
    # and turned by 90 degrees so that a mix-up of u and v, or of UV and position, shows
    uv = plane.data.uv_layers.active.data
    flat = np.empty(2 * len(uv), np.float32)
    uv.foreach_get("uv", flat)
    flat = flat.reshape(-1, 2)
    turned = np.stack([1 - flat[:, 1], flat[:, 0]], axis=1)
    uv.foreach_set("uv", (0.2 + 0.6 * turned).astype(np.float32).ravel())
    corner_uv = (0.2 + 0.6 * turned).astype(np.float64)
    loops = np.empty(len(plane.data.loops), np.int64)
    plane.data.loops.foreach_get("vertex_index", loops)
    vert_uv = np.zeros((len(plane.data.vertices), 2))
    vert_uv[loops] = corner_uv  # every corner of a grid vertex has the same UV
    rho = np.stack([red(*vert_uv.T), green(*vert_uv.T), np.full(len(vert_uv), 0.4)], axis=1)
    _mod(blender).bake_radiosity_reports([plane], _mod(blender).settings_from(samples=8))
    got = _colours([plane], "radiosity")
    assert np.allclose(got, rho * 3.0 / math.pi, rtol=1e-4, atol=1e-6), np.abs(got - rho * 3.0 / math.pi).max()


def test_emission_shader_emits_its_colour_times_strength(blender):
    # a surface with an Emission shader bakes to exactly its emission (ρ = 0: Cycles' Emission
    # shader reflects nothing) and lights the plane under it as a Principled BSDF emitting the
    # same radiance does (same seed: the same rays)
    import bpy

    plane = _grey_plane(bpy, n=4)
    bpy.ops.mesh.primitive_plane_add(size=0.5, location=(0, 0, 0.5), rotation=(math.pi, 0, 0))
    lamp = bpy.context.object
    shader = bpy.data.materials.new("emission shader")
    if shader.node_tree is None:
        shader.use_nodes = True
    nodes = shader.node_tree.nodes
    nodes.remove(nodes["Principled BSDF"])
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    emission.inputs["Strength"].default_value = 4.0
    shader.node_tree.links.new(emission.outputs["Emission"], nodes["Material Output"].inputs["Surface"])
    lamp.data.materials.append(shader)
    mod = _mod(blender)
    settings = mod.settings_from(samples=32, seed=3)
    rep = mod.bake_radiosity_reports([plane, lamp], settings)
    assert not rep[0]["unsupported_materials"]
    assert np.allclose(_colours([lamp], "radiosity"), [4.0, 2.0, 1.0], rtol=1e-6)
    lit = _colours([plane], "radiosity")
    assert lit.mean() > 0.01
    principled = bpy.data.materials.new("principled")
    if principled.node_tree is None:
        principled.use_nodes = True
    bsdf = principled.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    bsdf.inputs["Emission Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    bsdf.inputs["Emission Strength"].default_value = 4.0
    lamp.data.materials[0] = principled
    mod.bake_radiosity_reports([plane, lamp], settings)
    assert np.allclose(_colours([plane], "radiosity"), lit, rtol=1e-6, atol=1e-9)


def test_esc_in_the_modal_run_writes_nothing(blender):
    # the operator's own modal() on timer events, then Esc: nothing written; run to the end
    # instead: written. (A background Blender has no window to run it modally, so modal() is
    # called as the window manager would, with stand-ins for the window and its events.)
    import bpy

    from bench_radiosity import _world_black, cornell_box

    walls = cornell_box(bpy, 3)
    _world_black(bpy)
    mod = _mod(blender)
    op_class = mod.ADVGFX_OT_bake_radiosity
    bar = []  # the progress bar's values (window_manager.progress_update: 0..100)
    context = SimpleNamespace(window_manager=SimpleNamespace(progress_update=bar.append))

    def operator():
        op = SimpleNamespace(messages=[], _stop=lambda context: None)
        op.report = lambda kind, text: op.messages.append((kind, text))
        op._finish = lambda: op_class._finish(op)
        op._job_obj = mod._Job(walls, mod.settings_from(samples=8))
        return op

    timer, esc = SimpleNamespace(type="TIMER"), SimpleNamespace(type="ESC")
    op = operator()
    for _ in range(3):
        assert op_class.modal(op, context, timer) == {"RUNNING_MODAL"}
    assert op_class.modal(op, context, esc) == {"CANCELLED"}
    assert all("radiosity" not in w.data.color_attributes for w in walls)
    assert op.messages and "nothing was changed" in op.messages[-1][1]
    assert len(bar) == 3 and bar == sorted(bar) and 0 <= bar[0], bar
    bar.clear()
    op = operator()
    for _ in range(1000):
        got = op_class.modal(op, context, timer)
        if got != {"RUNNING_MODAL"}:
            break
    assert got == {"FINISHED"}
    assert all("radiosity" in w.data.color_attributes for w in walls)
    assert len(bar) > 3 and bar == sorted(bar) and 0 <= bar[0] and bar[-1] <= 100 and bar[-1] > bar[0], bar


def test_patch_size_bias_falls_with_the_patch_size(blender):
    # the flat patches' bias, seen without the gather's re-lighting of near hits (near=0), at
    # the Cornell box's creases against Cycles: halving the patch size shrinks it
    import bpy

    from bench_radiosity import _world_black, cornell_box, cycles_bake

    n = 6
    walls = cornell_box(bpy, n)
    _world_black(bpy)
    _, ref = cycles_bake(bpy, walls, 64)
    from importlib import import_module

    settings_class = import_module(blender.__name__ + ".addon.geometry.radiosity.bake").RadiositySettings
    k = n + 1
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    first, last = (i == 0) | (j == 0), (i == k - 1) | (j == k - 1)
    # grid axes of floor (x, y), ceiling (y, x), back (x, z), left (y, z), right (z, y); y = 0 open
    edges = [(i == 0) | (i == k - 1) | (j == k - 1), (i == k - 1) | (j == 0) | (j == k - 1), first | last,
             (i == k - 1) | (j == 0) | (j == k - 1), (i == 0) | (i == k - 1) | (j == k - 1)]
    crease = np.concatenate([e.ravel() for e in edges])
    bias = {}
    for patch in (0.0, 0.5 / n, 0.25 / n):
        settings = settings_class(samples=128, near=0, patch_size=patch, seed=1)
        _mod(blender).bake_radiosity_reports(walls, settings)
        bias[patch] = (_colours(walls, "radiosity") - ref)[crease].mean()
    assert bias[0.0] > bias[0.5 / n] > bias[0.25 / n], bias
    assert bias[0.25 / n] < 0.6 * bias[0.0], bias


def _corner_factor(a, b):
    """Form factor from a point to an a x b rectangle parallel to it at distance 1, the point
    under one corner (Howell's catalogue, C-12); 0 when a side is 0."""
    p, q = math.sqrt(1 + a * a), math.sqrt(1 + b * b)
    return (a / p * math.atan(b / p) + b / q * math.atan(a / q)) / (2 * math.pi)


def test_the_other_meshes_reflect_occlude_or_are_left_out(blender):
    # the floor is the receiver; a unit lamp 1 m above it (Principled, base colour 0.8, emission
    # 2) is the rest of the scene. As an occluder it emits but reflects nothing: the floor is
    # its direct light alone, ρ E F with Howell's F under the lamp; as a reflector it also sends
    # back the floor's light (more, with the same rays); left out, the floor is black
    import bpy

    from bench_radiosity import _material

    floor = _grey_plane(bpy, n=4)
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0, 0, 1), rotation=(math.pi, 0, 0))
    lamp = bpy.context.object
    lamp.data.materials.append(_material(bpy, "lamp", (0.8, 0.8, 0.8), emission=2.0))
    mod = _mod(blender)
    settings = mod.settings_from(samples=64, seed=2)
    got, err, reports = {}, {}, {}
    for others in ("OCCLUDERS", "REFLECTORS", "NONE"):
        reports[others] = mod.bake_radiosity_reports([floor], settings, others=others)[0]
        got[others], err[others] = _colours([floor], "radiosity"), _colours([floor], "radiosity_stderr")
    V = np.array([v.co[:] for v in floor.data.vertices])
    under = (np.abs(V[:, 0]) <= 0.5 + 1e-9) & (np.abs(V[:, 1]) <= 0.5 + 1e-9)
    F = np.array([sum(_corner_factor(0.5 + sx * x, 0.5 + sy * y) for sx in (-1, 1) for sy in (-1, 1))
                  for x, y in V[under, :2]])
    exact = 0.5 * 2.0 * F
    assert np.all(np.abs(got["OCCLUDERS"][under] - exact[:, None]) < 4 * err["OCCLUDERS"][under] + 1e-6), (
        got["OCCLUDERS"][under, 0], exact)
    more = got["REFLECTORS"] - got["OCCLUDERS"]
    assert more.min() > -1e-6 and more.mean() > 1e-3 * got["OCCLUDERS"].mean(), more.mean()
    assert np.all(got["NONE"] == 0) and reports["NONE"]["emitted"] == 0
    assert "radiosity" not in lamp.data.color_attributes  # the others are solved, never written
    # the lamp turned to face away from the floor: its back emits as its front (as Cycles')
    lamp.rotation_euler = (0, 0, 0)
    mod.bake_radiosity_reports([floor], settings, others="OCCLUDERS")
    back, err = _colours([floor], "radiosity"), _colours([floor], "radiosity_stderr")
    assert np.all(np.abs(back[under] - exact[:, None]) < 4 * err[under] + 1e-6), (back[under, 0], exact)


@pytest.mark.parametrize("kind", ["POINT", "SUN"])
def test_lights_cast_shadows(blender, kind):
    # a point light 1 m over the plane (or a sun straight down) and a 0.5 m square occluder (it
    # absorbs) 0.5 m up: the vertices whose line to the light crosses the square get nothing,
    # the others the light's closed form, ρ I cos θ / (π r²) or ρ S / π
    import bpy

    plane = _grey_plane(bpy, n=8)
    if kind == "POINT":
        _light(bpy, "POINT", 100.0, shadow_soft_size=0.0)
    else:
        _light(bpy, "SUN", 2.0, angle=0.0)
    bpy.ops.mesh.primitive_plane_add(size=0.5, location=(0.1, 0.05, 0.5))
    mod = _mod(blender)
    mod.bake_radiosity_reports([plane], mod.settings_from(samples=8), others="OCCLUDERS")
    got = _colours([plane], "radiosity")[:, 0]
    V = np.array([v.co[:] for v in plane.data.vertices])
    r2 = (V[:, :2] ** 2).sum(axis=1) + 1
    lit = 0.5 * 100 / (4 * math.pi) / r2**1.5 / math.pi if kind == "POINT" else np.full(len(V), 0.5 * 2.0 / math.pi)
    crossing = V[:, :2] * (0.5 if kind == "POINT" else 1.0)  # where the line to the light passes z = 0.5
    inside = np.all(np.abs(crossing - [0.1, 0.05]) < 0.25 - 1e-3, axis=1)
    outside = np.any(np.abs(crossing - [0.1, 0.05]) > 0.25 + 1e-3, axis=1)
    assert inside.sum() >= 4 and np.all(got[inside] == 0)
    assert np.allclose(got[outside], lit[outside], rtol=5e-4)


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_furnace_against_cycles(blender, rho):
    # a closed box (six 3 x 3 grids, normals inwards), reflectance ρ and emitted radiance 1
    # everywhere: L = 1 / (1 − ρ) at every point; Cycles' own Combined bake (256 bounces,
    # clamps off) is that too, and ours is it to the residual (tolerance 1e-7)
    import bpy

    from bench_radiosity import _grid, _material, _world_black, cycles_bake

    _world_black(bpy)
    mat = _material(bpy, "furnace", (rho, rho, rho), emission=1.0)
    x, y, z = np.eye(3)
    walls = [_grid(bpy, name, o, u, v, 3, mat) for name, o, u, v in (
        ("floor", (0, 0, 0), x, y), ("ceiling", (0, 0, 1), y, x), ("back", (0, 1, 0), x, z),
        ("front", (0, 0, 0), z, x), ("left", (0, 0, 0), y, z), ("right", (1, 0, 0), z, y))]
    exact = 1 / (1 - rho)
    t_ref, ref = cycles_bake(bpy, walls, 128, bounces=256)
    mod = _mod(blender)
    report = mod.bake_radiosity_reports(walls, mod.settings_from(samples=16, tolerance=1e-7, max_iterations=2000))[0]
    got = _colours(walls, "radiosity")
    assert report["residual"] <= 1e-7 and report["escaped"] == 0
    assert np.abs(got - exact).max() <= 1e-6 * exact * (1 + exact), np.abs(got - exact).max()
    # Cycles' paths end by Russian roulette: noisy per vertex, its mean to ~1% (1.996 and 9.94
    # here at 128 samples; the issue measured 1.999 and 10.05 at 256)
    assert abs(ref.mean() - exact) < 0.02 * exact, (ref.mean(), ref.std(), t_ref)
    assert abs(got.mean() - ref.mean()) < 0.02 * exact


def test_image_target_dilates_the_islands_by_the_margin(blender):
    # under a sun every texel of a 0.5 grey plane is ρ S / π; the plane's UVs squeezed to the
    # middle half of a 32² image cover its texels 8..23 each way (their centres inside
    # [0.25, 0.75]); a margin of 3 fills 5..26 with the island's value (8-neighbour passes),
    # and the rest stays 0
    import bpy

    plane = _grey_plane(bpy, n=4)
    _light(bpy, "SUN", 2.0, angle=0.0)
    uv = plane.data.uv_layers.active.data
    flat = np.empty(2 * len(uv), np.float32)
    uv.foreach_get("uv", flat)
    uv.foreach_set("uv", (0.25 + 0.5 * flat).astype(np.float32))
    mod = _mod(blender)
    rep = mod.bake_radiosity_reports([plane], mod.settings_from(samples=8), target="IMAGE", image_size=32,
                                     margin=3)[0]
    px = np.empty(32 * 32 * 4, np.float32)
    bpy.data.images[rep["radiosity_image"]].pixels.foreach_get(px)
    px = px.reshape(32, 32, 4)[..., :3]
    inside = np.zeros((32, 32), bool)
    inside[5:27, 5:27] = True
    assert rep["texels"] == 16 * 16 and rep["texels_margin"] == 22 * 22 - 16 * 16, rep
    assert np.allclose(px[inside], 0.5 * 2.0 / math.pi, rtol=1e-4) and np.all(px[~inside] == 0)
