"""chebdiff precompute: diffraction BRDF tables from surface height fields.

Pure NumPy/SciPy; no bpy. The formulas are those of ``docs/MODEL.md``; the layout of
this package and the shader contract are in ``docs/ARCHITECTURE.md``.
"""
