"""granwork: granular metamaterials that compute, designed by evolution and simulated with LAMMPS."""

__version__ = "0.1.0"
