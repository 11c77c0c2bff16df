"""chebdiff precompute: diffraction BRDF tables from surface height fields.

Pure NumPy/SciPy; no bpy. ``../shared/docs/MODEL.md`` (kept in the project as
``docs/MODEL.md``'s source of truth) defines every formula used here.
"""
