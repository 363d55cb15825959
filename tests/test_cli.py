"""The batch CLI as users run it: a subprocess, JSON lines on stdout, exit codes, files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import meshes
from objio import write_obj

pytestmark = pytest.mark.bpy

CLI = Path(__file__).resolve().parents[1] / "scripts" / "advgfx.py"
COMMON = {"op", "object", "time_s", "V", "E", "F", "euler"}
INVARIANT_FIELDS = {"components", "boundary_loops", "genus", "manifold", "oriented",
                    "angle_deficit_sum", "gauss_bonnet_residual"}


def run(*args, cwd=None):
    proc = subprocess.run([sys.executable, str(CLI), *map(str, args)], capture_output=True,
                          text=True, timeout=300, cwd=cwd)
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    return proc.returncode, lines, proc.stderr


def test_arguments_after_double_dash_as_inside_blender():
    # `blender -b --python scripts/advgfx.py -- invariants ...` hands the script everything after --
    code, lines, err = run("--", "invariants", meshes.OPENSUBDIV / "catmark_cube.obj")
    assert code == 0, err
    assert lines[0]["euler"] == 2


def test_invariants_json_lines(tmp_path):
    torus = meshes.OPENSUBDIV / "catmark_torus.obj"
    cube = meshes.OPENSUBDIV / "catmark_cube.obj"
    code, lines, err = run("invariants", torus, cube)
    assert code == 0, err
    assert len(lines) == 2
    for line in lines:
        assert COMMON | INVARIANT_FIELDS <= set(line)
        assert line["op"] == "invariants"
    assert lines[0]["genus"] == [1] and lines[1]["euler"] == 2
    assert abs(lines[1]["angle_deficit_sum"] - 4 * np.pi) < 1e-12


@pytest.mark.parametrize("scale", [1e-9, 1e9])
@pytest.mark.parametrize("ext", [".obj", ".ply", ".blend"])
def test_round_trip_keeps_every_bit(tmp_path, scale, ext):
    import bpy  # noqa: F401  (only to compare with what Blender stores: float32)

    V, o, c = meshes.torus(8, 6)
    rng = np.random.default_rng(3)
    V = (V + rng.normal(scale=0.01, size=V.shape)) * scale
    src = tmp_path / "in.obj"
    write_obj(src, V, o, c)
    out = tmp_path / f"out{ext}"
    code, first, err = run("invariants", src, "-o", out)
    assert code == 0, err
    code, second, err = run("invariants", out)
    assert code == 0, err
    assert {k: v for k, v in first[0].items() if k in INVARIANT_FIELDS | {"V", "E", "F"}} == \
           {k: v for k, v in second[0].items() if k in INVARIANT_FIELDS | {"V", "E", "F"}}
    # bit-exact float32 coordinates after the round trip
    back = tmp_path / "back.obj"
    code, _, err = run("invariants", out, "-o", back)
    assert code == 0, err
    V2, o2, c2 = meshes.read_obj(back)
    assert np.array_equal(V2.astype(np.float32), V.astype(np.float32))
    assert np.array_equal(o2, o) and np.array_equal(c2, c)


def test_stl_input(tmp_path):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_torus_add()
    stl = tmp_path / "torus.stl"
    bpy.ops.wm.stl_export(filepath=str(stl))
    code, lines, err = run("invariants", stl, "-o", tmp_path / "torus.ply")
    assert code == 0, err
    # STL stores triangles without shared vertices; Blender's importer welds them back
    assert lines[0]["F"] == 2 * 576 and lines[0]["genus"] == [1]


def test_bad_inputs_exit_2_and_write_nothing(tmp_path):
    import bpy

    # Blender's OBJ importer reads "nan" as 0 (measured), so NaN arrives through a .blend
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.data.vertices[2].co.x = float("nan")
    nan = tmp_path / "nan.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(nan))
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    cases = {
        nan: "NaN",
        empty: "no mesh objects",
        tmp_path / "missing.obj": "no such file",
        tmp_path / "mesh.xyz": "unsupported input",
    }
    (tmp_path / "mesh.xyz").write_text("1 2 3\n")
    for src, message in cases.items():
        out = tmp_path / "out.obj"
        code, lines, err = run("invariants", src, "-o", out)
        assert code == 2, (src, err)
        assert message in err
        assert len(err.strip().splitlines()[-1]) < 300
        assert not out.exists() and not list(tmp_path.glob(".out.*"))
        assert lines == []
    code, _, err = run("invariants", meshes.OPENSUBDIV / "catmark_cube.obj", "-o", tmp_path / "x.fbx")
    assert code == 2 and "unsupported output" in err
    code, _, err = run("nonsense")
    assert code == 2


def test_blend_input_object_filter_and_attributes_kept(tmp_path):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.object
    cube.name = "Box"
    attr = cube.data.attributes.new("weight", "FLOAT", "POINT")
    attr.data.foreach_set("value", np.arange(8, dtype=np.float32))
    bpy.ops.mesh.primitive_torus_add()
    bpy.context.object.name = "Ring"
    src = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    code, lines, err = run("invariants", src)
    assert code == 0, err
    assert [line["object"] for line in lines] == ["Box", "Ring"]
    out = tmp_path / "out.blend"
    code, lines, err = run("invariants", src, "--object", "Ring", "-o", out)
    assert code == 0 and [line["genus"] for line in lines] == [[1]]
    bpy.ops.wm.open_mainfile(filepath=str(out))
    vals = np.zeros(8, np.float32)
    bpy.data.objects["Box"].data.attributes["weight"].data.foreach_get("value", vals)
    assert np.array_equal(vals, np.arange(8))
    code, _, err = run("invariants", src, "--object", "Nope")
    assert code == 2 and "no mesh object named" in err


def test_stdout_is_json_lines_only_with_ocio_set(tmp_path):
    # Studios set $OCIO; Blender then logs its colour-management set-up to stdout at import
    import os

    import bpy

    config = Path(bpy.utils.resource_path("LOCAL")) / "datafiles" / "colormanagement" / "config.ocio"
    assert config.is_file(), config
    env = dict(os.environ, OCIO=str(config))
    proc = subprocess.run([sys.executable, str(CLI), "invariants", meshes.OPENSUBDIV / "catmark_cube.obj"],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    assert lines and all(line.startswith("{") for line in lines), proc.stdout[:500]
    assert json.loads(lines[0])["euler"] == 2
