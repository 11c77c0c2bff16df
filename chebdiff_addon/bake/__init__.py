"""Bakes: the settings of a bake, the height field it reads, the worker thread, the scene
analysis of *Fit Tables to Scene*, writing the result into a material, and the headless
``chebdiff bake`` command.

Imports ``shading`` and ``contract``, never ``ui`` (``tests/test_structure.py``).
"""
