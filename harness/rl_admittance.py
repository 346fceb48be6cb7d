"""A learned variable admittance against the best constant one: PPO and SAC on ExoAdmittance-v0.

The question an RL researcher brings to the toolkit: given the same amount of simulated walking
as a tuner, does a policy that changes (M_d, B_d, K_d) with the measured state beat the best
constant admittance? Two methods answer it, ``ppo-admittance`` and ``sac-admittance``
(Stable-Baselines3's PPO and SAC), trained on ``ExoAdmittance-v0`` through the native vector
environment (:class:`exo_env.sb3.ExoVecEnv`) on the problem's own scenarios.

Budget, in the tuners' unit. One evaluation of an exo problem is one walk of each of its
scenarios, so a budget of B evaluations is B walks' worth of control steps:
``B * steps_per_evaluation`` environment steps, ``steps_per_evaluation`` the sum over the
scenarios of their control steps per episode (280 on "nominal"). The harness counts them, not
SB3 (whose ``total_timesteps`` is a lower bound): the training environment is wrapped in a
counter that charges the run's :class:`~harness.methods.EvaluationLog` one evaluation per
``steps_per_evaluation`` steps and refuses a step beyond the budget. ``learn`` is asked for
whole collection units only (PPO: a rollout, ``n_envs * n_steps`` steps; SAC: ``n_envs *
train_freq`` steps), which it then collects exactly; the remainder, less than one unit, is
charged without being simulated (forfeited), so every run is charged exactly its budget.

Unsafe trials. A training walk the safety supervisor stops is an unsafe trial, counted with
the tuner's in the record's ``unsafe_trials``; the environment does not report actuator
saturation, so ``saturated_trials`` counts the tuner's walks only.

What counts. Training walks count, random exploration (SAC's ``learning_starts``) included;
with the ``tuned`` residual, the tuner's evaluations count too. The deterministic evaluation
walks do not: at ``eval_points`` regular points of the budget (and after the first charged
walk) the current policy is run deterministically, observation normalisation frozen at the
training statistics, on each of the problem's scenarios, and its J (the mean over the
scenarios of the episode's J, which is minus its return) is reported to the log
(:meth:`~harness.methods.EvaluationLog.report`). The run's best J is thus the best policy seen
at those points, as a tuner's is its best point; its curve is that J over the budget. On a
problem with held-out patients (``exo-patients``), the same policy's J on them is reported
with it (``best_held_out`` in the record).

A fair chance. Hyperparameters are RL Zoo's for comparable tasks, shipped as rl_zoo3 YAML in
``exo_env/hyperparams/`` and read from there (the source of each value is in the files);
observations (and PPO's rewards) are normalised with SB3's ``VecNormalize``; and ``residual``
makes the action an offset of a base admittance, so that the zero action -- about what an
untrained policy outputs -- is already a sound controller:

``none``
    the action is the normalised parameters (the registered environment as it is);
``centre``
    offsets of ``residual_scale`` around the box's centre (geometric mean);
``tuned`` (default)
    offsets of ``residual_scale`` around the best constant a tuner (``tuner``, PSO by default)
    found with the first ``tuner_share`` of the budget, counted. The policy then only has to
    learn the state-dependent corrections, which is what variable admittance claims to add.

Training is seeded (SB3's seed, the environments' seeds) and single-threaded; one training
per process runs at a time (see :data:`harness.seeding.PROCESS_RNG`), so a seed repeats a run.
"""

from __future__ import annotations

import functools
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from metaheuristics.base import is_finite_real

ENV_ID = "ExoAdmittance-v0"
#: Method name -> (SB3 algorithm, hyperparameter file in exo_env/hyperparams).
ALGORITHMS = {"ppo-admittance": ("PPO", "ppo.yml"), "sac-admittance": ("SAC", "sac.yml")}
SUMMARIES = {
    "ppo-admittance": "PPO (SB3, RL Zoo settings) learning a variable admittance on "
                      "ExoAdmittance-v0; walks counted as evaluations",
    "sac-admittance": "SAC (SB3, RL Zoo settings) learning a variable admittance on "
                      "ExoAdmittance-v0; walks counted as evaluations",
}
RESIDUALS = ("none", "centre", "tuned")
#: The harness's own options (the algorithm's come from the YAML, overridden by ``hyperparams``).
DEFAULTS: dict[str, Any] = {
    "residual": "tuned",
    "residual_scale": 0.5,  # offsets of +-0.5 in normalised units: a quarter of each log range
    "tuner": "pso",
    "tuner_share": 0.2,
    "eval_points": 10,
    "hyperparams": {},
}
#: rl_zoo3's own keys (what it removes before passing the rest to the algorithm).
ZOO_KEYS = ("n_envs", "n_timesteps", "normalize", "policy", "env_kwargs", "env_wrapper",
            "vec_env_wrapper", "frame_stack", "callback", "monitor_kwargs")


