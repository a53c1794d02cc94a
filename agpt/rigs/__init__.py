"""agpt.rigs: where the devices live and how their time advances, above the drivers and the
simulator.

* :mod:`agpt.rigs.sim_rig` -- :class:`~agpt.rigs.sim_rig.SimRig`, the simulator in real time
  behind the emulated gripper, tactile board and arm link (``agpt-emulate``): the hardware path
  end to end without hardware.
* :mod:`agpt.rigs.compare` -- the same pour over the simulator path and over the hardware path
  against a ``SimRig``, with the timing of each (the command: :mod:`agpt.cli.compare`).

Nothing is imported here: both need the ``sim`` extra (mujoco).
"""
