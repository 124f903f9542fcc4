"""Many independent tasks (one video, one sequence, one grid point, one study row) run in
this process or on Ray workers, each worker loading what the tasks share once.

Modules:
    engine    the pool: serial in this process, or Ray actors (local or a cluster)
    ledger    what finished with which settings (``--skip-existing``)
    manifest  a file of inputs, one video or sequence per line

`polycepta track` drives them (commands/track_many.py); so do bench/tune_tracker.py's grid
points and `polycepta study`'s rows.

Ray is an optional dependency (``pip install 'polycepta[ray]'``); everything serial runs
without it."""
