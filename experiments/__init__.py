"""granwork's experiment files, shipped as package data (read with importlib.resources)."""
