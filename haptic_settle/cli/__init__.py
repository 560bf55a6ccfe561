"""The ``haptic-settle`` command line, one module per group of sub-commands.

- :mod:`.main`: the entry point, which registers every sub-command.
- :mod:`.theory`: ``optimum``, ``stability``, ``rule``, ``design``, ``figures``.
- :mod:`.plant`: ``cost`` and ``--plant FILE`` on ``stability`` and ``design``.
- :mod:`.analyze`: ``analyze BAG``.
- :mod:`.bringup`: ``bringup``, the launch-free way to start the loop.
- :mod:`.demo`: ``demo``, the main job on the built-in mock.
- :mod:`.host`: ``host-check``, whether this host can run the 1 kHz loop on time.
"""
