"""Blender materials and lights -> plain numbers for the radiosity bake (bulk reads only); baked
images -> files (:func:`save_png`).

Beside :mod:`addon.bridge` (meshes, attributes, images), which is at its size: the same rule,
read with ``foreach_get`` into typed arrays, nothing of bpy leaves this module.

What a material gives the bake (:func:`read_materials`), from the shader linked to the active
Material Output's Surface:

- Principled BSDF: reflectance = Base Color (its value, or an Image Texture node linked to it,
  sampled through the UV map the texture's vector input names, else the active one),
  emission = Emission Color x Emission Strength (values; a linked emission input is read as its
  unlinked value);
- Diffuse BSDF: reflectance = Color; Emission shader: emission = Color x Strength, reflectance 0;
- anything else (no material, no nodes, other shaders): Blender's default grey 0.8, no emission,
  and the material is named in ``unsupported``.
"""

from __future__ import annotations

import math
import struct
import zlib

import bpy
import numpy as np

from .geometry.radiosity.lights import Light

__all__ = ["read_materials", "read_lights", "Material", "save_png", "load_image"]

DEFAULT_GREY = (0.8, 0.8, 0.8)


class Material:
    """What the bake needs of one material slot: ``rho`` (3,), ``emission`` (3,), optionally
    ``texture`` (h, w, 3) float64 linear and ``uv_name``; ``supported`` False for the default."""

    def __init__(self, name="", rho=DEFAULT_GREY, emission=(0, 0, 0), texture=None, uv_name=None, supported=True):
        self.name, self.supported = name, supported
        self.rho = np.asarray(rho, dtype=np.float64)[:3]
        self.emission = np.asarray(emission, dtype=np.float64)[:3]
        self.texture, self.uv_name = texture, uv_name


def _surface_shader(mat):
    if mat is None or mat.node_tree is None:
        return None
    outs = [n for n in mat.node_tree.nodes if n.type == "OUTPUT_MATERIAL"]
    out = next((n for n in outs if n.is_active_output), outs[0] if outs else None)
    if out is None or not out.inputs["Surface"].is_linked:
        return None
    return out.inputs["Surface"].links[0].from_node


def _image_pixels(image):
    """(h, w, 3) float64 scene-linear pixels of an image (sRGB bytes decoded)."""
    w, h = image.size
    if w == 0 or h == 0:
        return None
    buf = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(buf)
    rgb = buf.reshape(h, w, 4)[..., :3].astype(np.float64)
    if not image.is_float and image.colorspace_settings.name == "sRGB":
        rgb = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    return rgb


def _texture(socket):
    """(pixels, uv_name) of an Image Texture node linked to ``socket``, else (None, None)."""
    if not socket.is_linked:
        return None, None
    node = socket.links[0].from_node
    if node.type != "TEX_IMAGE" or node.image is None:
        return None, None
    uv_name = None
    vec = node.inputs["Vector"]
    if vec.is_linked and vec.links[0].from_node.type == "UVMAP":
        uv_name = vec.links[0].from_node.uv_map or None
    return _image_pixels(node.image), uv_name


def read_materials(obj):
    """One :class:`Material` per material slot of ``obj`` (at least one)."""
    out = []
    for slot in obj.material_slots or [None]:
        mat = slot.material if slot is not None else None
        node = _surface_shader(mat)
        name = mat.name if mat is not None else ""
        if node is None:
            out.append(Material(name, supported=mat is None))
        elif node.type == "BSDF_PRINCIPLED":
            colour = node.inputs["Emission Color"].default_value
            strength = node.inputs["Emission Strength"].default_value
            tex, uv_name = _texture(node.inputs["Base Color"])
            out.append(Material(name, node.inputs["Base Color"].default_value,
                                np.asarray(colour)[:3] * strength, tex, uv_name))
        elif node.type == "BSDF_DIFFUSE":
            tex, uv_name = _texture(node.inputs["Color"])
            out.append(Material(name, node.inputs["Color"].default_value, (0, 0, 0), tex, uv_name))
        elif node.type == "EMISSION":
            colour = np.asarray(node.inputs["Color"].default_value)[:3]
            out.append(Material(name, (0, 0, 0), colour * node.inputs["Strength"].default_value))
        else:
            out.append(Material(name, supported=False))
    return out


def read_lights(scene, depsgraph=None):
    """The visible lights of ``scene`` as :class:`~addon.geometry.radiosity.lights.Light`."""
    lights = []
    for obj in scene.objects:
        if obj.type != "LIGHT" or not obj.visible_get():
            continue
        d = obj.data
        lights.append(Light(kind=d.type, color=tuple(d.color), energy=float(d.energy),
                            matrix=np.array(obj.matrix_world, dtype=np.float64),
                            spot_size=float(getattr(d, "spot_size", math.pi / 4)),
                            spot_blend=float(getattr(d, "spot_blend", 0.15)),
                            shape=getattr(d, "shape", "SQUARE"), size=float(getattr(d, "size", 1.0)),
                            size_y=float(getattr(d, "size_y", 1.0))))
    return lights




def save_png(path, values, bits=16):
    """Write ``values`` (H, W) in [0, 1] (row 0 at the bottom, Blender's order) to ``path`` as a
    greyscale PNG of ``bits`` (8 or 16) per texel.

    ``Image.save`` writes RGBA through zlib at its default level: ~0.25 s for a 512 x 512 float
    image here, most of a fast AO bake; one grey channel at zlib level 1 (PNG spec, ISO/IEC
    15948: IHDR colour type 0, filter 0 on every row) is ~10x faster and a third of the size.
    Values round to the nearest step (``round(v * 255)``, as Blender's byte conversion).
    """
    v = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0)[::-1]  # PNG rows run top-down
    H, W = v.shape
    if bits == 16:
        rows = np.round(v * 65535).astype(">u2").view(np.uint8).reshape(H, 2 * W)
    elif bits == 8:
        rows = np.round(v * 255).astype(np.uint8)
    else:
        raise ValueError(f"PNG bit depth must be 8 or 16 (got {bits})")
    raw = np.zeros((H, rows.shape[1] + 1), dtype=np.uint8)  # a filter-type byte (0) a row
    raw[:, 1:] = rows

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", W, H, bits, 0, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw.tobytes(), 1))
                + chunk(b"IEND", b""))


def load_image(name, path, colorspace="Non-Color"):
    """Image ``name`` read from the file ``path``, taking the place (and the users) of an image of
    that name if there is one."""
    image = bpy.data.images.load(path, check_existing=False)
    old = bpy.data.images.get(name)
    if old is not None and old != image:
        old.user_remap(image)
        bpy.data.images.remove(old)
    image.name = name
    image.colorspace_settings.name = colorspace
    return image
