"""Gymnasium environments of the admittance-tuning task.

* :class:`ExoAdmittanceEnv` (``ExoAdmittance-v0``) — variable admittance: every control step
  (10 ms) the action sets the admittance parameters (M_d, B_d, K_d); the reward is the negative
  cost of eq. 24 accrued over the step.
* :class:`ExoAdmittanceVectorEnv` — the same, ``num_envs`` at once, all advanced by one
  compiled, parallel call (``gym.make_vec(..., vectorization_mode="vector_entry_point")``).
* :class:`ExoAdmittanceTuningEnv` (``ExoAdmittanceTuning-v0``) — one step per episode: the
  action is a parameter vector, the reward −J (a contextual bandit over patients).

The physics is :mod:`exo_env.dynamics` (its docstring has the equations); a control step of
the first two environments is one compiled call there (:func:`exo_env.dynamics.step_kernel`: map
the actions, integrate, reward, restart what an autoreset restarts, observe). Actions in
[−1, 1] are mapped onto the parameter box log-uniformly by :func:`action_to_params` (inverse
:func:`params_to_action`) — use them to feed a known parameter vector to an agent or to read a
policy's action as parameters.

    >>> import gymnasium as gym
    >>> from exo_env.envs import params_to_action
    >>> env = gym.make("exo_env:ExoAdmittance-v0")
    >>> obs, info = env.reset(seed=0)
    >>> a = params_to_action([2.0, 12.0, 52.0], env.unwrapped.bounds)
    >>> obs, reward, terminated, truncated, info = env.step(a)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import dynamics as D
from .model import PackedScenarios, expand_admittance
from .params import Scenario, Weights, is_finite_real
from .scenarios import get_scenario, sample_scenario
from .task import (
    METRIC_NAMES,
    joint_flag,
    metrics_from_accumulators,
    parameter_box,
    parameter_names,
)

__all__ = [
    "ExoAdmittanceEnv", "ExoAdmittanceVectorEnv", "ExoAdmittanceTuningEnv",
    "action_to_params", "params_to_action", "OBSERVATION_NAMES",
]


# --- the action <-> parameter mapping ---------------------------------------------------------
def action_to_params(action, bounds) -> np.ndarray:
    """Parameters for actions in [−1, 1]^d: log-uniform on the box ``bounds`` (d, 2).

    p = exp(log lo + (a + 1)/2 · (log hi − log lo)): −1 is the lower bound, +1 the upper and 0
    the geometric mean (for the paper's box M_d 2.24, B_d 10, K_d 38.7). Log scale because each
    parameter spans one to three decades and what matters is its ratio to the others. Actions
    outside [−1, 1] are clipped; non-finite actions raise ValueError. Works on any leading
    shape (..., d).
    """
    a = np.asarray(action, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"actions must be finite, got {a!r}")
    return _to_params(np.clip(a, -1.0, 1.0), *_log_box(bounds))


def _to_params(a, log_lo, log_span):
    """The mapping itself, for actions already in [−1, 1]: the environments' own compiled
    kernel, so that both give the same parameters to the last bit."""
    a = np.asarray(a, dtype=float)
    flat = np.ascontiguousarray(a.reshape(-1, a.shape[-1]))
    out = np.empty_like(flat)
    D.params_from_actions(flat, log_lo, log_span, out)
    return out.reshape(a.shape)


def params_to_action(params, bounds) -> np.ndarray:
    """The inverse of :func:`action_to_params` (float64; no clipping: parameters outside the
    box give actions outside [−1, 1])."""
    p = np.asarray(params, dtype=float)
    if not np.all(np.isfinite(p) & (p > 0)):
        raise ValueError(f"parameters must be finite and > 0, got {p!r}")
    log_lo, log_span = _log_box(bounds)
    return 2.0 * (np.log(p) - log_lo) / log_span - 1.0


def _log_box(bounds):
    b = np.asarray(bounds, dtype=float)
    log_lo = np.log(b[..., 0])
    return log_lo, np.log(b[..., 1]) - log_lo


# --- the observation ----------------------------------------------------------------------------
#: Names of the observation entries before the parameters (which follow, normalised).
OBSERVATION_NAMES = (
    "q_e_hip", "q_e_knee", "dq_e_hip", "dq_e_knee", "q_r_hip", "q_r_knee",
    "T_int_hip", "T_int_knee", "sin_phase", "cos_phase",
)
#: The observation box (before the parameters): values outside it are clipped into it.
_OBS_HIGH = np.array([math.pi, math.pi, 50.0, 50.0, 2 * math.pi, 2 * math.pi,
                      500.0, 500.0, 1.0, 1.0])


def _observation_space(dim):
    high = np.concatenate([_OBS_HIGH, np.ones(dim)]).astype(np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


def _reset_options(options, allowed=("scenario",)) -> dict:
    """``reset``'s options as a new dict, refusing keys the environment does not know (a typo
    such as "scenaro" would otherwise reset into the default scenario without a word)."""
    if options is not None and not isinstance(options, Mapping):
        raise TypeError(f"reset options must be a dict such as {{'scenario': 'weak'}}, got "
                        f"{options!r}")
    options = dict(options or {})
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; this environment takes "
                         f"{list(allowed)}")
    return options


def _resolve(choice, rng) -> Scenario:
    """A Scenario from a name, a Scenario, "sample" (drawn from ``rng``) or a tuple of names
    and Scenarios (one of them, drawn uniformly from ``rng``)."""
    if isinstance(choice, str) and choice == "sample":
        return sample_scenario(rng)
    if isinstance(choice, tuple):
        return get_scenario(choice[int(rng.integers(len(choice)))])
    return get_scenario(choice)


def _drawn(choice) -> bool:
    """Whether the scenario ``choice`` is drawn anew at every reset ("sample" or a tuple)."""
    return isinstance(choice, tuple) or (isinstance(choice, str) and choice == "sample")


class _Episodes:
    """``n`` simulated episodes side by side: the state every environment here keeps.

    Arrays (one row per episode) are the kernels' own: ``x`` state, ``k`` step counter,
    ``status``, ``acc`` metrics (``acc[:, M_J]`` the fitness so far), ``adm`` the admittance in
    force. ``action`` holds the current parameters normalised to [−1, 1] and ``params`` the same
    in physical units (a view of the first d columns of ``adm``). Episode i reads the packed
    scenario ``sp[slot[i]]``, ``tables[slot[i]]``: a small bank with one slot per distinct
    scenario in use, so that 1 000 episodes of one scenario share one reference table, and
    sampled patients reuse the slots of the ones they replace.
    """

    def __init__(self, n, bounds, weights, control_dt):
        self.n = n
        self.bounds = bounds
        self.dim = len(bounds)
        self.weights = weights
        self.control_dt = control_dt
        self.n_sub = None  # integration steps per control step, fixed by the first scenario
        self._action_shape = (n, self.dim)
        self.x = np.zeros((n, D.N_STATE))
        self.k = np.zeros(n, np.int64)
        self.status = np.full(n, D.FINISHED, np.int64)
        self.acc = np.zeros((n, D.N_METRICS))
        self._log_lo, self._log_span = _log_box(bounds)
        self.action = np.zeros((n, self.dim))
        self.adm = np.ascontiguousarray(
            expand_admittance(_to_params(self.action, self._log_lo, self._log_span)))
        self.params = self.adm[:, :self.dim]  # a view: d = 3 shares (M_d, B_d, K_d)
        self._centre_adm = self.adm[0].copy()  # the admittance at action 0
        self.scenario: list[Scenario | None] = [None] * n
        self.common: Scenario | None = None  # the scenario of every episode, if they share one
        self.names = np.full(n, None, dtype=object)  # the scenarios' names (for infos)
        self.phase_rate = np.zeros(n)  # dt / stride: gait phase per integration step
        self.slot = np.full(n, -1, np.int64)
        self.sp = np.zeros((0, D.N_PARAMS))
        self.tables = np.zeros((0, 1, D.N_REF))
        self._slot_of: dict[Any, int] = {}  # scenario -> slot
        self._key: list[Any] = []  # slot -> scenario
        self._users: list[int] = []  # slot -> number of episodes reading it
        self._high = np.concatenate([_OBS_HIGH, np.ones(self.dim)])
        self._work = D.new_workspace(n)
        self.residual: tuple[np.ndarray, float] | None = None  # (base action, scale): _residual
        # (read-only, as the vector env's restart masks are: numba compiles a kernel once per
        # argument type, and a read-only array is another type)
        self._no_restart = np.zeros(n, dtype=bool)
        self._no_restart.flags.writeable = False
        self._step_kernel = D.step_kernel(n)
        self._kernel_state()

    def _kernel_state(self):
        """The state arguments of :func:`exo_env.dynamics.step_kernel`, in its order, held as one
        tuple: a step passes them without looking each one up. Made again whenever one of them
        is replaced (a new scenario slot, the step count)."""
        self._state = (self._log_lo, self._log_span, self.action, self.x, self.k, self.status,
                       self.n_sub, self.adm, self.sp, self.tables, self.slot, self.acc,
                       self._work, self.phase_rate, self._high, self._centre_adm)

    # --- starting episodes ---------------------------------------------------------------------
    def start(self, index, scenarios):
        """Put the episodes ``index`` (an int or an array) at t = 0 of their ``scenarios`` (one
        each, or one for all), parameters at the centre of the box."""
        index = self.assign(index, scenarios)
        D.start_episodes(index, self.x, self.k, self.status, self.sp, self.tables, self.slot,
                         self.acc)
        self.action[index] = 0.0
        self.adm[index] = self._centre_adm

    def assign(self, index, scenarios) -> np.ndarray:
        """Give the episodes ``index`` their ``scenarios`` (one each, or one for all) for their
        next start, without starting them (:meth:`step` restarts). Returns the index array."""
        index = np.atleast_1d(np.asarray(index, dtype=np.int64))
        if isinstance(scenarios, Scenario):
            scenarios = [scenarios] * len(index)
        changed = False
        try:
            for i, scenario in zip(index.tolist(), scenarios):
                if scenario is not self.scenario[i]:  # (a restart of the same one keeps its slot)
                    changed = True
                    self._assign(i, scenario)
        finally:  # (also when one fails: those before it have their new slots)
            if changed:
                first = self.scenario[0]
                self.common = first if all(s is first for s in self.scenario) else None
                self._kernel_state()
        return index

    def _assign(self, i, scenario: Scenario):
        """Give episode i ``scenario``: check its step count, load it into a bank slot."""
        n_sub = round(self.control_dt / scenario.sim.dt)
        if n_sub < 1 or abs(n_sub * scenario.sim.dt - self.control_dt) > 1e-9 * self.control_dt:
            raise ValueError(
                f"control_dt={self.control_dt} must be a whole multiple of the scenario's "
                f"integration step Simulation.dt={scenario.sim.dt}")
        if n_sub != self.n_sub:
            others_running = any(s is not None for j, s in enumerate(self.scenario) if j != i)
            if self.n_sub is not None and others_running:
                raise ValueError(
                    f"all episodes of a vector environment need the same Simulation.dt; "
                    f"scenario {scenario.name!r} has {scenario.sim.dt}, the others "
                    f"{self.control_dt / self.n_sub}")
        old = self.slot[i]
        if old >= 0:  # (first, so that its slot can take the new scenario)
            self._users[old] -= 1
        try:
            slot = self._load(scenario)
        except BaseException:
            if old >= 0:
                self._users[old] += 1
            raise
        self._users[slot] += 1
        self.n_sub = n_sub  # (the only episode, or the first, sets the step count)
        self.slot[i] = slot
        self.scenario[i] = scenario
        self.names[i] = scenario.name
        self.phase_rate[i] = scenario.sim.dt / scenario.gait.stride_time

    def _load(self, scenario) -> int:
        """The bank slot holding ``scenario``, packing it into a free (or new) slot if needed."""
        try:
            key = scenario
            slot = self._slot_of.get(key)
        except TypeError:  # unhashable (e.g. numpy gait coefficients): never shared
            key, slot = object(), None
        if slot is not None:
            return slot
        packed = PackedScenarios([scenario], self.weights)
        free = [j for j, users in enumerate(self._users) if users == 0]
        if free:
            slot = free[0]
            self._slot_of.pop(self._key[slot], None)
        else:
            slot = len(self._users)
            self._users.append(0)
            self._key.append(None)
            self.sp = np.concatenate([self.sp, np.zeros((1, D.N_PARAMS))])
            self.tables = np.concatenate(
                [self.tables, np.zeros((1, *self.tables.shape[1:]))])
        rows = packed.tables.shape[1]
        if rows > self.tables.shape[1]:
            grown = np.zeros((len(self._users), rows, D.N_REF))
            grown[:, :self.tables.shape[1]] = self.tables
            self.tables = grown
        self.sp[slot] = packed.sp[0]
        self.tables[slot, :rows] = packed.tables[0]
        self._key[slot] = key
        self._slot_of[key] = slot
        return slot

    # --- stepping -------------------------------------------------------------------------------
    def _actions(self, actions) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != self._action_shape:  # (a tuple comparison: this runs every step)
            if not (self.n == 1 and a.shape == (self.dim,)):
                shape = f"({self.dim},)" if self.n == 1 else f"({self.n}, {self.dim})"
                raise ValueError(f"actions must have shape {shape}, got {a.shape}")
            a = a.reshape(self._action_shape)
        if self.residual is not None:  # (NaN stays NaN: it is refused by the kernels' check)
            base, scale = self.residual
            a = np.clip(base + scale * a, -1.0, 1.0)
        # C-contiguous and writeable, as the kernels were compiled for: a transposed, strided
        # or broadcast (read-only) array is another numba type, which would compile anew
        flags = a.flags
        if not (flags.c_contiguous and flags.writeable):
            a = np.array(a, order="C")
        return a

    def actions(self, actions) -> np.ndarray:
        """The actions (n, d) as float64, checked: a non-finite action of a running episode
        raises ValueError naming it."""
        a = self._actions(actions)
        i = D.first_bad_action(a, self.status, 0, self.n)
        if i >= 0:
            self._refuse(i, a)
        return a

    def _refuse(self, i, actions):
        where = f" (env {i})" if self.n > 1 else ""
        raise ValueError(f"action{where} must be finite, got {actions[i]!r}")

    def set_actions(self, actions):
        """Set the parameters of the running episodes from their actions (n, d); clipped to
        [−1, 1]. Rows of finished episodes are ignored (they are about to be reset)."""
        a = self._actions(actions)
        i = D.set_actions(a, self.status, self._log_lo, self._log_span, self.action, self.adm)
        if i >= 0:
            self._refuse(i, a)

    def advance(self, n_sub: int):
        """Integrate every running episode by ``n_sub`` integration steps (the tuning env's
        whole walk; a control step of the others is :meth:`step`)."""
        D.advance_batch(self.x, self.k, self.status, n_sub, self.adm, self.sp, self.tables,
                        self.slot, True, self.acc, self._work)

    def step(self, actions, restart=None):
        """:meth:`set_actions`, :meth:`advance` one control step, restart the (ended) episodes
        flagged in the bool array ``restart`` (in the scenarios :meth:`assign` gave them) and
        :meth:`observe`, in one compiled call. Returns (rewards, observations, flags, number
        ended): flags' rows are terminated, truncated, ended and stable (``D.F_*``)."""
        a = self._actions(actions)
        n = self.n
        rewards = np.empty(n)
        obs = np.empty((n, D.OBS_P + self.dim), np.float32)
        flags = np.empty((4, n), dtype=bool)
        i, n_ended = self._step_kernel(a, self._no_restart if restart is None else restart,
                                       rewards, obs, flags, *self._state)
        if i >= 0:
            self._refuse(i, a)
        return rewards, obs, flags, n_ended

    def observe(self) -> np.ndarray:
        """The observations (n, 10 + d) as float32, clipped into the observation box."""
        obs = np.empty((self.n, D.OBS_P + self.dim), np.float32)
        D.observe(self.x, self.k, self.slot, self.tables, self.phase_rate, self.action,
                  self._high, obs)
        return obs

    def metrics(self, i) -> dict:
        return metrics_from_accumulators(self.acc[i], int(self.status[i]))

    def metric_columns(self, mask) -> np.ndarray:
        """The metrics as columns (METRIC_NAMES × episodes) of the episodes where ``mask``,
        zero elsewhere."""
        table = np.zeros((len(METRIC_NAMES), self.n))
        D.metric_columns(self.acc, self.status, mask, table)
        return table

    def draw(self, renderer, i):
        """Draw episode i with ``renderer`` (a :class:`exo_env.render.LegRenderer`)."""
        sp, x, k = self.sp[self.slot[i]], self.x[i], int(self.k[i])
        ref = self.tables[self.slot[i], 2 * k]
        q_ref = ref[D.R_QD:D.R_QD + 2] + x[D.X_DQ:D.X_DQ + 2]
        p = self.params[i]
        lines = [f"{self.scenario[i].name}   t = {k * sp[D.DT]:.2f} s"]
        for j, joint in enumerate(("",) if self.dim == 3 else ("hip ", "knee ")):
            m, b, kd = p[3 * j:3 * j + 3]
            lines.append(f"{joint}M_d {m:.2f}  B_d {b:.1f}  K_d {kd:.1f}")
        failed = self.status[i] == D.FAILED
        if failed:
            lines.append("unstable: stopped by the safety supervisor")
        clean = np.nan_to_num(x, posinf=0.0, neginf=0.0)
        return renderer.draw(
            l1=sp[D.L1], l2=sp[D.L2], cuffs=(sp[D.S_R1], sp[D.S_R2]),
            q_wearer=clean[D.X_QH:D.X_QH + 2], q_exo=clean[D.X_QE:D.X_QE + 2],
            q_ref=np.nan_to_num(q_ref), torque=clean[D.X_TF:D.X_TF + 2],
            lines=lines, failed=failed)


