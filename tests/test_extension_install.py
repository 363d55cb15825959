"""The user's path: build the zips with Blender's extension tool (one per platform), validate
them, install this platform's into a temporary user repository, enable it, run operators (the
fast paths from the bundled wheels: Embree for AO, the native kernels on Linux), disable and
remove it; the other platforms' zips are refused.

Runs in a subprocess with its own BLENDER_USER_RESOURCES so no real preferences are touched, and
with the test environment's own copies of the bundled packages (embreex, manifold3d,
advgfx_native) hidden, so that what runs is what the zip installed. Run it under each Blender
the extension supports (the bpy of 4.2, 4.5, 5.0 on CPython 3.11; 5.3 on 3.13): the zip carries
the wheels of both Pythons and Blender installs its own.
"""

import os
import subprocess
import sys
import sysconfig
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.bpy

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ("embreex", "manifold3d", "advgfx_native")  # the manifest's wheels

INSTALL = textwrap.dedent('''
    import os, sys
    zip_path, repo_dir, site, hide = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(os.pathsep)
    # the test environment's site-packages without the bundled packages (see the module docstring)
    sys.path[:] = [p for p in sys.path if os.path.realpath(p) not in hide] + [site]
    import bpy, addon_utils
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.preferences.extension_repo_add(
        name="agt_test", type="LOCAL", custom_directory=repo_dir,
        use_custom_directory=True) == {"FINISHED"}
    repos = bpy.context.preferences.extensions.repos
    repo = next(r for r in repos if r.name == "agt_test")
    assert bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo=repo.module, enable_on_install=True) == {"FINISHED"}
    module = "bl_ext." + repo.module + ".advanced_graphics_toolkit"
    assert module in bpy.context.preferences.addons, "not enabled"
    local = os.path.realpath(bpy.utils.user_resource("EXTENSIONS", path=".local"))
    import importlib
    pkg = importlib.import_module(module)
    from_local = lambda m: os.path.realpath(m.__file__).startswith(local + os.sep)
    import manifold3d, embreex
    assert from_local(manifold3d) and from_local(embreex), (manifold3d.__file__, embreex.__file__)
    raycast = importlib.import_module(module + ".addon.geometry.occlusion.raycast")
    native = importlib.import_module(module + ".addon.geometry.native")
    reports = importlib.import_module(module + ".addon.reports")
    print("EMBREEX", raycast._embreex_version(), embreex.__file__)
    assert raycast.available_engines()[0] == "embree"
    assert raycast._embree_c() is not None, "the direct Embree path is off"
    if sys.platform.startswith("linux"):
        import advgfx_native
        assert from_local(advgfx_native) and native.available(), native._STATE["why"]
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    assert bpy.ops.advgfx.check_invariants() == {"FINISHED"}
    assert bpy.ops.advgfx.subdivide(levels=2) == {"FINISHED"}
    assert len(cube.data.polygons) == 96 and reports.get(cube, "subdivide")["F"] == 96
    bpy.ops.mesh.primitive_uv_sphere_add(location=(3, 0, 0))
    bpy.ops.mesh.primitive_plane_add(size=20, location=(3, 0, -1.2))
    sphere = bpy.data.objects["Sphere"]
    bpy.ops.object.select_all(action="DESELECT")
    sphere.select_set(True)
    bpy.context.view_layer.objects.active = sphere
    assert bpy.ops.advgfx.bake_ao(samples=16) == {"FINISHED"}
    report = reports.get(sphere, "bake_ao")
    assert report["engine"] == "embree" and 0 < report["ao_mean"] < 1, report
    print("AO", report["engine"], report["ao_mean"], "native", native.available())
    # the metaball marcher, on two threads where two cores are free (the split's worker thread)
    bpy.ops.object.metaball_add(type="BALL", location=(0, 0, 6))
    ball = bpy.context.active_object
    ball.data.elements.new().co = (1.2, 0.3, 0.0)
    native.set_threads(2)
    assert bpy.ops.advgfx.polygonize(resolution=0.03) == {"FINISHED"}
    report = reports.get(ball, "polygonize")
    assert report["closed"] and report["components"] == 1 and report["V"] > 10000, report
    import threading
    worker = lambda: [t for t in threading.enumerate() if t.name.startswith("advgfx_native")]
    assert not native.available() or worker(), "the two-thread marcher did not run"
    addon_utils.disable(module)
    assert not worker(), "a worker thread left behind"
    assert not hasattr(bpy.types, "ADVGFX_PT_invariants"), "panel left behind"
    assert "check_invariants" not in dir(bpy.ops.advgfx), "operator left behind"
    assert bpy.ops.extensions.package_uninstall(
        repo_index=list(repos).index(repo), pkg_id="advanced_graphics_toolkit") == {"FINISHED"}
    assert not os.path.exists(os.path.join(repo_dir, "advanced_graphics_toolkit"))
    print("INSTALL-OK")
''')

