"""The theory guard on the wall's live gains: refuse a ``(K, B, d)`` outside the region.

A guarded wall (parameter ``guard``: ``stable`` or ``passive``; ``off`` by default, the
experiment's protocol explores unstable gains on purpose) refuses a change of its
``stiffness`` or ``damping``, and the delay node a change of its ``delay_ticks``, when
the resulting loop would leave the theory's region for the wall's plant, less a margin:

- ``stable``: every closed-loop pole strictly inside the unit circle (Sect. III; the
  exact sampled model of any plant, rigid or flexible, :func:`.theory.general.loop_is_stable`,
  which for the rigid plant is :func:`.theory.stability.is_stable`);
- ``passive``: the Colgate-Schenkel criterion with the delay, ``b >= b_min(K, B, d)``
  (:func:`.theory.passivity.is_passive`, docs/passivity.md); it needs the rigid plant's
  physical damping ``b > 0`` (without it only zero gains are passive).

The loop delay is ``d = intrinsic_delay_ticks + delay_ticks`` (docs/CONTRACT.md, Stamps):
the wall's own configuration and the delay node's parameter in force, never a value a
caller supplies.

Margin (``guard_margin`` ``m``, relative): a pair ``(K, B)`` passes only if every pair
``(K (1 + m u), B (1 + m v))``, ``|u|, |v| <= 1``, lies in the region, i.e. every pair
within ``+-m`` of both gains: the rectangle's border (:data:`SIDE_POINTS` points per
side, the corners among them) and its centre are checked.  The passive region is convex,
so its corners decide exactly; the stable region of Fig. 3 has slices along ``K`` and
``B`` that are intervals, for which the corners decide too, and the points between them
check it.  ``m = 0.1`` keeps 10 % of both gains from the boundary; a zero gain has no
margin (``0 (1 + m u) = 0``).

The wall off, ``K = B = 0`` (no torque but the excitation: the joint as without the
wall), is always accepted: the stable region excludes it only by the free joint's pole
at ``z = 1`` (``alpha > -gamma``).

A refusal is one line with ``K_max`` at that ``B`` (the region's largest stiffness at
the damping asked for, at the delay in force: a scan along ``K`` refined by
multisection).  :class:`GuardedLoop` is what one node of the loop knows of the other:
the wall learns the delay node's ``delay_ticks``, the delay node the wall's guard, plant
and gains (``haptic_settle.nodes``: in one process directly, else through their
parameter services and ``/parameter_events``).  Pure Python and numpy, no rclpy.
"""

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
import math

from haptic_settle.records.parameters import ParameterSpec
from haptic_settle.theory import general
from haptic_settle.theory.passivity import is_passive, passive_limit
from haptic_settle.theory.plants import (
    config_file,
    Plant,
    PLANT_PARAMETERS,
    read_plant_file,
    RigidPlant,
)
import numpy as np

__all__ = ['GUARDS', 'GUARD_PARAMETERS', 'SIDE_POINTS', 'WALL_GUARD_NAMES', 'Guard',
           'GuardedLoop', 'guard_from_parameters']

GUARDS = ('off', 'stable', 'passive')
"""Values of the wall's ``guard`` parameter."""
SIDE_POINTS = 16
"""Points per side of the margin's rectangle checked (corners included)."""
#: The scan for ``K_max`` at a damping: points over ``(0, K upper]``, log-spaced over
#: ``_SCAN_DECADES`` (6 % apart), then rounds and points of the multisection that refines
#: the top of the region's slice.
_SCAN_POINTS = 512
_SCAN_DECADES = 12
_SECTION_ROUNDS = 4
_SECTION_POINTS = 32
#: The stable scan ends at ``alpha = K T^2 / I`` (Table I, the low-frequency inertia) of
#: this: far beyond any region (the rigid plant's largest, at d = 0, is 0.69), computed
#: with no region (a D-decomposition costs tens of ms in the loop's executor).
_ALPHA_SCAN_MAX = 100.0
#: The passive scan ends at this many times the passive ``K_max`` (a closed form).
_SCAN_HEADROOM = 1.01