def hyperparams_path(method: str) -> Path:
    """The rl_zoo3 YAML file of ``method`` (package data of exo_env)."""
    import exo_env

    return Path(exo_env.__file__).parent / "hyperparams" / ALGORITHMS[method][1]


def hyperparameters(method: str) -> dict[str, Any]:
    """The ``ExoAdmittance-v0`` entry of ``method``'s YAML file, as rl_zoo3 reads it."""
    import yaml

    with open(hyperparams_path(method)) as f:
        return dict(yaml.safe_load(f)[ENV_ID])


def _error(method: str, message: str):
    from harness.methods import MethodError

    return MethodError(f"method {method!r}: {message}")


def check_options(method: str, options: dict[str, Any]) -> None:
    """Raise MethodError for an unknown option or a value that cannot work, naming it."""
    if method not in ALGORITHMS:
        raise _error(method, f"not an RL admittance method; valid: {', '.join(ALGORITHMS)}")
    for key in options:
        if key not in DEFAULTS:
            raise _error(method, f"unknown option {key!r}; valid options: {', '.join(DEFAULTS)}")
    s = {**DEFAULTS, **options}
    if s["residual"] not in RESIDUALS:
        raise _error(method, f"option 'residual' must be one of {', '.join(RESIDUALS)}, "
                             f"got {s['residual']!r}")

    def number(key, ok):
        v = s[key]
        if not (is_finite_real(v) and ok(v)):
            raise _error(method, f"option {key!r} out of range: {v!r}")

    number("residual_scale", lambda v: 0 < v <= 2)
    number("tuner_share", lambda v: 0 < v < 1)
    if not (isinstance(s["eval_points"], int) and not isinstance(s["eval_points"], bool)
            and s["eval_points"] >= 1):
        raise _error(method, f"option 'eval_points' must be a positive integer, "
                             f"got {s['eval_points']!r}")
    if not isinstance(s["hyperparams"], dict):
        raise _error(method, "option 'hyperparams' must be a table of the algorithm's settings")
    zoo_only = sorted(set(s["hyperparams"]) & {"n_timesteps", "env_kwargs", "env_wrapper",
                                               "vec_env_wrapper", "frame_stack", "callback",
                                               "monitor_kwargs"})
    if zoo_only:
        raise _error(method, f"hyperparams {zoo_only} are not used here (the budget sets the "
                             f"steps; the environment is the problem's)")
    if s["hyperparams"]:
        import inspect

        import stable_baselines3

        algo = getattr(stable_baselines3, ALGORITHMS[method][0])
        valid = (set(inspect.signature(algo.__init__).parameters) - {"self", "env"}) | {
            "n_envs", "normalize"}
        unknown = sorted(set(s["hyperparams"]) - valid)
        if unknown:
            raise _error(method, f"unknown hyperparams {unknown}; valid: "
                                 f"{', '.join(sorted(valid))}")
    if s["residual"] == "tuned":
        from harness import methods

        try:
            tuner = methods.get(s["tuner"])
        except methods.MethodError:
            tuner = None
        if not isinstance(tuner, methods.Metaheuristic):
            valid = ", ".join(n for n, m in methods.registered().items()
                              if isinstance(m, methods.Metaheuristic))
            raise _error(method, f"option 'tuner' must be a metaheuristic, got "
                                 f"{s['tuner']!r}; valid choices: {valid}")


def resolved_options(method: str, options: dict[str, Any]) -> dict[str, Any]:
    """Every setting the run uses: the harness's options and the algorithm's hyperparameters
    (the YAML's, with ``hyperparams`` over them), so that an edited YAML is a changed run."""
    s = {**DEFAULTS, **options}
    s["hyperparams"] = {**hyperparameters(method), **s["hyperparams"]}
    s["hyperparams"].pop("n_timesteps", None)  # (the budget sets it)
    return s


