#!/usr/bin/env bash
# Creates .venv at the repository root with everything the demo and the tests need.
# Idempotent: a second run only checks. pip's wheel cache keeps the 374 MB bpy wheel
# on this machine, so a fresh clone reinstalls it without downloading again.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
if ! command -v "$PYTHON" >/dev/null; then
    echo "setup: $PYTHON not found (bpy 5.0 wheels need Python 3.11)" >&2
    exit 1
fi

# Mesa's llvmpipe gives EEVEE and the GLSL tests a software OpenGL; install it if absent.
if ! ldconfig -p | grep -q libEGL_mesa; then
    if command -v apt-get >/dev/null; then
        apt-get update -qq && apt-get install -y -qq libegl-mesa0 libgl1-mesa-dri libegl1 libgl1 >/dev/null
    else
        echo "setup: Mesa EGL (libEGL_mesa) is missing and apt-get is unavailable" >&2
    fi
fi

stamp=.venv/.requirements.sha256
want=$(sha256sum requirements.txt | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    exit 0
fi
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q -r requirements.txt
echo "$want" > "$stamp"
