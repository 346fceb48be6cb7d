"""Fair, reproducible comparative studies of optimisers.

The command line is ``python -m harness run|report|list|export`` (see :mod:`harness.cli`).

The package is laid out along the path a study takes:

- :mod:`harness.study` reads a study file (problems x methods x runs x budget) and checks it;
  :mod:`harness.seeding` gives every run its own seed; :mod:`harness.problems` and
  :mod:`harness.methods` (with :mod:`harness.ppo`, the RL baseline) know what can be compared.
- :mod:`harness.worker` executes one run; :mod:`harness.executors` spreads runs over a process
  pool or a Dask cluster; :mod:`harness.runner` drives a study and feeds :mod:`harness.store`.
- :mod:`harness.stats`, :mod:`harness.plots`, :mod:`harness.report` (with :mod:`harness.paper`,
  the seed paper's numbers) and :mod:`harness.export` turn the stored runs into results.
- :mod:`harness.cli` is the command line.
"""