# --- the environments ---------------------------------------------------------------------------
def admittance_task(problem):
    """The :class:`exo_env.AdmittanceTask` a built exo ``problem`` evaluates (through the run's
    trial counter, :class:`harness.problems.CountedTrials`); None for any other problem (a
    noisy-trial one included: its objective is not the environment's)."""
    task = getattr(problem.evaluate, "task", problem.evaluate)
    return task if hasattr(task, "scenarios") and hasattr(task, "rollout") else None


def env_kwargs(task) -> dict[str, Any]:
    """``ExoAdmittance-v0``'s arguments for an :class:`exo_env.AdmittanceTask`: its scenario(s)
    (several: one drawn per episode), weights, joint mode and box."""
    scenarios = task.scenarios
    return {"scenario": scenarios[0] if len(scenarios) == 1 else tuple(scenarios),
            "per_joint": task.per_joint, "weights": task.weights,
            "bounds": task.bounds[:3]}


def control_steps(scenario, control_dt: float = 0.01) -> int:
    """Control steps of one episode of ``scenario`` (its horizon over ``control_dt``)."""
    return int(round(scenario.n_steps * scenario.sim.dt / control_dt))


def steps_per_evaluation(task) -> int:
    """Environment steps worth one evaluation of ``task``: one walk of each of its scenarios."""
    return sum(control_steps(s) for s in task.scenarios)


class StepCounter:
    """The harness's count of training steps: charges ``log`` one evaluation per ``per_eval``
    environment steps, and refuses a step that would pass ``cap``."""

    def __init__(self, log, per_eval: int, cap: int):
        self.log, self.per_eval, self.cap = log, int(per_eval), int(cap)
        self.steps = 0
        self.charged = 0  # evaluations charged for these steps

    def add(self, n: int) -> None:
        from harness.methods import BudgetExceeded

        if self.steps + n > self.cap:
            raise BudgetExceeded(f"a step of {n} environment steps would pass the training "
                                 f"budget ({self.steps} of {self.cap} spent)")
        self.steps += n
        walks = self.steps // self.per_eval - self.charged
        if walks:
            self.log.charge(walks)
            self.charged += walks


@functools.lru_cache(maxsize=1)
def _counted_class():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class CountedVecEnv(VecEnvWrapper):
        """A VecEnv whose every step is counted by a :class:`StepCounter` before it is taken,
        and whose episodes the safety supervisor stops are counted as unsafe trials in
        ``trial_counts`` (a :class:`harness.problems.TrialCounts`, or None): each training
        walk is a trial a wearer would have walked."""

        def __init__(self, venv, counter: StepCounter, trial_counts=None):
            super().__init__(venv)
            self.counter, self.trial_counts = counter, trial_counts

        def reset(self):
            return self.venv.reset()

        def step_async(self, actions):
            self.counter.add(self.num_envs)  # (raises before anything is simulated)
            self.venv.step_async(actions)

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            if self.trial_counts is not None and dones.any():
                self.trial_counts.unsafe += sum(not infos[i]["stable"]
                                                for i in np.flatnonzero(dones).tolist())
            return obs, rewards, dones, infos

    return CountedVecEnv


def evaluate_policy_J(model, normalizer, kwargs: dict, scenarios) -> tuple[float, np.ndarray]:
    """The policy's deterministic J on each of ``scenarios`` (one episode each, side by side),
    observations normalised with ``normalizer``'s statistics, frozen (None: raw). Returns the
    mean J over the scenarios (as AdmittanceTask averages) and the time-mean parameters of the
    episodes (averaged over the scenarios), a summary of what the policy held."""
    from exo_env.sb3 import ExoVecEnv

    n = len(scenarios)
    env = ExoVecEnv(n, **{**kwargs, "scenario": scenarios[0]})
    env.set_options([{"scenario": s} for s in scenarios])
    obs = env.reset()
    J = np.full(n, np.nan)
    params_sum, steps = np.zeros((n, env.venv.dim)), np.zeros(n)
    while np.isnan(J).any():
        x = normalizer.normalize_obs(obs) if normalizer is not None else obs
        actions, _ = model.predict(x, deterministic=True)
        obs, _, dones, infos = env.step(actions)
        running = np.isnan(J)
        for i in np.flatnonzero(running).tolist():
            params_sum[i] += infos[i]["params"]
            steps[i] += 1
            if dones[i]:
                J[i] = infos[i]["J"]
    env.close()
    return float(J.mean()), (params_sum / steps[:, None]).mean(axis=0)


