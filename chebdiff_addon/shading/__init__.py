"""What renders a Diffraction Skin: the node groups (node path, OSL path, EEVEE's light loop),
the table images they read, the lights and the world they are driven by, the materials that
hold them and the viewport preview.

The room every other room builds on: its modules import only each other, ``contract`` and
``precompute`` (``tests/test_structure.py``).
"""
