"""Offline and online analysis of the step-excitation experiment (paper Sect. VI).

Python API (no rclpy):

- :func:`analyze_bag` ``(path, out_dir=None, threshold=None, *, figures=True,
  topics=None, joint=None, progress=None) -> dict`` -- analyze one bag (MCAP or
  sqlite3, as written by the experiment or by ``ros2 bag record``); with ``out_dir``
  it writes ``results.json``, ``report.md`` and the PNG figures (Figs. 8, 9, 10).
  The returned dict is the content of ``results.json`` (docs/CONTRACT.md,
  Analysis results): ``plant`` (``delay_ticks``, ``inertia``, ``damping``,
  ``coulomb_friction``, ``delta`` and their spreads), ``selected_model`` and ``models``
  (which plant models the comparisons use,
  docs/models.md), ``delays`` (one entry per total delay: ``total_delay_ticks``,
  ``trials``, ``stable_trials``, ``Cstar_opt``, ``K_opt``, ``B_opt``, the estimated
  rigid model's ``theory_*``, and ``models``: the experiment against each model),
  ``trials`` (one entry per trial, with the energy observer), ``problems`` (what was
  wrong with the bag, one sentence each) and ``figures`` (name -> PNG file in
  ``out_dir``). Raises :class:`BagError` (a ``ValueError``) when nothing could be
  analyzed.

Modules: :mod:`.trials`
(segmentation), :mod:`.measure` (per-trial C*, delays, momentum balance),
:mod:`.estimate` (plant), :mod:`.identify` (rigid and flexible fits), :mod:`.models`
(which model a comparison uses), :mod:`.compare` (experiment against the models per
delay), :mod:`.energy` and :mod:`.observer` (the energy observer of every trial),
:mod:`.report`, :mod:`.pipeline`.
"""

from haptic_settle.bag import BagError

__all__ = ['BagError', 'analyze_bag']


def __getattr__(name: str):
    """Import :func:`analyze_bag` on first use (the reader alone needs no theory stack)."""
    if name == 'analyze_bag':
        from haptic_settle.analysis.pipeline import analyze_bag
        return analyze_bag
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
