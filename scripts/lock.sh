#!/usr/bin/env bash
# Refresh the lock of one Blender version: a fresh venv from requirements.txt with bpy==V and
# the bundled wheels' versions (blender_manifest.toml), then its pip freeze into
# scripts/locks/bpy-V.txt. Review the diff, run the suite (ADVGFX_BPY=V bash scripts/test.sh),
# commit. A new Blender release: add "V PYTHON" to scripts/locks/matrix.txt first.
#
#   bash scripts/lock.sh 5.3.1
set -euo pipefail
cd "$(dirname "$0")/.."
version=${1:?usage: lock.sh BPY_VERSION}
python=$(grep -v '^#' scripts/locks/matrix.txt | awk -v v="$version" '$1 == v {print $2}')
[ -n "$python" ] || { echo "lock: $version is not in scripts/locks/matrix.txt" >&2; exit 2; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"python$python" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install -q --upgrade pip
# the bundled wheels' versions are the locked ones (tests/test_pins.py checks it)
bundled=$(sed -n 's#.*"\./wheels/\(manifold3d\|embreex\)-\([^-]*\)-.*#\1==\2#p' blender_manifest.toml | sort -u)
grep -v '^bpy\b' requirements.txt | sed 's/#.*//' | awk 'NF' > "$tmp/req.txt"
"$tmp/venv/bin/python" -m pip install -q "bpy==$version" -r "$tmp/req.txt" $bundled
{ echo "# pip freeze of a fresh venv with bpy==$version (refresh: bash scripts/lock.sh $version)"
  "$tmp/venv/bin/python" -m pip freeze --exclude advgfx_native; } > "scripts/locks/bpy-$version.txt"
echo "lock: wrote scripts/locks/bpy-$version.txt" >&2
