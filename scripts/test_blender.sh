#!/usr/bin/env bash
# Runs the Blender suite (tests/blender) on one tested Blender series, in that series'
# environment (scripts/setup.sh creates or reuses it):
#
#   scripts/test_blender.sh 5.2             bpy 5.2.x in .venv-bpy52
#   scripts/test_blender.sh 4.2 -k bake     the 4.2 LTS floor, extra pytest arguments passed through
#   scripts/test_blender.sh 5.3             the main .venv's Blender
#
# On a series other than the main one (make test's other versions) the slow render tests run only
# where they test what differs between versions (marker every_version); CHEBDIFF_ALL_TESTS=1 runs all.
set -euo pipefail
cd "$(dirname "$0")/.."

series=${1:?usage: scripts/test_blender.sh SERIES [pytest arguments]}
shift
bash scripts/setup.sh "$series"
venv=.venv-bpy${series/./}
[ -x "$venv/bin/python" ] || venv=.venv
echo "test_blender: $("$venv/bin/python" -c 'import bpy; print("Blender", bpy.app.version_string)' 2>/dev/null | tail -1)"
selection=()
if [ "$venv" != .venv ] && [ -z "${CHEBDIFF_ALL_TESTS:-}" ]; then
    selection=(-m "not slow or every_version")
fi
# TEST_JOBS pytest workers (pytest-xdist; make passes one per core, at most 4).
MESA_SHADER_CACHE_DISABLE=true exec "$venv/bin/python" -m pytest -q -n "${TEST_JOBS:-2}" tests/blender "${selection[@]}" "$@"
