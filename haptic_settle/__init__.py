"""Optimal settling time of a delayed haptic virtual wall (Hulin).

Sub-packages:

- ``haptic_settle.theory``: the paper's theory in numpy/scipy (no rclpy).
- ``haptic_settle.nodes``: thin rclpy nodes for the experiment loop.
"""

__version__ = '0.1.0'
