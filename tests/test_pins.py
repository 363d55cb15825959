"""What ships is what is tested: wheels/, blender_manifest.toml and the locks agree.

Every wheel the manifest lists exists in wheels/ and every wheel in wheels/ is listed; the
bundled third-party wheels (manifold3d, embreex) have one version each, and that version is the
one every lock of scripts/locks/ pins; every Blender version of the test matrix has a lock that
pins its bpy; the native wheel's version is the one scripts/build_native.py builds.
"""

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOCKS = ROOT / "scripts" / "locks"


def manifest_wheels():
    with open(ROOT / "blender_manifest.toml", "rb") as fh:
        return [Path(w).name for w in tomllib.load(fh)["wheels"]]


def matrix():
    rows = [line.split() for line in (LOCKS / "matrix.txt").read_text().splitlines()
            if line.strip() and not line.startswith("#")]
    return [(v, py) for v, py in rows]


def lock(version):
    pins = {}
    for line in (LOCKS / f"bpy-{version}.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, ver = line.partition("==")
            assert ver, f"bpy-{version}.txt: '{line}' is not pinned with =="
            pins[name.lower().replace("_", "-")] = ver
    return pins


def wheel_versions(name):
    return {w.split("-")[1] for w in manifest_wheels() if w.split("-")[0].lower() == name}


def test_manifest_lists_exactly_the_wheels_in_the_folder():
    listed = set(manifest_wheels())
    present = {p.name for p in (ROOT / "wheels").glob("*.whl")}
    assert listed == present, (f"in the manifest, not in wheels/: {sorted(listed - present)}; "
                               f"in wheels/, not in the manifest: {sorted(present - listed)}")


@pytest.mark.parametrize("name", ["manifold3d", "embreex"])
def test_bundled_wheels_are_the_locked_versions(name):
    versions = wheel_versions(name)
    assert len(versions) == 1, f"{name}: several bundled versions {sorted(versions)}"
    (bundled,) = versions
    for version, _ in matrix():
        assert lock(version).get(name) == bundled, \
            f"scripts/locks/bpy-{version}.txt pins {name}=={lock(version).get(name)}, the extension bundles {bundled}"


def test_every_matrix_version_has_a_lock_of_its_bpy():
    for version, python in matrix():
        assert lock(version)["bpy"] == version
        assert re.fullmatch(r"3\.\d+", python)


def test_bundled_wheels_cover_every_python_of_the_matrix():
    pythons = {"cp" + py.replace(".", "") for _, py in matrix()}
    for name in ("manifold3d", "embreex"):
        tags = {w.split("-")[2] for w in manifest_wheels() if w.split("-")[0].lower() == name}
        missing = pythons - tags
        assert not missing, f"{name}: no bundled wheel for {sorted(missing)}"


def test_native_wheel_is_the_built_version():
    built = re.search(r'^VERSION = "([^"]+)"', (ROOT / "scripts" / "build_native.py").read_text(), re.M)
    assert built, "scripts/build_native.py names no VERSION"
    assert wheel_versions("advgfx_native") == {built.group(1)}


def test_requirements_pins_are_the_locked_versions():
    # requirements.txt is lock.sh's input: every package it names is pinned, to what every lock has
    for line in (ROOT / "requirements.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if not line:
            continue
        name, _, version = line.partition("==")
        assert version, f"requirements.txt: '{line}' is not pinned"
        name = re.sub(r"\[.*\]", "", name).lower()
        for v, _ in matrix():
            assert lock(v).get(name) == version, f"bpy-{v}.txt pins {name}=={lock(v).get(name)}, requirements.txt {version}"


def test_native_libraries_need_no_glibc_newer_than_their_tag():
    # a manylinux_2_17 wheel whose library asks for GLIBC_2.29 (exp, since glibc 2.29) fails to
    # load on a studio's glibc 2.28 (Rocky 8) and Blender quietly falls back to numpy; the
    # versions a library needs are the GLIBC_x.y names in its version-needs strings (read as
    # the build reads them; the floor here is the wheel's own tag)
    import importlib.util
    import zipfile

    spec = importlib.util.spec_from_file_location("build_native", ROOT / "scripts" / "build_native.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    wheels = [w for w in manifest_wheels() if w.startswith("advgfx_native-") and "manylinux_" in w]
    assert wheels
    for name in wheels:
        floor = tuple(int(p) for p in re.search(r"manylinux_(\d+)_(\d+)_", name).groups())
        with zipfile.ZipFile(ROOT / "wheels" / name) as z:
            (lib,) = [n for n in z.namelist() if n.endswith(".so")]
            data = z.read(lib)
        found = build.glibc_versions(data)
        assert found and max(found) <= floor, f"{name}: needs glibc {sorted(v for v in found if v > floor)}"
