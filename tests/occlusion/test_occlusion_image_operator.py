"""``advgfx.bake_ao(target='IMAGE')`` in background Blender: the PNG against the closed form,
material wiring, and refusals that create nothing."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test_occlusion import UP, polygon_form_factor

pytestmark = pytest.mark.bpy

CLI = Path(__file__).resolve().parents[2] / "scripts" / "advgfx.py"


def _plane_under_square(bpy, L=6.0, half=1.0, h=0.8):
    """A ground plane of side L (default UVs: the whole image, uv = (x, y) / L + 1/2) under a
    2 * half square at height h; the plane selected and active."""
    bpy.ops.mesh.primitive_plane_add(size=2 * half, location=(0, 0, h))
    roof = bpy.context.object
    bpy.ops.mesh.primitive_plane_add(size=L)
    ground = bpy.context.object
    bpy.ops.object.select_all(action="DESELECT")
    ground.select_set(True)
    bpy.context.view_layer.objects.active = ground
    return ground, roof


def _load_png(bpy, path):
    img = bpy.data.images.load(str(path), check_existing=False)
    img.colorspace_settings.name = "Non-Color"
    buf = np.empty(len(img.pixels), dtype=np.float32)
    img.pixels.foreach_get(buf)
    W, H = img.size
    return buf.reshape(H, W, 4)[..., 0].astype(np.float64)


def test_image_bake_matches_the_closed_form_per_texel(blender, tmp_path):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    L, half, h, size = 6.0, 1.0, 0.8, 32
    ground, _roof = _plane_under_square(bpy, L, half, h)
    png = tmp_path / "ground_ao.png"
    assert bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=size, samples=1024, float_buffer=True,
                                  image_path=str(png)) == {"FINISHED"}
    report = reports.get(ground, "bake_ao")
    assert report["target"] == "image" and report["texels"] == size * size and report["image_path"] == str(png)
    assert report["rays"] == 1024 * size * size and report["stderr_max"] >= report["stderr_mean"] > 0
    ao = _load_png(bpy, png)  # a 16-bit PNG: quantization 1.5e-5
    j, i = np.divmod(np.arange(size * size), size)
    P = np.column_stack([((i + 0.5) / size - 0.5) * L, ((j + 0.5) / size - 0.5) * L, np.zeros(size * size)])
    poly = [[-half, -half, h], [half, -half, h], [half, half, h], [-half, half, h]]
    exact = np.array([1 - polygon_form_factor(p, UP, poly) for p in P]).reshape(size, size)
    # MC error per texel: at most 1/sqrt(4 * 1024) (a {0,1} variable); stratified does better
    assert np.abs(ao - exact).max() < 4.5 / np.sqrt(4 * 1024)
    assert np.abs(ao - exact).mean() < report["stderr_mean"] * 1.2
    # wired into a new material as an image texture through the plane's UV map
    mat = ground.active_material
    node = mat.node_tree.nodes["advgfx_ao"]
    assert node.image.name == report["image"] and node.image.colorspace_settings.name == "Non-Color"
    assert mat.node_tree.nodes["advgfx_ao_uv"].uv_map == ground.data.uv_layers.active.name
    assert any(link.from_node == node and link.to_socket.name == "Base Color" for link in mat.node_tree.links)
    # a second bake overwrites the same image and node, at a new size (images: it and the PNG read back)
    assert bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=16, samples=16, float_buffer=True,
                                  image_path=str(png)) == {"FINISHED"}
    assert len(bpy.data.images) == 2 and tuple(bpy.data.images[report["image"]].size) == (16, 16)
    assert len(mat.node_tree.nodes) == 4 and len(ground.data.materials) == 1


def test_an_exr_path_saves_a_float_openexr(blender, tmp_path):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    ground, _roof = _plane_under_square(bpy)
    exr = tmp_path / "ground_ao.exr"
    assert bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=16, samples=64, image_path=str(exr)) == {"FINISHED"}
    report = reports.get(ground, "bake_ao")
    assert report["image_path"] == str(exr) and report["float_buffer"] and exr.read_bytes()[:4] == b"v/1\x01"
    ao = _load_png(bpy, exr)  # any format Blender reads
    baked = np.empty(16 * 16 * 4, dtype=np.float32)
    bpy.data.images[report["image"]].pixels.foreach_get(baked)
    assert np.allclose(ao, baked.reshape(16, 16, 4)[..., 0], atol=1e-3)  # half floats on disk
    assert 0.3 < ao.min() < ao.max() <= 1.0


def test_margin_extends_islands_in_the_saved_png(blender, tmp_path):
    import bpy

    ground, _ = _plane_under_square(bpy)
    uv = ground.data.uv_layers.active.data
    buf = np.empty(2 * len(uv), dtype=np.float32)
    uv.foreach_get("uv", buf)
    uv.foreach_set("uv", 0.25 + 0.5 * buf)  # the island is the middle half of the image
    ground.data.update()  # (Blender 4.2 does not tag a script's foreach_set for the depsgraph)
    assert bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=32, samples=64, margin=3,
                                  image_path=str(tmp_path)) == {"FINISHED"}
    from advanced_graphics_toolkit.addon import reports

    png = Path(reports.get(ground, "bake_ao")["image_path"])
    assert png.parent == tmp_path and png.name == bpy.path.clean_name(f"{ground.name}_AO") + ".png"
    ao = _load_png(bpy, png)  # 8-bit by default
    inside = ao[8:24, 8:24]
    assert inside.min() < 0.5  # the island, under the square
    margin = np.zeros((32, 32), dtype=bool)
    margin[5:27, 5:27] = True
    margin[8:24, 8:24] = False
    # baked values (the island border sees a little of the square), not the background...
    assert np.all(ao[margin] <= inside.max() + 1 / 255) and ao[margin].min() < 1 - 3 / 255
    outside = np.ones((32, 32), dtype=bool)
    outside[5:27, 5:27] = False
    assert np.all(ao[outside] == 1.0)  # ...and beyond the margin the open background


def test_no_uvs_or_bad_size_create_nothing(blender, tmp_path):
    import bpy

    ground, _ = _plane_under_square(bpy)
    images = len(bpy.data.images)
    with pytest.raises(RuntimeError, match="image size"):
        bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=0, image_path=str(tmp_path))
    with pytest.raises(RuntimeError, match="image size"):
        bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=100000, image_path=str(tmp_path))
    ground.data.uv_layers.remove(ground.data.uv_layers[0])
    ground.data.update()  # (a script's removal is not tagged for the depsgraph by itself)
    with pytest.raises(RuntimeError, match="no UV map"):
        bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=16, image_path=str(tmp_path))
    assert len(bpy.data.images) == images and not list(tmp_path.iterdir())
    assert ground.active_material is None and "ao" not in ground.data.attributes


def test_unsaved_blend_without_a_path_packs_the_image(blender):
    import bpy
    from advanced_graphics_toolkit.addon import reports

    ground, _ = _plane_under_square(bpy)
    assert not bpy.data.filepath
    assert bpy.ops.advgfx.bake_ao(target="IMAGE", image_size=16, samples=16, use_material=False) == {"FINISHED"}
    report = reports.get(ground, "bake_ao")
    assert report["image_path"] is None and bpy.data.images[report["image"]].packed_file is not None
    assert ground.active_material is None


def test_cli_bake_ao_image(tmp_path):
    obj = tmp_path / "floor.obj"
    # a floor with UVs over the whole image and a square roof (no UVs: only an occluder)
    obj.write_text("v -2 -2 0\nv 2 -2 0\nv 2 2 0\nv -2 2 0\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n"
                   "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                   "o floor\nf 1/1 2/2 3/3 4/4\no roof\nf 5 6 7 8\n")
    out = tmp_path / "baked.blend"
    proc = subprocess.run([sys.executable, str(CLI), "bake-ao", str(obj), "--object", "floor", "--samples", "32",
                           "--target", "image", "--image-size", "24", "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["target"] == "image" and report["texels"] == 24 * 24 and report["rays"] == 32 * 24 * 24
    assert Path(report["image_path"]).parent == tmp_path and Path(report["image_path"]).is_file()
    assert 0 < report["ao_mean"] < 1 and out.is_file()
    bad = subprocess.run([sys.executable, str(CLI), "bake-ao", str(obj), "--target", "image",
                          "--image-size", "0"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "image size" in bad.stderr


def test_progress_and_esc_of_the_image_target_write_nothing(blender, tmp_path):
    # what the modal operator does: step the job's generator on timer events (progress bar),
    # close it on Esc (nothing written), or write once it is done
    import bpy
    from advanced_graphics_toolkit.addon.geometry.occlusion.ao import BakeCancelled
    from advanced_graphics_toolkit.operators.occlusion import ImageSettings, _Job, bake_ao_report, settings_from

    ground, _ = _plane_under_square(bpy)
    images, png = len(bpy.data.images), tmp_path / "ao.png"
    image = ImageSettings(size=32, path=str(png))
    settings = settings_from(samples=1024)
    job = _Job(ground, settings, "SCENE", target="IMAGE", image=image)
    fractions = [next(job.steps) for _ in range(2)]
    job.steps.close()  # Esc
    assert 0 < fractions[0] < fractions[1] < 1
    seen = []
    with pytest.raises(BakeCancelled):
        bake_ao_report(ground, settings, target="IMAGE", image=image, progress=lambda f: seen.append(f) or f < 0.5)
    assert seen and seen[-1] >= 0.5 and seen == sorted(seen)
    assert len(bpy.data.images) == images and not png.exists() and ground.active_material is None
    # stepped to the end, then written (the modal's finish)
    job = _Job(ground, settings_from(samples=64), "SCENE", target="IMAGE", image=image)
    steps = []
    with pytest.raises(StopIteration) as done:
        while True:
            steps.append(next(job.steps))
    job.result = done.value.value
    extra = job.write()
    assert steps[-1] == 1.0 and png.is_file() and extra["texels"] == 32 * 32
    assert 0 < extra["texels_smoothed"] <= extra["texels"] and len(bpy.data.images) == images + 1
