"""The parts of the haptic loop, free of rclpy (the nodes in :mod:`haptic_settle.nodes` wrap them).

- :mod:`.wall`: the virtual wall, the paper's discrete spring-damper (eq. (1)) plus the
  excitation torque, with gain validation.
- :mod:`.delay_line`: the delay injection, a FIFO of ``delay_ticks`` samples.
- :mod:`.mock_joint`: the mock joint's physics (exact ZOH step), realism and safety limits.
- :mod:`.flexible_joint`: the flexible mock joint (motor, elastic joint, link, inner
  torque loop, exact substeps) and ``make_joint`` for either plant.
"""
