"""Every figure, drawn with matplotlib's object API (Agg, no pyplot).

- :mod:`.theory`: Figs. 3, 4, 5, 6, 7a and 7b from :mod:`haptic_settle.theory`.
- :mod:`.experiment`: Figs. 8, 9 and 10 from an analyzed bag, against the theory.
"""
