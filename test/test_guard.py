"""The theory guard on live gains (haptic_settle.loop.guard), against the theory itself.

Plain pytest, no ROS.  Each refusal and acceptance is checked against an independent
computation: the closed-loop poles as eigenvalues (not the Schur-Cohn test the guard
uses), the stability region's D-decomposition (Fig. 3), the passivity criterion
evaluated from the wall's transfer function on a dense frequency grid.
"""

from haptic_settle.cli.bringup import loop_parameters
from haptic_settle.loop.guard import (
    Guard,
    guard_from_parameters,
    GUARD_PARAMETERS,
    GuardedLoop,
    SIDE_POINTS,
)
from haptic_settle.theory import general
from haptic_settle.theory.passivity import passive_limit
from haptic_settle.theory.plants import (
    config_file,
    FlexiblePlant,
    PACKAGE_CONFIG,
    read_plant_file,
    RigidPlant,
)
from haptic_settle.theory.stability import closed_loop_poles, stability_region
import numpy as np
import pytest
from test_theory_passivity import criterion

INERTIA, PERIOD, INTRINSIC = 0.19, 1e-3, 2
PLANT = RigidPlant(INERTIA)


def pole_radius(stiffness, damping, delay):
    """Largest closed-loop pole radius of the rigid loop (eigenvalues, Sect. III)."""
    alpha = np.asarray(stiffness) * PERIOD ** 2 / INERTIA
    beta = np.asarray(damping) * PERIOD / INERTIA
    return np.abs(closed_loop_poles(alpha, beta, delay)).max(axis=-1)


def region_tip(delay):
    """``(K_max, B at K_max)`` of the rigid loop's stable region (D-decomposition)."""
    region = stability_region(delay)
    return (region.alpha_max * INERTIA / PERIOD ** 2,
            region.beta_at_alpha_max * INERTIA / PERIOD)


@pytest.mark.parametrize('added', [0, 3, 6])
def test_a_gain_just_outside_the_stable_region_is_refused_and_one_just_inside_accepted(added):
    """Done when: unstable at the configured delay refused, just inside accepted."""
    delay = INTRINSIC + added
    guard = Guard('stable', PLANT, PERIOD, INTRINSIC, margin=0.0)
    k_max, b_at = region_tip(delay)
    outside, inside = 1.001 * k_max, 0.999 * k_max
    assert pole_radius(outside, b_at, delay) > 1.0 > pole_radius(inside, b_at, delay)
    reason = guard.reason(outside, b_at, added)
    assert reason is not None and 'is outside the stable region' in reason
    assert f'd = {delay} ticks (intrinsic {INTRINSIC} + delay_ticks {added})' in reason
    stated = float(reason.split(' is ')[-1].split(' Nm/rad')[0])
    assert stated == pytest.approx(k_max, rel=1e-4)       # K_max at that B, as Fig. 4 has it
    assert guard.reason(inside, b_at, added) is None
    assert '\n' not in reason


def test_the_margin_keeps_every_pair_within_it_stable():
    """Every accepted pair has a stable rectangle of +-10 % in both gains (eigenvalues)."""
    guard = Guard('stable', PLANT, PERIOD, INTRINSIC, margin=0.1)
    k_max, _ = region_tip(INTRINSIC)
    b_max = stability_region(INTRINSIC).bounding_box[3] * INERTIA / PERIOD
    rng = np.random.default_rng(7)
    pairs = np.column_stack([rng.uniform(0.01, 1.0, 300) * k_max,
                             rng.uniform(0.01, 1.0, 300) * b_max])
    u = np.linspace(-1.0, 1.0, 21)
    accepted = margin_only = 0
    for stiffness, damping in pairs:
        grid_k, grid_b = np.meshgrid(stiffness * (1 + 0.1 * u), damping * (1 + 0.1 * u))
        all_stable = (pole_radius(grid_k, grid_b, INTRINSIC) < 1.0).all()
        if guard.reason(stiffness, damping, 0) is None:
            accepted += 1
            assert all_stable, (stiffness, damping)
        elif pole_radius(stiffness, damping, INTRINSIC) < 1.0:
            margin_only += 1                   # stable itself, but too near the boundary
    assert accepted > 30 and margin_only > 10, (accepted, margin_only)
    # Just within the margin of the tip: stable, accepted without a margin, refused with one.
    k_max, b_at = region_tip(INTRINSIC)
    near = guard.reason(0.95 * k_max, b_at, 0)
    assert 'within 10% of the boundary of the stable region (guard_margin 0.1)' in near
    assert Guard('stable', PLANT, PERIOD, INTRINSIC, margin=0.0).reason(
        0.95 * k_max, b_at, 0) is None
    assert SIDE_POINTS >= 2


