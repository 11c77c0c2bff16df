"""Lookup tables as packed float images inside the .blend file (main thread only).

One RGBA float32 image per table, named ``chebdiff.<material>.T00``, ``…T01``, …
(RGB = the stored X, Y, Z values of table m, A = 1), plus ``chebdiff.<material>.domain``
(R = w_lo, G = w_hi, B = 0, A = 1) when the tables carry a per-texel w interval.
Row 0 of every image is the bottom row, v = −2, exactly ``tables.images[m][0]``.

Images are ``float_buffer`` (32-bit, ``use_half_precision = False``), colour space
``Non-Color`` (the shader applies the XYZ → RGB matrix itself), ``alpha_mode =
'CHANNEL_PACKED'`` (alpha is data, never premultiplied), packed (OpenEXR inside the
.blend: exact float32) and kept with a fake user so they survive a save even before a
material uses them.

Metadata (JSON string, see :func:`describe`) is stored as the custom property
``chebdiff_tables`` on the T00 image; the caller copies it onto the material too
(``bake_job.apply_tables``). Every image also has ``chebdiff_index`` (m, -1 for the
domain image) and ``chebdiff_scale`` (scales[m], float).

A re-bake rewrites the existing images in place (``image.scale`` when the resolution
changed; see _write_image), and removes surplus ones, so no orphan datablocks pile up.
"""
from __future__ import annotations

import json
import re

import bpy
import numpy as np

from ..precompute.tables import Tables
from ..precompute.texgrid import TexelGrid

TABLES_PROPERTY = "chebdiff_tables"
INDEX_PROPERTY = "chebdiff_index"
SCALE_PROPERTY = "chebdiff_scale"
FORMAT_VERSION = 1


#: Longest datablock name Blender 4.2 keeps (MAX_ID_NAME - 2, in UTF-8 bytes); longer ones are cut.
MAX_NAME_BYTES = 63


def image_prefix(material_name: str) -> str:
    """``chebdiff.<material>.``; shortened with a hash when the names would be too long."""
    prefix = f"chebdiff.{material_name}."
    if len((prefix + "domain").encode("utf-8")) <= MAX_NAME_BYTES:
        return prefix
    import hashlib

    digest = hashlib.sha1(material_name.encode("utf-8")).hexdigest()[:8]
    short = material_name.encode("utf-8")[:36].decode("utf-8", "ignore")
    return f"chebdiff.{short}~{digest}."


def table_image_name(material_name: str, m: int) -> str:
    return f"{image_prefix(material_name)}T{m:02d}"


def domain_image_name(material_name: str) -> str:
    return f"{image_prefix(material_name)}domain"


def describe(tables: Tables, image_names: list[str], domain_name: str | None) -> dict:
    """The metadata record stored as JSON (``chebdiff_tables``) for the material builder."""
    return {
        "format_version": FORMAT_VERSION,
        "method": tables.method,
        "L": int(tables.count),
        "grid_half_count": int(tables.grid.half_count),
        "grid_exponent": float(tables.grid.exponent),
        "grid_extent": float(tables.grid.extent),
        "grid_size": int(tables.grid.size),
        "domain": tables.domain,
        "scales": [float(s) for s in tables.scales],
        "images": list(image_names),
        "domain_image": domain_name,
        "meta": tables.meta,
    }


def _write_image(name: str, rgba: np.ndarray) -> bpy.types.Image:
    """Create or rewrite the float image ``name`` with ``rgba`` (G, G, 4), row 0 = bottom."""
    height, width = rgba.shape[:2]
    image = bpy.data.images.get(name)
    if image is not None and (not image.is_float or image.source not in {'GENERATED', 'FILE'}
                              or image.library is not None):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, width, height, alpha=True, float_buffer=True, is_data=True)
    else:
        # Rewrite in place (same datablock, so node trees keep pointing at it). A packed image
        # only repacks from new pixels once its old packed file is gone, and after that it has
        # no buffer (no file behind it), so it becomes a generated float image of the new size
        # first; this also covers a resolution change (what image.scale() would do, but
        # image.scale() needs a loaded buffer, which a just-unpacked image lacks).
        if image.packed_file is not None:
            image.unpack(method='REMOVE')
        image.source = 'GENERATED'
        image.generated_type = 'BLANK'
        image.use_generated_float = True
        image.generated_width = width
        image.generated_height = height
        if tuple(image.size) != (width, height):
            image.scale(width, height)
    image.use_half_precision = False
    image.colorspace_settings.name = 'Non-Color'
    image.alpha_mode = 'CHANNEL_PACKED'
    image.use_fake_user = True
    image.pixels.foreach_set(np.ascontiguousarray(rgba, dtype=np.float32).ravel())
    image.update()
    image.pack()
    return image


