"""Build the ``advgfx_native`` wheel (the optional C kernels of addon/geometry/native.py).

Compiles ``addon/geometry/_native/advgfx_native.c`` with the system C compiler into a shared
library and packs it, with a two-line loader package, as a ``py3-none`` wheel in ``wheels/``
(plain C called through ctypes: no Python ABI, one build per platform). The library uses only
libc and libm (malloc, memcpy, sqrt, exp, atan2, sincos, ...) at symbol versions no newer than
glibc 2.17, so the Linux build is tagged manylinux2014 (glibc 2.17; Blender 4.2 needs 2.28, the
VFX platform's Rocky 8): checked here on the built library, which fails the build otherwise.
Checks that the built library exports the expected version.

Run:  .venv/bin/python scripts/build_native.py     (then: pip install wheels/advgfx_native-*.whl)
"""

import base64
import ctypes
import hashlib
import platform
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "addon" / "geometry" / "_native" / "advgfx_native.c"
VERSION = "1.9.0"
NAME = "advgfx_native"

INIT = '''"""C kernels of the Advanced Graphics Toolkit (loaded with ctypes by addon/geometry/native.py)."""
import os

LIBRARY = os.path.join(os.path.dirname(__file__), "{lib}")
'''


def platform_tag():
    machine = platform.machine().lower()
    if sys.platform.startswith("linux") and machine in ("x86_64", "amd64"):
        return "manylinux_2_17_x86_64.manylinux2014_x86_64", "libadvgfx_native.so"
    raise SystemExit(f"build_native: no recipe for {sys.platform} {machine} yet")


GLIBC_FLOOR = (2, 17)  # the manylinux2014 tag's promise


def glibc_versions(data):
    """The ``GLIBC_x.y`` symbol versions an ELF library's bytes name (its version needs)."""
    import re

    return sorted({tuple(int(p) for p in m.group(1).split(b"."))
                   for m in re.finditer(rb"GLIBC_(\d+\.\d+(?:\.\d+)?)\x00", data)})


def check_glibc(data, floor):
    newer = [v for v in glibc_versions(data) if v > floor]
    if newer:
        raise SystemExit("build_native: the library needs glibc "
                         + ", ".join(".".join(map(str, v)) for v in newer)
                         + f", newer than its tag's {'.'.join(map(str, floor))}: pin the symbol "
                         "(see the .symver line in advgfx_native.c)")


def record_line(name, data):
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def main():
    tag, lib_name = platform_tag()
    with tempfile.TemporaryDirectory() as tmp:
        lib_path = Path(tmp) / lib_name
        subprocess.run(["gcc", "-O2", "-std=c99", "-fPIC", "-shared", "-Wall", "-Werror",
                        "-o", str(lib_path), str(SOURCE), "-lm"], check=True)
        check_glibc(lib_path.read_bytes(), GLIBC_FLOOR)
        lib = ctypes.CDLL(str(lib_path))
        assert lib.advgfx_native_version() == 10
        files = {
            f"{NAME}/__init__.py": INIT.format(lib=lib_name).encode(),
            f"{NAME}/{lib_name}": lib_path.read_bytes(),
        }
    info = f"{NAME}-{VERSION}.dist-info"
    files[f"{info}/METADATA"] = (f"Metadata-Version: 2.1\nName: {NAME}\nVersion: {VERSION}\n"
                                 "Summary: C kernels of the Advanced Graphics Toolkit (ctypes)\n"
                                 "License: GPL-3.0-or-later\n").encode()
    files[f"{info}/WHEEL"] = (f"Wheel-Version: 1.0\nGenerator: scripts/build_native.py\n"
                              f"Root-Is-Purelib: false\n"
                              + "".join(f"Tag: py3-none-{t}\n" for t in tag.split("."))).encode()
    record = [record_line(k, v) for k, v in files.items()] + [f"{info}/RECORD,,"]
    files[f"{info}/RECORD"] = ("\n".join(record) + "\n").encode()
    out = ROOT / "wheels" / f"{NAME}-{VERSION}-py3-none-{tag}.whl"
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            info_z = zipfile.ZipInfo(name, date_time=(2026, 1, 1, 0, 0, 0))   # reproducible
            info_z.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            z.writestr(info_z, data, zipfile.ZIP_DEFLATED)
    print(out.relative_to(ROOT))


if __name__ == "__main__":
    main()
