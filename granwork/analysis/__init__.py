"""The paper's analyses, one module each; pure functions over a material, a model and an engine.

* ``response``: time signals and spectra of the four input cases (Figs. 5, 6).
* ``sweep``: gains and NAND-ness against the drive frequency (Fig. 7).
* ``particle_map``: every free particle taken as the output (Figs. 8, 12).
* ``robustness``: gains under white Gaussian noise on the input signals (Fig. 13).
* ``modes``: normal-mode spectrum of the relaxed packing, from the analytic Hessian or LAMMPS.
* ``simultaneous``: polycomputation with both frequencies in one run per case.
* ``common``: shared parsing and output helpers of the analysis commands.

Engines are the ones of ``granwork.evaluation.make_engine``; nothing here starts LAMMPS itself.
"""
