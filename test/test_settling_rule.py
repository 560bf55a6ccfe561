"""A model predicts a trial's verdict by the rule the runner judges it by (docs/models.md).

The runner's ``settled`` needs ``hold_ticks`` samples in the band *and* ``hold_fraction`` of
the settling time within ``trial_ticks``: pairs at the edge of the stable region, whose
``C*`` is near the window, are ``unstable`` ("not settled within") although stable.
"""

import math

from haptic_settle.analysis import analyze_bag
from haptic_settle.analysis.compare import SettlingRule
from haptic_settle.experiment.parameters import defaults
from haptic_settle.records.verdict import Verdict
from haptic_settle.theory.costmap import settling_costs
from sim_loop import INERTIA, PERIOD, record

#: (K, B) at d = 2 on the mock: the adaptive demo's optimum (C* 15), and two pairs at the
#: region's edge (C* 2856 and 2430 samples: they fit the 3000-sample window with hold_ticks
#: 50, not with hold_fraction 0.25 of their settling time). The demo's protocol met both.
PAIRS = [(3751.13, 39.0501), (3520.0, 10.0), (5120.0, 15.0)]


def cost(stiffness, damping):
    return float(settling_costs(stiffness * PERIOD ** 2 / INERTIA, damping * PERIOD / INERTIA,
                                2, discrete=True))


def test_the_rule_is_the_runners():
    config = defaults()
    rule = SettlingRule.of(config)
    assert (rule.hold_ticks, rule.trial_ticks, rule.hold_fraction) == (
        config['hold_ticks'], config['trial_ticks'], config['hold_fraction'])
    edge = config['trial_ticks'] / (1 + config['hold_fraction'])        # 2400 samples
    assert list(rule.settles([15.0, edge, edge + 1, math.inf], [0] * 4, [True] * 4)) == [
        True, True, False, False]


def test_edge_pairs_are_predicted_as_judged(tmp_path):
    assert [cost(k, b) for k, b in PAIRS] == [15.0, 2856.0, 2430.0]
    path = tmp_path / 'bag'
    results = record(path, {'mode': 'grid', 'grid_K_list': sorted({k for k, _ in PAIRS}),
                            'grid_B_list': sorted({b for _, b in PAIRS}),
                            'park_stiffness': 300.0, 'park_damping': 15.0})
    verdicts = {(r.K, r.B): r.verdict for r in results if not r.repeated}
    assert [verdicts[pair] for pair in PAIRS] == [Verdict.SETTLED, Verdict.UNSTABLE,
                                                  Verdict.UNSTABLE]
    analyzed = analyze_bag(path, figures=False)
    assert len(analyzed['trials']) == len(verdicts)
    for trial in analyzed['trials']:
        assert trial['predicted_settled'] == (trial['verdict'] == 'settled'), trial
