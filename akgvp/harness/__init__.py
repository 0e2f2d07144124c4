"""The harness: every row x seed of a spec run, logged to MLflow, and the paper's tables read back.

Four layers, listed from the ground up; a file imports only files listed before it
(``tests/test_import_layers.py`` holds this list against the code):

1. **Tracking** — the record of runs in MLflow.
   ``metrics.py``: metric names of a final evaluation (``test_SR`` / ``val_SR``), mean ± sample std.
   ``identity.py``: what a run is and reads: its identity (digest), tags, params and dataset inputs, the git commit.
   ``tracking.py``: the MLflow store: experiments per family, runs by digest, logging into one run.
   ``parents.py``: one parent run per family x variant (and per sweep study), seeds nested under it.
2. **Leases** — ``leases.py``: at most one live runner owns a run's digest (the claim table).
3. **Runner** — runs execute.
   ``executors.py``: where a run executes: a spawned process, this process, or Ray.
   ``artifacts.py``: one copy of a FINISHED run's files (MLflow's), the local duplicates dropped.
   ``recordings.py``: Figure 3's episode rule; the evaluation records those episodes to Rerun.
   ``runner.py``: the matrix: lease each job, train, evaluate and log it on an executor.
   ``sweep.py``: Optuna over a spec's searchable hyperparameters, trials run as the runner runs them.
4. **Reports** — read the runs, write ``reports/``.
   ``tables.py``: Tables I-IV (Markdown, CSV, LaTeX, plots); ``paper_tables.json``: the paper's numbers.
   ``behaviour.py``: beside each table, how each row's test episodes went (near / far SR, endings, actions).
   ``budget.py``: beside each table, whether each row's budget is at the plateau of its val curve.
   ``paper_claims.py``: which of the paper's claims the tables support.
   ``figure3_report.py``: the paper's Figure 3 from the tables' runs.

``cli.py`` on top: the commands ``akgvp spec check | run | tables | paper-claims | figure3-report |
sweep | wall-time``.
"""
