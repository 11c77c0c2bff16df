"""Lookup tables as packed float images inside the .blend file (main thread only).

Per material (names in :mod:`.contract`): ``chebdiff.<material>.T00`` … (table m: RGB =
the stored X, Y, Z values, A = 1), ``….domain`` (R = w_lo, G = w_hi) when the tables have a
per-texel w interval, and the BRDF's sampling images (:mod:`precompute.importance`) for
lights of visible size and the world: ``….rows`` (R = the row of
each row slot), ``….columns`` (RGBA = the columns of four consecutive column slots, one
image row per grid row) and ``….pdf`` (R = the density of each cell). Row 0 of every
image is the bottom row, v = −E.

Images are 32-bit float (``use_half_precision = False``), ``Non-Color``, ``CHANNEL_PACKED``
alpha, packed (OpenEXR inside the .blend: exact float32) and kept with a fake user. The
record (:func:`describe`, JSON) is stored as ``contract.TABLES_PROPERTY`` on the material
and on its T00 image; every image has its index and scale as custom properties.

Writing is all-or-nothing: every array is computed and checked before the first image
changes (:func:`prepare`), so a failure leaves the previous tables exactly as they were.
"""
from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass

import bpy
import numpy as np

from ...precompute import importance
from ...precompute.tables import Tables
from ...precompute.texgrid import TexelGrid
from .. import contract

FORMAT_VERSION = 2
#: Longest datablock name Blender 4.2 keeps (MAX_ID_NAME − 2, in UTF-8 bytes); longer ones are cut.
MAX_NAME_BYTES = 63
#: Images one GPU shader may sample: EEVEE cannot compile a material beyond it ("uses too many samplers
#: (34/32)", Blender 5.3 on llvmpipe; 32 is also what desktop GPUs' drivers give a fragment shader) and shows
#: its error colour instead. 27 Taylor tables rendered (32/32), 29 did not.
GPU_SAMPLERS = 32
#: Images the material samples besides its tables and w domain: the BRDF's three sampling images (lights of
#: visible size, the world) and two of EEVEE's own; measured as 37 samplers for 35 tables and a point light,
#: 40 with a sun of visible size and a lit world.
OTHER_SAMPLERS = 5


def check_renderable(method: str, count: int, has_domain: bool, name: str) -> None:
    """Refuse tables a material cannot render: more images than one GPU shader samples (raises ValueError)."""
    most = GPU_SAMPLERS - OTHER_SAMPLERS - int(has_domain)
    if count > most:
        odd = most if method != "taylor" or most % 2 else most - 1
        raise ValueError(f"{name} {count}: a material samples each table as an image, and with its {OTHER_SAMPLERS} "
                         f"other images at most {GPU_SAMPLERS} fit a GPU shader (EEVEE cannot render more): keep at "
                         f"most {odd} {method} tables (bake more with python -m precompute for comparisons)")


def image_prefix(material_name: str) -> str:
    """``chebdiff.<material>.``, shortened with a hash when the names would be too long."""
    prefix = f"{contract.IMAGE_PREFIX}{material_name}."
    if len((prefix + contract.DOMAIN_SUFFIX).encode("utf-8")) <= MAX_NAME_BYTES:
        return prefix
    digest = hashlib.sha1(material_name.encode("utf-8")).hexdigest()[:8]
    short = material_name.encode("utf-8")[:36].decode("utf-8", "ignore")
    return f"{contract.IMAGE_PREFIX}{short}~{digest}."


def image_name(material_name: str, kind: str, m: int = 0) -> str:
    """The name of table ``m`` (kind 'T'), or of the domain or a sampling image."""
    prefix = image_prefix(material_name)
    if kind in (contract.DOMAIN_SUFFIX, *contract.SAMPLING_SUFFIXES):
        return prefix + kind
    return f"{prefix}{kind}{m:02d}"


def describe(tables: Tables, sampling: importance.SamplingTables, names: dict) -> dict:
    """The record stored as JSON for the material builder (ARCHITECTURE.md, data contract)."""
    return {
        "format_version": FORMAT_VERSION,
        "method": tables.method,
        "units": tables.units,
        "L": int(tables.count),
        "grid_half_count": int(tables.grid.half_count),
        "grid_exponent": float(tables.grid.exponent),
        "grid_extent": float(tables.grid.extent),
        "grid_size": int(tables.grid.size),
        "domain": tables.domain,
        "scales": [float(s) for s in tables.scales],
        "images": names["tables"],
        "domain_image": names["domain"],
        "sampling_images": names["sampling"],
        "sampling": {"row_slots": int(len(sampling.row_slots)), "column_slots": int(sampling.column_slots.shape[1]),
                     "hemisphere_share": importance.HEMISPHERE_SHARE, "choice_density": True},
        "meta": tables.meta,
    }


