"""The system being simulated: the lattice (``geometry``), a material's stiffnesses and ports
(``material``), and the model with its numerical settings and fidelity presets (``model``)."""
