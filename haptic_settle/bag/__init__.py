"""Recording and reading the experiment's MCAP bags (rosbags), free of rclpy.

- :mod:`.mcap`: what writer and reader share: the MCAP magic and record walk, the
  Jazzy typestore, and the one :class:`BagError`.
- :mod:`.writer`: the crash-safe recorder (chunked MCAP, ``metadata.yaml`` kept current),
  :func:`~.writer.recover` and :func:`~.writer.read_trials`.
- :mod:`.reader`: the streaming reader of the analysis.
- :mod:`.chunks`: an indexed MCAP file's messages one chunk at a time, as numpy columns.
- :mod:`.decode`: those messages to the analysis' sink, JointStates as columns.
- :mod:`.cdr`: the CDR layouts read without deserializing (also the nodes' in-place reads).
- :mod:`.recovery`: reading what a crash or a damaged file left (both use it).
"""

__all__ = ['BagError']


def __getattr__(name: str):
    """Import :class:`BagError` on first use (the nodes' in-place reads need no rosbags)."""
    if name == 'BagError':
        from haptic_settle.bag.mcap import BagError
        return BagError
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