@dataclass
class Prepared:
    """Everything :func:`write` puts into Blender, computed and checked beforehand."""

    names: dict
    pixels: dict  # image name → float32 (G, G, 4)
    properties: dict  # image name → {property: value}
    record: dict


def prepare(material_name: str, tables: Tables) -> Prepared:
    """The images and record of ``tables`` for a material; raises ValueError if any value is not finite."""
    sampling = importance.build(tables)
    names = {"tables": [image_name(material_name, contract.TABLE_SUFFIX, m) for m in range(tables.count)],
             "domain": image_name(material_name, contract.DOMAIN_SUFFIX) if tables.w_range is not None else None,
             "sampling": {kind: image_name(material_name, kind) for kind in contract.SAMPLING_SUFFIXES}}
    pixels, properties = {}, {}

    def add(name, values, index, scale):
        rgba = _rgba(values)
        if not np.isfinite(rgba).all():
            raise ValueError(f"image {name} would hold NaN or Inf values")
        pixels[name] = rgba
        properties[name] = {contract.INDEX_PROPERTY: index, contract.SCALE_PROPERTY: float(scale)}

    for m in range(tables.count):
        add(names["tables"][m], tables.images[m], m, tables.scales[m])
    if names["domain"] is not None:
        add(names["domain"], tables.w_range, -1, 1.0)
    rows, column_slots = sampling.column_slots.shape
    add(names["sampling"]["rows"], sampling.row_slots.astype(np.float32).reshape(1, -1, 1), -2, 1.0)
    add(names["sampling"]["columns"], sampling.column_slots.astype(np.float32).reshape(rows, column_slots // 4, 4),
        -2, 1.0)
    add(names["sampling"]["pdf"], pdf_channels(sampling), -2, 1.0)
    if not np.isfinite(tables.scales).all():
        raise ValueError("the tables' scales are not finite")
    return Prepared(names, pixels, properties, describe(tables, sampling, names))


def _rgba(values: np.ndarray) -> np.ndarray:
    """(height, width, 4) float32 pixels of ``values`` (height, width, channels ≤ 4), alpha 1 where not given."""
    height, width = values.shape[:2]
    rgba = np.zeros((height, width, 4), dtype=np.float32)
    rgba[..., 3] = 1.0
    rgba[..., : values.shape[-1]] = values
    return rgba


def pdf_channels(sampling: importance.SamplingTables) -> np.ndarray:
    """The BRDF density image's channels: R the exact cells' density, G the light choice's coarse one
    (:func:`precompute.importance.choice_grid`)."""
    return np.stack([sampling.pdf, sampling.choice], axis=-1)


def add_choice_density(material: bpy.types.Material) -> bool:
    """Write the light choice's coarse density into the density image of tables applied without it
    (its G channel was 0 there), recomputed from the material's own tables; True when written."""
    record = tables_record(material)
    if record is None or record["sampling"].get("choice_density"):
        return False
    image = bpy.data.images.get(record["sampling_images"]["pdf"])
    tables = read_tables(material)
    if image is None or image.library is not None or tables is None:
        return False
    _write_image(image.name, _rgba(pdf_channels(importance.build(tables))))
    record["sampling"]["choice_density"] = True
    _store_record(material, record)
    return True


def _store_record(material: bpy.types.Material, record: dict) -> None:
    """The tables record, as JSON, on the material and on its first table image (which
    :func:`tables_record` falls back to)."""
    text = json.dumps(record)
    bpy.data.images[record["images"][0]][contract.TABLES_PROPERTY] = text
    material[contract.TABLES_PROPERTY] = text


def _write_image(name: str, rgba: np.ndarray, shared: bool = False) -> bpy.types.Image:
    """Create or rewrite the float image ``name`` (same datablock, so node trees keep pointing at it).

    ``shared``: another material's record names the image (a duplicated material), so it is left as it is
    and a new image is made, under Blender's next free name (``name.001``)."""
    height, width = rgba.shape[:2]
    image = None if shared else bpy.data.images.get(name)
    if image is not None and (not image.is_float or image.source not in {'GENERATED', 'FILE'}
                              or image.library is not None):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, width, height, alpha=True, float_buffer=True, is_data=True)
    else:
        # A packed image repacks from new pixels only once its old packed file is gone, and then
        # has no buffer, so it becomes a generated float image of the new size first.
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


def write(material: bpy.types.Material, prepared: Prepared) -> None:
    """Swap the material's tables for ``prepared`` in one step: images, record, and old images dropped.

    Images are owned by one material: those another material's record also names (a duplicate made by
    ``material.copy()`` shares its original's) stay with it, and this material gets new ones."""
    previous = record_image_names(tables_record(material))
    shared = images_used_by_other_materials(material.name)
    written = {}
    for name, rgba in prepared.pixels.items():
        image = _write_image(name, rgba, shared=name in shared)
        for key, value in prepared.properties[name].items():
            image[key] = value
        if contract.TABLES_PROPERTY in image:
            del image[contract.TABLES_PROPERTY]
        written[name] = image.name
    record = _renamed(prepared.record, written)
    _store_record(material, record)
    keep = set(written.values()) | shared
    remove_own_images(material.name, keep=keep, names=previous - keep)


