"""Which changes of the loop's trial parameters the experiment did not make.

The experiment sets the wall's ``stiffness``, ``damping``, ``setpoint`` and the delay
node's ``delay_ticks`` (:data:`~haptic_settle.experiment.restore.FOUND`) for every trial;
any other participant on the domain can set them too (docs/threat_model.md).  Every
change a node makes is published on ``/parameter_events``; the experiment node hands
those of the two nodes to a :class:`ParameterWatch`, which tells its own changes from
the others:

- a changed value is the experiment's own if it equals a value the experiment sent that
  no event has shown yet (a request in flight or answered), or the value the parameter
  already had (a request sent again, or a change to the same value: nothing changed);
- any other changed value, and a node declaring its parameters anew (a restarted node
  runs its configuration's values, not the trial's), is foreign: the runner flags the
  attempt under way and runs it again (``Runner.on_foreign``);
- except a node's start: the events of its declarations and the answer to the
  experiment's read of its values travel apart, and may come after it (seen in a demo on
  a loaded machine).  A declaration of the value read, before any event of a change of
  that node, is its start.

A refused request leaves no event; its values are forgotten.  Pure logic, no rclpy.
"""

from collections import deque
from collections.abc import Mapping

from haptic_settle.experiment.restore import FOUND

__all__ = ['ParameterWatch']

_PENDING = 1000
"""Values sent per parameter that no event has shown yet, kept at most: seconds of trials.

Events can come seconds late, in a burst: a reliable reader gets a lost sample at the
writer's next heartbeat (3 s by default in Fast DDS) and the samples after it only then,
in order.  With 8 kept, an experiment on a loaded machine took the late events of its own
first four trials for foreign changes and stopped."""


class ParameterWatch:
    """Tell the experiment's own parameter changes from foreign ones (module docstring).

    Parameters
    ----------
    names : mapping
        The loop node (``WALL``, ``DELAY``) -> the names watched (default
        :data:`~haptic_settle.experiment.restore.FOUND`).
    """

    def __init__(self, names: Mapping[str, tuple] = FOUND):
        self.names = {node: tuple(watched) for node, watched in names.items()}
        self._pending = {(node, name): deque(maxlen=_PENDING)
                         for node, watched in self.names.items() for name in watched}
        self._values: dict = {}
        """(node, name) -> the value in force, as last seen (a read or an event)."""
        self._changed: set = set()
        """The nodes an event of a change of a watched value came from."""

    def found(self, node: str, values: Mapping) -> None:
        """Take the values read from ``node`` (the values in force)."""
        for name, value in values.items():
            if (node, name) in self._pending:
                self._values[node, name] = value

    def sent(self, node: str, values: Mapping) -> None:
        """Take a request of the experiment to ``node``: its values are its own."""
        for name, value in values.items():
            if (node, name) in self._pending:
                self._pending[node, name].append(value)

    def refused(self, node: str, values: Mapping) -> None:
        """Take a refused request: no event will show its values."""
        for name, value in values.items():
            pending = self._pending.get((node, name))
            if pending is not None and value in pending:
                pending.remove(value)

    def event(self, node: str, target: str, changed: Mapping, declared: Mapping = None
              ) -> str:
        """Take a parameter event of ``node`` (named ``target``); return why it is foreign.

        ``changed``: its ``changed_parameters``, ``declared`` its ``new_parameters`` (name
        -> value; names not watched are ignored).  Returns ``''`` for the experiment's
        own changes, else one line naming the change.
        """
        foreign = []
        restarted = ''
        for name, value in (declared or {}).items():
            key = (node, name)
            if key not in self._pending:
                continue
            starting = node not in self._changed and self._values.get(key) == value
            self._values[key] = value
            if not starting:
                foreign.append(f'{name} declared anew as {value!r}')
                restarted = ' (restarted)'
        for name, value in changed.items():
            key = (node, name)
            if key not in self._pending:
                continue
            self._changed.add(node)
            pending = self._pending[key]
            if value in pending:
                while pending and pending.popleft() != value:
                    pass                  # older values sent: superseded by this one
            elif key not in self._values or self._values[key] != value:
                foreign.append(f'{name} set to {value!r}')
            self._values[key] = value
        if not foreign:
            return ''
        return (f'{target}{restarted}: {", ".join(foreign)}, not by the experiment (another '
                'participant changed the loop)')