def _make_renderer(mode, fps):
    from .render import LegRenderer

    return LegRenderer(mode, fps=fps)


class _ScenarioChoice:
    """The environments' ``scenario`` attribute (the scenario of the episodes that start next),
    checked whenever it is set — by the constructor, or later with ``set_attr`` — so that an
    unknown name fails there, not at an autoreset hundreds of steps later."""

    @property
    def scenario(self):
        return self._scenario

    @scenario.setter
    def scenario(self, value):
        if isinstance(value, list):  # (a tuple, so that it stays hashable and unchanged)
            value = tuple(value)
        if isinstance(value, tuple):
            if not value:
                raise ValueError("scenario: an empty list of scenarios")
            value = tuple(get_scenario(v) for v in value)
        elif not (isinstance(value, str) and value == "sample"):
            get_scenario(value)  # raises naming the valid choices
        self._scenario = value


def _configure(env, scenario, per_joint, weights, bounds, control_dt, render_mode):
    """Check and store the arguments the three environments share."""
    weights = Weights() if weights is None else weights
    if not isinstance(weights, Weights):
        raise TypeError(f"weights must be exo_env.Weights, got {type(weights).__name__}")
    if not (is_finite_real(control_dt) and control_dt > 0):
        raise ValueError(f"control_dt must be a positive number of seconds, got {control_dt!r}")
    modes = env.metadata["render_modes"]
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}")
    env.weights = weights
    env.scenario = scenario
    env.per_joint = joint_flag(per_joint)
    env.bounds = parameter_box(bounds, env.per_joint)
    env.names = parameter_names(env.per_joint)
    env.dim = len(env.names)
    env.control_dt = float(control_dt)
    env.render_mode = render_mode


