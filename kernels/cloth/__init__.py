"""The cloth step's device kernels, beside the detection kernels they share a frame with.

* ``step``: spring forces, symplectic Euler, strain limiting a colour at a time, tethers, the step's bookkeeping;
* ``sweep_tiled``: a whole strain sweep in one launch (a tile and its halo in shared memory);
* ``response``: the inelastic contact projections, the fail-safe and the end-of-step overlaps.

The driver that launches them in order, one CUDA graph a step, is ``validation.sim.cloth.Cloth``.
"""
