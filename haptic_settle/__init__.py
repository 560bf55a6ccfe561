"""Optimal settling time of a delayed haptic virtual wall (Hulin).

Sub-packages, from the bottom up (imports point down only; nothing but ``nodes`` and
``cli`` imports rclpy):

- :mod:`haptic_settle.records`: the vocabulary every layer above shares (verdicts, the
  named choices, a trial's timing and measurement, the plant estimate, a delay's
  comparison); it imports nothing of the package.
- :mod:`haptic_settle.theory`: the paper's theory in numpy/scipy.
- :mod:`haptic_settle.loop` and :mod:`haptic_settle.bag` (neither imports the other): the
  loop parts (wall, delay line, mock joint physics); MCAP recording and reading.
- :mod:`haptic_settle.plots`: every figure.
- :mod:`haptic_settle.analysis`: bags to trials, plant, cost maps, report.
- :mod:`haptic_settle.experiment`: schedules and the trial runner.
- :mod:`haptic_settle.nodes`: thin rclpy nodes and their runtime.
- :mod:`haptic_settle.cli`: the ``haptic-settle`` command line.

A module imports only from its own sub-package and the ones listed before it
(``test/test_layers.py`` checks).
"""

__version__ = '0.1.0'