def _render_one(env, started: bool):
    """``render()`` of the single-episode environments: a frame of episode 0."""
    if env.render_mode is None:
        gym.logger.warn(
            "render() called without a render mode; create the environment with "
            'render_mode="rgb_array" or "human".')
        return None
    if not started:
        raise gym.error.ResetNeeded("call reset() before render()")
    if env._renderer is None:
        env._renderer = _make_renderer(env.render_mode, env.metadata["render_fps"])
    return env._ep.draw(env._renderer, 0)


def _close_renderer(env):
    if env._renderer is not None:
        env._renderer.close()
        env._renderer = None


def _residual(env, residual_to, residual_scale):
    """Check the residual option and give it to the environment's episodes.

    With ``residual_to`` (parameters in physical units, shape (d,), inside the box) an action
    ``a`` sets the parameters of the normalised action ``clip(b + residual_scale · a, −1, 1)``,
    b = :func:`params_to_action` (``residual_to``): an offset in log-parameter space, so that a
    zero action holds ``residual_to`` and a policy only has to learn a correction. The
    environment's ``residual_to`` is what the zero action holds exactly: the given parameters
    to the rounding of one log and exp. The observed parameters are the ones in force.
    """
    if residual_to is None:
        env.residual_to = None
        return
    base = np.asarray(residual_to, dtype=float)
    if base.shape != (env.dim,):
        raise ValueError(f"residual_to must be {env.dim} parameters {env.names}, "
                         f"got shape {base.shape}")
    if not (np.all(np.isfinite(base)) and np.all(base >= env.bounds[:, 0])
            and np.all(base <= env.bounds[:, 1])):
        raise ValueError(f"residual_to must lie inside the parameter box {env.bounds.tolist()}, "
                         f"got {base.tolist()}")
    if not (is_finite_real(residual_scale) and residual_scale > 0):
        raise ValueError(f"residual_scale must be a positive number, got {residual_scale!r}")
    action = params_to_action(base, env.bounds)
    env._ep.residual = (action, float(residual_scale))
    env.residual_to = action_to_params(action, env.bounds)  # what the zero action holds


