#!/usr/bin/env python3
"""Build the chebdiff extension zip(s) with Blender's own ``blender_ext.py build``.

    python scripts/build_extension.py --out dist [--split-platforms] [--no-wheels]

The repository is staged into ``build/extension_src`` (the manifest's exclusions
applied, so tests/, studies/, analysis/, benchmarks/, scripts/, .venv/ ... stay out). With wheels (the default) the
Python packages Blender does not bundle are downloaded once into ``build/wheels/<platform>/py<X.Y>``
for every Python a supported Blender runs (``PYTHON_VERSIONS``: 3.11 for Blender 4.2-5.0, 3.13 for
5.1 and newer; ``pip download --only-binary=:all: --no-deps --platform ... --python-version X.Y``)
and copied into the staged ``wheels/`` folder; the staged manifest gets the ``wheels`` and
``platforms`` lists. Each wheel is pinned to the version installed in the running interpreter, so
the zip ships what the tests ran against; where that release has no wheel for a Python (SciPy 1.18
dropped 3.11) that Python gets the newest release that has one, and a pure-Python wheel is the
one chosen for the oldest Python. Blender installs only the wheels
whose tags match its own Python and platform. The committed manifest lists no wheels, so a plain
``blender_ext.py build`` of the tree works too (for Blenders that have the packages).

``build_extension(out_dir, wheels=True, split_platforms=False) -> list[Path]`` is the
function tests and the demo call. ``blender_ext.py`` is taken from the installed ``bpy``
module (``<site-packages>/bpy/<ver>/scripts/addons_core/bl_pkg/cli/blender_ext.py``) or from
``$BLENDER_EXT`` if set.
"""
from __future__ import annotations

import argparse
import fnmatch
import importlib.metadata
import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = "blender_manifest.toml"
WHEELS_MARKER = "# CHEBDIFF_WHEELS"
#: The Pythons of the supported Blenders: 4.2 LTS to 5.0 bundle 3.11, 5.1 and newer 3.13.
PYTHON_VERSIONS = ("3.11", "3.13")

#: Distributions the add-on imports at run time that Blender does not bundle.
#: colour-science imports typing_extensions at import time and declares imageio (which
#: needs pillow); pillow also reads PNG height fields, tifffile TIFFs, gwyfile .gwy files.
RUNTIME_DISTRIBUTIONS = (
    "scipy", "colour-science", "typing_extensions", "imageio", "pillow",
    "OpenEXR", "tifffile", "gwyfile",
)

#: Blender platform -> pip --platform tags (the first one pip finds a wheel for wins).
PLATFORMS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64",
                  "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_14_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64"],
    "macos-x64": ["macosx_14_0_x86_64", "macosx_12_0_x86_64", "macosx_10_15_x86_64",
                  "macosx_10_14_x86_64", "macosx_10_9_x86_64"],
}

#: What goes into the package (the manifest's paths_exclude_pattern filters inside them).
STAGED = ("__init__.py", MANIFEST, "chebdiff_addon", "precompute", "shaders", "LICENSE", "README.md")


def blender_ext_path() -> Path:
    if os.environ.get("BLENDER_EXT"):
        return Path(os.environ["BLENDER_EXT"])
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("bpy is not installed in this Python; set BLENDER_EXT to blender_ext.py")
    base = Path(list(spec.submodule_search_locations)[0])
    found = sorted(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise RuntimeError(f"no blender_ext.py under {base}")
    return found[-1]


def _installed_version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _wheel_dist_name(filename: str) -> str:
    return re.sub(r"[-_.]+", "_", filename.split("-")[0]).lower()


def _pip_download(requirement: str, platform: str, python_version: str, target: Path) -> bool:
    command = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "--no-deps",
               "--python-version", python_version, "--implementation", "cp", "--dest", str(target)]
    for tag in PLATFORMS[platform]:
        command += ["--platform", tag]
    command.append(requirement)
    print(f"build_extension: pip download {requirement} ({platform}, Python {python_version})", flush=True)
    return subprocess.run(command, stderr=subprocess.DEVNULL if "==" in requirement else None).returncode == 0


def _cached_wheel(folder: Path, key: str, version: str | None = None) -> Path | None:
    found = [w for w in folder.glob("*.whl") if _wheel_dist_name(w.name) == key
             and (version is None or w.name.split("-")[1] == version)]
    return max(found, key=lambda w: w.name) if found else None


