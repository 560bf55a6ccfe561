"""Recording and reading the experiment's MCAP bags (rosbags), free of rclpy.

- :mod:`.writer`: the crash-safe recorder (chunked MCAP, ``metadata.yaml`` kept current).
- :mod:`.reader`: the streaming reader with crash recovery, and :class:`BagError`.
"""

from haptic_settle.bag.reader import BagError

__all__ = ['BagError']
