"""Real-time hygiene of a loop process, for the node that owns the process's settings.

The controller (:mod:`haptic_settle.nodes.controller`) and the mock driver
(:mod:`haptic_settle.nodes.joint_driver`) declare the parameters (all read-only)

- ``cpu_affinity`` (integer[], default ``[-1]``: off, all cores): the cores every thread of
  the process runs on (an array parameter needs a non-empty default to be dumped and
  loaded: :func:`haptic_settle.nodes.common.declare_parameters`);
- ``realtime_priority`` (integer, ``0..99``, default 0: off): ``SCHED_FIFO`` priority of the
  executor thread and the DDS receive threads (the middleware's other threads stay under
  ``SCHED_OTHER``: :func:`haptic_settle.loop.realtime.set_realtime_priority`), and, once
  the executor spins, of the threads it started (its timer thread:
  :func:`~haptic_settle.loop.realtime.set_executor_threads_priority`);
- ``cpu_dma_latency`` (integer, us, ``-1..1000000``, default -1: off): the longest the
  CPUs' idle states may take to wake while the process runs; 0 keeps idle CPUs polling
  (:class:`haptic_settle.loop.realtime.WakeupLatency`; needs root);
- ``gc_idle_interval`` (s): the garbage collector is frozen after start-up, automatic
  collection is off, and it collects only while no excitation is in force, at most this
  often (:class:`haptic_settle.loop.realtime.IdleCollector`),

and subscribe ``excitation`` into :meth:`Hygiene.on_excitation`.  A setting the OS refuses
is logged as one warning line and the node runs on without it.
"""

from haptic_settle.loop.realtime import (
    IdleCollector,
    set_cpu_affinity,
    set_executor_threads_priority,
    set_realtime_priority,
    thread_ids,
    WakeupLatency,
)
from haptic_settle.records.parameters import ParameterSpec

ALL_CORES = [-1]
"""``cpu_affinity`` that pins nothing (the default)."""

_P = ParameterSpec
#: The process's real-time settings, all read-only (the module docstring).
HYGIENE_PARAMETERS = (
    _P('realtime_priority', 0,
       'SCHED_FIFO priority of the executor, its timer and DDS receive threads (0: off)', 0,
       99),
    _P('cpu_dma_latency', -1,
       "longest wake-up latency of the CPUs' idle states while the process runs, us "
       '(0: idle CPUs poll; -1: off)', -1, 1000000),
    _P('gc_idle_interval', 1.0,
       'garbage collection at most this often, only while no excitation is in force, s',
       0.01, 3600.0),
    _P('cpu_affinity', ALL_CORES, 'cores every thread of the process runs on ([-1]: all)'),
)
GC_POLL_S = 0.05
"""How often the collector checks whether it may collect (s)."""


class Hygiene:
    """Apply affinity, priority and wake-up latency now; collect garbage only while idle.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that logs and owns the collector's timer.
    values : dict
        ``realtime_priority``, ``cpu_dma_latency``, ``gc_idle_interval`` and
        ``cpu_affinity`` (:data:`HYGIENE_PARAMETERS`; :data:`ALL_CORES` pins nothing).
    """

    def __init__(self, node, values):
        cores = [] if values['cpu_affinity'] == ALL_CORES else values['cpu_affinity']
        self.logger = node.get_logger()
        self.wakeup = WakeupLatency()
        priority = values['realtime_priority']
        affinity = set_cpu_affinity(cores)
        granted, message = set_realtime_priority(priority)
        for result in (affinity, (granted, message),
                       self.wakeup.hold(values['cpu_dma_latency'])):
            self._log(*result)
        self.collector = IdleCollector(values['gc_idle_interval'])
        node.create_timer(GC_POLL_S, self.collector.poll)
        self._once_spinning = None
        if granted and priority > 0:
            started = thread_ids()
            self._once_spinning = node.create_timer(
                GC_POLL_S, lambda: self._prioritize_executor_threads(priority, started))

    def _log(self, ok, message):
        if ok:
            self.logger.info(message)
        else:  # one line; the node runs on without the setting
            self.logger.warning(message)

    def _prioritize_executor_threads(self, priority, started):
        """Once, from the spinning executor: its own threads at the loop's priority."""
        self._once_spinning.cancel()
        self._log(*set_executor_threads_priority(priority, started))

    def close(self) -> None:
        """Give up the wake-up latency limit (the node is being destroyed)."""
        self.wakeup.release()

    def report(self) -> str:
        """Return one line: the collections run while idle and the longest of them."""
        collector = self.collector
        return (f'garbage collections while idle: {collector.collections}, longest '
                f'{collector.longest_s * 1e3:.2f} ms')

    def on_excitation(self, msg):
        """Take an ``excitation`` message: collection pauses while it is non-zero."""
        self.collector.excitation(msg.data)
