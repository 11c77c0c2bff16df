"""Materials put on objects so that a call that fails afterwards can take them off again.

The batch command and Load Tables may give an object a material (a new one, or the one named) before the
bake or the load that can still fail; :func:`slots_of` remembers what the objects wore and :func:`restore`
puts it back and removes a material the call created, so a failure leaves every object and material as
it was.
"""
from __future__ import annotations

import bpy


def slots_of(objects) -> dict:
    """{object: the materials of its slots, in order}."""
    return {obj: [slot.material for slot in obj.material_slots] for obj in objects}


def restore(slots: dict, created: bpy.types.Material | None = None) -> None:
    """Give the objects of ``slots`` their materials back; remove ``created`` once nothing uses it."""
    for obj, materials in slots.items():
        for slot, material in zip(obj.material_slots, materials, strict=False):
            if slot.material != material:
                slot.material = material
        while len(obj.data.materials) > len(materials):
            obj.data.materials.pop()
    if created is not None and created.users == 0:
        bpy.data.materials.remove(created)
