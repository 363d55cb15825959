#!/usr/bin/env bash
# Make this checkout ready on a fresh Debian machine: the Debian libraries bpy needs for
# headless (EGL/Mesa) work and a virtual environment per Blender version of the test matrix
# (scripts/locks/matrix.txt), each installed exactly from its lock (scripts/locks/bpy-V.txt).
#
#   bash scripts/setup.sh            # the current release (first matrix line) into .venv
#   bash scripts/setup.sh 4.2.23     # that version into .venv-4.2.23
#   bash scripts/setup.sh all        # every version of the matrix
#
# Idempotent: a venv whose installed packages already match its lock is left alone.
set -euo pipefail
cd "$(dirname "$0")/.."

debs=(libegl1 libgl1 libgl1-mesa-dri libegl-mesa0 libx11-6 libxrender1 libxfixes3 libxi6
      libxkbcommon0 libxxf86vm1 libsm6 libice6)
missing=()
for p in "${debs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if (( ${#missing[@]} )); then
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  echo "setup: installing Debian packages: ${missing[*]}" >&2
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
fi

matrix() { grep -v '^#' scripts/locks/matrix.txt | awk 'NF {print $1, $2}'; }
current=$(matrix | head -1 | cut -d' ' -f1)

venv_of() { if [ "$1" = "$current" ]; then echo .venv; else echo ".venv-$1"; fi; }

setup_one() {
  local version=$1 python=$2 venv lock py
  venv=$(venv_of "$version")
  lock=scripts/locks/bpy-$version.txt
  [ -f "$lock" ] || { echo "setup: no lock $lock (bash scripts/lock.sh $version)" >&2; exit 1; }
  py=""
  # on PATH, or installed by pyenv but not selected (its shim then refuses to run it)
  for cand in "python$python" python3 "${PYENV_ROOT:-$HOME/.pyenv}"/versions/"$python".*/bin/"python$python"; do
    if command -v "$cand" >/dev/null && "$cand" -c "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$python'.split('.'))))" 2>/dev/null; then
      py="$cand"; break
    fi
  done
  [ -n "$py" ] || { echo "setup: CPython $python is needed for bpy==$version" >&2; exit 1; }
  # the venv matches when every locked requirement is installed at its version
  if ! "$venv/bin/python" - "$lock" 2>/dev/null <<'PY'
import sys, importlib.metadata as m
for line in open(sys.argv[1]):
    line = line.split("#")[0].strip()
    if line:
        name, version = line.split("==")
        if m.version(name) != version:
            sys.exit(1)
PY
  then
    echo "setup: creating $venv (bpy==$version, CPython $python; bpy is a large download)" >&2
    rm -rf "$venv"
    "$py" -m venv "$venv"
    "$venv/bin/python" -m pip install -q --upgrade pip
    "$venv/bin/python" -m pip install -q --no-deps -r "$lock"
  fi
  # this project's own C kernels (optional fast path; the wheel is built by scripts/build_native.py)
  local native=(wheels/advgfx_native-*-py3-none-manylinux*_x86_64.whl) nversion
  if [ "$(uname -m)" = x86_64 ] && [ -f "${native[0]}" ]; then
    nversion=$(basename "${native[0]}" | cut -d- -f2)
    if ! "$venv/bin/python" -c "import importlib.metadata as m, sys; sys.exit(m.version('advgfx_native') != '$nversion')" 2>/dev/null; then
      "$venv/bin/python" -m pip install -q --no-deps --force-reinstall "${native[0]}"
    fi
  fi
}

want=${1:-$current}
found=0
while read -r version python; do
  if [ "$want" = all ] || [ "$want" = "$version" ]; then
    setup_one "$version" "$python"; found=1
  fi
done < <(matrix)
(( found )) || { echo "setup: $want is not in scripts/locks/matrix.txt" >&2; exit 2; }
