"""The trial vocabulary that the experiment, the analysis and the figures share.

Plain data (numpy only), below every layer that reads it:

- :mod:`.verdict`: :class:`~.verdict.Verdict`, how a trial ended
  (docs/CONTRACT.md, The trials topic).
- :mod:`.timing`: :class:`~.timing.TrialTiming`, which command the joint applied at each
  tick of a trial.
- :mod:`.measurement`: :class:`~.measurement.TrialMeasurement`, what one trial says.
- :mod:`.plant`: :class:`~.plant.PlantEstimate` and :class:`~.plant.Spread`, the plant
  estimated from all trials.
- :mod:`.comparison`: :class:`~.comparison.DelayComparison`, one total delay against the
  theory (results.json's ``delays``).
"""