REFUSE = textwrap.dedent('''
    import os, sys
    zip_path, repo_dir = sys.argv[1], sys.argv[2]
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.extension_repo_add(name="agt_test", type="LOCAL", custom_directory=repo_dir,
                                           use_custom_directory=True)
    repo = next(r for r in bpy.context.preferences.extensions.repos if r.name == "agt_test")
    try:
        result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo=repo.module,
                                                          enable_on_install=True)
    except RuntimeError as err:  # the operator's error report
        result = {"ERROR: " + str(err).strip()}
    installed = os.path.exists(os.path.join(repo_dir, "advanced_graphics_toolkit"))
    print("RESULT", sorted(result), "installed" if installed else "not-installed")
''')


def blender_ext_tool():
    import bpy

    tool = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    assert tool.is_file(), tool
    return tool


def this_platform():
    """The manifest's name of this machine's platform (the builder's zip suffix)."""
    machine = sysconfig.get_platform()
    if machine.startswith("linux") and machine.endswith("x86_64"):
        return "linux-x64"
    if machine.startswith("win") and machine.endswith("amd64"):
        return "windows-x64"
    if machine.startswith("macosx"):
        return "macos-arm64" if machine.endswith("arm64") else "macos-x64"
    pytest.skip(f"no zip for {machine}")


def filtered_site(tmp_path):
    """This environment's site-packages as links, less the bundled packages; the real folders."""
    real = sorted({os.path.realpath(p) for p in sys.path if p.endswith("site-packages") and os.path.isdir(p)})
    site = tmp_path / "site"
    site.mkdir()
    for folder in real:
        for entry in os.scandir(folder):
            name = entry.name.lower().replace("-", "_")
            if name.startswith(BUNDLED) or name.endswith(".pth") or (site / entry.name).exists():
                continue
            (site / entry.name).symlink_to(entry.path)
    return site, real


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    """{platform: zip} built with this Blender's tool, --split-platforms, each validated."""
    tool = blender_ext_tool()
    dist = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, str(tool), "build", "--source-dir", str(ROOT), "--output-dir", str(dist),
                    "--split-platforms"], check=True, capture_output=True, timeout=300)
    platforms = tomllib.loads((ROOT / "blender_manifest.toml").read_text())["platforms"]
    built = {p: dist / f"advanced_graphics_toolkit-0.1.0-{p.replace('-', '_')}.zip" for p in platforms}
    for zip_path in built.values():
        subprocess.run([sys.executable, str(tool), "validate", str(zip_path)], check=True,
                       capture_output=True, timeout=120)
    return built


def test_each_platform_zip_carries_its_wheels_for_both_pythons(zips):
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    wheels = [Path(w).name for w in manifest["wheels"]]
    tags = {"linux-x64": ("linux", "_x86_64"), "windows-x64": ("win", "_amd64"),
            "macos-arm64": ("macosx", "_arm64"), "macos-x64": ("macosx", "_x86_64")}
    for platform, zip_path in zips.items():
        names = zipfile.ZipFile(zip_path).namelist()
        assert "blender_manifest.toml" in names and "__init__.py" in names
        assert not [n for n in names if n.startswith(("tests/", "scripts/", ".venv/", ".ci/")) or "__pycache__" in n]
        inside = sorted(Path(n).name for n in names if n.endswith(".whl"))
        system, machine = tags[platform]
        want = sorted(w for w in wheels if w.split("-")[-1].startswith(("many" + system, system))
                      and w.endswith(machine + ".whl"))
        assert inside == want, platform
        for package in ("embreex", "manifold3d"):
            for python in ("cp311", "cp313"):
                assert [w for w in inside if w.startswith(package + "-") and f"-{python}-{python}-" in w], \
                    (platform, package, python)


def test_build_validate_install_enable_run_remove(zips, tmp_path):
    zip_path = zips[this_platform()]
    script = tmp_path / "install.py"
    script.write_text(INSTALL)
    site, hidden = filtered_site(tmp_path)
    env = {"BLENDER_USER_RESOURCES": str(tmp_path / "user"), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, str(script), str(zip_path), str(tmp_path / "repo"), str(site),
                           os.pathsep.join(hidden)], capture_output=True, text=True, timeout=600, env=env)
    assert "INSTALL-OK" in proc.stdout, proc.stdout + proc.stderr


def test_another_platforms_zip_is_refused(zips, tmp_path):
    other = next(p for p in zips if p != this_platform())
    script = tmp_path / "refuse.py"
    script.write_text(REFUSE)
    env = {"BLENDER_USER_RESOURCES": str(tmp_path / "user"), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, str(script), str(zips[other]), str(tmp_path / "repo")],
                          capture_output=True, text=True, timeout=300, env=env)
    out = proc.stdout + proc.stderr
    # (the operator itself returns FINISHED: the refusal is its error report and no package)
    assert "not-installed" in out and f"This platform ({this_platform()}) isn't one of ({other})" in out, out
