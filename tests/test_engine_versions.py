"""The optional engines against versions they were not built for: an embreex release other than
the verified ones, an EmbreeScene of another layout, an advgfx_native library of another ABI or
with an entry point missing. Each must end in a clear fallback (the same answers, by a slower
path) or a refusal, never in a pointer read from an unknown layout or a call of the wrong
signature. Run under every interpreter the extension ships wheels for (CPython 3.11 and 3.13):
the EmbreeScene layout follows the interpreter's object head.
"""

import ctypes
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from addon.geometry import native, occlusion
from addon.geometry.occlusion import raycast as _raycast
from addon.geometry.subdivision.catmull_clark import catmull_clark_refinement

from tests import meshes

HAVE_EMBREEX = _raycast._embreex() is not None
needs_embreex = pytest.mark.skipif(not HAVE_EMBREEX, reason="embreex is not installed")
SOURCE = Path(__file__).resolve().parents[1] / "addon" / "geometry" / "_native" / "advgfx_native.c"


def scene_and_rays(k=6000):
    V, offsets, corners = meshes.torus(24, 12)
    T = occlusion.fan_triangles(offsets, corners)
    o, d = meshes.random_rays(11, k, half=3.0)
    t = np.random.default_rng(12).uniform(0.1, 6.0, k)
    return V, T, o, d, t


def assert_same_hits_as_numpy(V, T, o, d, t):
    for back_faces in (True, False):
        want = _raycast.make_engine(V, T, "numpy", back_faces=back_faces).occluded(o, d, t)
        got = _raycast.make_engine(V, T, "embree", back_faces=back_faces).occluded(o, d, t)
        assert np.array_equal(got, want), f"back_faces={back_faces}: {(got != want).sum()} rays differ"
        assert 0.02 < want.mean() < 0.9


@pytest.fixture
def fresh_embree(monkeypatch):
    """The direct Embree path probed anew in this test (and forgotten after it)."""
    monkeypatch.setattr(_raycast, "_EMBREE_C", {})
    _raycast.clear_engine_cache()
    yield
    _raycast.clear_engine_cache()


@needs_embreex
def test_verified_release_finds_the_scene_after_this_pythons_object_head(fresh_embree):
    if _raycast._embreex_version() not in _raycast.VERIFIED_EMBREEX:
        pytest.skip(f"embreex {_raycast._embreex_version()} is not a verified release")
    from embreex import rtcore_scene

    assert _raycast._embree_c() is not None
    head = object.__basicsize__  # 16 on CPython 3.11 and 3.13 (a free-threaded build: more)
    assert _raycast._EMBREE_C["offset"] == head
    assert rtcore_scene.EmbreeScene.__basicsize__ == head + 24  # scene_i, is_committed, device
    V, T, o, d, t = scene_and_rays()
    engine = _raycast.make_engine(V, T, "embree")
    assert engine._packets is not None or not native.available()
    assert_same_hits_as_numpy(V, T, o, d, t)


@needs_embreex
@pytest.mark.parametrize("release", ["2.17.7.post7", "4.3.0", "4.4.1", "4.5.0", "5.0.0", ""])
def test_other_releases_build_through_embreex_without_reading_its_object(release, fresh_embree, monkeypatch):
    # an older or newer embreex (or one whose version is unknown): embreex's own constructor,
    # the same hits; the object is never read (the version is checked first)
    monkeypatch.setattr(_raycast, "_embreex_version", lambda: release)
    with monkeypatch.context() as m:
        m.setattr(ctypes, "string_at", lambda *a: pytest.fail("read the object of an unverified embreex"))
        assert _raycast._embree_c() is None
    V, T, o, d, t = scene_and_rays()
    built = []
    real = _raycast._EmbreeEngine._build_with_embreex
    monkeypatch.setattr(_raycast._EmbreeEngine, "_build_with_embreex",
                        lambda self, *a: built.append(1) or real(self, *a))
    engine = _raycast.make_engine(V, T, "embree")
    assert built and engine._packets is None
    assert_same_hits_as_numpy(V, T, o, d, t)


@needs_embreex
def test_a_release_without_metadata_counts_as_unverified(fresh_embree, monkeypatch):
    # a copy bundled without its dist-info: embreex 4.4's own __version__ looks the metadata
    # up too and raises; 2.17's says "0.1.6". Either way: unknown, embreex's constructor
    import importlib.metadata as metadata

    def missing(name):
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "version", missing)
    import embreex

    monkeypatch.delitem(vars(embreex), "__version__", raising=False)  # (no getattr: it would raise)
    assert _raycast._embreex_version() not in _raycast.VERIFIED_EMBREEX
    assert _raycast._embree_c() is None


def _slots(n):
    return type("FakeScene", (), {"__slots__": ("scene_i", "is_committed", "device", "extra")[:n]})


