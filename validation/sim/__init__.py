"""The cloth a user steps: a mass-spring grid whose step runs on the device as one CUDA graph.

* ``model``: ``ClothModel``, what does not change during a run (topology, springs, colours, tethers, pinned set);
* ``state``: ``ClothState``, what a step writes (positions, velocities and the step's buffers, on the device);
* ``cloth``: ``Cloth``, the driver (``step()``, ``render()``) over one model, its state and one captured step;
* ``scenes``: the curtain, drape and twist the lessons, tests and report use;
* ``twin``: the same step in float64 numpy, reading the model's public fields;
* ``run``: ``python -m validation.sim.run``, a scene for many steps, its record, plot and animation.

Detection goes through ``kernels``' one frame path like every other caller.
"""
