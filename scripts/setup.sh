#!/usr/bin/env bash
# Creates the virtual environment of one tested Blender series, with bpy (Blender as a Python
# module) and everything the demo and the tests need:
#
#   scripts/setup.sh          .venv        the newest Blender (MAIN_SERIES): the demo and every test
#   scripts/setup.sh 5.2      .venv-bpy52  another tested series, for its Blender suite (tests/blender)
#
# The newest bpy of the series on the package index is installed (BPY_VERSION overrides it; the
# last known release is used when the index cannot be asked), then requirements.txt. Idempotent:
# a second run only checks its stamp. pip's wheel cache keeps the ≈ 380 MB bpy wheels on this
# machine, so a fresh clone reinstalls them without downloading again.
set -euo pipefail
cd "$(dirname "$0")/.."

MAIN_SERIES=5.3
series=${1:-$MAIN_SERIES}

# series -> the Python its bpy wheels are built for, and the last release known to install here.
case "$series" in
    5.3) python_version=3.13; fallback=5.3.1 ;;
    5.2) python_version=3.13; fallback=5.2.6 ;;
    4.2) python_version=3.11; fallback=4.2.23 ;;
    *) echo "setup: untested Blender series '$series' (tested: 5.3, 5.2, 4.2)" >&2; exit 2 ;;
esac
if [ "$series" = "$MAIN_SERIES" ]; then venv=.venv; else venv=.venv-bpy${series/./}; fi

find_python() {
    local candidate
    for candidate in "${PYTHON:-}" "python$python_version" "$HOME"/.pyenv/versions/"$python_version".*/bin/"python$python_version" \
            /usr/bin/"python$python_version" /usr/local/bin/"python$python_version"; do
        [ -n "$candidate" ] || continue
        # pyenv's shims answer "command not found" for a version that is installed but not active.
        if "$candidate" -c 'import sys' >/dev/null 2>&1; then echo "$candidate"; return 0; fi
    done
    return 1
}
if ! PYTHON=$(find_python); then
    if command -v apt-get >/dev/null; then
        apt-get update -qq && apt-get install -y -qq "python$python_version" "python$python_version-venv" >/dev/null || true
    fi
    PYTHON=$(find_python) || { echo "setup: Python $python_version not found (bpy $series wheels need it)" >&2; exit 1; }
fi

# Mesa's llvmpipe gives EEVEE and the GLSL tests a software OpenGL; install it if absent.
if ! ldconfig -p | grep -q libEGL_mesa; then
    if command -v apt-get >/dev/null; then
        apt-get update -qq && apt-get install -y -qq libegl-mesa0 libgl1-mesa-dri libegl1 libgl1 >/dev/null
    else
        echo "setup: Mesa EGL (libEGL_mesa) is missing and apt-get is unavailable" >&2
    fi
fi

newest_in_series() {
    "$venv/bin/pip" index versions bpy 2>/dev/null | sed -n 's/^Available versions: //p' | tr ',' '\n' | tr -d ' ' \
        | grep -E "^${series//./\\.}\.[0-9]+$" | sort -t. -k3,3n | tail -1
}

[ -x "$venv/bin/python" ] || "$PYTHON" -m venv "$venv"
version=${BPY_VERSION:-$(newest_in_series || true)}
version=${version:-$fallback}
# Blender 4.2-5.0 bundle numpy 1.26 (their Python 3.11); bpy's own requirement would pull numpy 2.
numpy_pin=""
[ "$python_version" = 3.11 ] && numpy_pin="numpy==1.26.4"

stamp=$venv/.chebdiff-stamp
want=$(printf 'bpy==%s %s\n' "$version" "$numpy_pin" | cat - requirements.txt | sha256sum | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    exit 0
fi
echo "setup: installing bpy==$version and requirements.txt into $venv (Python $python_version)"
"$venv/bin/pip" install -q --upgrade pip
"$venv/bin/pip" install -q "bpy==$version" $numpy_pin -r requirements.txt
echo "$want" > "$stamp"