# --- the run ----------------------------------------------------------------------------------
def optimise(method: str, problem, log, *, seed: int, options: dict[str, Any],
             pop_size: int = 30):
    """Spend exactly ``log.budget`` evaluations of an exo ``problem`` (a built
    :class:`harness.problems.Problem`, whose ``evaluate`` is an AdmittanceTask) training
    ``method``, reporting the policy's deterministic J to ``log`` along the way. Returns the
    trained SB3 model (a method registry's ``run`` returns None: the answer is in the log)."""
    import torch

    from harness import methods, seeding

    check_options(method, options)
    task = admittance_task(problem)
    if task is None:
        raise _error(method, f"needs an exoskeleton problem (kind 'exo', without trials), got "
                             f"{problem.name!r}")
    s = resolved_options(method, options)
    hp = dict(s["hyperparams"])
    kwargs = env_kwargs(task)
    per_eval = steps_per_evaluation(task)

    if s["residual"] == "tuned":  # a constant found with the first share of the budget
        n = max(2, int(round(s["tuner_share"] * log.budget)))  # (population: at most n)
        if n >= log.budget:
            raise _error(method, f"the tuner's share ({n}) leaves no budget to train")
        inner = methods.EvaluationLog(log, n)  # (every evaluation counts in both logs)
        methods.run(s["tuner"], inner, problem.bounds, pop_size=min(pop_size, n),
                    seed=seeding.child_seed(seed, 2), options={})
        kwargs.update(residual_to=inner.best_x, residual_scale=s["residual_scale"])
    elif s["residual"] == "centre":
        centre = np.sqrt(problem.bounds[:, 0] * problem.bounds[:, 1])
        kwargs.update(residual_to=centre, residual_scale=s["residual_scale"])

    remaining = log.budget - log.evaluations
    cap = remaining * per_eval
    counter = StepCounter(log, per_eval, cap)
    algo = ALGORITHMS[method][0]
    n_envs = int(hp.pop("n_envs", 1))
    unit = n_envs * (int(hp["n_steps"]) if algo == "PPO" else _train_freq(hp))
    units = cap // unit
    points = _checkpoints(log.evaluations, log.budget, s["eval_points"])
    held_out = getattr(problem, "held_out", None)

    with seeding.PROCESS_RNG:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            model, normalizer = _model(method, hp, kwargs, n_envs, counter, seed,
                                       problem.trial_counts)

            def evaluate():
                J, x = evaluate_policy_J(model, normalizer, kwargs, task.scenarios)
                J_out = (evaluate_policy_J(model, normalizer, kwargs, held_out.scenarios)[0]
                         if held_out is not None else None)
                log.report(J, x, held_out=J_out)

            if units:
                model.learn(total_timesteps=units * unit,
                            callback=_checkpoint_callback(counter, log, points, evaluate))
            if counter.steps != units * unit:
                raise AssertionError(f"{method} took {counter.steps} steps, asked for "
                                     f"{units * unit}")
            forfeit = log.budget - log.evaluations  # the last partial unit, not simulated
            if forfeit:
                log.charge(forfeit)
            evaluate()
        finally:
            torch.set_num_threads(threads)
    if log.evaluations != log.budget:
        raise AssertionError(f"{method} was charged {log.evaluations}, budget {log.budget}")
    return model


def _train_freq(hp) -> int:
    freq = hp.get("train_freq", 1)
    if isinstance(freq, (list, tuple)):
        if freq[1] != "step":
            raise ValueError("train_freq must count steps here, not episodes")
        freq = freq[0]
    return int(freq)


def _checkpoints(start: int, budget: int, points: int) -> list[int]:
    """Evaluation counts at which the policy is evaluated: right after the first training
    walk, then at ``points`` regular points of the training budget (the last is the end,
    evaluated after ``learn``)."""
    span = budget - start
    marks = {start + 1} | {start + math.ceil(span * j / points) for j in range(1, points)}
    return sorted(m for m in marks if m < budget)


def _checkpoint_callback(counter, log, points, evaluate):
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoints(BaseCallback):
        def __init__(self):
            super().__init__()
            self.todo = list(points)

        def _on_step(self) -> bool:
            if self.todo and log.evaluations >= self.todo[0]:
                while self.todo and log.evaluations >= self.todo[0]:
                    self.todo.pop(0)
                evaluate()
            return True

    return Checkpoints()


