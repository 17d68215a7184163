"""The linear model of the packing: energy, forces, Hessian, relaxation and the damped
frequency-domain steady state (``packing``); the same for the discretised equations LAMMPS
integrates, which gives the MD warm start and the time-step correction (``discrete``); and the
frequency-domain engine (``engine``)."""