class ExoAdmittanceEnv(_ScenarioChoice, gym.Env):
    r"""Variable admittance control of a lower-limb rehabilitation exoskeleton.

    ## Description

    A wearer's swing leg (hip and knee, 2 links) is strapped at thigh and shank to a 2-link
    exoskeleton walking a prescribed gait q_d (Winter's). The interaction torque T_int the
    straps pass, filtered by the torque sensor, drives the admittance filter (seed eqs 2–4)

        M_d Δq̈ + B_d Δq̇ + K_d Δq = −T_f (T_int as sensed),      q_r = q_d + Δq,

    and the exoskeleton's inner position loop tracks q_r with saturating actuators. The wearer
    pushes toward an intended gait that differs from q_d (amplitude, offset, phase, cadence;
    see :class:`exo_env.Wearer`). Small M_d against the stiff straps makes the loop unstable.
    The agent chooses (M_d, B_d, K_d) every ``control_dt``, so it can vary the admittance over
    the gait cycle: low where the wearer should lead, stiff where the exoskeleton should. The
    equations are in :mod:`exo_env.dynamics`; every constant is a documented field of the
    scenario (:mod:`exo_env.params`).

    ## Action Space

    ``Box(-1, 1, (d,), float32)``, d = 3 — (M_d, B_d, K_d) for both joints — or d = 6 with
    ``per_joint=True`` — (M_d, B_d, K_d) of the hip, then of the knee. Each entry maps onto its
    range log-uniformly (:func:`action_to_params`): −1 is the lower bound, +1 the upper, 0 the
    geometric mean. Default ranges (the paper's box): M_d 0.1–50 kg·m², B_d 1–100 N·m·s/rad,
    K_d 10–150 N·m/rad. Actions outside [−1, 1] are clipped; a non-finite action raises
    ValueError. The parameters hold for the whole control step.

    ## Observation Space

    ``Box(float32)`` of shape (10 + d,): what the exoskeleton's controller measures. Values
    beyond the bounds below (possible only in the step that ends a run for instability) are
    clipped into them; a NaN becomes the lower bound.

    | Num    | Observation                                             | Unit  | Bounds  |
    |--------|---------------------------------------------------------|-------|---------|
    | 0, 1   | exoskeleton joint angles q_e (hip, knee) — encoders      | rad   | ±π      |
    | 2, 3   | exoskeleton joint velocities q̇_e                        | rad/s | ±50     |
    | 4, 5   | reference the inner loop tracks, q_r = q_d + Δq         | rad   | ±2π     |
    | 6, 7   | sensed (low-pass filtered) interaction torque T_int     | N·m   | ±500    |
    | 8, 9   | sin and cos of 2π·(gait phase), phase = t / T_stride    | –     | ±1      |
    | 10 ... | the current parameters, normalised as the action is     | –     | ±1      |

    Angles: the hip's is the thigh's angle from the downward vertical (flexion +), the knee's
    its flexion. T_int is the load the wearer puts on the exoskeleton (the paper's sign); the
    wearer pushes with −T_int. The wearer's own angles are *not* observed. The names are
    :data:`OBSERVATION_NAMES` followed by ``env.names``. Entries are in physical units, not
    normalised: for learning, wrap with ``NormalizeObservation`` (or SB3's ``VecNormalize``).

    ## Rewards

    −(J after − J before) over the control step, J the paper's fitness (eq. 24):
    J = ∫ ρ1 (|e_hip| + |e_knee|) + ρ2 (|T_int,hip| + |T_int,knee|) dt with e = q_d − q_e
    (ρ1, ρ2 and their defaults: :class:`exo_env.Weights`). The rewards of an episode sum to
    −J, so an episode held at constant parameters returns exactly
    −``AdmittanceTask(scenario)(params)``. J is capped at ``unstable_cost × horizon``; when the
    run goes unstable, that step's reward brings the return to the documented penalty
    −unstable_cost · T_h · (2 − t_fail / T_h), worse than every stable episode.

    ## Starting State

    Where the scenario's passive warm-up walk (``Simulation.warmup_strides``) ended: wearer and
    exoskeleton walking together, settled, the admittance at rest (Δq = 0) and about to be
    switched on; parameters at the centre of the box (action 0). The start is deterministic;
    only the scenario can be random (``"sample"``).

    ## Episode End

    * Truncation: the horizon, ``Simulation.strides`` strides (2 × 1.4 s = 280 steps on
      "nominal").
    * Termination: the safety supervisor stops an unstable run — non-finite state, a joint
      beyond its angle or speed limit, sustained chatter, or an actuator that stays saturated
      (:class:`exo_env.Simulation`).

    ## Arguments

    * ``scenario``: a name from ``exo_env.SCENARIOS``, a :class:`exo_env.Scenario`,
      ``"sample"`` — a new random patient (:func:`exo_env.sample_scenario`) at every reset,
      drawn from the environment's ``np_random`` — or a list of names and Scenarios, one of
      which is drawn uniformly from ``np_random`` at every reset (a fixed population of
      training patients, say).
    * ``per_joint``: separate hip and knee parameters (d = 6).
    * ``weights``: :class:`exo_env.Weights` (ρ1, ρ2, the penalty).
    * ``bounds``: the (3, 2) box of (M_d, B_d, K_d); default the paper's.
    * ``control_dt``: seconds per step, a multiple of the 1 ms integration step (default 0.01).
    * ``render_mode``: ``"rgb_array"`` (480×480×3 uint8 frames) or ``"human"`` (a pygame
      window at real time).
    * ``residual_to``, ``residual_scale``: residual control. The action offsets the base
      parameters ``residual_to`` in the normalised (log-parameter) space: the parameters are
      those of the action ``clip(params_to_action(residual_to) + residual_scale · a, −1, 1)``,
      so that the zero action holds the base admittance (a sound controller before any
      learning). Default None: the action is the normalised parameters themselves.

    ``reset(seed=..., options={"scenario": name | Scenario | "sample"})`` picks the scenario of
    that episode only; later resets return to the constructor's choice.

    ``info`` of every step: ``"params"`` (the parameters in force, physical units, shape (d,))
    and ``"stable"``; at the end of the episode also the metrics of
    :meth:`exo_env.AdmittanceTask.evaluate` (J, its two terms, peak/RMS interaction torque,
    RMS tracking and inner-loop errors per joint, ``t_end``). ``reset`` returns ``"params"``,
    ``"stable"`` and ``"scenario"`` (its name).

    ## Vectorized environment

    ``gym.make_vec("ExoAdmittance-v0", num_envs=64, vectorization_mode="vector_entry_point")``
    gives :class:`ExoAdmittanceVectorEnv`: the same episodes, step for step, as ``"sync"``.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(self, scenario="nominal", *, per_joint: bool = False,
                 weights: Weights | None = None, bounds=None, control_dt: float = 0.01,
                 render_mode: str | None = None, residual_to=None, residual_scale: float = 1.0):
        _configure(self, scenario, per_joint, weights, bounds, control_dt, render_mode)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.control_dt}
        self.action_space = spaces.Box(-1.0, 1.0, (self.dim,), np.float32)
        self.observation_space = _observation_space(self.dim)
        self._ep = _Episodes(1, self.bounds, self.weights, self.control_dt)
        _residual(self, residual_to, residual_scale)
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        choice = _reset_options(options).get("scenario", self.scenario)
        super().reset(seed=seed)
        self._ep.start(0, _resolve(choice, self.np_random))
        if self.render_mode == "human":
            self.render()
        return self._ep.observe()[0], self._reset_info()

    @property
    def current_scenario(self) -> Scenario | None:
        """The scenario of the current episode (None before the first reset)."""
        return self._ep.scenario[0]

    def _reset_info(self):
        return {"params": self._ep.params[0].copy(), "stable": True,
                "scenario": self._ep.scenario[0].name}

    def step(self, action):
        ep = self._ep
        if ep.scenario[0] is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if ep.status[0] != D.RUNNING:
            gym.logger.warn("step() called after the episode ended; call reset() first.")
        rewards, obs, flags, _ = ep.step(action)
        terminated, truncated = bool(flags[D.F_TERMINATED, 0]), bool(flags[D.F_TRUNCATED, 0])
        info = {"params": ep.params[0].copy(), "stable": not terminated}
        if terminated or truncated:
            info.update(ep.metrics(0))
        if self.render_mode == "human":
            self.render()
        return obs[0], float(rewards[0]), terminated, truncated, info

    def render(self):
        return _render_one(self, started=self._ep.scenario[0] is not None)

    def close(self):
        _close_renderer(self)


class ExoAdmittanceVectorEnv(_ScenarioChoice, VectorEnv):
    """``num_envs`` copies of :class:`ExoAdmittanceEnv` stepped together.

    A step is one compiled call, parallel over blocks of episodes
    (:func:`exo_env.dynamics.step_kernel`). Same arguments, spaces (batched), rewards and
    info keys as the single environment, and the semantics of Gymnasium's ``SyncVectorEnv``:
    next-step autoreset (the step after an episode ends resets it, returning its first
    observation with reward 0 and both flags False; the action is ignored), ``reset(seed=s)``
    seeds episode i with s + i (a list gives one seed per episode), reset options apply to
    every episode (``"reset_mask"`` resets only some; the infos then fill only those). An
    autoreset episode starts ``self.scenario`` (the constructor's; a fresh sample for
    ``"sample"``). One difference from SyncVectorEnv's infos: the ``_key`` masks are read-only,
    and one array may serve several keys. ``render()`` returns a tuple of frames.

    ``max_episode_steps`` (what ``gym.make_vec`` passes a vector entry point; None or -1: no
    limit, as for ``gym.make``) truncates every episode after that many steps, as Gymnasium's
    ``TimeLimit`` does the single environment's, so that the two agree with ``SyncVectorEnv``
    step for step: such a truncation's infos carry no metrics (the episode did not end by
    itself).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario="nominal", *, per_joint: bool = False,
                 weights: Weights | None = None, bounds=None, control_dt: float = 0.01,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 residual_to=None, residual_scale: float = 1.0):
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_episode_steps is not None and not (
                isinstance(max_episode_steps, (int, np.integer))
                and not isinstance(max_episode_steps, bool)
                and (max_episode_steps >= 1 or max_episode_steps == -1)):
            raise ValueError(f"max_episode_steps must be None, -1 (none, as gym.make reads it) "
                             f"or a positive integer, got {max_episode_steps!r}")
        self.max_episode_steps = (None if max_episode_steps in (None, -1)
                                  else int(max_episode_steps))
        _configure(self, scenario, per_joint, weights, bounds, control_dt, render_mode)
        self.num_envs = int(num_envs)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.control_dt}
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.dim,), np.float32)
        self.single_observation_space = _observation_space(self.dim)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._ep = _Episodes(self.num_envs, self.bounds, self.weights, self.control_dt)
        _residual(self, residual_to, residual_scale)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._autoreset = self._ep._no_restart  # ended at the last step (read-only, as all)
        self._any_autoreset = False
        self._metric_keys = [(key, f"_{key}", row) for row, key in enumerate(METRIC_NAMES)
                             if key != "stable"]  # ("stable" is in every step's infos)
        self._every = np.ones(self.num_envs, dtype=bool)
        self._every.flags.writeable = False
        self._elapsed = np.zeros(self.num_envs, np.int64)  # steps since each episode's start
        self._all_reset = False
        self._renderers = None

    @property
    def current_scenarios(self) -> tuple[Scenario | None, ...]:
        """The scenario of each current episode (None for one never reset)."""
        return tuple(self._ep.scenario)

    def get_attr(self, name: str) -> tuple:
        """An attribute of every sub-environment, as ``SyncVectorEnv.get_attr`` gives it: the
        episodes share the environment's attributes, and ``current_scenario`` is each one's."""
        if name == "current_scenario":
            return self.current_scenarios
        return (getattr(self, name),) * self.num_envs

    def set_attr(self, name: str, values) -> None:
        """As ``SyncVectorEnv.set_attr``, for ``scenario`` (the others are fixed at
        construction): one value for every sub-environment, or a list or tuple of one each —
        equal ones, as the episodes share the attribute."""
        if name != "scenario":
            raise ValueError(f"set_attr: only 'scenario' can be set on {type(self).__name__} "
                             f"(the other attributes are fixed at construction), got {name!r}")
        if isinstance(values, (list, tuple)):
            if len(values) != self.num_envs:
                raise ValueError(f"set_attr: {len(values)} values for {self.num_envs} "
                                 f"sub-environments")
            if any(not (v is values[0] or v == values[0]) for v in values):
                raise ValueError("set_attr: the episodes of a native vector env share one "
                                 "scenario attribute; for different ones per episode, use "
                                 "reset options or SyncVectorEnv")
            values = values[0]
        self.scenario = values

    def _rng(self, i):
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        n = self.num_envs
        options = _reset_options(options, ("scenario", "reset_mask"))  # (before any seeding)
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(
                    f"a list of seeds must have num_envs={n} entries, got {len(seeds)}")
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,)
                  and mask.any()):
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with a "
                             f"True entry, got {mask!r}")
        choice = options.get("scenario", self.scenario)
        index = np.flatnonzero(mask)
        for i in index.tolist():
            if seeds[i] is not None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        self._ep.start(index, [_resolve(choice, self._rng(i)) for i in index.tolist()])
        self._autoreset = self._autoreset & ~mask
        self._autoreset.flags.writeable = False
        self._elapsed[mask] = 0
        self._any_autoreset = bool(self._autoreset.any())
        self._all_reset = all(s is not None for s in self._ep.scenario)
        obs = self._ep.observe()
        # as SyncVectorEnv's: only the episodes reset have infos
        reset = mask.copy()
        reset.flags.writeable = False
        infos = {"params": np.where(mask[:, None], self._ep.params, 0.0), "_params": reset,
                 "stable": mask.copy(), "_stable": reset}
        return obs, self._add_scenario_names(infos, reset)

    def step(self, actions):
        ep = self._ep
        if not self._all_reset:  # as SyncVectorEnv: every sub-environment must have been reset
            never = [i for i, s in enumerate(ep.scenario) if s is None]
            raise gym.error.ResetNeeded(
                f"call reset() before step(): sub-environments {never[:8]} were never reset")
        # next-step autoreset: the episodes that ended at the last step restart in this one's
        # compiled call, in self.scenario (a fresh sample for "sample")
        restart, any_restart = self._autoreset, self._any_autoreset
        if any_restart:
            if _drawn(self.scenario):
                actions = ep.actions(actions)  # refused before the RNGs draw
                index = np.flatnonzero(restart).tolist()
                ep.assign(index, [_resolve(self.scenario, self._rng(i)) for i in index])
            elif ep.common is not get_scenario(self.scenario):  # (else they have it already)
                actions = ep.actions(actions)  # refused before anything changes
                ep.assign(np.flatnonzero(restart), get_scenario(self.scenario))
        rewards, obs, flags, n_ended = ep.step(actions, restart)
        terminated, truncated, ended, stable = flags  # (the rows D.F_*, in their order)
        ended.flags.writeable = False  # it is the infos' mask of this step's and the next's
        infos = self._infos(stable, ended, n_ended > 0, restart, any_restart)
        if self.max_episode_steps is not None:
            ended, n_ended = self._time_limit(restart, truncated, ended, n_ended)
        self._autoreset, self._any_autoreset = ended, n_ended > 0
        return obs, rewards, terminated, truncated, infos

    def _time_limit(self, restarted, truncated, ended, n_ended):
        """TimeLimit's count: truncate (in place) the episodes at ``max_episode_steps``; they
        stop (not advanced again) and restart at the next step. Returns the autoreset mask and
        its count."""
        elapsed = self._elapsed
        elapsed += 1
        elapsed[restarted] = 0  # (this step was their reset)
        limit = elapsed >= self.max_episode_steps
        if not limit.any():
            return ended, n_ended
        truncated |= limit
        self._ep.status[limit & ~ended] = D.FINISHED
        ended = ended | limit
        ended.flags.writeable = False
        return ended, int(ended.sum())

    def _infos(self, stable, ended, any_ended, started, any_started):
        """The infos of a step, as SyncVectorEnv would assemble them from the single
        environments': arrays with ``_key`` masks (read-only; one may serve several keys)."""
        ep = self._ep
        infos = {"params": ep.params.copy(), "_params": self._every,
                 "stable": stable, "_stable": self._every}
        if any_started:
            self._add_scenario_names(infos, started)
        if any_ended:  # the metrics of the episodes that ended, 0 elsewhere
            table = ep.metric_columns(ended)
            for key, mask_key, row in self._metric_keys:
                infos[key] = table[row]
                infos[mask_key] = ended
        return infos

    def _add_scenario_names(self, infos, started):
        """infos["scenario"]: the scenario names of the episodes that ``started``."""
        infos["scenario"] = np.where(started, self._ep.names, None)
        infos["_scenario"] = started  # (read-only)
        return infos

    def render(self):
        if self.render_mode is None:
            gym.logger.warn('render() called without a render mode; use render_mode="rgb_array".')
            return None
        if self._ep.scenario[0] is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self._renderers is None:
            self._renderers = [_make_renderer(self.render_mode, self.metadata["render_fps"])
                               for _ in range(self.num_envs)]
        return tuple(self._ep.draw(r, i) for i, r in enumerate(self._renderers))

    def close_extras(self, **kwargs):
        for r in self._renderers or ():
            r.close()
        self._renderers = None


