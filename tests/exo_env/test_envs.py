"""The Gymnasium environments: API checks, returns equal to the task's J, determinism, the
native vector environment against SyncVectorEnv, rendering."""

import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import exo_env
from exo_env import PAPER_OPTIMUM, AdmittanceTask
from exo_env.envs import (
    OBSERVATION_NAMES,
    ExoAdmittanceEnv,
    ExoAdmittanceTuningEnv,
    ExoAdmittanceVectorEnv,
    action_to_params,
    params_to_action,
)

# pygame is imported at the first render: windows go to SDL's dummy driver
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

UNSTABLE = np.array([0.1, 12.0, 52.0])  # fails after 0.27 s on "nominal"


def run_episode(env, action, seed=0, options=None):
    """Hold one action for a whole episode; returns (return, steps, last step's result)."""
    env.reset(seed=seed, options=options)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        steps += 1
        if terminated or truncated:
            return total, steps, (obs, reward, terminated, truncated, info)


# --- the action mapping -----------------------------------------------------------------------
def test_action_mapping_is_log_uniform_and_invertible():
    bounds = exo_env.PAPER_BOUNDS
    np.testing.assert_allclose(action_to_params([-1, -1, -1], bounds), bounds[:, 0])
    np.testing.assert_allclose(action_to_params([1, 1, 1], bounds), bounds[:, 1])
    np.testing.assert_allclose(action_to_params([0, 0, 0], bounds), np.sqrt(bounds.prod(axis=1)))
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (50, 3))
    np.testing.assert_allclose(params_to_action(action_to_params(a, bounds), bounds), a,
                               atol=1e-12)
    # clipped outside [-1, 1]; non-finite rejected
    np.testing.assert_allclose(action_to_params([5, -5, 1], bounds), [50.0, 1.0, 150.0])
    with pytest.raises(ValueError, match="finite"):
        action_to_params([np.nan, 0, 0], bounds)


def test_the_environment_maps_actions_exactly_as_action_to_params():
    env = ExoAdmittanceEnv(per_joint=True)
    env.reset(seed=0)
    good = params_to_action(np.tile(PAPER_OPTIMUM, 2), env.bounds)
    rng = np.random.default_rng(3)
    for _ in range(30):
        a = (good + rng.normal(0, 0.2, 6)).astype(np.float32)
        a[0] = 1.5  # clipped
        *_, terminated, truncated, info = env.step(a)
        assert not (terminated or truncated)
        np.testing.assert_array_equal(info["params"], action_to_params(a, env.bounds))


# --- registration and API checks --------------------------------------------------------------
def test_make_in_a_fresh_interpreter():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('exo_env:ExoAdmittance-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "env.step(env.action_space.sample())\n"
        "env = gym.make('exo_env:ExoAdmittanceTuning-v0')\n"
        "env.reset(seed=0)\n"
        "print(env.step(env.action_space.sample())[2])\n"
    )
    out = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


def _parallel_kernels(module):
    return {name for name, f in vars(module).items()
            if hasattr(f, "targetoptions") and f.targetoptions.get("parallel")}


def test_no_compiled_function_calls_a_parallel_kernel():
    # numba issue #8578: a cached function that calls a parallel=True one can be cached
    # without the threading layer's start-up, and segfaults in the next process that loads it
    import importlib
    import pkgutil

    import metaheuristics

    modules = [importlib.import_module(m.name) for package in (exo_env, metaheuristics)
               for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")
               if not m.name.endswith("__main__")]
    parallel = set().union(*map(_parallel_kernels, modules))
    assert parallel  # (the threaded kernels exist: otherwise this checks nothing)
    for module in modules:
        for name, f in vars(module).items():
            if hasattr(f, "py_func"):
                called = parallel & set(f.py_func.__code__.co_names)
                assert not called, f"{module.__name__}.{name} calls the parallel kernel {called}"


_CACHE_WORKLOAD = """
import numpy as np
from exo_env import AdmittanceTask
from exo_env.envs import ExoAdmittanceEnv, ExoAdmittanceVectorEnv
vec, single = ExoAdmittanceVectorEnv(20), ExoAdmittanceEnv()
vec.reset(seed=0)
single.reset(seed=0)
r = [vec.step(np.full((20, 3), 0.3))[1].sum() for _ in range(3)]
r.append(single.step(np.full(3, -0.2))[1])
r.extend(AdmittanceTask()(np.tile([2.0, 12.0, 52.0], (20, 1)))[:1])
print(repr([float(v) for v in r]))
"""


