"""Headless command line: ``blender -b scene.blend -c chebdiff bake --object Plane --save``.

Registered with ``bpy.utils.register_cli_command("chebdiff", ...)`` (Blender 4.2+) when
the add-on is enabled; also callable directly as ``main([...])`` (returns the exit code),
e.g. ``bl_ext.user_default.chebdiff.chebdiff_addon.bake.batch.main(["bake", "--object", "Plane"])``.
Progress lines go to stdout, errors to stderr with a non-zero exit code: 2 for bad input, refused
before anything changes (every flag goes through the rules of :mod:`precompute.validation`, as the
command line's and the operators' do; nothing clamps a value into a property's range; an unknown
``--material`` unless ``--new-material``, linked or library data the file would not save, a damaged or
read-only .blend), 1 when the bake or the save fails (the material's settings and the object's materials
are restored; the previous tables were never touched).
"""
from __future__ import annotations

import argparse
import atexit
import os
import sys
import traceback
from types import SimpleNamespace

import bpy

from ...precompute import validation
from ...precompute.validation import InputError
from ..shading import skin_material, table_images
from . import assignment, bake_results, bake_settings, bake_worker

PROG = "blender -b FILE.blend -c chebdiff"
EXIT_FAILED = 1
EXIT_REFUSED = 2
EXIT_STATUS = ("exit status: 0 done; 2 bad input, refused before anything changed (one line naming the flag "
               "and value, or the file); 1 the bake or the save failed (the material's settings are restored, its "
               "previous tables kept)")
#: The flag a refusal names for each setting it sets (the others keep the panel's labels).
FLAGS = {"filepath": "--heightfield", "pixel_size_um": "--pixel-size-um", "height_um": "--height-um",
         "builtin_size_px": "--field-size", "max_L": "--max-L", "resolution": "--resolution",
         "illuminant": "--illuminant", "illuminant_path": "--illuminant", "error_tolerance": "--tolerance", "L": "-L",
         "tiles": "--tiles"}
#: The material settings a call may set, in the order they are assigned (method before L: Taylor L is odd).
SETTINGS = ("source", "filepath", "override_units", "builtin_size_px", "pixel_size_um", "height_um", "method",
            "domain", "max_L", "resolution", "illuminant", "illuminant_path", "error_tolerance", "tiles", "auto_L",
            "L")


