#!/usr/bin/env python3
"""The demo batch: builds a scene from Blender's built-in primitives, runs every operator family
the toolkit has on it, and writes ``out/demo.blend``, ``out/report.jsonl`` and ``out/demo.png``.

    python scripts/demo.py [--out DIR] [--size 960x540]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import bpy

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _loader  # noqa: E402


def build_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    specs = [
        ("Cube", lambda: bpy.ops.mesh.primitive_cube_add(size=1.6, location=(-4.5, 0, 0))),
        ("Sphere", lambda: bpy.ops.mesh.primitive_uv_sphere_add(radius=1, location=(-1.5, 0, 0))),
        ("Torus", lambda: bpy.ops.mesh.primitive_torus_add(location=(1.5, 0, 0))),
        ("Suzanne", lambda: bpy.ops.mesh.primitive_monkey_add(size=1.8, location=(4.5, 0, 0))),
    ]
    objects = []
    for name, add in specs:
        add()
        obj = bpy.context.object
        obj.name = name
        obj.color = (0.8, 0.35 + 0.15 * len(objects), 0.3, 1)  # shaders that use the object colour
        if name != "Cube":
            bpy.ops.object.shade_smooth()
        objects.append(obj)
    bpy.ops.object.camera_add(location=(0, -17, 5.5), rotation=(math.radians(73), 0, 0))
    scene.camera = bpy.context.object
    bpy.ops.object.light_add(type="SUN", rotation=(math.radians(40), math.radians(20), 0))
    return objects


def run_families(objects):
    """Every operator family's demo step, on the demo objects; returns the report lines."""
    from advanced_graphics_toolkit.operators import family_modules

    lines = []
    # steps that change geometry first, pictures of the result last (DEMO_ORDER, default 50)
    steps = [m for m in family_modules() if hasattr(m, "demo")]
    for module in sorted(steps, key=lambda m: getattr(m, "DEMO_ORDER", 50)):
        lines.extend(module.demo(objects))
    return lines


def render(path, size):
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    # the families write colour attributes (curvature, AO): show the active one
    scene.display.shading.color_type = "VERTEX"
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out", help="output directory (default: out)")
    parser.add_argument("--size", default="960x540", help="picture size WxH")
    args = parser.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.environ["ADVGFX_DEMO_OUT"] = str(out)  # families that write pictures put them here
    size = tuple(int(v) for v in args.size.lower().split("x"))

    pkg = _loader.load_package()
    objects = build_scene()
    pkg.register()
    try:
        lines = run_families(objects)
    finally:
        pkg.unregister()
    with open(out / "report.jsonl", "w") as fh:
        for line in lines:
            fh.write(json.dumps(line) + "\n")
    render(out / "demo.png", size)
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "demo.blend"))
    for line in lines:
        print(json.dumps(line))
    print(f"demo: wrote {out / 'demo.blend'}, {out / 'report.jsonl'}, {out / 'demo.png'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    _loader.leave(main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else None))
