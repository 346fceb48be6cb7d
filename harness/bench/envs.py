"""[env] and [vector]: the Gymnasium environment's steps per second, single and vectorised,
against Gymnasium's and Stable-Baselines3's own ways of stepping environments."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time

from harness.bench.core import SEED, Bench, Row, fmt, interleaved, judge, median, spread


def _run_env_steps(env, actions) -> None:
    env.reset(seed=SEED)
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()


def bench_env(b: Bench) -> None:
    import gymnasium as gym

    import exo_env  # noqa: F401  (registers the environments)

    n = b.settings.env_steps
    envs = {"ours": gym.make("exo_env:ExoAdmittance-v0"), "pendulum": gym.make("Pendulum-v1")}
    actions = {}
    for name, env in envs.items():
        env.action_space.seed(SEED)
        actions[name] = [env.action_space.sample() for _ in range(n)]
        _run_env_steps(env, actions[name][: min(200, n)])  # warm-up
    times = interleaved({name: (lambda e=env, a=actions[name]: _run_env_steps(e, a))
                          for name, env in envs.items()}, b.settings.repeats)
    for env in envs.values():
        env.close()
    ours, pend = n / median(times["ours"]), n / median(times["pendulum"])
    ratio = ours / pend
    b.add(Row("env_single", "ExoAdmittance-v0 steps/s, single env, vs Pendulum-v1", ours,
              "steps/s", pend, "Gymnasium Pendulum-v1 (gym.make, default wrappers)", ratio,
              ">= 0.5x", judge(ratio >= 0.5), spread([n / t for t in times["ours"]]),
              f"{n} steps each incl. resets, seeded random actions drawn beforehand, "
              f"median of {b.settings.repeats}, interleaved"))


def _run_vec_steps(envs, actions) -> None:
    envs.reset(seed=SEED)
    for a in actions:
        envs.step(a)


def bench_vector(b: Bench) -> None:
    import gymnasium as gym
    import numba

    import exo_env  # noqa: F401  (registers the environments)

    s = b.settings
    envs = {
        "native": gym.make_vec("ExoAdmittance-v0", num_envs=s.vec_envs,
                               vectorization_mode="vector_entry_point"),
        "sync": gym.make_vec("ExoAdmittance-v0", num_envs=s.vec_envs, vectorization_mode="sync"),
    }
    actions = {}
    for name, env in envs.items():
        env.action_space.seed(SEED)
        actions[name] = [env.action_space.sample() for _ in range(s.vec_steps)]
        _run_vec_steps(env, actions[name][:10])  # warm-up
    threads = numba.get_num_threads()

    def native_one_thread(e=envs["native"], a=actions["native"]):
        numba.set_num_threads(1)
        try:
            _run_vec_steps(e, a)
        finally:
            numba.set_num_threads(threads)

    runs = {name: (lambda e=env, a=actions[name]: _run_vec_steps(e, a))
            for name, env in envs.items()}
    if threads > 1:  # the same native env on one thread: how much the threads bring
        runs["native_1"] = native_one_thread
    times = interleaved(runs, s.repeats)
    for env in envs.values():
        env.close()
    n = s.vec_steps * s.vec_envs
    native, sync = n / median(times["native"]), n / median(times["sync"])
    ratio = native / sync
    one = (f"; native on 1 numba thread {fmt(n / median(times['native_1']))} env-steps/s"
           if "native_1" in times else "")
    b.add(Row("vector_native", f"native vector env, {s.vec_envs} envs, env-steps/s, vs sync",
              native, "env-steps/s", sync, f"SyncVectorEnv of {s.vec_envs} ExoAdmittance-v0",
              ratio, "", "INFO", spread([n / t for t in times["native"]]),
              f"{s.vec_steps} vector steps (autoreset) each, seeded random actions, numba "
              f"threads {threads}, median of {s.repeats}, interleaved{one}; its target is its "
              "overhead over the bare kernel (vector_kernel_overhead)"))
    _bench_vector_kernel(b)
    _bench_sb3_vec_env(b)
    _bench_side_by_side(b)


def _bench_vector_kernel(b: Bench) -> None:
    """The native vector env's step against the bare integration kernel it wraps, for the same
    control steps of the same episodes at the same parameters from a seeded reset: the env's
    overhead (actions, rewards, observations, flags, autoreset bookkeeping) in per cent of the
    kernel. Judged on one numba thread, where both sides are this process's own work; on all
    of numba's threads it is reported beside it: there the kernel's half of the work shrinks
    only while the second core is free, so the same code reads anywhere from that figure to
    several times it on a shared host (the capacity probe says how free it was)."""
    import numba
    import numpy as np

    from exo_env.envs import ExoAdmittanceVectorEnv

    s = b.settings
    steps = 10  # control steps per round: none of them an episode's end (which the env
    # restarts at the next step and the bare kernel does not), so rounds are short and many
    env = ExoAdmittanceVectorEnv(s.vec_envs)
    actions = np.random.default_rng(SEED).uniform(-1, 1, (steps, s.vec_envs, 3)).astype(
        np.float32)  # (as an agent's, and converted before either side is timed)

    def stepped():
        env.reset(seed=SEED)
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        return time.perf_counter() - start

    def bare():
        # the same integration at the same parameters: each step's actions set untimed
        env.reset(seed=SEED)
        episodes, elapsed = env._ep, 0.0
        for a in actions:
            episodes.set_actions(a)
            start = time.perf_counter()
            episodes.advance(episodes.n_sub)
            elapsed += time.perf_counter() - start
        return elapsed

    def overhead(threads):
        """(median overhead %, bare ms per control step, env/bare, the per-round spread)."""
        default = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            stepped(), bare()  # warm-up
            t_env, t_bare = [], []
            for _ in range(rounds):
                t_env.append(stepped())
                t_bare.append(bare())
        finally:
            numba.set_num_threads(default)
        env_s, bare_s = median(t_env), median(t_bare)
        per_round = [100 * (e / k - 1) for e, k in zip(t_env, t_bare)]
        return 100.0 * (env_s / bare_s - 1.0), bare_s * 1e3 / steps, env_s / bare_s, per_round

    rounds = max(60, 30 * s.repeats)
    threads = numba.get_num_threads()
    what = (f"{steps} control steps of {s.vec_envs} envs x {{n_sub}} integration steps from a "
            f"seeded reset, env.step against _Episodes.advance at the same actions (set "
            f"untimed), median of {rounds} interleaved rounds")
    one, bare_ms, ratio, per_round = overhead(1)
    n_sub = env._ep.n_sub
    b.add(Row("vector_kernel_overhead", f"native vector env step, {s.vec_envs} envs, overhead "
              f"over the bare kernel, 1 numba thread", one, "%", bare_ms,
              "ms per control step of the bare kernel", ratio, "<= 25 %", judge(one <= 25.0),
              spread(per_round), what.format(n_sub=n_sub), baseline_unit="ms"))
    if threads > 1:
        all_, bare_ms, ratio, per_round = overhead(threads)
        b.add(Row("vector_kernel_overhead_threads", f"native vector env step, {s.vec_envs} envs, "
                  f"overhead over the bare kernel, {threads} numba threads", all_, "%", bare_ms,
                  "ms per control step of the bare kernel", ratio, "", "INFO", spread(per_round),
                  what.format(n_sub=n_sub) + "; with the second core contended the bare "
                  "kernel's time, the denominator, grows less than the env's fixed part "
                  "shrinks: read it beside the capacity probe", baseline_unit="ms"))
    env.close()


#: One of the processes of :func:`_bench_side_by_side`: the native vector env, warmed up, then
#: (on "go" from stdin, so that all of them start together) stepped for ``seconds``, all of
#: them at once, whatever their speed; prints env-steps/s.
_SIDE_BY_SIDE = """\
import sys, time
import numpy as np
from exo_env.envs import ExoAdmittanceVectorEnv
n, seconds = int(sys.argv[1]), float(sys.argv[2])
env = ExoAdmittanceVectorEnv(n)
actions = np.random.default_rng(0).uniform(-1, 1, (1000, n, 3)).astype(np.float32)
env.reset(seed=0)
for a in actions[:50]:
    env.step(a)
