"""Thin rclpy nodes of the haptic loop (the logic lives in plain modules beside them).

- :class:`haptic_settle.nodes.joint_driver.JointDriver` (``joint_driver``): mock joint.
- :class:`haptic_settle.nodes.virtual_wall.VirtualWall` (``virtual_wall``): spring-damper.
- :class:`haptic_settle.nodes.delay_injection.DelayInjection` (``delay_injection``).

Each is a console script and also constructible in-process, so several can share one
executor (``haptic-settle bringup --layout single``), as composition would.
"""
