"""The shader library: what each shader needs, its create-info, and the compiled-shader cache.

Every shader is built with ``gpu.shader.create_from_info`` (the only constructor Blender 5's
Vulkan/Metal backends accept). Parameters travel in one std140 uniform block per shader whose
GLSL struct is generated from the Python layout below, so packing and declaration cannot
drift apart; push constants are avoided (their guaranteed size, 128 bytes, is less than two
matrices).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["SHADERS", "MESH_SHADERS", "ShaderSpec", "source", "get_shader", "get_sdf_shader",
           "pack", "MESH_LAYOUT", "SDF_LAYOUT", "free", "compiled"]

_DIR = Path(__file__).resolve().parent

# (field, GLSL type); std140 with only vec4 and mat4 members is a plain concatenation
MESH_LAYOUT = (
    ("model", "mat4"),          # object -> world
    ("view_proj", "mat4"),      # world -> clip
    ("normal_matrix", "mat4"),  # inverse transpose of model's 3x3, in a mat4
    ("camera", "vec4"),         # world eye position; w = 1 perspective, 0 orthographic
    ("view_dir", "vec4"),       # world view axis (used when orthographic)
    ("light", "vec4"),          # world light position
    ("color", "vec4"),          # material colour, scene-linear
    ("phong", "vec4"),          # kA, kD, kS, shininess n
    ("warm", "vec4"),           # Gooch k_yellow rgb, beta
    ("cool", "vec4"),           # Gooch k_blue rgb, alpha
    ("outline", "vec4"),        # silhouette width px, viewport width, height, -
    ("procedural", "vec4"),     # wood: ring scale, noise scale, noise amount; brick: w, h, mortar, noise
    ("mortar", "vec4"),         # brick mortar colour
    ("heat", "vec4"),           # heat map limit, -, -, -
)
SDF_LAYOUT = (
    ("inv_view_proj", "mat4"),
    ("view_proj", "mat4"),
    ("camera", "vec4"),
    ("view_dir", "vec4"),
    ("light", "vec4"),
    ("color", "vec4"),
    ("phong", "vec4"),
    ("march", "vec4"),          # max steps, max distance, hit epsilon, shadow k
    ("shading", "vec4"),        # AO distance, shadows on, AO on, -
)
_SIZES = {"mat4": 16, "vec4": 4}


@dataclass(frozen=True)
class ShaderSpec:
    """A mesh shader: its GLSL files and the vertex attributes it reads.

    ``attributes`` is what the batch cache uploads for it (``pos`` always; ``nor`` corner
    normals; ``value`` the chosen float attribute) -- nothing else leaves the CPU.
    """

    name: str
    label: str
    description: str
    vertex: str
    fragment: str
    libs: tuple = ()
    attributes: tuple = ("pos", "nor")
    outline: bool = False  # drawn after a back-face silhouette pass


SHADERS = {s.name: s for s in (
    ShaderSpec("GOURAUD", "Gouraud", "Lighting per vertex, colours interpolated",
               "gouraud_vert.glsl", "gouraud_frag.glsl", libs=("lighting_lib.glsl",)),
    ShaderSpec("PHONG", "Phong", "Normals interpolated, lighting per fragment",
               "mesh_vert.glsl", "phong_frag.glsl", libs=("lighting_lib.glsl",)),
    ShaderSpec("GOOCH", "Gooch", "Warm/cool technical illustration with black silhouettes",
               "mesh_vert.glsl", "gooch_frag.glsl", libs=("lighting_lib.glsl",), outline=True),
    ShaderSpec("WOOD", "Wood", "Procedural wood rings (x\u00b2 + z\u00b2 + noise) mod 1, object space",
               "mesh_vert.glsl", "wood_frag.glsl", libs=("lighting_lib.glsl", "noise_lib.glsl")),
    ShaderSpec("BRICK", "Brick", "Procedural brick pattern, object space",
               "mesh_vert.glsl", "brick_frag.glsl", libs=("lighting_lib.glsl", "noise_lib.glsl")),
    ShaderSpec("HEATMAP", "Heat Map", "A float attribute in the diverging colour map of the CPU colours",
               "mesh_vert.glsl", "heatmap_frag.glsl", attributes=("pos", "value")),
)}
MESH_SHADERS = tuple(SHADERS)
_OUTLINE = ShaderSpec("OUTLINE", "Outline", "Gooch silhouette pass", "outline_vert.glsl",
                      "outline_frag.glsl")

_compiled: dict = {}


def source(name):
    """The text of ``addon/shaders/<name>`` (a GLSL file of this package)."""
    return (_DIR / name).read_text()


def _struct(type_name, layout):
    fields = "".join(f"  {t} {name};\n" for name, t in layout)
    return f"struct {type_name} {{\n{fields}}};\n"


def pack(layout, values):
    """Pack ``values`` (field -> matrix / sequence) into std140 bytes for ``layout``.

    Matrices are given row-major (``mathutils.Matrix`` or (4, 4) arrays) and stored
    column-major as GLSL expects; missing fields are zero. Unknown fields raise ValueError.
    """
    unknown = set(values) - {name for name, _ in layout}
    if unknown:
        raise ValueError(f"unknown uniform fields {sorted(unknown)}")
    out = np.zeros(sum(_SIZES[t] for _, t in layout), dtype=np.float32)
    i = 0
    for name, t in layout:
        n = _SIZES[t]
        if name in values:
            v = np.asarray(values[name], dtype=np.float64)
            if t == "mat4":
                v = v.reshape(4, 4).T  # column-major
            flat = v.ravel()
            out[i:i + flat.size] = flat
        i += n
    return out


def _create_info(spec):
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    info.typedef_source(_struct("MeshParams", MESH_LAYOUT))
    info.uniform_buf(0, "MeshParams", "params")
    info.vertex_in(0, "VEC3", "pos")
    slot = 1
    if "nor" in spec.attributes:
        info.vertex_in(slot, "VEC3", "nor")
        slot += 1
        info.define("USE_NORMAL")
    if "value" in spec.attributes:
        info.vertex_in(slot, "FLOAT", "value")
        info.define("USE_VALUE")
    iface = gpu.types.GPUStageInterfaceInfo(f"advgfx_{spec.name.lower()}_iface")
    has_varyings = True
    if spec.name == "GOURAUD":
        iface.smooth("VEC3", "v_color")
    elif "value" in spec.attributes:
        iface.smooth("FLOAT", "v_value")
    elif spec.name == "OUTLINE":
        has_varyings = False
    else:
        for name in ("v_world", "v_normal", "v_object", "v_object_normal"):
            iface.smooth("VEC3", name)
    if has_varyings:
        info.vertex_out(iface)
    info.fragment_out(0, "VEC4", "frag_color")
    libs = "".join(source(lib) + "\n" for lib in spec.libs)
    info.vertex_source(libs + source(spec.vertex))
    info.fragment_source(libs + source(spec.fragment))
    return info


def _sdf_create_info(scene_glsl):
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    info.typedef_source(_struct("SdfParams", SDF_LAYOUT))
    info.uniform_buf(0, "SdfParams", "params")
    info.vertex_in(0, "VEC2", "pos")
    iface = gpu.types.GPUStageInterfaceInfo("advgfx_sdf_iface")
    iface.no_perspective("VEC2", "v_ndc")
    info.vertex_out(iface)
    info.fragment_out(0, "VEC4", "frag_color")
    if hasattr(info, "depth_write"):  # 4.3+; Blender 4.2's OpenGL backend takes gl_FragDepth as it is
        info.depth_write("ANY")
    info.vertex_source(source("fullscreen_vert.glsl"))
    info.fragment_source(source("lighting_lib.glsl") + "\n" + scene_glsl + "\n"
                         + source("sdf_march_frag.glsl"))
    return info


def get_shader(name):
    """The compiled ``gpu.types.GPUShader`` for a mesh shader name (or ``"OUTLINE"``), cached.

    Needs a GPU context (a viewport draw, or in background mode after one render).

    Raises
    ------
    ValueError
        Unknown shader name.
    """
    import gpu

    if name not in _compiled:
        spec = _OUTLINE if name == "OUTLINE" else SHADERS.get(name)
        if spec is None:
            raise ValueError(f"unknown shader '{name}' (one of {', '.join(MESH_SHADERS)})")
        _compiled[name] = gpu.shader.create_from_info(_create_info(spec))
    return _compiled[name]


def get_sdf_shader(scene_glsl):
    """The ray-marching shader for a generated ``sdf_scene`` source (see :func:`sdf.glsl`)."""
    import gpu

    key = ("SDF", scene_glsl)
    if key not in _compiled:
        # one SDF scene at a time: an edited tree replaces the previous shader
        for old in [k for k in _compiled if isinstance(k, tuple)]:
            del _compiled[old]
        _compiled[key] = gpu.shader.create_from_info(_sdf_create_info(scene_glsl))
    return _compiled[key]


def compiled():
    """Names (and SDF keys) of the shaders compiled so far."""
    return list(_compiled)


def free():
    """Drop every compiled shader (``unregister()`` calls this)."""
    _compiled.clear()
