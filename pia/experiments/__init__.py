"""Experiments of the paper as data, and the machinery that runs and aggregates them.

definitions.py  one `Experiment` per table (rows = methods or variants, tasks, data, seeds)
methods.py      method name -> `cli.py` command (the one place that knows the baselines)
plan.py         an experiment -> cells: shared dataset cells and (row, task, seed) run cells
runner.py       cell state on disk (done / running / failed / left), ETA, the sequential executor
ray_executor.py the same cells as Ray tasks (optional extra `ray`)
stats.py        mean, IQM and rliable's stratified-bootstrap confidence intervals, in NumPy
aggregate.py    Appendix E metrics per row and task over seeds, beside the paper's values
plots.py        bars with intervals, learning curves with seed bands, failure maps (extra `plot`)
paper.py        the paper's values (reference/paper_results.csv)
"""