def _renamed(record: dict, names: dict) -> dict:
    """``record`` naming the images as written (``names``: prepared name → the image's name)."""
    sampling = record["sampling_images"]
    return {**record, "images": [names[n] for n in record["images"]],
            "domain_image": names[record["domain_image"]] if record["domain_image"] else None,
            "sampling_images": {kind: names[n] for kind, n in sampling.items()}}


def remove_own_images(material_name: str, keep: set = frozenset(), names=()) -> int:
    """Remove this material's table images except ``keep`` (plus any listed ``names``)."""
    prefix = image_prefix(material_name)
    named = "|".join((contract.DOMAIN_SUFFIX, *contract.SAMPLING_SUFFIXES))
    own = re.compile(re.escape(prefix) + rf"({contract.TABLE_SUFFIX}\d{{2,}}|{named})")
    doomed = [image for image in bpy.data.images
              if image.name not in keep and (image.name in names or (
                  own.fullmatch(image.name) and contract.INDEX_PROPERTY in image))]
    for image in doomed:
        bpy.data.images.remove(image)
    return len(doomed)


def record_image_names(record: dict | None) -> set[str]:
    if not record:
        return set()
    names = set(record.get("images", []))
    names |= set((record.get("sampling_images") or {}).values())
    return names | ({record["domain_image"]} if record.get("domain_image") else set())


def images_used_by_other_materials(material_name: str) -> set[str]:
    """Table images named in the records of other materials (e.g. a duplicated material)."""
    used = set()
    for other in bpy.data.materials:
        if other.name != material_name and contract.TABLES_PROPERTY in other:
            try:
                used |= record_image_names(json.loads(other[contract.TABLES_PROPERTY]))
            except (TypeError, ValueError):
                pass
    return used


def remove_material_images(material: bpy.types.Material) -> int:
    """Remove the material's table images unless another material's record still uses them."""
    keep = images_used_by_other_materials(material.name)
    return remove_own_images(material.name, keep=keep, names=record_image_names(tables_record(material)) - keep)


def tables_record(material: bpy.types.Material) -> dict | None:
    """The material's tables record (material property, else its T00 image), or None."""
    if material is None:
        return None
    text = material.get(contract.TABLES_PROPERTY)
    if text is None:
        first = bpy.data.images.get(image_name(material.name, contract.TABLE_SUFFIX, 0))
        text = first.get(contract.TABLES_PROPERTY) if first is not None else None
    try:
        record = json.loads(text) if text else None
    except (TypeError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("format_version") == FORMAT_VERSION else None


def table_images(material: bpy.types.Material) -> dict | None:
    """{"tables": [T00 …], "domain": image or None, "sampling": {kind: image}}; None if any is gone."""
    record = tables_record(material)
    if record is None:
        return None
    found = {"tables": [bpy.data.images.get(name) for name in record.get("images", [])]}
    domain = bpy.data.images.get(record["domain_image"]) if record.get("domain_image") else None
    sampling = {kind: bpy.data.images.get(name) for kind, name in (record.get("sampling_images") or {}).items()}
    if (any(image is None for image in found["tables"] + list(sampling.values()))
            or (record.get("domain_image") and domain is None) or set(sampling) != set(contract.SAMPLING_SUFFIXES)):
        return None
    return {**found, "domain": domain, "sampling": sampling}


def _read_rgba(image: bpy.types.Image) -> np.ndarray:
    width, height = image.size
    flat = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(flat)
    return flat.reshape(height, width, 4)


def read_tables(material: bpy.types.Material) -> Tables | None:
    """The :class:`Tables` behind the material's packed images (None if it has none)."""
    record = tables_record(material)
    images = table_images(material)
    if record is None or images is None:
        return None
    grid = TexelGrid(int(record["grid_half_count"]), float(record["grid_exponent"]),
                     float(record.get("grid_extent", 2.0)))
    count = int(record["L"])
    stack = np.empty((count, grid.size, grid.size, 3), dtype=np.float32)
    for m in range(count):
        rgba = _read_rgba(images["tables"][m])
        if rgba.shape[:2] != (grid.size, grid.size):
            return None
        stack[m] = rgba[..., :3]
    w_range = None
    if images["domain"] is not None:
        w_range = np.ascontiguousarray(_read_rgba(images["domain"])[..., :2])
    return Tables(record["method"], stack, np.asarray(record["scales"], dtype=np.float64), grid,
                  record.get("domain", "paper"), w_range, record.get("meta", {}), units=record.get("units",
                                                                                              "relative"))
