"""The native vector environment as a Stable-Baselines3 ``VecEnv``.

SB3 does not take Gymnasium's ``VectorEnv``: ``make_vec_env("ExoAdmittance-v0", n_envs=64)``
builds a ``DummyVecEnv`` that steps 64 single environments one after the other.
:class:`ExoVecEnv` gives SB3 the same episodes from :class:`exo_env.envs.ExoAdmittanceVectorEnv`
(one compiled call per step):

    >>> from stable_baselines3 import PPO
    >>> from stable_baselines3.common.vec_env import VecMonitor
    >>> from exo_env.sb3 import ExoVecEnv
    >>> env = VecMonitor(ExoVecEnv(64, scenario="sample"))
    >>> model = PPO("MlpPolicy", env, n_steps=64, seed=0).learn(8192)

It follows SB3's conventions, as ``DummyVecEnv`` of ``gym.make("ExoAdmittance-v0", **kwargs)``
does, with the same numbers to the last bit for the same seeds and actions:
  * an episode that ends is reset in the same step: the observation returned is the new
    episode's first one, the last is in ``infos[i]["terminal_observation"]``;
  * ``infos[i]["TimeLimit.truncated"]`` marks an episode cut at its horizon, or at
    ``max_episode_steps`` (not failed);
  * rewards are float32, and ``infos`` is a list of one dict per environment, holding what the
    single environment's info holds ("params", "stable", and the metrics when the episode ends
    by itself: failed or at its horizon; a cut at ``max_episode_steps``, as ``TimeLimit``'s,
    carries none);
  * ``seed(s)`` seeds environment i with s + i at the next ``reset()``.

The environments are one object: ``get_attr`` returns its attribute for every index (the
single environment's spaces for ``observation_space`` and ``action_space``, its ``spec`` as
``gym.make`` records it, and each episode's scenario for ``current_scenario``); ``set_attr``
and ``env_method`` apply to all of them at once (``set_attr("scenario", ...)`` sets the scenario
of the episodes that start next), and ``env_method("reset" | "step")`` is refused: use the
VecEnv's own.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as err:  # pragma: no cover - depends on the installation
    raise ImportError("exo_env.sb3 needs Stable-Baselines3: pip install "
                      "'exo-admittance-toolkit[rl]'") from err

from .envs import ExoAdmittanceVectorEnv
from .task import METRIC_NAMES

__all__ = ["ExoVecEnv"]

_METRICS = [key for key in METRIC_NAMES if key != "stable"]  # ("stable" is in every info)


class ExoVecEnv(VecEnv):
    """``num_envs`` episodes of ``ExoAdmittance-v0`` for Stable-Baselines3. Keyword arguments
    are those of :class:`exo_env.envs.ExoAdmittanceEnv` (``scenario``, ``per_joint``,
    ``weights``, ``bounds``, ``control_dt``, ``render_mode``), and ``max_episode_steps`` (as
    ``gym.make``'s ``TimeLimit``); ``venv`` is the Gymnasium vector environment underneath."""

    def __init__(self, num_envs: int = 1, **env_kwargs):
        self.venv = ExoAdmittanceVectorEnv(num_envs, **env_kwargs)
        # what gym.make("ExoAdmittance-v0", **env_kwargs) records as its spec (get_attr("spec"))
        kwargs = {k: v for k, v in env_kwargs.items() if k != "max_episode_steps"}
        self._spec = dataclasses.replace(gym.spec("ExoAdmittance-v0"), kwargs=kwargs,
                                         max_episode_steps=env_kwargs.get("max_episode_steps"))
        super().__init__(self.venv.num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self.metadata["render_fps"] = self.venv.metadata["render_fps"]
        self._actions: np.ndarray | None = None

    # --- the VecEnv interface ----------------------------------------------------------------
    def reset(self) -> np.ndarray:
        n = self.num_envs
        if len(self._options) < n:
            raise ValueError(f"set_options() needs a dict or a list of num_envs={n} dicts, got "
                             f"{len(self._options)}")
        groups: dict[int, list[int]] = {}  # environments sharing one options dict reset together
        for i, options in enumerate(self._options[:n]):
            groups.setdefault(id(options), []).append(i)
        for index in groups.values():
            mask = np.zeros(n, dtype=bool)
            mask[index] = True
            seeds = [self._seeds[i] if mask[i] else None for i in range(n)]
            obs, infos = self.venv.reset(
                seed=seeds, options={**(self._options[index[0]] or {}), "reset_mask": mask})
            for i in index:
                self.reset_infos[i] = self._reset_info(infos, i)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(actions)")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        infos = [{"params": params, "stable": stable, "TimeLimit.truncated": cut}
                 for params, stable, cut in zip(info["params"], info["stable"].tolist(),
                                                (truncated & ~terminated).tolist())]
        if dones.any():  # SB3 resets in the same step: keep the last observation and metrics
            ended = np.flatnonzero(dones)
            with_metrics = info.get("_J", np.zeros(len(dones), bool))  # (not at a time limit)
            for i in ended.tolist():
                if with_metrics[i]:
                    infos[i].update({key: float(info[key][i]) for key in _METRICS})
                infos[i]["terminal_observation"] = obs[i].copy()
            new_obs, reset_info = self.venv.reset(options={"reset_mask": dones})
            obs[dones] = new_obs[dones]
            for i in ended.tolist():
                self.reset_infos[i] = self._reset_info(reset_info, i)
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self):
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render())

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        indices = list(self._get_indices(indices))
        if attr_name == "current_scenario":
            return [self.venv.current_scenarios[i] for i in indices]
        single = {"observation_space": self.venv.single_observation_space,
                  "action_space": self.venv.single_action_space, "spec": self._spec,
                  "metadata": {key: value for key, value in self.venv.metadata.items()
                               if key != "autoreset_mode"}}  # (this one resets in the step)
        value = single[attr_name] if attr_name in single else getattr(self.venv, attr_name)
        return [value] * len(indices)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._all(indices, "set_attr")
        self.venv.set_attr(attr_name, value)  # (only "scenario": the others are fixed)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        self._all(indices, "env_method")
        if method_name in ("reset", "step"):
            raise ValueError(f"env_method({method_name!r}) would bypass the same-step reset: "
                             f"call the VecEnv's own {method_name}()")
        if method_name == "get_wrapper_attr":  # (a gymnasium.Env method: the attribute itself)
            return self.get_attr(*method_args, **method_kwargs)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * self.num_envs

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    # --- helpers -----------------------------------------------------------------------------
    def _all(self, indices, what: str) -> None:
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"{what}: the environments of an ExoVecEnv are one object; it "
                             f"applies to all of them (indices=None), got indices={indices!r}")

    @staticmethod
    def _reset_info(infos: dict, i: int) -> dict:
        """What the single environment's reset() returns as its info."""
        return {"params": infos["params"][i], "stable": True, "scenario": infos["scenario"][i]}