class _ArgumentError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting (Blender must not be killed by a typo)."""

    def error(self, message):
        raise _ArgumentError(f"{message} (see {self.prog} --help)")

    def exit(self, status=0, message=None):
        if message:
            (sys.stderr if status else sys.stdout).write(message)
        raise SystemExit(status)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="chebdiff: bake diffraction tables without the UI.", epilog=EXIT_STATUS)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    bake = commands.add_parser("bake", help="bake the tables of an object's diffraction material",
                               description="Bake the diffraction tables of an object's material "
                                           "(creating the 'Diffraction Skin' material if it has none).",
                               epilog=EXIT_STATUS)
    bake.add_argument("--blend", metavar="FILE", help="open this .blend first (else the file Blender loaded)")
    bake.add_argument("--object", required=True, metavar="NAME", help="object to bake for")
    bake.add_argument("--material", metavar="NAME",
                      help="material to bake, which must exist unless --new-material is given (default: the "
                           f"object's active material, else a new '{bake_results.DEFAULT_MATERIAL_NAME}')")
    bake.add_argument("--new-material", action="store_true",
                      help="create the material named by --material when the file has none of that name")
    bake.add_argument("--heightfield", metavar="FILE", help="height-field file (default: the material's setting)")
    bake.add_argument("--builtin", action="store_true", help="use the built-in finger field")
    bake.add_argument("--field-size", type=int, metavar="PX", help="side of the built-in field in pixels")
    bake.add_argument("--pixel-size-um", type=float, metavar="DX",
                      help="pixel size in µm (for a file that records its own: overrides it)")
    bake.add_argument("--height-um", type=float, metavar="H",
                      help="height range in µm, or an integer image's full scale (for a file with height "
                           "units: overrides them)")
    bake.add_argument("-L", type=int, metavar="L", help="tables used by the shader")
    bake.add_argument("--max-L", type=int, metavar="N", help="tables to bake")
    bake.add_argument("--resolution", type=int, metavar="R", help="table resolution (odd)")
    bake.add_argument("--method", choices=("chebyshev", "taylor"), help="Method M (chebyshev) or B (taylor)")
    bake.add_argument("--illuminant", metavar="NAME|FILE", help="E, D65, A or a spectrum CSV file")
    bake.add_argument("--tiles", metavar="auto|1|N",
                      help="coherence cells: auto, 1 (one window over the field) or N tiles along the shorter axis")
    bake.add_argument("--fit-scene", action="store_true",
                      help="fit the tables to the scene's cameras and lights over the frame range (Chebyshev, "
                           "domain Scene) and use the smallest L meeting --tolerance (unless -L is given)")
    bake.add_argument("--auto-L", action="store_true", help="turn Auto L on (smallest L meeting --tolerance)")
    bake.add_argument("--tolerance", type=float, metavar="TOL",
                      help="error tolerance for Auto L, relative to the peak (default: the material's, 0.02)")
    bake.add_argument("--save", action="store_true", help="save the .blend file afterwards")
    bake.add_argument("--save-as", metavar="FILE", help="save to this .blend file afterwards")
    return parser


def _fail(message: str, code: int = EXIT_FAILED) -> int:
    print(f"chebdiff: error: {message}", file=sys.stderr, flush=True)
    return code


def _refuse(message: str) -> int:
    return _fail(message, EXIT_REFUSED)


def _check_flags(args) -> None:
    """The flags that do not depend on the material, checked before the .blend is opened (InputError)."""
    if args.heightfield is not None and not args.heightfield.strip():
        raise InputError("--heightfield is empty: give a height-field file, or --builtin")
    if args.heightfield is not None and args.builtin:
        raise InputError("--builtin and --heightfield: the bake uses one field, give one of them")
    if args.new_material and not args.material:
        raise InputError("--new-material: name the material to create with --material NAME")
    if args.pixel_size_um is not None:
        validation.check_pixel_size_um(args.pixel_size_um, "--pixel-size-um")
    validation.check_height_um(args.height_um, "--height-um")
    if args.field_size is not None:
        validation.check_field_size_px(args.field_size, "--field-size")
    if args.tiles is not None:
        validation.check_tiles(args.tiles, "--tiles")
    if args.tolerance is not None:
        validation.check_tolerance(args.tolerance, "--tolerance")
    if args.illuminant is not None:
        validation.check_illuminant(args.illuminant, "--illuminant")
    if args.save_as is not None:
        validation.check_output_path(args.save_as, (args.heightfield, args.illuminant), ".blend", "--save-as")


def _current(material) -> dict:
    """The material's settings (a new material's defaults when there is none yet)."""
    if material is not None:
        return {key: getattr(material.chebdiff, key) for key in SETTINGS}
    properties = bpy.types.Material.bl_rna.properties["chebdiff"].fixed_type.properties
    return {key: properties[key].default for key in SETTINGS}


def _changes(current: dict, args) -> dict:
    """The settings this call sets: every value checked by the shared rules, with the settings it leaves as
    they are, and within the add-on's own limits (said, never clamped). Raises InputError or BakeError."""
    changes = {}
    if args.heightfield:
        changes.update(source='FILE', filepath=os.path.abspath(args.heightfield))
    if args.builtin:
        changes["source"] = 'BUILTIN'
    for key, value in (("builtin_size_px", args.field_size), ("pixel_size_um", args.pixel_size_um),
                       ("height_um", args.height_um), ("max_L", args.max_L), ("resolution", args.resolution),
                       ("error_tolerance", args.tolerance)):
        if value is not None:
            changes[key] = value
    if args.method:
        changes["method"] = args.method.upper()
    if args.tiles is not None:
        tiles = validation.check_tiles(args.tiles, "--tiles")
        changes["tiles"] = 0 if tiles == "auto" else tiles
    if args.illuminant:
        if args.illuminant.upper() in validation.KNOWN_ILLUMINANTS:
            changes["illuminant"] = args.illuminant.upper()
        else:
            changes.update(illuminant='FILE', illuminant_path=os.path.abspath(args.illuminant))
    if args.fit_scene:
        changes.update(method='CHEBYSHEV', domain='SCENE')
        if args.max_L is None and current["max_L"] > bake_settings.MAX_CHEBYSHEV_L:
            changes["max_L"] = bake_settings.MAX_CHEBYSHEV_L
    if args.auto_L:
        changes["auto_L"] = True
    values = {**current, **changes}
    if values["source"] == 'FILE' and (args.pixel_size_um is not None or args.height_um is not None):
        changes.update(_override_units(values, args))
        values.update(changes)
    if args.L is not None:
        method = values["method"].lower()
        if args.max_L is not None:
            validation.check_max_L(args.max_L, method, "--max-L")
        else:  # -L alone bakes at least L tables
            changes["max_L"] = values["max_L"] = max(values["max_L"], validation.check_max_L(args.L, method, "-L"))
        changes["L"] = validation.check_L(args.L, method, values["max_L"], "-L")
    names = {**bake_settings.LABELS, **{key: FLAGS[key] for key in changes if key in FLAGS}}
    bake_settings.check_settings(bake_settings.snapshot(SimpleNamespace(**values)), names)
    _check_limits(changes)
    return changes


