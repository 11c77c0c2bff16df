"""Fixtures for tests that run the real Blender (``bpy`` as a Python module).

``BLENDER_USER_RESOURCES`` is pointed at a throw-away folder when this file is
imported, i.e. before any test here imports ``bpy``, so nothing touches a real
user's configuration. Fixtures:

- ``extension`` (session): builds the extension zip (``scripts/build_extension.py``,
  no wheels: this venv has scipy, colour-science and OpenEXR), installs it with
  ``bpy.ops.extensions.package_install_files(repo="user_default", enable_on_install=True)``
  and yields the imported package ``bl_ext.user_default.chebdiff``.
- ``empty_scene`` (function): ``bpy.ops.wm.read_factory_settings(use_empty=True)``,
  then enables the add-on again (factory settings reset the preferences, which
  disables every extension and unregisters its classes; the module stays in
  ``sys.modules``). Yields the package, like ``extension``.
- ``extension_zip`` (session): the built zip's path.
- ``bpy_module`` (session): ``bpy`` itself, imported safely.

Set ``CHEBDIFF_EXTENSION_ZIP`` to test a zip built elsewhere (e.g. ``make extension``).
"""
from __future__ import annotations

import atexit
import importlib.util
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ADDON_ID = "chebdiff"
REPO = "user_default"
ADDON_MODULE = f"bl_ext.{REPO}.{ADDON_ID}"

if "bpy" not in sys.modules:
    _USER_RESOURCES = tempfile.mkdtemp(prefix="chebdiff-blender-user-")
    os.environ["BLENDER_USER_RESOURCES"] = _USER_RESOURCES
    atexit.register(shutil.rmtree, _USER_RESOURCES, True)
else:  # imported earlier by another test module: only safe if it already used a temporary folder
    _USER_RESOURCES = os.environ.get("BLENDER_USER_RESOURCES", "")


def _load_build_script():
    spec = importlib.util.spec_from_file_location("chebdiff_build_extension", ROOT / "scripts" / "build_extension.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def bpy_module():
    if not _USER_RESOURCES or not _USER_RESOURCES.startswith(tempfile.gettempdir()):
        pytest.fail("bpy was imported before tests/blender/conftest.py could point BLENDER_USER_RESOURCES "
                    "at a temporary folder; set BLENDER_USER_RESOURCES before importing bpy")
    import bpy

    return bpy


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory) -> Path:
    given = os.environ.get("CHEBDIFF_EXTENSION_ZIP")
    if given:
        return Path(given)
    for name in ("scipy", "colour", "OpenEXR"):
        if importlib.util.find_spec(name) is None:
            pytest.fail(f"{name} is not importable: a no-wheels extension build cannot run here")
    out = tmp_path_factory.mktemp("extension_zip")
    zips = _load_build_script().build_extension(out, wheels=False)
    assert len(zips) == 1, zips
    return zips[0]


def enable_addon():
    """Enable the installed extension (after factory settings); returns the package."""
    import addon_utils

    module = addon_utils.enable(ADDON_MODULE, default_set=True, handle_error=_raise)
    if module is None:
        raise RuntimeError(f"could not enable {ADDON_MODULE}")
    return module


def _raise(exc):
    raise exc


@pytest.fixture(scope="session")
def extension(bpy_module, extension_zip):
    bpy = bpy_module
    result = bpy.ops.extensions.package_install_files(
        filepath=str(extension_zip), repo=REPO, enable_on_install=True)
    assert result == {"FINISHED"}, result
    assert ADDON_MODULE in bpy.context.preferences.addons, "installed but not enabled"
    module = sys.modules[ADDON_MODULE]
    yield module
    import addon_utils

    addon_utils.disable(ADDON_MODULE, default_set=True)


@pytest.fixture
def empty_scene(extension, bpy_module):
    """A factory-empty file with the add-on enabled; yields the extension package."""
    bpy = bpy_module
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if ADDON_MODULE not in bpy.context.preferences.addons:
        enable_addon()
    yield sys.modules[ADDON_MODULE]


# bpy as a Python module before 5.0 (seen with bpy 4.2.23) segfaults when the interpreter
# exits after an add-on registered a property with a Python update/poll callback (it does
# even after unregistering; a plain Blender is unaffected). The tests have all run and been
# reported by then, so leave with pytest's own exit status before that teardown.
_EXIT_STATUS = [0]


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS[0] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    bpy = sys.modules.get("bpy")
    if bpy is None or tuple(bpy.app.version) >= (5, 0, 0):
        return
    sys.stdout.flush()
    sys.stderr.flush()
    shutil.rmtree(_USER_RESOURCES, ignore_errors=True)
    os._exit(_EXIT_STATUS[0])
