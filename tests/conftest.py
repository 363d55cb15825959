"""Test setup: the repo root on sys.path (kernels import as ``addon.geometry...``) and the
extension package loaded under its real id for the bpy tests.

bpy is imported first when present: importing pymeshlab before bpy in one process fails
(both ship Embree: ``undefined symbol: rtcGetSceneTraversable``).
"""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

try:
    import bpy  # noqa: F401  (import order matters, see above)
    HAVE_BPY = True
except ImportError:
    HAVE_BPY = False


_EXIT = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT["status"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    # Blender 4.2's bpy crashes in its teardown at interpreter exit after GPU work (SIGSEGV
    # after the summary): leave with pytest's own status before that teardown runs
    import _loader

    if "status" in _EXIT and _loader.teardown_crashes():
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT["status"])


def pytest_collection_modifyitems(config, items):
    if HAVE_BPY:
        return
    skip = pytest.mark.skip(reason="bpy is not importable here")
    for item in items:
        if "bpy" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def blender():
    """A fresh empty Blender scene with the extension registered; unregistered afterwards."""
    import _loader

    bpy.ops.wm.read_factory_settings(use_empty=True)
    pkg = _loader.load_package()
    pkg.register()
    try:
        yield pkg
    finally:
        pkg.unregister()


@pytest.fixture
def numpy_only():
    """Sparse products in plain numpy, as inside Blender (which has no scipy)."""
    from addon.geometry.subdivision import sparse

    old = sparse.use_scipy(False)
    yield
    sparse.use_scipy(old)


@pytest.fixture(params=["native", "numpy"])
def ring_sums(request):
    """The limit error's ring sums through the C pass (skipped where the advgfx_native wheel
    is not installed or lacks it) and through numpy."""
    from addon.geometry import native

    if request.param == "native" and not native.available():
        pytest.skip("advgfx_native is not installed here")
    old = native.use_native(request.param == "native")
    yield request.param
    native.use_native(old)