def test_the_delay_in_force_decides():
    """The same gains: accepted at the intrinsic delay, refused 6 ticks later (d = 8)."""
    guard = Guard('stable', PLANT, PERIOD, INTRINSIC)
    assert pole_radius(2000.0, 20.0, INTRINSIC) < 1.0 < pole_radius(2000.0, 20.0, 8)
    assert guard.reason(2000.0, 20.0, 0) is None
    assert 'at d = 8 ticks (intrinsic 2 + delay_ticks 6) is outside' in guard.reason(
        2000.0, 20.0, 6)


def test_the_wall_off_is_always_accepted():
    guard = Guard('stable', PLANT, PERIOD, INTRINSIC)
    assert guard.reason(0.0, 0.0, 20) is None
    assert pole_radius(0.0, 5.0, INTRINSIC) >= 1.0 - 1e-12   # the free joint's pole at z = 1
    assert guard.reason(0.0, 5.0, 0) is not None


def test_the_passive_guard_is_the_colgate_schenkel_criterion():
    """Refused just beyond the passive K_max, accepted just inside; (P1) on 200000 points."""
    damping_b, delay = 2.0, INTRINSIC
    guard = Guard('passive', RigidPlant(INERTIA, damping_b), PERIOD, INTRINSIC, margin=0.0)
    limit = passive_limit(period=PERIOD, delay_samples=delay, physical_damping=damping_b)
    theta = np.linspace(0.0, np.pi, 200_001)[1:]

    def needed(stiffness, damping):           # b_min from H(z), not from the closed form
        return criterion(stiffness * PERIOD, damping, delay, theta).max()

    stiffness, damping = limit.K_max_passive, limit.B_at_K_max_passive
    assert needed(1.001 * stiffness, damping) > damping_b > needed(0.999 * stiffness, damping)
    reason = guard.reason(1.001 * stiffness, damping, 0)
    assert 'is outside the passive region' in reason
    assert guard.reason(0.999 * stiffness, damping, 0) is None
    stated = float(reason.split(' is ')[-1].split(' Nm/rad')[0])
    assert stated == pytest.approx(stiffness, rel=1e-4)
    with pytest.raises(ValueError, match='physical damping b > 0'):
        Guard('passive', PLANT, PERIOD, INTRINSIC)


def test_a_flexible_plant_file_is_guarded_by_its_own_region():
    """lwr_joint5_flexible.yaml: the region of the flexible plant (theory.general)."""
    guard = guard_from_parameters({'guard': 'stable', 'guard_margin': 0.0, 'period': PERIOD,
                                   'plant_file': 'lwr_joint5_flexible.yaml'})
    found = read_plant_file(config_file('lwr_joint5_flexible.yaml', 'plant_file'))
    assert isinstance(guard.plant, FlexiblePlant) and guard.plant == found.plant
    assert guard.intrinsic_delay_ticks == found.intrinsic_delay_ticks == 2
    loop = general.delayed_loop(found.plant, 2, PERIOD)
    region = general.loop_stability_region(loop)
    radius = np.abs(general.loop_poles(
        loop, [1.001 * region.K_max, 0.999 * region.K_max], region.B_at_K_max)).max(axis=-1)
    assert radius[0] > 1.0 > radius[1]
    assert guard.reason(1.001 * region.K_max, region.B_at_K_max, 0) is not None
    assert guard.reason(0.999 * region.K_max, region.B_at_K_max, 0) is None
    # The rigid theory of the same low-frequency inertia would let this pass: the robot's
    # smaller region (Sect. VI.C) is the flexible plant's.
    rigid = Guard('stable', RigidPlant(0.19), PERIOD, 2, margin=0.0)
    assert rigid.reason(1.2 * region.K_max, region.B_at_K_max, 0) is None
    assert guard.reason(1.2 * region.K_max, region.B_at_K_max, 0) is not None


