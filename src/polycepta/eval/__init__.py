"""Scoring tracker output.

* :mod:`polycepta.eval.metrics`: HOTA / CLEAR / Identity through TrackEval (``evaluate``,
  ``evaluate_tables``): strict reading of every file, protocols, result-set names;
* :mod:`polycepta.eval.trackeval_run`: TrackEval's folder layout, its quiet run, collecting;
* :mod:`polycepta.eval.results`: ``EvalResult`` and the reported columns (no TrackEval);
* :mod:`polycepta.eval.report`: an ``EvalResult`` as a terminal table, CSV and JSON.

Nothing is imported here, so that importing a sibling module does not load TrackEval.
"""
