"""Load the repository as the extension package, whatever the checkout folder is called.

The repo root is the extension (``__init__.py`` at the top), so scripts and tests load it under
its manifest id exactly as Blender would name the add-on module.
"""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "advanced_graphics_toolkit"


def load_package():
    """Import and return the extension package (idempotent)."""
    if PACKAGE in sys.modules:
        return sys.modules[PACKAGE]
    spec = importlib.util.spec_from_file_location(
        PACKAGE, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[PACKAGE] = module
    spec.loader.exec_module(module)
    return module


def leave(code):
    """Exit with ``code`` once stdout and stderr are flushed.

    Blender 4.2's bpy module crashes in its own teardown at interpreter exit after GPU (EGL)
    work (SIGSEGV, exit status -11, after everything was written), so where bpy is older than
    4.3, or inside a Blender binary (which would go on running its own main loop), the process
    leaves at once with ``os._exit``; elsewhere through ``sys.exit``.
    """
    import os

    sys.stdout.flush()
    sys.stderr.flush()
    if "--" in sys.argv or teardown_crashes():
        os._exit(code)
    sys.exit(code)


def teardown_crashes():
    """True where the imported bpy crashes in its own teardown at exit (Blender 4.2)."""
    bpy = sys.modules.get("bpy")
    return bpy is not None and bpy.app.version < (4, 3, 0)