_PLANT = {spec.name: spec for spec in PLANT_PARAMETERS}
_P = ParameterSpec
#: The wall's guard parameters, all read-only.
GUARD_PARAMETERS = (
    _P('guard', 'off', 'off | stable | passive: refuse gains and delays outside the theory '
       "region for the wall's plant"),
    _P('guard_margin', 0.1, 'relative: every pair within +- this of both gains must lie in the '
       'region', 0.0, 0.99),
    _P('plant_file', '', "the guard's plant, period and intrinsic delay from a joint-driver "
       "parameters YAML (relative: in the config share; '': the parameters below)"),
    _P('inertia', _PLANT['inertia'].default, "the guard's plant: inertia I, kg m^2",
       _PLANT['inertia'].low, _PLANT['inertia'].high),
    _P('plant_damping', _PLANT['damping'].default, "the guard's plant: physical damping b, "
       'Nms/rad', _PLANT['damping'].low, _PLANT['damping'].high),
    _P('plant_stiffness', _PLANT['stiffness'].default, "the guard's plant: physical stiffness "
       'k, Nm/rad', _PLANT['stiffness'].low, _PLANT['stiffness'].high),
    _P('intrinsic_delay_ticks', 0, "the robot's own loop delay, ticks", 0, 1000),
    _P('delay_node', 'delay_injection', 'the delay node whose delay_ticks adds to the loop '
       "delay ('': none)"),
)
WALL_GUARD_NAMES = ('guard', 'guard_margin', 'plant_file', 'inertia', 'plant_damping',
                    'plant_stiffness', 'intrinsic_delay_ticks', 'period')
"""The wall's parameters that make its :class:`Guard` (:func:`guard_from_parameters`)."""


@lru_cache(maxsize=256)
def _loop(plant: Plant, period: float, delay: int) -> general.DelayedLoop:
    """Return the delayed loop of ``plant`` at ``delay`` ticks (cached: one per delay)."""
    return general.delayed_loop(plant, delay, period)


def _unit_rectangle() -> tuple[np.ndarray, np.ndarray]:
    """Return ``(u, v)`` of the border of ``[-1, 1]^2`` (counter-clockwise) and its centre."""
    side = np.linspace(-1.0, 1.0, SIDE_POINTS)
    ones = np.ones_like(side)
    return (np.concatenate([side, ones, side[::-1], -ones, [0.0]]),
            np.concatenate([-ones, side, ones, side[::-1], [0.0]]))


_U, _V = _unit_rectangle()


