"""The verdict of a trial (docs/CONTRACT.md, The trials topic).

:class:`Verdict` is a :class:`str` enum: a member compares, hashes, formats and
serializes (JSON, the bag) as its value, so records written with it are byte-identical
to records written with the plain strings, and a record read back from a bag (plain
strings) compares equal to the members.
"""

import enum


class Verdict(enum.StrEnum):
    """How a trial ended.

    Attributes
    ----------
    SETTLED
        The step response stayed in the settling band for the hold window.
    UNSTABLE
        It diverged (deviation beyond ``divergence`` times the step) or did not settle
        within the trial window.
    STUCK
        It came to rest off its final value (static friction holds the joint): still for
        the hold window, further than the rest tolerance from where the loop's own
        equilibrium is.  Inside the band it has a ``C*``, outside none.
    SAFETY_STOP
        The driver braked, the joint did not come to rest, or the excitation never
        reached the wall.
    REFUSED
        The loop refused the trial's gains (or another parameter of the trial), or the
        response was degenerate (its step far from ``tau0/K``) at every attempt.
    DISTURBED
        At every attempt the loop applied some command at another than the nominal delay
        (the per-tick timing audit, :mod:`haptic_settle.loop.timing_audit`).
    INCOMPLETE
        At every attempt joint states or wall commands of the trial window were missing
        from the record.
    """

    SETTLED = 'settled'
    UNSTABLE = 'unstable'
    STUCK = 'stuck'
    SAFETY_STOP = 'safety_stop'
    REFUSED = 'refused'
    DISTURBED = 'disturbed'
    INCOMPLETE = 'incomplete'

    @property
    def stable(self) -> bool:
        """Whether the trial counts as stable: ``settled`` and ``stuck`` do.

        A stuck response came to rest after the step instead of diverging: friction is
        part of the plant, and for this step the loop with it is stable (it holds the
        joint only where the wall's spring pulls by less than the friction torque, within
        ``coulomb_friction / tau0`` of the step around the final value).  The schedules
        go on up the stiffness column of a damping only after a stable trial; the
        analysis counts both in the stability boundary.  Only a settled response is the
        loop's own motion as the linear theory has it (its ``C*`` tests the theory).
        """
        return self in (Verdict.SETTLED, Verdict.STUCK)

    @property
    def unjudged(self) -> bool:
        """Whether the trial was never judged (disturbed or incomplete at every attempt).

        The loop did not run it as specified, or the record does not hold it whole.
        Nothing is known of its gains: a schedule goes on as if it had not been run (a
        stiffness column goes on past it; the adaptive search may try the pair again).
        """
        return self in UNJUDGED

    @property
    def is_evidence(self) -> bool:
        """Whether the verdict says something about the plant.

        A refusal does not, nor an :attr:`unjudged` trial.
        """
        return self is not Verdict.REFUSED and not self.unjudged

    @classmethod
    def parse(cls, value: str) -> 'Verdict':
        """Return the member of ``value``.

        Raises
        ------
        ValueError
            ``value`` is no verdict (the message lists the verdicts).
        """
        try:
            return cls(value)
        except ValueError:
            expected = tuple(member.value for member in cls)
            raise ValueError(f'unknown verdict {value!r} (expected one of {expected})') from None


UNJUDGED = frozenset((Verdict.DISTURBED, Verdict.INCOMPLETE))
"""The verdicts of trials never judged (:attr:`Verdict.unjudged`); plain strings match too."""
