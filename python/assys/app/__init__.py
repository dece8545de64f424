"""The wiring: real devices or the simulated cell put together with the supervisor.

Nothing below imports this package; it is the only package (besides the tests) that may import
:mod:`assys.sim`.

- :mod:`.config`: the cell's TOML file (``assys run``), validated with messages naming the key,
  and the watcher that holds the robot when the file changes under a running supervisor.
- :mod:`.run`: ``assys run``, the real cameras and controller of a cell file wired into the
  supervisor (:func:`~assys.app.run.build_supervisor`).
- :mod:`.replay`: ``assys replay``, a recorded session served through virtual cameras, the
  virtual controller standing in for the robot.
- :mod:`.demo`: ``assys demo``, the whole system on the simulated cell with its verdict.
- :mod:`.reconstruct`: ``assys reconstruct``, perception once on the simulated cell or on image
  files, with its pictures.
- :mod:`.console`: the status lines and timing tables the commands print.
"""
