"""granwork's LAMMPS input templates, shipped as package data (read with importlib.resources)."""