class ExoAdmittanceTuningEnv(_ScenarioChoice, gym.Env):
    """Admittance tuning as a one-step episode: a parameter vector in, −J out.

    ## Description

    The optimisation task of :class:`exo_env.AdmittanceTask` for RL and bandit algorithms:
    each episode is one whole simulated walk (2 strides) at constant parameters.

    ## Action Space

    ``Box(-1, 1, (d,), float32)`` mapped onto the parameter box exactly as in
    :class:`ExoAdmittanceEnv` (:func:`action_to_params`); d = 3 or 6 (``per_joint``).

    ## Observation Space

    ``Box(float32)`` of shape (3,), what a clinician knows about the session before it starts:

    | Num | Observation            | Unit | Bounds    |
    |-----|------------------------|------|-----------|
    | 0   | wearer's body mass     | kg   | 30 – 200  |
    | 1   | wearer's height        | m    | 1.0 – 2.5 |
    | 2   | treadmill stride time  | s    | 0.5 – 5   |

    Constant for a fixed scenario; with ``"sample"`` it is the context of a contextual bandit.
    The same observation is returned by ``reset`` and ``step``.

    ## Rewards

    −J (seed eq. 24, :class:`exo_env.Weights`) of the episode: identical to
    ``-AdmittanceTask(scenario)(params)``. Unstable parameters score the finite penalty.

    ## Episode End

    Every step terminates (``terminated=True``). Stepping again without ``reset`` evaluates
    the new action on the same scenario.

    ## Arguments

    ``scenario``, ``per_joint``, ``weights``, ``bounds``, ``render_mode`` as for
    :class:`ExoAdmittanceEnv`; reset options too (``{"scenario": ...}``). ``info`` of a step:
    the metrics (as :meth:`exo_env.AdmittanceTask.evaluate`) and ``"params"``. ``render()``
    draws the last instant of the evaluated walk (the start pose before any step).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}
    _OBS_LOW = np.array([30.0, 1.0, 0.5], dtype=np.float32)
    _OBS_HIGH = np.array([200.0, 2.5, 5.0], dtype=np.float32)

    def __init__(self, scenario="nominal", *, per_joint: bool = False,
                 weights: Weights | None = None, bounds=None, render_mode: str | None = None):
        _configure(self, scenario, per_joint, weights, bounds, 1.0, render_mode)
        self.action_space = spaces.Box(-1.0, 1.0, (self.dim,), np.float32)
        self.observation_space = spaces.Box(self._OBS_LOW, self._OBS_HIGH, dtype=np.float32)
        self._ep = None
        self._obs = None
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        choice = _reset_options(options).get("scenario", self.scenario)
        super().reset(seed=seed)
        scenario = _resolve(choice, self.np_random)
        if self._ep is None or self._ep.control_dt != scenario.sim.dt:
            # advanced by a whole episode at once (step), so its "control step" is one dt
            self._ep = _Episodes(1, self.bounds, self.weights, scenario.sim.dt)
        self._ep.start(0, scenario)
        s = scenario
        self._obs = np.clip(
            np.array([s.leg.body_mass, s.leg.height, s.gait.stride_time], dtype=np.float32),
            self._OBS_LOW, self._OBS_HIGH)
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), {"scenario": scenario.name}

    def step(self, action):
        if self._ep is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        ep = self._ep
        ep.start(0, ep.scenario[0])
        ep.set_actions(action)
        ep.advance(n_sub=ep.scenario[0].n_steps)
        info = ep.metrics(0)
        info["params"] = ep.params[0].copy()
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), -info["J"], True, False, info

    def render(self):
        return _render_one(self, started=self._ep is not None)

    def close(self):
        _close_renderer(self)
