"""The joint driver's clock: which command is applied when, timeouts, brake resets, statistics.

Pure Python (no rclpy): the node :mod:`haptic_settle.nodes.joint_driver` feeds it the
commands it receives and the current time, and publishes what it returns.  Times are
integers in ns (``now_ns``): monotonic in lockstep, wall-clock (``time.time_ns``) in
realtime, whose stamps start at the wall-clock start ``t0``.

The command stamped ``s`` (tick ``s`` of the state it answers) is applied over
``[s + d, s + d + 1)``, ``d = intrinsic_delay_ticks + delay_ticks``; the clock holds a
FIFO for the intrinsic part.

- ``lockstep``: publish state ``j`` (stamp ``j * period``, sim time from 0), wait for
  exactly one new command (:meth:`DriverClock.answer`), step, repeat -- as fast as the
  loop answers, bit-for-bit reproducible.  While waiting, state ``j`` is re-sent every
  ``resend_ns`` (:meth:`DriverClock.watchdog`).  With ``intrinsic_delay_ticks = 0`` the
  torque over ``[j, j+1)`` is the answer to state ``j`` itself, unknown when that state
  goes out: its effort is NaN then.
- ``realtime``: a 1/period wall-clock timer applies the newest command each tick.  The
  transport takes one tick (the answer to state ``j`` can be applied at ``j + 1`` at the
  earliest), so the FIFO holds ``intrinsic_delay_ticks - 1`` commands and
  ``intrinsic_delay_ticks >= 1`` is required.  The loop gets at least half a period to
  answer each state: a timer call sooner after the previous tick, with that tick's state
  not answered yet, is not a tick (:meth:`DriverClock.realtime_due`).  The EventsExecutor
  queues a timer's expiries while another callback runs and then runs them back to back,
  which left the loop no time to answer the first (a robot's cycle never comes twice at
  once).

A command timeout (lockstep: the answer to a state takes longer than
``command_timeout_ns``; realtime: no fresh command for that long) brakes the joint.  It is
armed (:meth:`DriverClock.arm`) by the first command, or earlier by the node once a
``joint_command`` publisher is matched (a wall is up: a driver restarted into a loop that
does not answer brakes instead of waiting silently; the first answer then gets
``FIRST_ANSWER_GRACE_S`` more, the discovery of the other endpoints); the time counts from
the later of the wait's start and the arming.  Realtime commands stamped before the driver's
start (a previous run's) are ignored.  A reset (:meth:`DriverClock.reset`) releases the brake,
puts the joint at rest, clears the FIFO and re-arms the timeout; commands answering
states from before the reset are not applied (zero torque), so the wall takes over
without a kick from stale states (the first clean command arrives ``d + 1`` ticks
after the reset); in lockstep the loop keeps its one-command-per-state rhythm while
braked.  A *counted* command (no stamp, e.g.
``std_msgs/Float64MultiArray``) is the answer to the outstanding lockstep state; for
those the loop delay is not measured and the reset filter does not apply.
"""

from collections import deque
import math
import sys
import time

from haptic_settle.loop.mock_joint import MockJoint
from haptic_settle.loop.wall import COMMAND_INTERFACES
from haptic_settle.records.choices import Clock
import numpy as np

NS_PER_S = 1_000_000_000
LATENCY_BIN_NS = 10_000
"""Resolution of the latency histogram (10 us)."""
FIRST_ANSWER_GRACE_S = 5.0
"""Time the loop gets for its first answer after a wall's publisher is matched (s)."""
PUBLISHED_RING = 4096
"""Ticks whose publication time is kept for the realtime latency (a power of two)."""


