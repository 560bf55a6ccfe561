"""Optimal settling time of a delayed haptic virtual wall (Hulin).

Sub-packages, from the bottom up (imports point down only; nothing but ``nodes`` and
``cli`` imports rclpy):

- :mod:`haptic_settle.theory`: the paper's theory in numpy/scipy.
- :mod:`haptic_settle.loop`: the loop parts (wall, delay line, mock joint physics).
- :mod:`haptic_settle.experiment`: schedules and the trial runner.
- :mod:`haptic_settle.bag`: MCAP recording and reading.
- :mod:`haptic_settle.analysis`: bags to trials, plant, cost maps, report.
- :mod:`haptic_settle.plots`: every figure.
- :mod:`haptic_settle.nodes`: thin rclpy nodes and their runtime.
- :mod:`haptic_settle.cli`: the ``haptic-settle`` command line.
"""

__version__ = '0.1.0'
