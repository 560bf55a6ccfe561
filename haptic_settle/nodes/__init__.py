"""Thin rclpy nodes of haptic_settle; the logic lives in loop/, experiment/, bag/, analysis/.

- :mod:`.joint_driver` (``joint_driver``): the mock joint (:mod:`haptic_settle.loop`).
- :mod:`.virtual_wall` (``virtual_wall``): the spring-damper wall.
- :mod:`.delay_injection` (``delay_injection``): the added loop delay.
- :mod:`.experiment` (``experiment``): the step-excitation protocol, recorded to a bag.
- :mod:`.analysis` (``analysis``): per-trial results online, or a bag offline.
- :mod:`.runtime`: the one way every node process (and the demo) spins and stops.
- :mod:`.common`: QoS profiles, stamps, executor choice, parameter declaration.
- :mod:`.cdr`: stamps and joint values read from serialized messages.
- :mod:`.help`: ``--help`` of every node: the usage and the parameters it declares.
- :mod:`.loop_keeper`: the experiment leaves the loop as it found it (parameter services).
- :mod:`.pacing`: the ``pace`` topic (the experiment's reports, a lockstep driver's wait).
- :mod:`.controller` (``controller``): the delay node and the wall in one process.
- :mod:`.remote_parameters`: another node's parameters, read and followed by its events
  (the guarded wall and delay node in separate processes).
- :mod:`.callers`: a refused change logged with the caller's node name.

Each node is a console script and also constructible in-process, so several can share
one executor (``haptic-settle bringup --layout single``), as composition would.  Every
node follows one parameter rule (in its module docstring): a parameter is live when
changing it mid-run has a defined effect the node applies at once; every other one is
read-only.
"""
