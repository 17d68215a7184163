"""Evolution: the genome, mutation and Age-Fitness Pareto selection (``afpo``), experiment
files (``experiment``), the generation loop (``loop``), evaluation runners for processes and
MPI (``parallel``), and the run folder with its journal and checkpoint (``runstore``)."""