@pytest.mark.slow  # (two cold compiles, 1–2 min: the static check above guards the pattern)
def test_kernels_load_from_a_cache_written_in_any_order(tmp_path):
    # the order that made a cached kernel crash: the parallel kernels cached by one process,
    # their callers compiled in another that loaded them, then a third process loading it all
    from exo_env import dynamics

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}

    def run():
        out = subprocess.run([sys.executable, "-c", _CACHE_WORKLOAD], capture_output=True,
                             text=True, timeout=300, env=env)
        assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
        return out.stdout

    first = run()  # compiles everything
    keep = tuple(f"dynamics.{name}-" for name in _parallel_kernels(dynamics))
    files = list(tmp_path.rglob("*.nb[ic]"))
    assert any(f.name.startswith(keep) for f in files)
    for f in files:
        if not f.name.startswith(keep):
            f.unlink()
    assert run() == first  # compiles the rest, the parallel kernels loaded from the cache
    assert run() == first  # loads everything


@pytest.mark.parametrize("env_id", ["ExoAdmittance-v0", "ExoAdmittanceTuning-v0"])
@pytest.mark.parametrize("kwargs", [{}, {"per_joint": True, "render_mode": "rgb_array"},
                                    {"scenario": "sample"}])
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id, kwargs):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)  # also renders every declared mode, "human" included
        sb3_check_env(env.unwrapped)
    env.close()


def test_spaces_and_python_types():
    env = ExoAdmittanceEnv(per_joint=True)
    assert env.action_space == gym.spaces.Box(-1, 1, (6,), np.float32)
    assert env.observation_space.shape == (len(OBSERVATION_NAMES) + 6,)
    assert env.names == ("M_d_hip", "B_d_hip", "K_d_hip", "M_d_knee", "B_d_knee", "K_d_knee")
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["scenario"] == "nominal" and info["stable"] is True
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert info["params"].shape == (6,) and info["stable"] is True


# --- rewards ------------------------------------------------------------------------------------
@pytest.mark.parametrize("scenario", ["nominal", "weak", "fast-cadence"])
def test_constant_parameter_return_is_minus_J(scenario):
    env = ExoAdmittanceEnv(scenario)
    J = AdmittanceTask(scenario)(PAPER_OPTIMUM)
    total, steps, (_, _, terminated, truncated, info) = run_episode(
        env, params_to_action(PAPER_OPTIMUM, env.bounds))
    assert total == pytest.approx(-J, rel=1e-9)
    assert truncated and not terminated
    assert steps == env.current_scenario.n_steps // 10
    assert info["J"] == pytest.approx(J, rel=1e-12)
    np.testing.assert_allclose(info["params"], PAPER_OPTIMUM, rtol=1e-12)


def test_per_joint_return_is_minus_J():
    p = np.array([2.0, 12.0, 52.0, 3.0, 8.0, 40.0])
    env = ExoAdmittanceEnv(per_joint=True)
    total, _, _ = run_episode(env, params_to_action(p, env.bounds))
    assert total == pytest.approx(-AdmittanceTask(per_joint=True)(p), rel=1e-9)


def test_random_actions_end_nearly_every_episode_early_as_unstable():
    # the README warns RL users of this hard start
    env = ExoAdmittanceEnv()
    early = 0
    for seed in range(6):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        scenario = env.current_scenario
        walk = round(scenario.n_steps * scenario.sim.dt / env.control_dt)  # control steps
        steps, terminated, truncated = 0, False, False
        while not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            steps += 1
        early += terminated and not info["stable"] and steps < 0.9 * walk
    assert early >= 5


def test_instability_terminates_with_the_penalty():
    env = ExoAdmittanceEnv()
    task = AdmittanceTask()
    J = task(UNSTABLE)
    total, steps, (obs, reward, terminated, truncated, info) = run_episode(
        env, params_to_action(UNSTABLE, env.bounds))
    assert terminated and not truncated
    assert info["stable"] is False and info["t_end"] < 0.5
    assert steps == int(np.ceil(info["t_end"] / 0.01 - 1e-9))
    assert total == pytest.approx(-J, rel=1e-9)
    assert -reward > 0.9 * J  # the penalty arrives in the last step's reward
    assert env.observation_space.contains(obs)


