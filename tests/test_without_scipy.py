"""The extension as Blender runs it: Blender's Python ships numpy but no scipy (nor igl,
pymeshlab, trimesh, scikit-image, dask), so the add-on must register and every operator must
run with those missing: a background bpy process whose imports of them fail."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.bpy

SCRIPT = textwrap.dedent('''
    import sys
    BLOCKED = ("scipy", "igl", "pymeshlab", "trimesh", "skimage", "sklearn", "dask", "distributed",
               "matplotlib")

    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{name} is not in Blender's Python")
            return None

    sys.meta_path.insert(0, Block())
    sys.path[:0] = [sys.argv[1], sys.argv[1] + "/scripts"]
    import bpy
    import _loader
    pkg = _loader.load_package()
    pkg.register()
    reports = sys.modules[pkg.__name__ + ".addon.reports"]
    if sys.argv[2] == "numpy":  # as on Windows and macOS, which have no native wheel yet
        sys.modules[pkg.__name__ + ".addon.geometry.native"].use_native(False)
    bpy.ops.object.metaball_add(type="BALL")
    ball = bpy.context.active_object
    ball.data.elements.new().co = (1.2, 0.3, 0.0)
    assert bpy.ops.advgfx.polygonize(resolution=0.1) == {"FINISHED"}
    assert reports.get(ball, "polygonize")["closed"]
    bpy.ops.mesh.primitive_cube_add(location=(0, 0, 6))
    cube = bpy.context.active_object
    assert bpy.ops.advgfx.subdivide(levels=1) == {"FINISHED"}
    assert bpy.ops.advgfx.curvature() == {"FINISHED"}
    assert bpy.ops.advgfx.check_invariants() == {"FINISHED"}
    assert bpy.ops.advgfx.bake_ao(samples=4) == {"FINISHED"}
    assert bpy.ops.advgfx.bake_radiosity() == {"FINISHED"}, "radiosity"
    assert bpy.ops.advgfx.voronoi_fracture() == {"FINISHED"}, "fracture"
    assert not [m for m in sys.modules if m.split(".")[0] in BLOCKED]
    print("WITHOUT-SCIPY-OK")
''')


@pytest.mark.parametrize("kernels", ["native", "numpy"])
def test_the_extension_registers_and_runs_without_scipy(tmp_path, kernels):
    script = tmp_path / "without_scipy.py"
    script.write_text(SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(ROOT), kernels], capture_output=True, text=True,
                          timeout=300)
    assert "WITHOUT-SCIPY-OK" in proc.stdout, proc.stdout[-2000:] + proc.stderr[-4000:]