def _override_units(values: dict, args) -> dict:
    """--pixel-size-um or --height-um given for a scan file: Override Units on, the scale not given kept at the
    file's own value (as the command line overrides only what it is given)."""
    changes = {"override_units": True}
    if not values["override_units"]:
        try:
            units = bake_settings.cached_file_units(bpy.path.abspath(values["filepath"]))
        except InputError:
            return changes  # check_settings names the file
        if args.pixel_size_um is None and units.pixel_size_um is not None:
            changes["pixel_size_um"] = units.pixel_size_um
        if args.height_um is None and units.height == "absolute":
            changes["height_um"] = units.height_range_um
    return changes


def _check_limits(changes: dict) -> None:
    """Refuse a number the shared rules allow but a material setting cannot hold (Blender would clamp it)."""
    properties = bpy.types.Material.bl_rna.properties["chebdiff"].fixed_type.properties
    for key, value in changes.items():
        prop = properties[key]
        if prop.type in {'INT', 'FLOAT'} and not prop.hard_min <= value <= prop.hard_max:
            raise InputError(f"{FLAGS[key]} {value:g}: the add-on's {prop.name} takes {prop.hard_min:g}–"
                             f"{prop.hard_max:g}")


def _assign(material, values: dict) -> None:
    s = material.chebdiff
    for key in SETTINGS:
        if key in values and getattr(s, key) != values[key]:
            setattr(s, key, values[key])


def blend_from_command_line(argv=None) -> str | None:
    """The .blend named before ``-c``/``--command`` on Blender's own command line, if any.

    ``blender -b scene.blend -c chebdiff ...``: whether Blender has loaded that file when
    the command runs has differed between versions, so the command opens it itself when
    the current file is still unsaved. Only inside a real Blender binary (not bpy-as-a-module,
    whose sys.argv is the Python script's).
    """
    if not bpy.app.binary_path:
        return None
    argv = list(sys.argv if argv is None else argv)
    for stop in ("-c", "--command"):
        if stop in argv:
            argv = argv[: argv.index(stop)]
    blends = [a for a in argv[1:] if a.lower().endswith(".blend") and os.path.isfile(a)]
    return blends[-1] if blends else None


def _open_blend(blend) -> None:
    """Open ``blend`` unless it is the current file; a file Blender cannot read raises InputError."""
    if os.path.abspath(blend) == os.path.abspath(bpy.data.filepath or "/nonexistent"):
        return
    print(f"chebdiff: opening {blend}", flush=True)
    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(blend))
    except RuntimeError as exc:
        reason = " ".join(str(exc).replace("Error:", "").split())
        raise InputError(f"--blend {blend}: Blender cannot open it (damaged or truncated?): {reason}") from None


def _linked(datablock) -> str:
    """Why ``datablock`` cannot be changed and saved by this file ("" when it can)."""
    library = getattr(datablock, "library", None)
    if library is None:
        return ""
    packed = " (packed into this file)" if library.packed_file is not None else ""
    return (f"is linked from the library {library.filepath}{packed}: a change to it is not saved in this file; "
            f"make it local first (Object ▸ Relations ▸ Make Local)")


def _find_object(name: str):
    obj = bpy.data.objects.get(name)
    if obj is None:
        names = ", ".join(sorted(o.name for o in bpy.data.objects)[:20]) or "none"
        raise InputError(f"--object {name!r}: no such object in {bpy.data.filepath or 'the current file'} "
                         f"(objects: {names})")
    if obj.data is None or not hasattr(obj.data, "materials"):
        raise InputError(f"--object {obj.name!r}: a {obj.type.lower()} object cannot have materials")
    if _linked(obj):
        raise InputError(f"--object {obj.name!r} {_linked(obj)}")
    return obj


def _find_material(obj, args):
    """The material to bake (None: one to create), refused when it does not exist and was not asked to be
    created, or when it or the slot it goes into belongs to a library."""
    if args.material:
        material = bpy.data.materials.get(args.material)
        if material is None and not args.new_material:
            names = ", ".join(sorted(m.name for m in bpy.data.materials)[:20]) or "none"
            raise InputError(f"--material {args.material!r}: no such material in "
                             f"{bpy.data.filepath or 'the current file'} (materials: {names}); pass --new-material "
                             f"to create it")
    else:  # the object's own, else a new one: never another object's
        material = obj.active_material
    if material is not None and _linked(material):
        raise InputError(f"--material {material.name!r} {_linked(material)}")
    if not _wears(obj, material) and _linked(obj.data):
        raise InputError(f"--object {obj.name!r}: its {obj.type.lower()} data {_linked(obj.data)}")
    return material


