"""Scoring tracker output.

* :mod:`polycepta.eval.metrics`: HOTA / CLEAR / Identity through TrackEval (``evaluate``,
  ``evaluate_tables``, ``EvalResult``).
* :mod:`polycepta.eval.report`: an ``EvalResult`` as a terminal table, CSV and JSON.

Nothing is imported here, so that importing a sibling module does not load TrackEval.
"""
