#!/usr/bin/env bash
# The test command: set up what is missing, then run the whole pytest suite in background bpy
# under every Blender version of scripts/locks/matrix.txt (the current release first), each in
# its own venv from its lock, with $OCIO set as in studio pipelines; then the fracture tests
# again against the newest manifold3d the registry serves (the drift check of issue #15).
#
#   bash scripts/test.sh                   # everything
#   ADVGFX_BPY=5.0.1 bash scripts/test.sh  # one version only (extra arguments go to pytest)
set -euo pipefail
cd "$(dirname "$0")/.."

versions=$(grep -v '^#' scripts/locks/matrix.txt | awk 'NF {print $1}')
current=$(echo "$versions" | head -1)
[ -n "${ADVGFX_BPY:-}" ] && versions=$ADVGFX_BPY
venv_of() { if [ "$1" = "$current" ]; then echo .venv; else echo ".venv-$1"; fi; }

# a studio-style OCIO config: Blender's own, named by $OCIO (Blender then logs to stdout)
ocio_of() { find "$1"/lib/python3*/site-packages/bpy -path '*colormanagement/config.ocio' | head -1; }

status=0
summary=()
for version in $versions; do
  bash scripts/setup.sh "$version"
  venv=$(venv_of "$version")
  echo "== bpy $version ($venv)" >&2
  if OCIO=$(ocio_of "$venv") "$venv/bin/python" -m pytest -q "$@"; then
    summary+=("bpy $version: passed")
  else
    summary+=("bpy $version: FAILED"); status=1
  fi
done

if [ -z "${ADVGFX_BPY:-}" ]; then
  # the fracture kernel against the newest manifold3d (unpinned on purpose: the next drift
  # shows up here as a red test, not as a user's wrong shards)
  newest=.venv-newest-manifold3d
  rm -rf "$newest"
  .venv/bin/python -m pip install -q --no-deps --target "$newest" manifold3d
  m3d=$(ls -d "$newest"/manifold3d-*.dist-info | sed 's/.*manifold3d-\(.*\)\.dist-info/\1/')
  echo "== fracture tests with the newest manifold3d ($m3d)" >&2
  if PYTHONPATH="$newest" .venv/bin/python -m pytest -q tests/fracture; then
    summary+=("manifold3d $m3d: passed")
  else
    summary+=("manifold3d $m3d: FAILED"); status=1
  fi
fi
printf '%s\n' "${summary[@]}" >&2
exit $status