def test_float32_actions_give_the_same_episode_up_to_rounding():
    env = ExoAdmittanceEnv()
    a = params_to_action(PAPER_OPTIMUM, env.bounds)
    total64, _, _ = run_episode(env, a)
    total32, _, _ = run_episode(env, a.astype(np.float32))
    assert total32 == pytest.approx(total64, rel=1e-5)


# --- observation ------------------------------------------------------------------------------
def test_observation_matches_the_rollout():
    env = ExoAdmittanceEnv()
    run = AdmittanceTask().rollout(PAPER_OPTIMUM)
    a = params_to_action(PAPER_OPTIMUM, env.bounds)
    obs, _ = env.reset(seed=0)
    stride = env.current_scenario.gait.stride_time
    for j in range(60):
        k = 10 * j  # the observation after j control steps is the state at step k
        np.testing.assert_allclose(obs[0:2], run.q_e[k], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(obs[4:6], run.q_r[k], rtol=1e-6, atol=1e-6)
        phase = 2 * np.pi * run.t[k] / stride
        np.testing.assert_allclose(obs[8:10], [np.sin(phase), np.cos(phase)], atol=1e-6)
        if j > 0:
            np.testing.assert_allclose(obs[10:], a, rtol=1e-6)
        obs, *_ = env.step(a)


def test_non_finite_states_are_observed_on_the_box():
    env = ExoAdmittanceEnv()
    env.reset(seed=0)
    box = env.observation_space
    env._ep.x[0] = np.nan  # NaN goes to the lower bound, infinities to their side
    np.testing.assert_array_equal(env._ep.observe()[0, :8], box.low[:8])
    env._ep.x[0] = np.inf
    np.testing.assert_array_equal(env._ep.observe()[0, :8], box.high[:8])
    env._ep.x[0] = -np.inf
    np.testing.assert_array_equal(env._ep.observe()[0, :8], box.low[:8])


# --- reset, seeding, determinism ----------------------------------------------------------------
def test_same_seed_same_actions_same_trajectory():
    def trajectory(seed):
        env = ExoAdmittanceEnv("sample", per_joint=True)
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(123)
        out = [obs]
        for _ in range(80):
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(-0.3, 0.3, 6))
            out.append(np.append(obs, [reward, terminated, truncated]))
            if terminated or truncated:
                break
        return env.current_scenario, np.concatenate(out)

    s1, t1 = trajectory(7)
    s2, t2 = trajectory(7)
    s3, t3 = trajectory(8)
    assert s1 == s2 and s1 != s3
    np.testing.assert_array_equal(t1, t2)
    assert t1.shape != t3.shape or not np.array_equal(t1, t3)


def test_reset_options_choose_the_scenario_for_one_episode():
    env = ExoAdmittanceEnv()
    _, info = env.reset(options={"scenario": "weak"})
    assert info["scenario"] == "weak"
    env.reset()
    assert env.current_scenario.name == "nominal"
    custom = exo_env.get_scenario("nominal").replace(name="slow", gait__stride_time=1.8)
    env.reset(options={"scenario": custom})
    assert env.current_scenario is custom
    env.reset(seed=3, options={"scenario": "sample"})
    first = env.current_scenario
    env.reset(seed=3, options={"scenario": "sample"})
    assert env.current_scenario == first
    assert first == exo_env.sample_scenario(gym.utils.seeding.np_random(3)[0])
    with pytest.raises(ValueError, match="unknown scenario"):
        env.reset(options={"scenario": "no-such-patient"})


def test_bad_arguments_and_actions():
    with pytest.raises(ValueError, match="unknown scenario"):
        ExoAdmittanceEnv("no-such-patient")
    with pytest.raises(ValueError, match="control_dt"):
        ExoAdmittanceEnv(control_dt=0.0105).reset()
    with pytest.raises(ValueError, match="render_mode"):
        ExoAdmittanceEnv(render_mode="ascii")
    with pytest.raises(TypeError, match="Weights"):
        ExoAdmittanceEnv(weights={"rho_error": 1.0})
    env = ExoAdmittanceEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0], np.float32))
    with pytest.raises(ValueError):
        env.step(np.zeros(4))
    # out of range: clipped onto the box
    *_, info = env.step(np.array([7.0, -7.0, 0.0]))
    np.testing.assert_allclose(info["params"][:2], [50.0, 1.0])