print("ready", flush=True)
sys.stdin.readline()
env.reset(seed=0)
steps, start = 0, time.perf_counter()
while time.perf_counter() - start < seconds:
    env.step(actions[steps % len(actions)])
    steps += 1
print(n * steps / (time.perf_counter() - start), flush=True)
"""


def _bench_side_by_side(b: Bench) -> None:
    """For users who run several trainings on one machine: one process per core, each with the
    native vector env, started together, on numba's default thread count (every core) and on
    NUMBA_NUM_THREADS=1. No target is set for it."""
    s = b.settings
    if s.cores < 2:
        return
    seconds = 0.2 if s.quick else 1.0

    def together(threads: int | None) -> list[float]:
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_NUM_THREADS"}
        if threads is not None:
            env["NUMBA_NUM_THREADS"] = str(threads)
        procs = [subprocess.Popen([sys.executable, "-c", _SIDE_BY_SIDE, str(s.vec_envs),
                                   str(seconds)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, env=env)
                 for _ in range(s.cores)]
        for proc in procs:
            proc.stdout.readline()  # "ready" (or "" if it failed: its error is read below)
        for proc in procs:
            with contextlib.suppress(BrokenPipeError):  # (one that failed)
                proc.stdin.write("go\n")
                proc.stdin.flush()
        rates = []
        for proc in procs:
            out, err = proc.communicate()
            if proc.returncode != 0:
                raise RuntimeError(f"a side-by-side process failed: {err.strip()[-400:]}")
            rates.append(float(out.split()[-1]))
        return rates

    runs = {"all": [], "one": []}
    for _ in range(s.fresh_repeats):
        runs["all"] += together(None)
        runs["one"] += together(1)
    one, every = median(runs["one"]), median(runs["all"])
    b.add(Row("vector_side_by_side", f"native vector env, {s.cores} processes side by side, "
              f"env-steps/s each: NUMBA_NUM_THREADS=1 vs all {s.cores} threads", one,
              "env-steps/s", every, f"each process on numba's {s.cores} threads", one / every,
              "", "INFO", spread(runs["one"]),
              f"{s.cores} processes (one per core) started together, {s.vec_envs} envs, "
              f"each stepped for {seconds:g} s (autoreset), seeded random actions; median "
              f"over the processes of {s.fresh_repeats} rounds of each setting"))


def _bench_sb3_vec_env(b: Bench) -> None:
    """For Stable-Baselines3 users: exo_env.sb3.ExoVecEnv against SB3's DummyVecEnv of single
    envs (what ``make_vec_env`` builds). No target is set for it."""
    try:
        from stable_baselines3.common.vec_env import DummyVecEnv
    except ImportError:
        return  # (the rl extra is not installed)
    import gymnasium as gym
    import numpy as np

    from exo_env.sb3 import ExoVecEnv

    s = b.settings
    envs = {"ours": ExoVecEnv(s.vec_envs),
            "dummy": DummyVecEnv([lambda: gym.make("exo_env:ExoAdmittance-v0")
                                  for _ in range(s.vec_envs)])}
    rng = np.random.default_rng(SEED)
    actions = [rng.uniform(-1, 1, (s.vec_envs, 3)).astype(np.float32)
               for _ in range(s.vec_steps)]

    def run(env):
        env.seed(SEED)
        env.reset()
        for a in actions:
            env.step(a)

    for env in envs.values():
        run(env)  # warm-up
    times = interleaved({name: (lambda e=env: run(e)) for name, env in envs.items()},
                         s.repeats)
    for env in envs.values():
        env.close()
    n = s.vec_steps * s.vec_envs
    ours, dummy = n / median(times["ours"]), n / median(times["dummy"])
    b.add(Row("sb3_vec_env", f"SB3 VecEnv, {s.vec_envs} envs, env-steps/s: ExoVecEnv vs "
              "DummyVecEnv", ours, "env-steps/s", dummy,
              f"SB3 DummyVecEnv of {s.vec_envs} ExoAdmittance-v0", ours / dummy, "", "INFO",
              spread([n / t for t in times["ours"]]),
              f"exo_env.sb3.ExoVecEnv; {s.vec_steps} steps from a seeded reset (SB3 resets "
              f"ended episodes in the step), seeded random actions, median of {s.repeats}, "
              "interleaved"))
