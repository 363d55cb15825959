"""``advgfx.voronoi_fracture``, its CLI subcommand and the closed-Suzanne guarantee, in bpy."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
pytest.importorskip("manifold3d")

CLI = Path(__file__).resolve().parents[2] / "scripts" / "advgfx.py"


def _select_only(bpy, obj):
    for o in bpy.context.scene.objects:
        o.select_set(o is obj)
    bpy.context.view_layer.objects.active = obj


def _closed_suzanne(bpy):
    """Blender's monkey is open (eyes, holes): a voxel remesh makes a closed, non-convex one."""
    bpy.ops.mesh.primitive_monkey_add()
    obj = bpy.context.object
    mod = obj.modifiers.new("remesh", "REMESH")
    mod.mode, mod.voxel_size = "VOXEL", 0.05
    bpy.ops.object.modifier_apply(modifier=mod.name)
    return obj


def test_operator_writes_closed_shards_at_their_centres_of_mass(blender):
    import bpy
    from advanced_graphics_toolkit.addon import bridge, reports
    from advanced_graphics_toolkit.addon.geometry.mesh.volume import volume_centroid

    bpy.ops.mesh.primitive_torus_add(location=(1, 2, 3))
    torus = bpy.context.object
    source = bridge.read_object(torus)
    _select_only(bpy, torus)
    assert bpy.ops.advgfx.voronoi_fracture(count=40, seed=3) == {"FINISHED"}
    r = reports.get(torus, "fracture")
    assert (r["shards"], r["closed_shards"]) == (40, 40) and r["volume_error"] < 1e-9
    shards = list(bpy.data.collections["Torus_shards"].objects)
    assert len(shards) == 40 and torus.hide_get() and torus.name in bpy.data.objects
    total = 0.0
    for obj in shards:
        arrays = bridge.read_object(obj)
        vol, centroid = volume_centroid(arrays.positions, arrays.offsets, arrays.corners)
        total += vol
        # origin at the centre of mass (float32 positions: to their rounding)
        assert np.abs(centroid).max() < 1e-5
        assert obj.data.materials[-1].name == "Fracture Interior"
        assert "UVMap" in obj.data.uv_layers
    ref = volume_centroid(source.positions, source.offsets, source.corners)[0]
    assert abs(total - ref) < 1e-5 * ref  # float32 storage in Blender
    # outer UVs are the source's: a shard's UV range stays inside the source's
    for obj in shards[:10]:
        a = bridge.read_object(obj)
        outer = np.repeat(a.attributes["material_index"].values == 0, np.diff(a.offsets))
        uv = a.attributes["UVMap"].values[outer]
        assert uv.min() >= -1e-6 and uv.max() <= 1 + 1e-6


def test_open_mesh_refused_untouched_and_repaired_on_request(blender):
    import bpy

    bpy.ops.mesh.primitive_monkey_add()
    monkey = bpy.context.object
    _select_only(bpy, monkey)
    n_before = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="not closed"):
        bpy.ops.advgfx.voronoi_fracture(count=10)
    assert len(bpy.data.objects) == n_before and not monkey.hide_get()
    assert bpy.ops.advgfx.voronoi_fracture(count=10, repair=True) == {"FINISHED"}
    assert len(bpy.data.collections["Suzanne_shards"].objects) == 10
    assert not monkey.modifiers  # the temporary remesh is gone


@pytest.mark.parametrize("n", [20, 100])
def test_closed_suzanne_volumes_add_up(blender, n):
    import bpy
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry import fracture as vo
    from advanced_graphics_toolkit.addon.geometry.fracture import cells as _cells

    a = bridge.read_object(_closed_suzanne(bpy))
    tc, _ = _cells._triangulate(a.offsets, a.corners)
    seeds = vo.random_seeds(a.positions, a.corners[tc], n, seed=5)
    res = vo.fracture(a.positions, a.offsets, a.corners, seeds)
    assert len(res.shards) == n and res.volume_error < 1e-9


def test_seeds_from_another_object_outside_points_reported(blender):
    import bpy
    from advanced_graphics_toolkit.operators.fracture import fracture_report

    bpy.ops.mesh.primitive_ico_sphere_add(radius=1, subdivisions=2)
    sphere = bpy.context.object
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4, size=3)
    grid = bpy.context.object  # coplanar points at spacing 0.75: radii 0, 0.75, 1.06, 1.5, ...
    co = np.array([v.co for v in grid.data.vertices])
    inside = int((np.linalg.norm(co, axis=1) < 0.9).sum())
    r = fracture_report(sphere, source="OBJECT", source_object=grid.name)
    assert (r["shards"], r["seeds_outside"]) == (inside, len(co) - inside) and inside >= 5
    assert r["volume_error"] < 1e-9


def test_cli_fracture_writes_the_shards(tmp_path):
    obj = tmp_path / "cube.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
                   "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n")
    out = tmp_path / "out.blend"
    proc = subprocess.run([sys.executable, str(CLI), "fracture", str(obj), "--cells", "12",
                           "--seed", "2", "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    line = json.loads(proc.stdout.splitlines()[0])
    assert line["shards"] == 12 and line["closed_shards"] == 12 and line["volume_error"] < 1e-9
    assert out.is_file()