def write_table_images(material_name: str, tables: Tables) -> list[bpy.types.Image]:
    """Write ``tables`` as images for the material; returns [T00, T01, …, (domain)]."""
    size = tables.grid.size
    rgba = np.ones((size, size, 4), dtype=np.float32)
    images = []
    for m in range(tables.count):
        rgba[..., :3] = tables.images[m]
        image = _write_image(table_image_name(material_name, m), rgba)
        image[INDEX_PROPERTY] = m
        image[SCALE_PROPERTY] = float(tables.scales[m])
        images.append(image)
    domain_name = None
    if tables.w_range is not None:
        rgba[..., :2] = tables.w_range
        rgba[..., 2] = 0.0
        domain = _write_image(domain_image_name(material_name), rgba)
        domain[INDEX_PROPERTY] = -1
        domain[SCALE_PROPERTY] = 1.0
        domain_name = domain.name
        images.append(domain)
    keep = {image.name for image in images}
    remove_table_images(material_name, keep=keep)
    record = describe(tables, [image.name for image in images[: tables.count]], domain_name)
    images[0][TABLES_PROPERTY] = json.dumps(record)
    for image in images[1:]:
        if TABLES_PROPERTY in image:
            del image[TABLES_PROPERTY]
    return images


def remove_table_images(material_name: str, keep: set[str] = frozenset(), names=()) -> int:
    """Remove this material's table images except ``keep`` (plus any listed ``names``)."""
    prefix = image_prefix(material_name)
    own = re.compile(re.escape(prefix) + r"(T\d{2,}|domain)")  # not "chebdiff.Skin.001.T00" for "Skin"
    doomed = [image for image in bpy.data.images
              if image.name not in keep and (image.name in names or (
                  own.fullmatch(image.name) and INDEX_PROPERTY in image))]
    for image in doomed:
        bpy.data.images.remove(image)
    return len(doomed)


def record_image_names(record: dict | None) -> set[str]:
    if not record:
        return set()
    return set(record.get("images", [])) | ({record["domain_image"]} if record.get("domain_image") else set())


def images_used_by_other_materials(material_name: str) -> set[str]:
    """Table images named in the records of other materials (e.g. a duplicated material)."""
    used = set()
    for other in bpy.data.materials:
        if other.name != material_name and TABLES_PROPERTY in other:
            try:
                used |= record_image_names(json.loads(other[TABLES_PROPERTY]))
            except (TypeError, ValueError):
                pass
    return used


def remove_material_images(material: bpy.types.Material) -> int:
    """Remove the material's table images (its own and those its record names), unless
    another material's record still uses them."""
    keep = images_used_by_other_materials(material.name)
    names = record_image_names(tables_record(material)) - keep
    return remove_table_images(material.name, keep=keep, names=names)


def tables_record(material: bpy.types.Material) -> dict | None:
    """The ``chebdiff_tables`` record of a material (material property, else its T00 image)."""
    text = material.get(TABLES_PROPERTY) if material is not None else None
    if text is None and material is not None:
        first = bpy.data.images.get(table_image_name(material.name, 0))
        text = first.get(TABLES_PROPERTY) if first is not None else None
    if not text:
        return None
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return None


def table_images(material: bpy.types.Material) -> list[bpy.types.Image] | None:
    """The material's images [T00 …, (domain)] as listed in its record; None if any is gone."""
    record = tables_record(material)
    if record is None:
        return None
    names = list(record["images"]) + ([record["domain_image"]] if record.get("domain_image") else [])
    images = [bpy.data.images.get(name) for name in names]
    if any(image is None for image in images):
        return None
    return images


def _read_rgba(image: bpy.types.Image) -> np.ndarray:
    width, height = image.size
    flat = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(flat)
    return flat.reshape(height, width, 4)


def read_tables(material: bpy.types.Material) -> Tables | None:
    """Reconstruct the :class:`Tables` from the material's packed images (None if it has none)."""
    record = tables_record(material)
    images = table_images(material)
    if record is None or images is None:
        return None
    grid = TexelGrid(int(record["grid_half_count"]), float(record["grid_exponent"]),
                     float(record.get("grid_extent", 2.0)))
    count = int(record["L"])
    stack = np.empty((count, grid.size, grid.size, 3), dtype=np.float32)
    for m in range(count):
        rgba = _read_rgba(images[m])
        if rgba.shape[:2] != (grid.size, grid.size):
            return None
        stack[m] = rgba[..., :3]
    w_range = None
    if record.get("domain_image"):
        w_range = np.ascontiguousarray(_read_rgba(images[count])[..., :2])
    return Tables(record["method"], stack, np.asarray(record["scales"], dtype=np.float64), grid,
                  record.get("domain", "paper"), w_range, record.get("meta", {}))
