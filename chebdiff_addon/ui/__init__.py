"""What the artist sees and clicks: the settings saved in the file, the panels and the operators.

The top room: it may import ``bake`` and ``shading``; neither imports it
(``tests/test_structure.py``).
"""
