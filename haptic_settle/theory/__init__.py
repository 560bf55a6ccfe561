"""The paper's theory in numpy/scipy (no rclpy, no matplotlib).

Modules: :mod:`normalization` (Table I, eqs. (2)-(3)), :mod:`plant` (exact ZOH),
:mod:`response` (exact hybrid step response), :mod:`settling` (costs C and C*,
eq. (4)), :mod:`stability` (poles, stability region, Figs. 3-4), :mod:`costmap`
(Fig. 5), :mod:`optimum` (Table II, Fig. 6), :mod:`rule` (eqs. (6)-(8), Fig. 7) and
:mod:`design` (eq. (5)); :mod:`plants` (rigid and flexible plant descriptions, plant
files, exact sampled models) and :mod:`general` (region, ``C*`` and optimum of any
sampled plant).
"""