def download_wheels(platform: str, python_version: str, cache: Path, pure: dict[str, Path]) -> list[Path]:
    """The runtime wheels for one Blender platform and Python, from the cache or the package index:
    the release installed here, else (none for that Python) the newest that has a wheel for it.

    ``pure`` maps a distribution to the pure-Python wheel already chosen for an older Python; it is
    reused (Blender would install two releases of a pure wheel side by side) and new ones are added."""
    target = cache / platform / f"py{python_version}"
    target.mkdir(parents=True, exist_ok=True)
    wheels = []
    for dist in RUNTIME_DISTRIBUTIONS:
        key = re.sub(r"[-_.]+", "_", dist).lower()
        if key in pure:
            wheels.append(pure[key])
            continue
        pinned = _installed_version(dist)
        wheel = _cached_wheel(target, key, pinned) if pinned else None
        if wheel is None and pinned and _pip_download(f"{dist}=={pinned}", platform, python_version, target):
            wheel = _cached_wheel(target, key, pinned)
        if wheel is None:
            wheel = _cached_wheel(target, key)
        if wheel is None and _pip_download(dist, platform, python_version, target):
            wheel = _cached_wheel(target, key)
        if wheel is None:
            raise RuntimeError(f"no wheel of {dist} for {platform} and Python {python_version}")
        if wheel.name.endswith("-none-any.whl"):
            pure[key] = wheel
        wheels.append(wheel)
    return wheels


def _ignore(directory: str, names: list[str]) -> set[str]:
    return {n for n in names if n in ("__pycache__", ".pytest_cache") or fnmatch.fnmatch(n, "*.py[co]")
            or fnmatch.fnmatch(n, "*.blend1")}


def stage(source: Path, staging: Path, wheel_files: list[Path], platforms: list[str] | None) -> Path:
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    for name in STAGED:
        path = source / name
        if path.is_dir():
            shutil.copytree(path, staging / name, ignore=_ignore)
        elif path.is_file():
            shutil.copy2(path, staging / name)
    manifest = (source / MANIFEST).read_text(encoding="utf-8")
    if wheel_files:
        (staging / "wheels").mkdir()
        for wheel in wheel_files:
            shutil.copy2(wheel, staging / "wheels" / wheel.name)
        listing = "wheels = [\n" + "".join(f'  "./wheels/{w.name}",\n' for w in wheel_files) + "]\n"
        if platforms:
            listing += "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]\n"
        if WHEELS_MARKER not in manifest:
            raise RuntimeError(f"{MANIFEST} lacks the '{WHEELS_MARKER}' line the wheel list replaces")
        manifest = manifest.replace(WHEELS_MARKER, listing, 1)
    (staging / MANIFEST).write_text(manifest, encoding="utf-8")
    return staging


def build_extension(out_dir, wheels: bool = True, split_platforms: bool = False,
                    platforms: list[str] | None = None, source: Path = ROOT,
                    cache: Path | None = None) -> list[Path]:
    """Build the extension into ``out_dir``; returns the zip paths written."""
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    build = source / "build"
    cache = build / "wheels" if cache is None else Path(cache)
    platforms = list(PLATFORMS) if platforms is None else list(platforms)
    wheel_files: list[Path] = []
    if wheels:
        seen, pure = {}, {}
        for platform in platforms:
            for python_version in PYTHON_VERSIONS:  # oldest first: a pure wheel must run on every one
                for wheel in download_wheels(platform, python_version, cache, pure):
                    seen.setdefault(wheel.name, wheel)
        wheel_files = sorted(seen.values(), key=lambda w: w.name)
    staging = stage(source, build / f"extension_src-{os.getpid()}", wheel_files, platforms if wheels else None)
    before = set(out_dir.glob("*.zip"))
    command = [sys.executable, str(blender_ext_path()), "build", "--source-dir", str(staging),
               "--output-dir", str(out_dir)]
    if split_platforms:
        if not wheels:
            raise ValueError("--split-platforms needs the wheels (nothing platform specific otherwise)")
        command.append("--split-platforms")
    try:
        result = subprocess.run(command, capture_output=True, text=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    sys.stdout.write(result.stdout)
    if result.returncode != 0:
        sys.stderr.write(result.stderr)
        message = result.stderr.strip() or result.stdout.strip()
        raise RuntimeError(f"blender_ext.py build failed (exit {result.returncode}): {message}")
    written = re.findall(r"^\s*(?:created|complete)?:?\s*\"?([^\s\"]+\.zip)\"?", result.stdout, re.M)
    zips = sorted({Path(p).resolve() for p in written if Path(p).is_file()} | (set(out_dir.glob("*.zip")) - before))
    if not zips:
        zips = sorted(out_dir.glob("chebdiff-*.zip"))
    return zips


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path, help="output folder for the zip(s)")
    parser.add_argument("--split-platforms", action="store_true", help="one zip per platform")
    parser.add_argument("--no-wheels", action="store_true",
                        help="leave the Python wheels out (for a Blender/venv that has scipy etc.)")
    parser.add_argument("--platform", action="append", choices=sorted(PLATFORMS),
                        help="only these platforms (repeatable; default: all)")
    args = parser.parse_args(argv)
    try:
        zips = build_extension(args.out, wheels=not args.no_wheels, split_platforms=args.split_platforms,
                               platforms=args.platform)
    except (RuntimeError, ValueError, subprocess.CalledProcessError) as exc:
        print(f"build_extension: error: {exc}", file=sys.stderr)
        return 1
    for z in zips:
        print(f"build_extension: wrote {z} ({z.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