def _rectangle(stiffness: float, damping: float, margin: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Return the gains of the margin's rectangle: its border and its centre (module doc)."""
    return stiffness * (1.0 + margin * _U), damping * (1.0 + margin * _V)


@dataclass(frozen=True)
class Guard:
    """The theory region a guarded wall keeps its gains in (module docstring).

    Attributes
    ----------
    mode : str
        ``stable`` or ``passive``.
    plant : RigidPlant or FlexiblePlant
        The wall's plant (:mod:`haptic_settle.theory.plants`).
    period : float
        Sampling period ``T``, s.
    intrinsic_delay_ticks : int
        The robot's own loop delay, ticks; the loop delay is this plus ``delay_ticks``.
    margin : float
        ``guard_margin``, relative, in ``[0, 1)``.
    source : str
        Where the plant comes from (the start line), e.g. a plant file.

    Raises
    ------
    ValueError
        One line: an unknown mode, a margin out of range, ``passive`` without a rigid
        plant with physical damping ``b > 0``.
    """

    mode: str
    plant: Plant
    period: float
    intrinsic_delay_ticks: int = 0
    margin: float = 0.1
    source: str = 'the wall parameters'

    def __post_init__(self):
        if self.mode not in GUARDS[1:]:
            raise ValueError(f'guard must be one of {", ".join(GUARDS)}, got {self.mode!r}')
        if not (isinstance(self.margin, (int, float)) and 0.0 <= self.margin < 1.0):
            raise ValueError(f'guard_margin must be in [0, 1), got {self.margin!r}')
        if isinstance(self.intrinsic_delay_ticks, bool) or not isinstance(
                self.intrinsic_delay_ticks, int) or self.intrinsic_delay_ticks < 0:
            raise ValueError(f'intrinsic_delay_ticks must be an integer >= 0, got '
                             f'{self.intrinsic_delay_ticks!r}')
        if self.mode == 'passive' and not (isinstance(self.plant, RigidPlant)
                                           and self.plant.damping > 0.0):
            raise ValueError('guard passive needs a rigid plant with physical damping b > 0 '
                             '(docs/passivity.md: without it only zero gains are passive), '
                             f'got {self.plant}')
        _loop(self.plant, self.period, self.intrinsic_delay_ticks)  # the plant samples

    @property
    def region(self) -> str:
        """``'stable region'`` or ``'passive region'``."""
        return f'{self.mode} region'

    def describe(self) -> str:
        """Return the guard in a few words (the wall's start line)."""
        return (f'guard {self.mode}: the {self.region} of the {self.plant} from '
                f'{self.source}, T = {self.period:g} s, intrinsic delay '
                f'{self.intrinsic_delay_ticks} ticks, margin {self.margin:g}')

    def inside(self, stiffness, damping, delay_ticks: int) -> np.ndarray:
        """Whether each gain pair lies in the region at ``delay_ticks`` added (no margin).

        Parameters
        ----------
        stiffness, damping : array_like
            ``K`` (Nm/rad) and ``B`` (Nms/rad), broadcast together.
        delay_ticks : int
            The delay node's ``delay_ticks``; ``d`` adds the intrinsic delay.

        Returns
        -------
        ndarray of bool
        """
        delay = self.intrinsic_delay_ticks + delay_ticks
        stiffness, damping = np.broadcast_arrays(np.asarray(stiffness, dtype=float),
                                                 np.asarray(damping, dtype=float))
        if self.mode == 'passive':
            return is_passive(stiffness * self.period, damping, delay,
                              delta=self.plant.damping)
        return general.loop_is_stable(_loop(self.plant, self.period, delay), stiffness, damping)

    def reason(self, stiffness: float, damping: float, delay_ticks: int) -> str | None:
        """Return why ``(K, B)`` at ``delay_ticks`` is refused (one line), or None.

        The margin's rectangle must lie in the region (module docstring); ``K = B = 0``
        (the wall off) always passes.
        """
        if stiffness == 0.0 and damping == 0.0:
            return None
        gains = _rectangle(stiffness, damping, self.margin)
        inside = self.inside(*gains, delay_ticks)
        if inside.all():
            return None
        where = (f'is outside the {self.region}' if not inside[-1] else
                 f'is within {self.margin:.0%} of the boundary of the {self.region} '
                 f'(guard_margin {self.margin:g})')
        delay = self.intrinsic_delay_ticks + delay_ticks
        top = self.stiffness_max(damping, delay_ticks)
        limit = (f'K_max at B = {damping:g} Nms/rad is {top:.6g} Nm/rad' if top is not None
                 else f'no stiffness lies in the {self.region} at B = {damping:g} Nms/rad')
        return (f'guard {self.mode}: K {stiffness:g} Nm/rad, B {damping:g} Nms/rad at d = '
                f'{delay} ticks (intrinsic {self.intrinsic_delay_ticks} + delay_ticks '
                f'{delay_ticks}) {where}; {limit} (d = {delay})')

    def stiffness_max(self, damping: float, delay_ticks: int) -> float | None:
        """Return ``K_max`` at ``damping``: the region's largest stiffness there (no margin).

        None if no stiffness lies in the region at that damping.  A log-spaced scan over
        ``K`` (stable: up to ``alpha = 100``; passive: the passive ``K_max``), then a
        multisection of the top of the highest run inside (to ``32^-4`` of a scan step).
        Cached: a refusal repeated costs no scan.
        """
        return _stiffness_max(self, float(damping), int(delay_ticks))

    def _scan(self, damping: float, delay_ticks: int) -> float | None:
        """:meth:`stiffness_max`, computed."""
        grid = self._scan_top(delay_ticks) * np.logspace(-_SCAN_DECADES, 0.0, _SCAN_POINTS)
        inside = self.inside(grid, damping, delay_ticks)
        if not inside.any():
            return None
        top = int(np.flatnonzero(inside)[-1])
        if top == len(grid) - 1:
            return float(grid[top])
        low, high = grid[top], grid[top + 1]
        for _ in range(_SECTION_ROUNDS):
            points = np.linspace(low, high, _SECTION_POINTS)
            flags = self.inside(points, damping, delay_ticks)
            last = int(np.flatnonzero(flags)[-1]) if flags.any() else 0
            low, high = points[last], points[min(last + 1, len(points) - 1)]
        return float(low)

    def _scan_top(self, delay_ticks: int) -> float:
        """Return the stiffness the scan for ``K_max`` ends at, Nm/rad."""
        if self.mode == 'passive':
            delay = self.intrinsic_delay_ticks + delay_ticks
            return _SCAN_HEADROOM * passive_limit(
                period=self.period, delay_samples=delay,
                physical_damping=self.plant.damping).K_max_passive
        return _ALPHA_SCAN_MAX * self.plant.low_frequency_inertia / self.period ** 2


@lru_cache(maxsize=1024)
def _stiffness_max(guard: Guard, damping: float, delay_ticks: int) -> float | None:
    """:meth:`Guard.stiffness_max`, cached."""
    return guard._scan(damping, delay_ticks)


def guard_from_parameters(values: Mapping[str, object]) -> Guard | None:
    """Return the guard a wall's parameters describe (:data:`WALL_GUARD_NAMES`), or None (off).

    With a ``plant_file`` the plant, its period and intrinsic delay are the file's
    (:func:`~haptic_settle.theory.plants.read_plant_file`; a relative path is looked up in
    the package's config share) and the wall's ``period`` must equal the file's; else the
    rigid plant of ``inertia``, ``plant_damping``, ``plant_stiffness`` with the wall's
    ``period`` and ``intrinsic_delay_ticks``.

    Raises
    ------
    ValueError
        One line: a plant file that cannot be read or disagrees on the period, a bad value.
    """
    mode = values['guard']
    if mode == 'off':
        return None
    if mode not in GUARDS:
        raise ValueError(f'guard must be one of {", ".join(GUARDS)}, got {mode!r}')
    period = float(values['period'])
    if values['plant_file']:
        found = read_plant_file(config_file(values['plant_file'], 'plant_file'))
        if not math.isclose(found.period, period, rel_tol=1e-12):
            raise ValueError(f"plant_file {values['plant_file']!r} has period {found.period:g} "
                             f's, the wall {period:g} s')
        return Guard(mode, found.plant, period, found.intrinsic_delay_ticks,
                     float(values['guard_margin']), f"plant file {values['plant_file']}")
    plant = RigidPlant(values['inertia'], values['plant_damping'], values['plant_stiffness'])
    return Guard(mode, plant, period, int(values['intrinsic_delay_ticks']),
                 float(values['guard_margin']))


@dataclass
class GuardedLoop:
    """What a node of the loop knows of the guard, the wall's gains and the added delay.

    The wall holds one with its own guard and gains and learns ``delay_ticks``; the delay
    node holds one with its own ``delay_ticks`` and learns the wall's guard and gains; in
    one process they share one.  A value not known yet is None.

    Attributes
    ----------
    guard : Guard or None
        None: no guard (``off``, or the wall's not known).
    stiffness, damping : float or None
        The wall's gains in force, Nm/rad and Nms/rad.
    delay_ticks : int or None
        The delay node's ``delay_ticks`` in force.
    delay_source : str
        Where ``delay_ticks`` comes from (the messages).
    """

    guard: Guard | None = None
    stiffness: float | None = None
    damping: float | None = None
    delay_ticks: int | None = None
    delay_source: str = 'the delay node'

    def gains_refused(self, stiffness: float, damping: float) -> str | None:
        """Return why the wall must refuse the gains ``(K, B)`` (one line), or None."""
        if self.guard is None:
            return None
        if self.delay_ticks is None:
            return (f'guard {self.guard.mode}: the loop delay is not known yet '
                    f'(no delay_ticks from {self.delay_source})')
        return self.guard.reason(stiffness, damping, self.delay_ticks)

    def delay_refused(self, delay_ticks: int) -> str | None:
        """Return why the delay node must refuse ``delay_ticks`` (one line), or None.

        Without a known guard or gains nothing is refused here: the wall checks the
        delay it learns (:meth:`violation`).
        """
        if self.guard is None or self.stiffness is None or self.damping is None:
            return None
        return self.guard.reason(self.stiffness, self.damping, delay_ticks)

    def violation(self) -> str | None:
        """Return why the loop in force is outside the guard (the wall must not answer)."""
        if self.guard is None or self.stiffness is None or self.damping is None:
            return None
        return self.gains_refused(self.stiffness, self.damping)
