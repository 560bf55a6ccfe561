"""The step-excitation experiment of the paper's Sect. VI, free of rclpy.

- :mod:`.protocol`: the schedules (the paper's protocol, a grid) and the trial
  :class:`~haptic_settle.experiment.protocol.Runner`, which turns states into actions.
- :mod:`.adaptive`: the theory-guided schedule (probe, estimate, predict, search).
"""