@pytest.mark.parametrize("make", [ExoAdmittanceEnv, ExoAdmittanceTuningEnv,
                                  lambda **kw: ExoAdmittanceVectorEnv(2, **kw)])
def test_arguments_with_a_truth_value_or_a_typo_are_refused(make):
    with pytest.raises(TypeError, match="per_joint must be True or False, got 'no'"):
        make(per_joint="no")
    assert make(per_joint=np.bool_(True)).per_joint is True
    if make is not ExoAdmittanceTuningEnv:  # (a whole walk per step: no control step)
        with pytest.raises(ValueError, match="control_dt must be a positive number"):
            make(control_dt=True)
        assert make(control_dt=np.float32(0.02)).control_dt == pytest.approx(0.02)
    env = make()
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['scenaro'\]"):
        env.reset(seed=0, options={"scenaro": "weak"})
    with pytest.raises(TypeError, match="per_joint"):
        AdmittanceTask(per_joint="yes")


def test_vector_env_refuses_a_non_finite_action_naming_it_and_changes_nothing():
    env = ExoAdmittanceVectorEnv(num_envs=8)
    env.reset(seed=0)
    env.step(np.zeros((8, 3), np.float32))
    before = (env._ep.x.copy(), env._ep.k.copy(), env._ep.adm.copy(), env._ep.acc.copy())
    actions = np.zeros((8, 3), np.float32)
    actions[5, 1] = np.inf
    with pytest.raises(ValueError, match=r"env 5\b.*finite"):
        env.step(actions)
    after = (env._ep.x, env._ep.k, env._ep.adm, env._ep.acc)
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)


def test_control_dt_sets_the_step_length():
    env = ExoAdmittanceEnv(control_dt=0.02)
    total, steps, _ = run_episode(env, params_to_action(PAPER_OPTIMUM, env.bounds))
    assert steps == 140
    assert total == pytest.approx(-AdmittanceTask()(PAPER_OPTIMUM), rel=1e-9)


# --- the tuning environment -------------------------------------------------------------------
def test_tuning_env_reward_is_minus_J():
    env = gym.make("ExoAdmittanceTuning-v0", scenario="weak")
    obs, _ = env.reset(seed=0)
    task = AdmittanceTask("weak")
    for p in (PAPER_OPTIMUM, UNSTABLE):
        obs2, reward, terminated, truncated, info = env.step(
            params_to_action(p, env.unwrapped.bounds))
        assert reward == pytest.approx(-task(p), rel=1e-12)
        assert terminated is True and truncated is False
        assert info["J"] == -reward and info["stable"] == (p is PAPER_OPTIMUM)
        np.testing.assert_array_equal(obs, obs2)
    leg = exo_env.get_scenario("weak").leg
    np.testing.assert_allclose(obs, [leg.body_mass, leg.height, 1.4], rtol=1e-6)


def test_tuning_env_sampled_context():
    env = ExoAdmittanceTuningEnv("sample")
    obs1, _ = env.reset(seed=5)
    obs2, _ = env.reset(seed=5)
    obs3, _ = env.reset(seed=6)
    np.testing.assert_array_equal(obs1, obs2)
    assert not np.array_equal(obs1, obs3)
    s = env._ep.scenario[0]
    _, reward, *_ = env.step(params_to_action(PAPER_OPTIMUM, env.bounds))
    assert reward == pytest.approx(-AdmittanceTask(s)(PAPER_OPTIMUM), rel=1e-12)


# --- the native vector environment --------------------------------------------------------------
def assert_same_step(native, sync):
    """The same step to the last bit: the native env's lanes compute what single envs do."""
    obs_n, rew_n, term_n, trunc_n, info_n = native
    obs_s, rew_s, term_s, trunc_s, info_s = sync
    np.testing.assert_array_equal(obs_n, obs_s)
    np.testing.assert_array_equal(rew_n, rew_s)
    np.testing.assert_array_equal(term_n, term_s)
    np.testing.assert_array_equal(trunc_n, trunc_s)
    assert_same_infos(info_n, info_s)


def assert_same_infos(info_n, info_s):
    assert sorted(info_n) == sorted(info_s)
    for key, value in info_s.items():
        if value.dtype == object:
            assert list(info_n[key]) == list(value), key
        else:
            np.testing.assert_array_equal(info_n[key], value, err_msg=key)


