"""Fields read straight from serialized (CDR) messages, without deserializing them.

The loop's raw subscriptions (``raw=True``) get the message as CDR bytes; the reads of
one message are those of :mod:`haptic_settle.bag.cdr` (the layouts, shared with the
analysis' reader): :func:`raw_stamp_ns`, :func:`joint_state_fields`,
:func:`joint_state_names`, :func:`joint_state_picked` (a joint picked by name, and its
values, in one walk over the message), :func:`float64_array`.  Here: :class:`NamedJoint`,
which picks the joint of a node's ``joint_name`` parameter out of the states.
"""

from haptic_settle.bag.cdr import (
    float64_array,
    joint_state_fields,
    joint_state_names,
    joint_state_picked,
    raw_stamp_ns,
)

__all__ = ['NamedJoint', 'float64_array', 'joint_state_fields', 'joint_state_names',
           'joint_state_picked', 'raw_stamp_ns']


class NamedJoint:
    """Reads one joint, picked by name, out of serialized JointStates.

    ``joint_name`` ``''`` takes the only joint of the states; several joints and no
    name is refused (as is a name that is not in the states), since which one moves
    cannot be told.  The index is looked up again whenever the ``name`` list changes.

    Parameters
    ----------
    joint_name : str
        The joint to read (``''``: the only one).
    """

    def __init__(self, joint_name: str = '') -> None:
        self.joint_name = joint_name
        self._names: list | None = None
        self._index: int | None = None
        self._why = ''

    def fields(self, raw: bytes) -> tuple[int, float, float, float]:
        """Return stamp (ns), position (rad), velocity (rad/s), effort (Nm) of the joint.

        Raises
        ------
        ValueError
            The joint cannot be picked from this state (one line: why, and the joints).
        """
        return joint_state_picked(raw, self._index_of)

    def _index_of(self, names: list[bytes]) -> int:
        """Return the joint's index in the raw ``names`` (looked up again when they change)."""
        if names != self._names:
            self._names = names
            self._index, self._why = self._pick([n.decode('utf-8', 'replace') for n in names])
        if self._index is None:
            raise ValueError(self._why)
        return self._index

    def _pick(self, names: list[str]) -> tuple[int | None, str]:
        """Return the index of the joint in ``names`` (None: refused) and why refused."""
        if self.joint_name:
            if self.joint_name in names:
                return names.index(self.joint_name), ''
            return None, f'joint_name {self.joint_name!r} is not in joint_states {names}'
        if len(names) > 1:
            return None, (f'joint_states has {len(names)} joints {names} and joint_name is '
                          "'': set joint_name to the one the wall renders on")
        return 0, ''
