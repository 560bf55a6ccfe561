"""Test shim: this process' wall clock runs ``HAPTIC_SETTLE_CLOCK_OFFSET_S`` seconds ahead.

Put this directory first on ``PYTHONPATH`` of the processes of a host whose clock is to
disagree with the other host's (test/test_two_hosts.py: the robot PC's clock days ahead of
the workstation's).  Python imports ``sitecustomize`` at start-up, before any module of
the package: ``time.time`` and ``time.time_ns`` (what the realtime driver stamps its
states with, docs/CONTRACT.md, Stamps) then read the offset clock; the monotonic clocks
and the C libraries (ROS logging, DDS) keep the machine's.
"""

import os
import time

_OFFSET_S = float(os.environ.get('HAPTIC_SETTLE_CLOCK_OFFSET_S', '0'))

if _OFFSET_S:
    _time, _time_ns, _offset_ns = time.time, time.time_ns, round(_OFFSET_S * 1e9)
    time.time = lambda: _time() + _OFFSET_S
    time.time_ns = lambda: _time_ns() + _offset_ns