def test_vector_env_matches_sync_over_an_episode_and_autoreset():
    n = 64
    native = gym.make_vec("ExoAdmittance-v0", num_envs=n, vectorization_mode="vector_entry_point")
    sync = gym.make_vec("ExoAdmittance-v0", num_envs=n, vectorization_mode="sync")
    assert isinstance(native, ExoAdmittanceVectorEnv)
    assert native.single_observation_space == sync.single_observation_space
    assert native.single_action_space == sync.single_action_space
    assert native.observation_space == sync.observation_space
    assert native.action_space == sync.action_space
    obs_n, info_n = native.reset(seed=42)
    obs_s, info_s = sync.reset(seed=42)
    np.testing.assert_array_equal(obs_n, obs_s)
    rng = np.random.default_rng(0)
    good = params_to_action(PAPER_OPTIMUM, native.bounds)
    terminated = truncated = autoreset = 0
    for _ in range(300):
        # half the envs explore wildly (many fail early), half stay near a stable optimum
        actions = np.vstack([rng.uniform(-1, 1, (n // 2, 3)),
                             good + rng.normal(0, 0.05, (n // 2, 3))]).astype(np.float32)
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_same_step(out_n, out_s)
        autoreset += int(out_s[4].get("_scenario", np.zeros(1, bool)).sum())
        terminated += int(out_s[2].sum())
        truncated += int(out_s[3].sum())
    assert terminated > 0 and truncated > 0 and autoreset > 0
    native.close()
    sync.close()


@pytest.mark.parametrize("max_steps", [1, 40])
def test_vector_env_max_episode_steps_matches_sync_of_time_limits(max_steps):
    n = 20
    kwargs = {"num_envs": n, "max_episode_steps": max_steps}
    native = gym.make_vec("ExoAdmittance-v0", vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec("ExoAdmittance-v0", vectorization_mode="sync", **kwargs)
    assert native.max_episode_steps == max_steps
    assert_same_infos(native.reset(seed=3)[1], sync.reset(seed=3)[1])
    rng = np.random.default_rng(2)
    good = params_to_action(PAPER_OPTIMUM, native.bounds)
    terminated = truncated = 0
    for _ in range(120):
        actions = np.vstack([rng.uniform(-1, 1, (n // 2, 3)),
                             good + rng.normal(0, 0.05, (n // 2, 3))]).astype(np.float32)
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_same_step(out_n, out_s)
        terminated += int(out_s[2].sum())
        truncated += int(out_s[3].sum())
    assert truncated >= n and (terminated > 0 or max_steps == 1)
    for bad in (0, -2, 2.5, True):
        with pytest.raises(ValueError, match="max_episode_steps"):
            ExoAdmittanceVectorEnv(2, max_episode_steps=bad)
    # -1: no limit, as gym.make reads it
    assert gym.make_vec("ExoAdmittance-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        max_episode_steps=-1).max_episode_steps is None


def test_vector_env_matches_sync_with_sampled_patients_and_seed_lists():
    n, kwargs = 4, {"scenario": "sample", "per_joint": True}
    native = gym.make_vec("ExoAdmittance-v0", num_envs=n,
                          vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec("ExoAdmittance-v0", num_envs=n, vectorization_mode="sync", **kwargs)
    seeds = [3, None, 11, 12]
    obs_n, _ = native.reset(seed=seeds)
    obs_s, _ = sync.reset(seed=seeds)
    np.testing.assert_array_equal(obs_n[[0, 2, 3]], obs_s[[0, 2, 3]])
    native.reset(seed=9)
    sync.reset(seed=9)
    good = params_to_action(np.tile(PAPER_OPTIMUM, 2), native.bounds)
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(700):  # sampled strides differ: episodes of 220-400 steps, 2+ each
        actions = (good + rng.normal(0, 0.05, (n, 6))).astype(np.float32)
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_same_step(out_n, out_s)
        ends += int((out_s[2] | out_s[3]).sum())
    assert ends >= n
    # reset_mask resets only the chosen episodes
    mask = np.array([True, False, False, True])
    obs_n, _ = native.reset(options={"reset_mask": mask, "scenario": "weak"})
    obs_s, _ = sync.reset(options={"reset_mask": mask, "scenario": "weak"})
    np.testing.assert_allclose(obs_n, obs_s, rtol=1e-6, atol=1e-7)
    assert [s.name for s in native._ep.scenario] == ["weak", "sampled", "sampled", "weak"]


def test_vector_env_autoreset_returns_to_the_constructors_scenario():
    # reset options pick the scenario of one episode only: the episodes restarted by autoreset
    # (inside the native env's compiled step) get the constructor's, as SyncVectorEnv's do
    n = 20
    native = gym.make_vec("ExoAdmittance-v0", num_envs=n, vectorization_mode="vector_entry_point")
    sync = gym.make_vec("ExoAdmittance-v0", num_envs=n, vectorization_mode="sync")
    obs_n, _ = native.reset(seed=7, options={"scenario": "weak"})
    obs_s, _ = sync.reset(seed=7, options={"scenario": "weak"})
    np.testing.assert_array_equal(obs_n, obs_s)
    rng = np.random.default_rng(3)
    restarted = 0
    for _ in range(300):  # wild actions: many episodes fail, the others reach the horizon
        actions = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_same_step(out_n, out_s)
        if "_scenario" in out_s[4]:
            names = out_n[4]["scenario"][out_n[4]["_scenario"]]
            assert set(names) == {"nominal"}
            restarted += len(names)
    assert restarted >= n // 2
    assert {s.name for s in native.unwrapped._ep.scenario} <= {"weak", "nominal"}
    native.close()
    sync.close()


@pytest.mark.parametrize("scenario, reset_options", [("sample", {}),
                                                     ("nominal", {"scenario": "fast-cadence"}),
                                                     ("nominal", {})])
def test_vector_env_refusing_an_action_with_an_autoreset_pending_changes_nothing(
        scenario, reset_options):
    # the autoreset's new scenario (for "sample" a draw from the env's RNG) must not be taken
    # before the actions are checked: after the refusal both envs go on alike. (With every
    # episode in the scenario they restart into, nothing is assigned: the compiled step refuses.)
    n = 4
    native = gym.make_vec("ExoAdmittance-v0", num_envs=n, scenario=scenario,
                          vectorization_mode="vector_entry_point")
    sync = gym.make_vec("ExoAdmittance-v0", num_envs=n, scenario=scenario,
                        vectorization_mode="sync")
    native.reset(seed=5, options=dict(reset_options))
    sync.reset(seed=5, options=dict(reset_options))
    rng = np.random.default_rng(0)
    for _ in range(2000):  # until env 0 runs and another env has just ended
        actions = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        actions[0] = 0.0  # (the centre of the box is stable)
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_same_step(out_n, out_s)
        ended = out_s[2] | out_s[3]
        if ended[1:].any() and not ended[0]:
            break
    else:
        pytest.fail("no episode ended")
    bad = np.zeros((n, 3), np.float32)
    bad[0, 1] = np.nan
    for env in (native, sync):
        with pytest.raises(ValueError):
            env.step(bad)
    mask = np.zeros(n, dtype=bool)
    mask[0] = True
    obs_n, info_n = native.reset(options={"reset_mask": mask})
    obs_s, info_s = sync.reset(options={"reset_mask": mask.copy()})
    np.testing.assert_array_equal(obs_n, obs_s)
    assert_same_infos(info_n, info_s)
    for _ in range(5):
        actions = np.zeros((n, 3), np.float32)
        assert_same_step(native.step(actions), sync.step(actions))


def test_vector_env_masked_reset_infos_and_a_changed_scenario_attribute_match_sync():
    n = 5
    native = gym.make_vec("ExoAdmittance-v0", num_envs=n, vectorization_mode="vector_entry_point")
    sync = gym.make_vec("ExoAdmittance-v0", num_envs=n, vectorization_mode="sync")
    _, info_n = native.reset(seed=1)
    _, info_s = sync.reset(seed=1)
    assert_same_infos(info_n, info_s)
    mask = np.array([False, True, False, True, False])
    _, info_n = native.reset(options={"reset_mask": mask, "scenario": "weak"})
    _, info_s = sync.reset(options={"reset_mask": mask.copy(), "scenario": "weak"})
    assert_same_infos(info_n, info_s)  # only the episodes reset have infos
    # autoreset restarts into the env's scenario attribute, read when the episode restarts
    native.set_attr("scenario", ["heavy-tall"] * n)
    sync.set_attr("scenario", "heavy-tall")
    assert native.get_attr("scenario") == sync.get_attr("scenario")
    assert native.get_attr("current_scenario") == sync.get_attr("current_scenario")
    with pytest.raises(ValueError, match="share one scenario"):
        native.set_attr("scenario", ["weak"] + ["nominal"] * (n - 1))
    with pytest.raises(ValueError, match="only 'scenario'"):
        native.set_attr("per_joint", True)
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        native.set_attr("scenario", "nope")
    assert native.scenario == "heavy-tall"
    rng = np.random.default_rng(2)
    restarted = set()
    for _ in range(300):
        actions = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_same_step(out_n, out_s)
        if "_scenario" in out_n[4]:
            restarted |= set(out_n[4]["scenario"][out_n[4]["_scenario"]])
    assert restarted == {"heavy-tall"}


def test_vector_env_info_masks_are_read_only_and_cannot_change_the_autoreset():
    # the mask of the episodes that ended is also the env's own list of the ones to restart
    env = ExoAdmittanceVectorEnv(4)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(300):  # wild actions: some episodes fail
        _, _, terminated, truncated, infos = env.step(rng.uniform(-1, 1, (4, 3)))
        if terminated.any():
            break
    else:
        pytest.fail("no episode failed")
    mask = infos["_rms_T_int_hip"]
    np.testing.assert_array_equal(mask, terminated | truncated)
    with pytest.raises(ValueError, match="read-only"):
        mask[:] = False
    terminated[:] = False  # the returned flags are the caller's to change
    _, _, _, _, infos = env.step(np.zeros((4, 3)))
    np.testing.assert_array_equal(infos["_scenario"], mask)
    with pytest.raises(ValueError, match="read-only"):
        infos["_scenario"][:] = True
    assert list(infos["scenario"][mask]) == ["nominal"] * int(mask.sum())
    assert all(name is None for name in infos["scenario"][~mask])


def test_every_kind_of_step_runs_one_compiled_kernel():
    # numba compiles a kernel once per argument type, and a read-only mask is another type: a
    # second signature of a step kernel would be a second compile (~15 s with a cold cache)
    from exo_env import dynamics

    vec = ExoAdmittanceVectorEnv(20)  # (more than one block: the threaded path)
    vec.reset(seed=0)
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(150):  # wild actions: episodes fail and restart
        _, _, terminated, truncated, _ = vec.step(rng.uniform(-1, 1, (20, 3)))
        ended += int((terminated | truncated).sum())
    mask = np.zeros(20, dtype=bool)
    mask[3] = True
    vec.reset(options={"reset_mask": mask, "scenario": "weak"})
    for _ in range(5):
        vec.step(np.zeros((20, 3), np.float32))
    # actions of any layout: transposed, strided, broadcast (read-only)
    vec.step(np.zeros((3, 20)).T)
    vec.step(np.zeros((20, 6))[:, ::2])
    vec.step(np.broadcast_to(np.zeros(3, np.float32), (20, 3)))
    single = gym.make("exo_env:ExoAdmittance-v0")
    single.reset(seed=0)
    single.step(single.action_space.sample())
    assert ended > 0
    for kernel in (dynamics._step_blocks, dynamics._step_one_block):
        assert len(kernel.signatures) == 1, kernel.signatures


def test_a_scenario_that_fails_to_load_leaves_the_slot_counts_as_they_were(monkeypatch):
    from exo_env import envs

    env = ExoAdmittanceVectorEnv(3)
    env.reset(seed=0)
    before = list(env._ep._users)

    def broken(*args, **kwargs):
        raise RuntimeError("cannot pack")

    monkeypatch.setattr(envs, "PackedScenarios", broken)
    with pytest.raises(RuntimeError, match="cannot pack"):
        env.reset(options={"scenario": "weak"})
    assert env._ep._users == before == [3]


def test_a_lone_episode_whose_new_scenario_fails_to_load_keeps_its_step_count(monkeypatch):
    from exo_env import envs

    env = ExoAdmittanceVectorEnv(1)
    env.reset(seed=0)
    n_sub = env._ep.n_sub
    fine = exo_env.SCENARIOS["nominal"].replace(sim__dt=5e-4)  # twice the integration steps
    monkeypatch.setattr(envs, "PackedScenarios", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        env.reset(options={"scenario": fine})
    assert env._ep.n_sub == n_sub
    monkeypatch.undo()
    before = env.step(np.zeros((1, 3), np.float32))[0]  # it steps its old scenario as before
    again = ExoAdmittanceVectorEnv(1)
    again.reset(seed=0)
    np.testing.assert_array_equal(before, again.step(np.zeros((1, 3), np.float32))[0])


def test_vector_env_shares_packed_scenarios():
    env = ExoAdmittanceVectorEnv(16)
    env.reset(seed=0)
    assert env._ep.tables.shape[0] == 1  # one reference table for 16 nominal episodes
    env.reset(options={"scenario": "sample"})
    assert env._ep.tables.shape[0] <= 16
    in_use = sum(u > 0 for u in env._ep._users)
    assert 1 < in_use == len(set(env._ep.slot)) <= 16  # 16 draws, each episode its own slot
    env.reset()  # all nominal again: one slot serves the 16, the drawn ones are freed
    assert env._ep.tables.shape[0] <= 16
    assert sum(u > 0 for u in env._ep._users) == 1 and len(set(env._ep.slot)) == 1


def test_vector_env_rejects_actions_of_the_wrong_shape():
    env = ExoAdmittanceVectorEnv(3)
    env.reset(seed=0)
    for actions in (np.zeros(9), np.zeros((3, 2)), np.zeros((1, 3))):
        with pytest.raises(ValueError, match=r"shape \(3, 3\)"):
            env.step(actions)


def test_vector_env_rejects_non_finite_actions_naming_the_env():
    env = ExoAdmittanceVectorEnv(3)
    env.reset(seed=0)
    actions = np.zeros((3, 3), np.float32)
    actions[1, 2] = np.inf
    with pytest.raises(ValueError, match=r"env 1"):
        env.step(actions)


# --- rendering --------------------------------------------------------------------------------
def test_rgb_array_frames_change_as_the_leg_swings():
    env = ExoAdmittanceEnv("phase-leading", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (480, 480, 3) and first.dtype == np.uint8
    a = params_to_action(PAPER_OPTIMUM, env.bounds)
    for _ in range(30):
        env.step(a)
    later = env.render()
    assert later.shape == first.shape and later.dtype == np.uint8
    assert np.abs(later.astype(int) - first).sum(axis=-1).astype(bool).mean() > 0.01
    # a failed run is drawn too (tinted background)
    run_episode(env, params_to_action(UNSTABLE, env.bounds))
    assert not np.array_equal(env.render()[5, 240], first[5, 240])
    env.close()


def test_human_mode_and_vector_render():
    env = ExoAdmittanceEnv(render_mode="human")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert env.render() is None
    env.close()
    env.close()
    vec = ExoAdmittanceVectorEnv(2, render_mode="rgb_array")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and all(f.shape == (480, 480, 3) for f in frames)
    vec.close()
    tuning = ExoAdmittanceTuningEnv(render_mode="rgb_array")
    tuning.reset(seed=0)
    start = tuning.render()
    tuning.step(np.zeros(3, np.float32))
    assert tuning.render().shape == start.shape


def test_rendering_without_pygame_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` fail
    env = ExoAdmittanceEnv(render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(gym.error.DependencyNotInstalled, match="pip install pygame-ce"):
        env.render()


def test_step_before_reset_is_refused():
    with pytest.raises(gym.error.ResetNeeded):
        ExoAdmittanceEnv().step(np.zeros(3))
    with pytest.raises(gym.error.ResetNeeded):
        ExoAdmittanceVectorEnv(2).step(np.zeros((2, 3)))


def test_single_env_can_switch_to_a_scenario_with_another_step():
    """Reset options choose the scenario, whatever its integration step."""
    env = ExoAdmittanceEnv()
    env.reset(seed=0)
    fine = exo_env.SCENARIOS["nominal"].replace(sim__dt=5e-4)
    obs, _ = env.reset(options={"scenario": fine})
    assert env.observation_space.contains(obs)
    a = params_to_action([2.0, 12.0, 52.0], env.bounds).astype(np.float32)
    ret, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(a)
        ret += r
        done = term or trunc
    assert ret == pytest.approx(-exo_env.AdmittanceTask(fine)([2.0, 12.0, 52.0]), rel=1e-9)


def test_vector_env_refuses_to_step_sub_environments_never_reset():
    env = ExoAdmittanceVectorEnv(4)
    mask = np.array([False, True, True, True])
    env.reset(seed=0, options={"reset_mask": mask})
    with pytest.raises(gym.error.ResetNeeded, match=r"\[0\]"):
        env.step(np.zeros((4, 3), np.float32))
    env.reset(seed=0)
    env.step(np.zeros((4, 3), np.float32))
