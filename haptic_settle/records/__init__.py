"""The vocabulary that the theory, the loop, the experiment, the analysis and the figures share.

Plain data (numpy only), the lowest layer (it imports nothing of the package):

- :mod:`.verdict`: :class:`~.verdict.Verdict`, how a trial ended
  (docs/CONTRACT.md, The trials topic).
- :mod:`.choices`: the named choices of the parameters (:class:`~.choices.Mode`,
  :class:`~.choices.Clock`, :class:`~.choices.PlantKind`), str enums like the verdicts.
- :mod:`.timing`: :class:`~.timing.TrialTiming`, which command the joint applied at each
  tick of a trial.
- :mod:`.measurement`: :class:`~.measurement.TrialMeasurement`, what one trial says.
- :mod:`.plant`: :class:`~.plant.PlantEstimate` and :class:`~.plant.Spread`, the plant
  estimated from all trials.
- :mod:`.comparison`: :class:`~.comparison.DelayComparison`, one total delay against the
  theory (results.json's ``delays``).
"""
