"""The named choices of the ROS parameters and the records, as :class:`str` enums.

Like :class:`~haptic_settle.records.verdict.Verdict`, a member compares, hashes, formats
and serializes (JSON, ROS string parameters) as its value, so a parameter or a record
holds the same string as before and a plain string read back compares equal to the
member (docs/CONTRACT.md, Parameters).
"""

import enum

__all__ = ['Choice', 'Clock', 'Mode', 'PlantKind']


class Choice(enum.StrEnum):
    """A str enum with the tuple of its values (for the one-line refusals)."""

    @classmethod
    def values(cls) -> tuple[str, ...]:
        """Return the values of the members, in their order."""
        return tuple(member.value for member in cls)


class Mode(Choice):
    """The experiment's schedule (its ``mode`` parameter)."""

    PROTOCOL = 'protocol'
    """The paper's staircase in ``K`` (Sect. VI.A)."""
    GRID = 'grid'
    """Every pair of the ``grid_K_list`` and ``grid_B_list``."""
    ADAPTIVE = 'adaptive'
    """The theory-guided search (:mod:`haptic_settle.experiment.adaptive`)."""


class Clock(Choice):
    """The joint driver's clock (its ``clock`` parameter)."""

    LOCKSTEP = 'lockstep'
    """The next state once the command of the last one is in (simulated time)."""
    REALTIME = 'realtime'
    """A wall-clock timer at the loop's rate."""


class PlantKind(Choice):
    """A plant model: the driver's ``plant_model`` and the analysis' named models."""

    RIGID = 'rigid'
    """The paper's rigid plant of eq. (1)."""
    FLEXIBLE = 'flexible'
    """Motor, elastic joint and link with an inner torque loop."""
    MUJOCO = 'mujoco'
    """One joint of a MuJoCo arm, the other joints braked (docs/mujoco.md)."""