def check_driver_options(clock: str, intrinsic_delay_ticks: int,
                         command_interface: str) -> str | None:
    """Return why the driver cannot run with these options, or ``None``.

    Parameters
    ----------
    clock : str
        ``'lockstep'`` or ``'realtime'``.
    intrinsic_delay_ticks : int
        The robot's own loop delay, ticks.
    command_interface : str
        ``'joint_state'`` (stamped) or ``'float64_multi_array'`` (counted).
    """
    if command_interface not in COMMAND_INTERFACES:
        return (f'command_interface must be one of {COMMAND_INTERFACES}, '
                f'got {command_interface!r}')
    if command_interface == 'float64_multi_array' and clock != Clock.LOCKSTEP:
        return ("command_interface 'float64_multi_array' needs clock lockstep "
                '(the realtime statistics need stamped commands)')
    if clock not in Clock.values():
        return f'clock must be one of {Clock.values()}, got {clock!r}'
    if clock == Clock.REALTIME and intrinsic_delay_ticks < 1:
        return 'realtime needs intrinsic_delay_ticks >= 1 (the transport itself takes one tick)'
    return None


class TickStatistics:
    """Counters and histograms of the driver's ticks; O(1) per tick, no allocation.

    The report: ticks, achieved rate, measured loop delay ``d`` (ticks, from the
    stamps), and in realtime the share of ticks that had a fresh, in-sequence command
    (one that arrived within one tick), late ticks and the loop latency (state
    published -> its command received) percentiles.

    Parameters
    ----------
    max_latency_s : float
        Latencies above this (s) land in the last bin.
    max_delay_ticks : int
        Loop delays above this (ticks) land in the last bin.
    """

    def __init__(self, max_latency_s=1.0, max_delay_ticks=4096):
        self.latency_counts = np.zeros(int(max_latency_s * NS_PER_S) // LATENCY_BIN_NS + 1,
                                       dtype=np.int64)
        self.delay_counts = np.zeros(max_delay_ticks + 1, dtype=np.int64)
        self.ticks = 0
        self.early_calls = 0
        self.answered_ticks = 0
        self.in_sequence_ticks = 0
        self.last_delay = None
        self.started_ns = time.monotonic_ns()

    def latency(self, ns: int) -> None:
        """Record one command's loop latency in ns."""
        counts = self.latency_counts
        counts[min(ns // LATENCY_BIN_NS, len(counts) - 1)] += 1

    def delay(self, ticks: int) -> None:
        """Record the loop delay of the command applied this tick, in ticks."""
        self.last_delay = ticks
        counts = self.delay_counts
        counts[min(max(ticks, 0), len(counts) - 1)] += 1

    def report(self) -> dict:
        """Return the figures since the start (JSON-ready)."""
        elapsed = (time.monotonic_ns() - self.started_ns) / NS_PER_S
        delays = np.flatnonzero(self.delay_counts)
        report = {'ticks': self.ticks, 'elapsed_s': round(elapsed, 3),
                  'rate_hz': round(self.ticks / elapsed, 1) if elapsed > 0 else None,
                  'loop_delay_ticks': self.last_delay,
                  'early_calls': self.early_calls,
                  'loop_delay_histogram': dict(zip(delays.tolist(),
                                                   self.delay_counts[delays].tolist(),
                                                   strict=True))}
        # Only the occupied bins: the report runs in the driver's executor, between ticks
        # (a walk over all 100,001 latency bins took 1.3 ms there, README "Real time").
        bins = np.flatnonzero(self.latency_counts)
        if bins.size:
            counts = self.latency_counts[bins]
            received = int(counts.sum())
            cumulative = np.cumsum(counts) / received
            report['latency_ms'] = {
                name: round(float(bins[np.searchsorted(cumulative, q)] + 1)
                            * LATENCY_BIN_NS / 1e6, 3)
                for name, q in (('p50', 0.5), ('p99', 0.99), ('max', 1.0))}
            report['commands'] = received
        if self.answered_ticks:
            report['answered_ticks'] = self.answered_ticks
            report['late_ticks'] = self.answered_ticks - self.in_sequence_ticks
            report['within_one_tick'] = round(self.in_sequence_ticks / self.answered_ticks, 5)
        return report


class JointLayout:
    """Which joint of ``joint_states`` is simulated, and where a command's effort is.

    ros2_control-like layout (defaults = one joint): ``joint_names`` are the joints
    ``joint_states`` lists (as ``joint_state_broadcaster`` publishes them); the active
    one is simulated, the others are held still at 0 rad, 0 Nm.  A ``JointState``
    command gives the active joint's effort by name (``effort[0]`` of an unnamed one);
    a ``std_msgs/Float64MultiArray`` command (a ``forward_command_controller``) one
    effort per ``joint_names`` entry, and another length brakes with the reason.

    Parameters
    ----------
    joint_names : list of str
        The joints ``joint_states`` lists.
    active_joint : str
        The simulated one ('': the first).

    Raises
    ------
    ValueError
        On repeated names or an ``active_joint`` not in ``joint_names``.
    """

    def __init__(self, joint_names: list, active_joint: str = ''):
        self.names = list(joint_names)
        self.active_joint = active_joint or self.names[0]
        if len(set(self.names)) != len(self.names):
            raise ValueError(f'joint_names has repeated names: {self.names}')
        if self.active_joint not in self.names:
            raise ValueError(f'active_joint {self.active_joint!r} is not in joint_names '
                             f'{self.names}')
        self.index = self.names.index(self.active_joint)
        self._command_names = None
        self._command_index = 0

    def command_index(self, names) -> int:
        """Return where a named command has the active joint's effort (else the first)."""
        if names != self._command_names:
            self._command_names = list(names)
            self._command_index = (names.index(self.active_joint)
                                   if self.active_joint in names else 0)
        return self._command_index

    def array_effort(self, data) -> tuple[float, str | None]:
        """Return the active joint's effort of one effort per joint, and why it is refused."""
        if len(data) != len(self.names):
            return 0.0, (f'command has {len(data)} efforts, expected one per joint_names '
                         f'entry ({len(self.names)})')
        return data[self.index], None


def physical(value: float) -> float:
    """Return ``value`` with a subnormal residue (below 2.2e-308) as the 0.0 it stands for.

    The exact ZOH decay of a joint settled at its wall ends in the subnormal range, where
    rounding stops it (the position of a settled mock joint stays at values like
    ``5e-324`` rad instead of reaching 0).
    """
    return 0.0 if abs(value) < sys.float_info.min else value


def summary(report: dict) -> str:
    """Return the one log line of a tick statistics report (:meth:`TickStatistics.report`)."""
    line = (f"tick stats: {report['ticks']} ticks, {report['rate_hz']} ticks/s, "
            f"loop delay {report['loop_delay_ticks']} ticks")
    if 'within_one_tick' in report:
        latency = report.get('latency_ms', {})
        line += (f", {100 * report['within_one_tick']:.2f} % within one tick, "
                 f"{report['late_ticks']} late, latency p50/p99/max "
                 f"{latency.get('p50')}/{latency.get('p99')}/{latency.get('max')} ms")
        if report.get('early_calls'):
            line += f", {report['early_calls']} early timer calls skipped"
    return line


class DriverClock:
    """Tick bookkeeping of the joint driver (see the module docstring).

    Parameters
    ----------
    joint : MockJoint
        The simulated joint (stepped, braked and reset here).
    period_ns : int
        Sampling period T, ns.
    intrinsic_delay_ticks : int
        The robot's own loop delay, ticks.
    clock : str
        ``'lockstep'`` or ``'realtime'``.
    command_timeout_s : float
        Brake after this long without an answer (lockstep) or a fresh command (realtime), s.
    counted : bool
        Commands carry no stamp: each is the answer to the outstanding lockstep state.
    t0_ns : int
        Stamp of tick 0 (0 in lockstep; the wall-clock start in realtime), ns.
    resend_ns : int
        Lockstep: re-send the outstanding state this often while waiting, ns.
    session : int
        This run of the driver (its wall-clock start, ns), reported in every status.
    """

    def __init__(self, joint: MockJoint, period_ns: int, intrinsic_delay_ticks: int,
                 clock: str = Clock.LOCKSTEP, command_timeout_s: float = 0.5,
                 counted: bool = False, t0_ns: int = 0, resend_ns: int = 50_000_000,
                 session: int = 0):
        self.joint = joint
        self.period_ns = period_ns
        self.clock = clock
        self.lockstep = clock == Clock.LOCKSTEP
        self.command_timeout_s = command_timeout_s
        self.counted = counted
        self.t0_ns = t0_ns
        self.resend_ns = resend_ns
        self.session = session
        self.fifo_length = intrinsic_delay_ticks - (not self.lockstep)
        self.fifo = deque()
        self._clear_fifo()
        self.tick = 0
        self.reset_tick = -1
        self.stats = TickStatistics()
        self.armed_ns = None
        self.torque = 0.0
        self.waiting_since = None
        self.resent_at = None
        self.newest = None
        self.newest_arrival = None
        self.previous_stamp_tick = None
        self.last_tick_ns = None
        self.published_ns = [0] * PUBLISHED_RING

    @property
    def armed(self) -> bool:
        """Whether the command timeout is armed."""
        return self.armed_ns is not None

    def arm(self, now_ns: int, grace_ns: int = 0) -> None:
        """Arm the command timeout (no-op if armed), counting from ``now_ns + grace_ns``.

        ``grace_ns``: time the rest of the loop gets to connect (the node arms with
        ``FIRST_ANSWER_GRACE_S`` when it sees a wall's publisher: its other endpoints are
        discovered later).
        """
        if self.armed_ns is None:
            self.armed_ns = now_ns + grace_ns

    def _clear_fifo(self):
        self.fifo.clear()
        self.fifo.extend([(0.0, None)] * self.fifo_length)

    def stamp_ns(self, tick=None) -> int:
        """Return the stamp of ``tick`` (default: the current one), ns."""
        return self.t0_ns + (self.tick if tick is None else tick) * self.period_ns

    def stamp_tick(self, stamp_ns: int) -> int:
        """Return the tick a stamp (ns) belongs to (rounded to the nearest)."""
        return (stamp_ns - self.t0_ns + self.period_ns // 2) // self.period_ns

    def _apply(self, torque, stamp_tick):
        """Return the torque applied over [tick, tick + 1) for a command; record its delay.

        Commands answering states up to the first one after the last reset (their damper
        term spans the reset's jump) are not applied: zero torque.
        """
        if stamp_tick is None:
            return self.joint.check_torque(0.0)
        if not self.counted:
            self.stats.delay(self.tick - stamp_tick)
        if stamp_tick <= self.reset_tick:
            torque = 0.0
        return self.joint.check_torque(torque)

    def _advance(self, torque):
        self.joint.step(torque)
        self.tick += 1
        self.stats.ticks += 1

    # -- lockstep -------------------------------------------------------------------------

    def publish(self, now_ns: int) -> float:
        """Lockstep: the state of ``tick`` goes out now; return its effort (Nm, or NaN).

        The effort is the torque applied over ``[tick, tick + 1)``, NaN while it is the
        answer to this very state (``intrinsic_delay_ticks = 0``).
        """
        effort = math.nan
        if self.fifo_length:
            self.torque = effort = self._apply(*self.fifo.popleft())
        self.waiting_since = now_ns
        return effort

    def answer(self, torque: float, stamp_tick: int | None = None) -> bool:
        """Lockstep: take a command; return whether it answered the outstanding state.

        If it did, the joint has been stepped (``tick`` advanced) and the next state is to
        be published (:meth:`publish`).

        Parameters
        ----------
        torque : float
            The commanded torque, Nm.
        stamp_tick : int, optional
            Tick of the state it answers (from its stamp); None for a counted command.
        """
        if self.waiting_since is None:
            return False  # answers no outstanding state (an extra)
        if stamp_tick is None:
            stamp_tick = self.tick  # counted: the answer to the outstanding state
        elif stamp_tick > self.tick:
            return False  # from another run
        self.arm(self.waiting_since)
        self.waiting_since = self.resent_at = None
        self.fifo.append((torque, stamp_tick))
        if not self.fifo_length:
            self.torque = self._apply(*self.fifo.popleft())
        self._advance(self.torque)
        return True

    def watchdog(self, now_ns: int) -> bool:
        """Lockstep: brake on a command timeout; return whether to re-send the state."""
        since = self.waiting_since
        if since is None:
            return False
        resend = now_ns - (self.resent_at or since) > self.resend_ns
        if resend:
            self.resent_at = now_ns
        if (self.armed and not self.joint.braked
                and now_ns - max(since, self.armed_ns) > self.command_timeout_s * NS_PER_S):
            self.joint.brake(f'no command within command_timeout {self.command_timeout_s:g} s '
                             f'(lockstep, waiting for the answer to tick {self.tick})')
        return resend

    # -- realtime -------------------------------------------------------------------------

    def receive(self, torque: float, stamp_tick: int, now_ns: int) -> None:
        """Realtime: a command arrived at ``now_ns``; it is applied from the next tick.

        A command stamped before this driver's start answers a previous run: ignored.
        """
        if stamp_tick < 0:
            return
        self.newest = (torque, stamp_tick)
        self.newest_arrival = now_ns
        if 0 <= self.tick - stamp_tick < PUBLISHED_RING:
            self.stats.latency(now_ns - self.published_ns[stamp_tick % PUBLISHED_RING])

    def realtime_due(self, now_ns: int) -> bool:
        """Realtime: whether the timer's call at ``now_ns`` is a tick (module docstring).

        Not if it comes less than half a period after the previous tick while the answer
        to that tick's state has not arrived (a queued expiry run back to back with the
        previous one): counted in the statistics' ``early_calls``.
        """
        last = self.last_tick_ns
        answered = self.newest is not None and self.newest[1] >= self.tick - 1
        if last is not None and not answered and now_ns - last < self.period_ns // 2:
            self.stats.early_calls += 1
            return False
        self.last_tick_ns = now_ns
        return True

    def realtime_torque(self, now_ns: int) -> float:
        """Realtime: return the torque over ``[tick, tick + 1)`` (the state's effort, Nm)."""
        stats = self.stats
        command = self.newest or (0.0, None)
        fresh = False
        if self.newest is not None:
            stamp_tick = command[1]
            stats.answered_ticks += 1
            previous = self.previous_stamp_tick
            fresh = stamp_tick != previous
            if fresh:
                if previous is None or stamp_tick == previous + 1:
                    stats.in_sequence_ticks += 1
                self.previous_stamp_tick = stamp_tick
                self.arm(now_ns)
        if (not fresh and self.armed and not self.joint.braked and
                now_ns - max(self.newest_arrival or 0, self.armed_ns)
                > self.command_timeout_s * NS_PER_S):
            self.joint.brake(f'no fresh command within command_timeout '
                             f'{self.command_timeout_s:g} s (realtime)')
        self.fifo.append(command)
        return self._apply(*self.fifo.popleft())

    def published(self, torque: float, now_ns: int) -> None:
        """Realtime: the state of ``tick`` went out at ``now_ns``; step by ``torque``."""
        self.published_ns[self.tick % PUBLISHED_RING] = now_ns
        self._advance(torque)

    def status(self, event: str, **extra) -> dict:
        """Return a ``driver_status`` record (JSON-ready) of ``event`` at the current tick."""
        joint = self.joint
        return {'event': event, 'braked': joint.braked, 'why': joint.why, 'tick': self.tick,
                'stamp': self.stamp_ns() / NS_PER_S, 'position': physical(joint.position),
                'velocity': physical(joint.velocity), 'clock': self.clock,
                'session': self.session, **extra}

    # -- reset ----------------------------------------------------------------------------

    def reset(self, now_ns: int) -> str | None:
        """Release the brake (see the module docstring); return why it was on, or None."""
        if not self.joint.braked:
            return None
        why = self.joint.why
        self.joint.reset()
        self._clear_fifo()
        waiting = self.lockstep and self.waiting_since is not None
        if waiting and self.fifo_length:
            # The outstanding state took its entry when it was published: one less, or the
            # loop delay stays one tick longer for the rest of the run.
            self.fifo.popleft()
        # The first state after the reset: tick + 1 in lockstep (state `tick` is out already).
        self.reset_tick = self.tick + self.lockstep
        if waiting:
            self.waiting_since = now_ns
        elif not self.lockstep:
            self.armed_ns = None
        return why
