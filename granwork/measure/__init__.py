"""From a run to numbers: amplitudes at the drive frequency (``spectral``), the four gains of a
material (``gains``), gate fitness and NAND-ness (``score``), and the objectives of an
evolution (``objectives``)."""