def _model(method, hp, kwargs, n_envs, counter, seed, trial_counts=None):
    """The SB3 model on the counted, normalised native vector env; and its normaliser."""
    import stable_baselines3
    from stable_baselines3.common.vec_env import VecNormalize

    from exo_env.sb3 import ExoVecEnv

    algo = ALGORITHMS[method][0]
    hp = dict(hp)
    normalize = hp.pop("normalize", False)
    policy = hp.pop("policy", "MlpPolicy")
    env = _counted_class()(ExoVecEnv(n_envs, **kwargs), counter, trial_counts)
    normalizer = None
    if normalize:
        norm = dict(normalize) if isinstance(normalize, dict) else {}
        norm.setdefault("gamma", hp.get("gamma", 0.99))
        env = normalizer = VecNormalize(env, **norm)
    cls = getattr(stable_baselines3, algo)
    model = cls(policy, env, seed=seed % 2**32, device="cpu", verbose=0, **_sb3_values(hp))
    return model, normalizer


def _sb3_values(hp: dict) -> dict:
    """The YAML's values as SB3 takes them: a [n, "step"] train_freq as a tuple."""
    hp = dict(hp)
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    return hp


# --- throughput, for harness bench ----------------------------------------------------------------
def training_throughput(method: str = "ppo-admittance", *, steps: int = 8192,
                        n_envs: int | None = None, native: bool = True, seed: int = 0) -> float:
    """Environment steps per second of ``method``'s update loop (its YAML settings) on the
    nominal scenario: on the native vector env (``native``) or on SB3's ``DummyVecEnv`` of
    single ``ExoAdmittance-v0`` environments. ``steps`` is rounded up to whole collection
    units; single-threaded torch. For ``python -m harness bench``."""
    import gymnasium as gym
    import stable_baselines3
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from exo_env.sb3 import ExoVecEnv

    hp = hyperparameters(method)
    hp.pop("n_timesteps")
    n = int(hp.pop("n_envs", 1)) if n_envs is None else int(n_envs)
    hp.pop("n_envs", None)
    normalize = hp.pop("normalize", False)
    policy = hp.pop("policy")
    if ALGORITHMS[method][0] == "SAC":
        hp["learning_starts"] = 0  # (measure the updates, not the random warm-up)
    env = ExoVecEnv(n) if native else DummyVecEnv(
        [lambda: gym.make(f"exo_env:{ENV_ID}") for _ in range(n)])
    if normalize:
        norm = dict(normalize) if isinstance(normalize, dict) else {}
        env = VecNormalize(env, gamma=hp.get("gamma", 0.99), **norm)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        model = getattr(stable_baselines3, ALGORITHMS[method][0])(
            policy, env, seed=seed, device="cpu", verbose=0, **_sb3_values(hp))
        start = time.perf_counter()
        model.learn(total_timesteps=steps)
        elapsed = time.perf_counter() - start
        return model.num_timesteps / elapsed
    finally:
        torch.set_num_threads(threads)


# --- reference values -------------------------------------------------------------------------
def references(problem) -> dict[str, float]:
    """J of the two controllers a study compares against without a budget: the constant
    admittance at the box's centre (the geometric mean, action 0) and passive training (no
    admittance), on the problem's scenarios and, for a problem with held-out patients, on
    those (keys with ``_held_out``). Deterministic: one number each."""
    out = {}
    tasks = {"": admittance_task(problem)}
    if getattr(problem, "held_out", None) is not None:
        tasks["_held_out"] = problem.held_out
    for suffix, task in tasks.items():
        centre = np.sqrt(task.bounds[:, 0] * task.bounds[:, 1])
        out[f"constant-centre{suffix}"] = float(task(centre))
        out[f"passive{suffix}"] = float(np.mean(
            [task.rollout(None, scenario=i).metrics["J"] for i in range(len(task.scenarios))]))
    return out


def main(argv=None) -> int:
    """``python -m harness.rl_admittance references [PROBLEM ...]`` prints the reference J
    values; ``... throughput`` the training throughput of both methods, native vector env
    against DummyVecEnv."""
    import argparse

    from harness import problems

    parser = argparse.ArgumentParser(prog="python -m harness.rl_admittance")
    parser.add_argument("what", choices=("references", "throughput"))
    parser.add_argument("problems", nargs="*", default=["exo", "exo-patients"])
    args = parser.parse_args(argv)
    if args.what == "references":
        for name in args.problems:
            for key, value in references(problems.build(problems.resolve(name))).items():
                print(f"{name},{key},{value:.6f}")
        return 0
    for method in ALGORITHMS:
        for native in (True, False):
            rate = training_throughput(method, native=native)
            print(f"{method},{'native' if native else 'DummyVecEnv'},{rate:.0f} env-steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
