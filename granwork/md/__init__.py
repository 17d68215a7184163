"""The molecular-dynamics engine: LAMMPS input text rendered from ``lammps_templates``
(``render``), one in-process LAMMPS instance that relaxes and drives a material (``engine``),
and the reader of the dumps a rendered input writes when run with ``lmp`` (``dumps``)."""
