"""The code itself: the import graph and its layers, the C3D guard."""