@needs_embreex
@pytest.mark.parametrize("case", ["no marker", "larger object", "null scene"])
def test_a_foreign_scene_layout_is_refused(case, fresh_embree, monkeypatch):
    # a verified version string over an EmbreeScene of another layout (another build of the
    # class): the marker must sit after the object head and the scene pointer, the object must
    # end with the pxd's three fields, the pointer must name an Embree scene; else: refused
    from embreex import rtcore_scene

    if not _raycast._embreex_version() in _raycast.VERIFIED_EMBREEX:
        pytest.skip("the probe runs only for a verified release")
    fake = _slots(4 if case == "larger object" else 3)
    if case != "no marker":   # the marker where embreex's is_committed would be
        real_string_at = ctypes.string_at

        def string_at(address, size):
            raw = bytearray(real_string_at(address, size))
            raw[24:28] = (0x5A17C0DE).to_bytes(4, "little")
            return bytes(raw)

        monkeypatch.setattr(ctypes, "string_at", string_at)
    with monkeypatch.context() as m:
        m.setattr(rtcore_scene, "EmbreeScene", fake)
        if case != "null scene":   # refused before any pointer is read out of the object
            m.setattr(ctypes.c_void_p, "from_address", lambda *a: pytest.fail("read a pointer"))
        assert _raycast._embree_c() is None
    monkeypatch.undo()
    monkeypatch.setattr(_raycast, "_EMBREE_C", {"lib": None})  # what the refusal left
    V, T, o, d, t = scene_and_rays()
    assert _raycast.make_engine(V, T, "embree")._packets is None
    assert_same_hits_as_numpy(V, T, o, d, t)


# -- advgfx_native ---------------------------------------------------------------------------

@pytest.fixture
def fresh_native(monkeypatch):
    """native._load() runs anew in this test; the process's loaded state is restored after."""
    monkeypatch.setattr(native, "_STATE", {"lib": None, "loaded": False, "on": True, "why": ""})


def subdivided(V, offsets, corners):
    ref = catmull_clark_refinement(len(V), offsets, corners, 2, cache=False)
    return ref.apply(V)


def numpy_reference(V, offsets, corners):
    was = native.use_native(False)
    try:
        return subdivided(V, offsets, corners)
    finally:
        native.use_native(was)


def fake_wheel(monkeypatch, library):
    module = types.ModuleType("advgfx_native")
    module.LIBRARY = str(library)
    monkeypatch.setitem(sys.modules, "advgfx_native", module)


def assert_numpy_fallback(why):
    assert not native.available() and native._load() is None
    assert why in native._STATE["why"], native._STATE["why"]
    V, offsets, corners = meshes.cube()
    assert np.array_equal(subdivided(V, offsets, corners), numpy_reference(V, offsets, corners))


@pytest.mark.parametrize("shift", [-1, 1])
def test_another_abi_number_means_the_numpy_paths(shift, fresh_native, monkeypatch):
    if not native.available():
        pytest.skip("advgfx_native is not installed here")
    wheel_abi = native.VERSION
    monkeypatch.setattr(native, "_STATE", {"lib": None, "loaded": False, "on": True, "why": ""})
    monkeypatch.setattr(native, "VERSION", wheel_abi + shift)   # an add-on older or newer than the wheel
    assert_numpy_fallback(f"ABI {wheel_abi}")


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
@pytest.mark.parametrize("abi", [native.VERSION - 1, native.VERSION + 1])
def test_a_library_built_for_another_abi_is_refused(abi, fresh_native, monkeypatch, tmp_path):
    # a real library of an older or newer wheel (the C source with its ABI number changed)
    text = SOURCE.read_text()
    line = f"#define ADVGFX_NATIVE_VERSION {native.VERSION}"
    assert line in text
    src = tmp_path / "other.c"
    src.write_text(text.replace(line, f"#define ADVGFX_NATIVE_VERSION {abi}"))
    lib = tmp_path / "libother.so"
    subprocess.run(["gcc", "-O1", "-std=c99", "-fPIC", "-shared", "-o", str(lib), str(src), "-lm"], check=True)
    fake_wheel(monkeypatch, lib)
    assert_numpy_fallback(f"ABI {abi}")


def test_a_library_missing_an_entry_point_is_refused(fresh_native, monkeypatch):
    if not native.available():
        pytest.skip("advgfx_native is not installed here")
    monkeypatch.setattr(native, "_STATE", {"lib": None, "loaded": False, "on": True, "why": ""})
    real = ctypes.CDLL

    class WithoutOccluded8(real):
        def __getattr__(self, name):
            if name == "advgfx_occluded8":
                raise AttributeError(f"undefined symbol: {name}")
            return super().__getattr__(name)

    monkeypatch.setattr(native.ctypes, "CDLL", WithoutOccluded8)
    assert_numpy_fallback("advgfx_occluded8")


def test_a_missing_or_unloadable_wheel_means_the_numpy_paths(fresh_native, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "advgfx_native", None)   # not installed
    assert_numpy_fallback("advgfx_native")
    monkeypatch.setattr(native, "_STATE", {"lib": None, "loaded": False, "on": True, "why": ""})
    broken = tmp_path / "libadvgfx_native.so"
    broken.write_bytes(b"not a shared library")               # another platform's, or damaged
    fake_wheel(monkeypatch, broken)
    assert_numpy_fallback("advgfx_native not loaded")