def test_guard_parameters():
    base = {'guard': 'stable', 'guard_margin': 0.2, 'plant_file': '', 'inertia': 0.5,
            'plant_damping': 1.0, 'plant_stiffness': 3.0, 'intrinsic_delay_ticks': 4,
            'period': 0.002}
    guard = guard_from_parameters(base)
    assert guard == Guard('stable', RigidPlant(0.5, 1.0, 3.0), 0.002, 4, 0.2)
    assert guard_from_parameters({**base, 'guard': 'off'}) is None
    with pytest.raises(ValueError, match='guard must be one of off, stable, passive'):
        guard_from_parameters({**base, 'guard': 'stabel'})
    with pytest.raises(ValueError, match='period 0.001 s, the wall 0.002 s'):
        guard_from_parameters({**base, 'plant_file': 'lwr_joint5_flexible.yaml'})
    with pytest.raises(ValueError, match="plant_file 'nowhere.yaml' not found"):
        guard_from_parameters({**base, 'plant_file': 'nowhere.yaml'})
    with pytest.raises(ValueError, match='guard_margin must be in'):
        Guard('stable', PLANT, PERIOD, 2, margin=1.0)
    assert 'margin 0.2' in guard.describe() and 'intrinsic delay 4 ticks' in guard.describe()


def test_what_a_node_knows_decides_what_it_refuses():
    guard = Guard('stable', PLANT, PERIOD, INTRINSIC)
    wall = GuardedLoop(guard, 2000.0, 20.0, None, '/delay_injection')
    assert 'the loop delay is not known yet (no delay_ticks from /delay_injection)' in (
        wall.gains_refused(2000.0, 20.0))
    assert wall.violation() == wall.gains_refused(2000.0, 20.0)
    wall.delay_ticks = 0
    assert wall.gains_refused(2000.0, 20.0) is None and wall.violation() is None
    assert wall.gains_refused(20000.0, 20.0) is not None
    wall.delay_ticks = 6                          # learned: the loop in force is outside
    assert 'is outside the stable region' in wall.violation()
    delay = GuardedLoop(delay_ticks=0)             # the wall not known yet: refuses nothing
    assert delay.delay_refused(20) is None
    delay.guard, delay.stiffness, delay.damping = guard, 2000.0, 20.0
    assert delay.delay_refused(1) is None and delay.delay_refused(6) is not None
    assert GuardedLoop(None, 1e5, 1e3, 20).violation() is None       # guard off


def test_the_guarded_config_guards_the_robots_model_and_the_experiments_do_not():
    """config/lwr_joint5_guarded.yaml: what its comment says; the other configs: guard off."""
    defaults = {spec.name: spec.default for spec in GUARD_PARAMETERS}
    wall = {**defaults, 'period': PERIOD,
            **loop_parameters('lwr_joint5_guarded')['virtual_wall']}
    guard = guard_from_parameters(wall)
    assert (guard.mode, guard.margin, guard.intrinsic_delay_ticks) == ('stable', 0.5, 2)
    assert isinstance(guard.plant, FlexiblePlant)
    assert guard.reason(wall['stiffness'], wall['damping'], 0) is None

    def most_added(stiffness, damping):
        allowed = [ticks for ticks in range(7) if guard.reason(stiffness, damping, ticks) is None]
        assert allowed == list(range(len(allowed)))
        return allowed[-1]

    assert (most_added(2000.0, 20.0), most_added(1000.0, 15.0), most_added(500.0, 10.0)) == (
        0, 1, 3)
    for config in sorted(PACKAGE_CONFIG.glob('*.yaml')):
        if config.name != 'lwr_joint5_guarded.yaml':
            assert loop_parameters(config)['virtual_wall'].get('guard', 'off') == 'off', config
