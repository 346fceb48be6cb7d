"""``python -m harness bench``: the performance figures of issue 5, each a ratio against a
baseline measured in the same invocation.

Machines are noisy (and often shared), so every figure is measured next to its baseline, in the
same process or back to back, with repeats where they are cheap; the median is reported. Where
two configurations are compared, their repeats are interleaved (A B A B ...) so that a change
of load hits both. The table is printed and written to ``results/bench.csv`` (``--out``) after
``#`` lines describing the machine: CPU, cores, load, versions, git commit, date; read it with
``pandas.read_csv(path, comment="#")``.

Figures (``--only`` takes the group names in brackets):

[exo]     episodes/s of ``AdmittanceTask`` (nominal scenario, default horizon) on one core (numba
          threads = 1, one call on a seeded batch in the search box, after warm-up), against
          the scipy reference (:mod:`exo_env.reference`, 2-3 episodes); the same
          batch with threads = cores, against one core. And (no target) one noisy trial of
          ``exo-hilo`` (``TrialTask``) against one deterministic evaluation, batches of 30.
[env]     ``ExoAdmittance-v0`` steps/s, single env, against Gymnasium's ``Pendulum-v1`` (same
          number of steps, actions drawn beforehand from each env's seeded action space,
          reset on termination or truncation).
[vector]  the native vector env (``vector_entry_point``), 64 envs, env-steps/s, against
          ``SyncVectorEnv`` of 64 of ours: 1 000 steps from a seeded reset (with autoreset:
          about four episodes per env), seeded actions.
          With Stable-Baselines3 installed, also (no target) :class:`exo_env.sb3.ExoVecEnv`
          against SB3's ``DummyVecEnv`` of 64 single envs, what ``make_vec_env`` builds. And
          (no target) one process per core running the native vector env at once, as several
          trainings on one machine: each on ``NUMBA_NUM_THREADS=1`` against numba's default.
[mealpy]  wall time of zoa, pso, gwo and woa on F1 (30-D, 18 030 evaluations, population 30)
          against mealpy 3's ``Original*`` at the same budget (its epochs set so that its
          schedule matches: ZOA evaluates 2 x pop per epoch, the others pop), each objective
          call counted.
[baselines] each library method's overhead per evaluation on F1 (30-D) through its harness
          adapter (:mod:`harness.baselines`, under an :class:`~harness.methods.EvaluationLog`)
          against the same library driven directly by a plain loop on the same objective;
          target: the direct time per evaluation at least 0.8 of the adapter's.
[bo]      (no target) the Bayesian optimiser's own time per trial at the HILO budgets (30, 100,
          300, 1 000 trials; --quick 30 and 100) on a cheap objective, against one simulated
          exoskeleton trial of a batch of the same size (``AdmittanceTask`` on one core).
[rl]      (no target) env-steps/s of the PPO and SAC update loops of ``ppo-admittance`` and
          ``sac-admittance`` (their shipped YAML settings, 16 envs, single-threaded torch;
          :func:`harness.rl_admittance.training_throughput`) on the native vector env
          (:class:`exo_env.sb3.ExoVecEnv`) against SB3's ``DummyVecEnv`` of single envs; a few
          thousand steps each, alternated, with the minutes a 3 030-walk run on ``exo`` would
          take at that rate (the issue's bound: 15 on one core).
[study]   ``python -m harness run paper-table2 --runs 10`` (480 runs: all 8 problems x 6
          methods, a third of the study's 30 runs; ``--study-runs 30`` for the whole study), in a
          temporary folder: ``--executor process --workers <cores>`` against ``--executor
          serial``, whole commands (start-up, runs, report). The commands' fixed part is
          measured next to them (``python -m harness report`` alone, and an empty ``run`` with
          every run stored) and given in the note with the machine's parallel capacity.
[fresh]   the first evaluation in a fresh process with a warm numba cache (after one warm-up
          process): import + construction + first J, and the process's total wall time.
[machine] (always, first and last) how much parallelism the machine gives right now:
          ``cores`` pure-Python processes at once against one alone. The all-core figures
          (``exo_allcores``, ``study_process``) are judged against it at the end: they pass at
          0.85 x the lower of its two readings (a shared host's second core comes and goes).

The native vector env's target is its overhead over the bare integration kernel
(``_Episodes.advance``) for the same control steps of 64 envs (10 integration steps each), on
one numba thread: at most 25 %. The same overhead on all of numba's threads (its denominator
depends on how free the second core is) and the ratio to ``SyncVectorEnv`` are reported beside
it.

``--quick`` (about 30 s) shrinks batches, repeats and the study; its figures are a smoke test,
not the measurement (docs/performance.md gives the full bench's time). Exit status: 0 every
target met, 1 a target missed or a figure could not be measured (the table says which), 2 a bad
flag; with ``--quick``, a missed target (the table still marks it) does not make it 1.

The package has one module per group of figures (:mod:`~harness.bench.exo_kernel`,
:mod:`~harness.bench.envs`, :mod:`~harness.bench.mealpy_speed`, :mod:`~harness.bench.baselines`,
:mod:`~harness.bench.rl`, :mod:`~harness.bench.study`), the machine's description and capacity
probe (:mod:`~harness.bench.machine`), what they share (:mod:`~harness.bench.core`: settings,
rows, interleaved timing, the table and CSV) and the command (:mod:`~harness.bench.cli`, whose
``FIGURES`` is the registry of the groups).
"""

from harness.bench.cli import FIGURES, GROUPS, build_parser, main
from harness.bench.core import (
                                COLUMNS,
                                STUDY,
                                STUDY_RUNS,
                                Bench,
                                Row,
                                Settings,
                                read_csv,
                                table,
                                write_csv,
)
from harness.bench.machine import bench_machine, judge_against_capacity

__all__ = ["COLUMNS", "FIGURES", "GROUPS", "STUDY", "STUDY_RUNS", "Bench", "Row", "Settings",
           "bench_machine", "build_parser", "judge_against_capacity", "main", "read_csv", "table",
           "write_csv"]
