#!/usr/bin/env bash
# Creates .venv at the repository root with everything the demo and the tests need.
# Idempotent: a second run only checks. pip's wheel cache keeps the 374 MB bpy wheel
# on this machine, so a fresh clone reinstalls it without downloading again.
set -euo pipefail
cd "$(dirname "$0")/.."

# bpy 5.0 wheels need exactly Python 3.11.
find_python() {
    for candidate in "${PYTHON:-}" python3.11 "$HOME"/.pyenv/versions/3.11*/bin/python3.11 /usr/bin/python3.11 /usr/local/bin/python3.11; do
        [ -n "$candidate" ] && command -v "$candidate" >/dev/null 2>&1 && { echo "$candidate"; return 0; }
    done
    return 1
}
if ! PYTHON=$(find_python); then
    if command -v apt-get >/dev/null; then
        apt-get update -qq && apt-get install -y -qq python3.11 python3.11-venv >/dev/null
    fi
    PYTHON=$(find_python) || { echo "setup: Python 3.11 not found (bpy 5.0 wheels need it)" >&2; exit 1; }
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
