"""The paper's appearance-quality study (Table I, the learning ablations, cross-category
generalisation): trains its rows with the project's trainers and scores them on held-out
objects. A layer above ``train/`` and ``eval/``; nothing below imports it.

* :mod:`~polycepta.study.rows`: the methods (rows) and ``--rows`` selections;
* :mod:`~polycepta.study.metrics`: similarity percentiles, curves, co-present cosines;
* :mod:`~polycepta.study.table`: training and evaluating every row (``run_study``);
* :mod:`~polycepta.study.cross`: the seen/unseen class experiment;
* :mod:`~polycepta.study.report`, :mod:`~polycepta.study.plots`: tables and figures;
* :mod:`~polycepta.study.run`: ``polycepta study`` end to end.

Nothing is imported here, so that importing one module does not load the others.
"""
