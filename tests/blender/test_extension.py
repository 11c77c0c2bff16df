"""The extension package: manifest, zip contents, install, enable, disable, re-enable."""
from __future__ import annotations

import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ADDON_MODULE = "bl_ext.user_default.chebdiff"
OUR_CLASSES = (
    "ChebdiffMaterialSettings", "ChebdiffSceneSettings",
    "CHEBDIFF_OT_import_heightfield", "CHEBDIFF_OT_bake", "CHEBDIFF_OT_cancel_bake", "CHEBDIFF_OT_apply_skin",
    "CHEBDIFF_OT_load_tables", "CHEBDIFF_OT_remove_skin",
    "CHEBDIFF_PT_material", "CHEBDIFF_PT_sidebar",
)


def _registered(bpy):
    """Our class names Blender has registered (bpy.types for operators/panels; property groups
    are not listed there, so their registered subclasses are looked up)."""
    groups = {c.__name__ for c in bpy.types.PropertyGroup.__subclasses__()
              if c.__module__.startswith(ADDON_MODULE) and c.is_registered}
    return [name for name in OUR_CLASSES if hasattr(bpy.types, name) or name in groups]


def test_manifest_fields():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text(encoding="utf-8"))
    assert manifest["schema_version"] == "1.0.0"
    assert manifest["id"] == "chebdiff"
    assert manifest["type"] == "add-on"
    assert manifest["blender_version_min"] == "4.2.0"  # the 4.2 LTS suite of make test
    assert manifest["blender_version_max"] == "5.4.0"  # exclusive: the 5.3 suite is the newest tested
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert "files" in manifest["permissions"]
    excluded = " ".join(manifest["build"]["paths_exclude_pattern"])
    for name in ("tests/", "benchmarks/", "studies/", "analysis/", "scripts/", "docs/", ".venv/", "out/", "dist/",
                 "build/", ".git*", "__pycache__/", "*.blend1", "Makefile", "pytest.ini", "requirements.txt", ".ci/"):
        assert name in excluded, name


def test_zip_contents(extension_zip):
    names = zipfile.ZipFile(extension_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    modules = sorted(path.relative_to(ROOT).as_posix() for path in (ROOT / "chebdiff_addon").rglob("*.py"))
    assert "chebdiff_addon/shading/skin_material.py" in modules and "chebdiff_addon/ui/panels.py" in modules
    assert not set(modules) - set(names), "add-on modules missing from the zip"
    shaders = sorted(path.relative_to(ROOT).as_posix() for path in (ROOT / "shaders").rglob("*.*"))
    assert "shaders/osl/chebdiff.h" in shaders and not set(shaders) - set(names)
    assert "precompute/chebyshev.py" in names and "precompute/scene_domain.py" in names
    for name in names:
        assert not name.startswith(("tests/", "scripts/", "docs/", "benchmarks/", "studies/", "analysis/", ".venv",
                                    "build/", ".git")), name
        assert "__pycache__" not in name and not name.endswith(".pyc"), name


def test_installed_and_enabled(extension, bpy_module):
    bpy = bpy_module
    assert extension.__name__ == ADDON_MODULE
    assert ADDON_MODULE in bpy.context.preferences.addons
    assert _registered(bpy) == list(OUR_CLASSES)
    assert hasattr(bpy.types.Material, "chebdiff") and hasattr(bpy.types.Scene, "chebdiff")
    assert extension.chebdiff_addon.bake.batch._handle is not None  # the "chebdiff" CLI command
    shader_dir = extension.chebdiff_addon.shading.osl_group.SHADER_DIR  # found from the installed module's path
    assert (shader_dir / "chebdiff.h").is_file() and Path(extension.__file__).parent in shader_dir.parents


def test_disable_and_reenable(empty_scene, bpy_module):
    import addon_utils

    bpy = bpy_module

    def fail(exc):
        raise exc

    addon_utils.disable(ADDON_MODULE, default_set=True, handle_error=fail)
    try:
        assert ADDON_MODULE not in bpy.context.preferences.addons
        assert _registered(bpy) == []
        assert not hasattr(bpy.types.Material, "chebdiff")
        assert not hasattr(bpy.types.Scene, "chebdiff")
        assert sys.modules[ADDON_MODULE].chebdiff_addon.bake.batch._handle is None
        menu = bpy.types.VIEW3D_MT_object._dyn_ui_initialize()
        assert not [f for f in menu if "chebdiff" in getattr(f, "__module__", "")]
    finally:
        addon_utils.enable(ADDON_MODULE, default_set=True, handle_error=fail)
    assert _registered(bpy) == list(OUR_CLASSES)
    material = bpy.data.materials.new("After re-enable")
    assert material.chebdiff.resolution == 251
    # a second cycle, as a user toggling the checkbox would
    addon_utils.disable(ADDON_MODULE, default_set=True, handle_error=fail)
    addon_utils.enable(ADDON_MODULE, default_set=True, handle_error=fail)
    assert _registered(bpy) == list(OUR_CLASSES)


def test_factory_reset_fixture(empty_scene, bpy_module):
    bpy = bpy_module
    assert ADDON_MODULE in bpy.context.preferences.addons
    assert len(bpy.data.objects) == 0 and len(bpy.data.materials) == 0
    assert bpy.context.scene.chebdiff.viewport_preview is False


def test_property_defaults(empty_scene, bpy_module):
    s = bpy_module.data.materials.new("Defaults").chebdiff
    assert (s.source, s.method, s.L, s.max_L, s.resolution, s.illuminant) == ('BUILTIN', 'CHEBYSHEV', 2, 4, 251, 'E')
    assert s.pixel_size_um == pytest.approx(0.1) and s.height_um == pytest.approx(0.44)  # the Sunbeam snake
    assert s.strength == pytest.approx(1.0) and s.f0 == pytest.approx(0.045)  # physical units, keratin
    assert tuple(s.base_color) == pytest.approx((0.008, 0.008, 0.008))  # a snake's dark pigment
    assert s.soft_samples == 1 and s.status == 'NONE' and not s.override_units
    s.resolution = 100
    assert s.resolution == 101  # odd: 2N+1


def test_every_property_has_a_tooltip(empty_scene, bpy_module):
    """Artist-facing settings: a name without a unit in it and a description on every property."""
    bpy = bpy_module
    for struct in (bpy.types.Material.bl_rna.properties["chebdiff"].fixed_type,
                   bpy.types.Scene.bl_rna.properties["chebdiff"].fixed_type):
        for prop in struct.properties:
            if prop.identifier == "rna_type":
                continue
            assert prop.description.strip(), f"{prop.identifier} has no tooltip"
            assert "(" not in prop.name and "µm" not in prop.name, f"{prop.identifier}: unit in the name {prop.name!r}"
            if prop.type == 'ENUM':
                assert all(item.description for item in prop.enum_items), f"{prop.identifier}: an item without tooltip"
