#!/usr/bin/env bash
# Runs tests/blender on the Blender 4.2 LTS floor (bpy 4.2.x as a Python module).
#
# Creates or reuses .venv-bpy42 (python3.11 -m venv), installs the newest bpy 4.2.x
# (found with `pip index versions bpy`; BPY42_VERSION overrides, and the last known
# 4.2.23 is used when the index cannot be asked) plus the non-bpy requirements of
# requirements.txt, and skips the install when the stamp file matches. Extra pytest
# arguments are passed through: scripts/test_blender_lts.sh -k bake
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
VENV=.venv-bpy42
STAMP=$VENV/.chebdiff-stamp
FALLBACK_VERSION=4.2.23

if ! command -v "$PYTHON" >/dev/null; then
    echo "test_blender_lts: $PYTHON not found (bpy 4.2 wheels need Python 3.11)" >&2
    exit 1
fi

newest_42() {
    local pip=$1
    "$pip" index versions bpy 2>/dev/null | sed -n 's/^Available versions: //p' | tr ',' '\n' | tr -d ' ' \
        | grep -E '^4\.2\.[0-9]+$' | sort -t. -k3,3n | tail -1
}

[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
version=${BPY42_VERSION:-$(newest_42 "$VENV/bin/pip" || true)}
version=${version:-$FALLBACK_VERSION}

requirements=$(grep -v -E '^\s*bpy\s*(==|>=|$)' requirements.txt)
want=$(printf 'bpy==%s\n%s\n' "$version" "$requirements" | sha256sum | cut -d' ' -f1)
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$want" ]; then
    echo "test_blender_lts: installing bpy==$version into $VENV"
    "$VENV/bin/pip" install -q --upgrade pip
    # bpy first: it pins numpy; then the rest (the same requirements as .venv, less bpy).
    "$VENV/bin/pip" install -q "bpy==$version"
    printf '%s\n' "$requirements" > "$VENV/requirements-nobpy.txt"
    "$VENV/bin/pip" install -q -r "$VENV/requirements-nobpy.txt"
    echo "$want" > "$STAMP"
fi

echo "test_blender_lts: $("$VENV/bin/python" -c 'import bpy; print("Blender", bpy.app.version_string)' 2>/dev/null | tail -1)"
exec "$VENV/bin/python" -m pytest -q tests/blender "$@"