def _wears(obj, material) -> bool:
    return material is not None and material.name in [m.name for m in obj.data.materials if m is not None]


def _save_target(args) -> str | None:
    """The .blend the call saves to (None: no save), checked as an output."""
    if args.save_as:
        return os.path.abspath(args.save_as)
    if not args.save:
        return None
    if not bpy.data.filepath:
        raise InputError("--save: this file has never been saved; pass --save-as FILE.blend")
    validation.check_output_path(bpy.data.filepath, (), ".blend", "--save")
    return bpy.data.filepath


def bake_command(args) -> int:
    blend = args.blend
    if blend is None and not bpy.data.filepath:
        blend = blend_from_command_line()
    try:
        if blend:
            blend = validation.check_blend_input(blend, "--blend")
        _check_flags(args)
        if blend:
            _open_blend(blend)
        obj = _find_object(args.object)
        material = _find_material(obj, args)
        target = _save_target(args)
        changes = _changes(_current(material), args)
    except (InputError, bake_settings.BakeError) as exc:
        return _refuse(str(exc))
    created = material is None
    if created:
        material = bpy.data.materials.new(args.material or bake_results.DEFAULT_MATERIAL_NAME)
    slots = assignment.slots_of([obj])
    if not _wears(obj, material):
        skin_material.assign_material(obj, material)
    previous = _current(material)
    _assign(material, changes)
    s = material.chebdiff
    print(f"chebdiff: baking {s.method.lower()} tables for {obj.name!r} / {material.name!r}: "
          f"max_L {s.max_L}, resolution {s.resolution}, "
          f"{'file ' + s.filepath if s.source == 'FILE' else 'built-in field'}", flush=True)
    level, message = bake_results.bake_material(material, progress=bake_worker.stdout_progress("", steps=20),
                                            pick_L=bool(args.fit_scene and args.L is None))
    if level == 'ERROR':
        _assign(material, previous)
        assignment.restore(slots, material if created else None)
        return _fail(message)
    print(f"chebdiff: {message}", flush=True)
    record = table_images.tables_record(material) or {}
    fit = record.get("meta", {}).get("scene_fit")
    if fit:
        print(f"chebdiff: fitted to frames {fit['frame_start']}…{fit['frame_end']} (step {fit['frame_step']}), "
              f"{fit['samples']} direction pairs, extent {fit['extent']:.3f}, mean w width "
              f"{fit['mean_w_width']:.3f}", flush=True)
    errors = s.error_by_L()
    if errors and 1 <= s.L <= len(errors):
        print(f"chebdiff: L = {s.L}, estimated error {errors[s.L - 1]:.2e} of the peak", flush=True)
    if target:
        try:
            result = bpy.ops.wm.save_as_mainfile(filepath=target, check_existing=False)
        except RuntimeError as exc:
            return _fail(f"saving {target} failed: {exc}")
        if result != {'FINISHED'}:
            return _fail(f"saving {target} failed")
        print(f"chebdiff: saved {target}", flush=True)
    return 0


def main(argv=None) -> int:
    """Run the command line ``argv`` (a list of strings, without the command id)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except _ArgumentError as exc:
        return _refuse(str(exc))
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return EXIT_REFUSED
    try:
        return bake_command(args)
    except Exception as exc:  # a clear message, never a traceback-only exit
        traceback.print_exc()
        return _fail(f"{type(exc).__name__}: {exc}")


_handle = None


def _cli(argv) -> int:
    return main(argv)


def _unregister_at_exit():
    global _handle
    if _handle is not None:
        try:
            bpy.utils.unregister_cli_command(_handle)
        except Exception:
            pass
        _handle = None


_exit_hook = False


def register():
    global _handle, _exit_hook
    if hasattr(bpy.utils, "register_cli_command"):  # Blender 4.2+
        _handle = bpy.utils.register_cli_command("chebdiff", _cli)
        if not bpy.app.binary_path and not _exit_hook:
            # bpy as a Python module (no Blender binary): bpy 4.2 crashes at interpreter exit
            # while a CLI command is still registered, so drop it first (atexit runs last-in
            # first-out, i.e. before bpy's own teardown). Inside Blender nothing changes.
            atexit.register(_unregister_at_exit)
            _exit_hook = True


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
