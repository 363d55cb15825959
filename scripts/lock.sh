#!/usr/bin/env bash
# Refresh the lock of one Blender version: a fresh venv from requirements.txt (its pins, which
# equal the bundled wheels': tests/test_pins.py) with bpy==V, then its pip freeze into
# scripts/locks/bpy-V.txt. Review the diff, run the suite (ADVGFX_BPY=V bash scripts/test.sh),
# commit. A new Blender release: add "V PYTHON" to scripts/locks/matrix.txt first.
#
#   bash scripts/lock.sh 5.3.1 [--upgrade]
set -euo pipefail
cd "$(dirname "$0")/.."
version=${1:?usage: lock.sh BPY_VERSION}
python=$(grep -v '^#' scripts/locks/matrix.txt | awk -v v="$version" '$1 == v {print $2}')
[ -n "$python" ] || { echo "lock: $version is not in scripts/locks/matrix.txt" >&2; exit 2; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
py=""
for cand in "python$python" "${PYENV_ROOT:-$HOME/.pyenv}"/versions/"$python".*/bin/"python$python"; do
  "$cand" -c "" 2>/dev/null && { py=$cand; break; }
done
[ -n "$py" ] || { echo "lock: CPython $python is needed for bpy==$version" >&2; exit 1; }
"$py" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install -q --upgrade pip
# numpy, scipy, matplotlib follow this bpy's numpy: the previous lock's pins are kept
# (--upgrade resolves them afresh, as for a new version without a lock)
per_version="numpy scipy matplotlib"
kept=""
if [ "${2:-}" != --upgrade ] && [ -f "scripts/locks/bpy-$version.txt" ]; then
  kept=$(grep -E "^($(echo $per_version | tr ' ' '|'))==" "scripts/locks/bpy-$version.txt" || true)
fi
[ -n "$kept" ] || kept=$per_version
sed 's/#.*//' requirements.txt | awk 'NF' > "$tmp/req.txt"
"$tmp/venv/bin/python" -m pip install -q "bpy==$version" -r "$tmp/req.txt" $kept
{ echo "# pip freeze of a fresh venv with bpy==$version (refresh: bash scripts/lock.sh $version)"
  "$tmp/venv/bin/python" -m pip freeze --exclude advgfx_native; } > "scripts/locks/bpy-$version.txt"
echo "lock: wrote scripts/locks/bpy-$version.txt" >&2
