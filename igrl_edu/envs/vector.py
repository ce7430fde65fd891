"""Gymnasium's synchronous vector env in same-step autoreset mode, with less bookkeeping per step.

``SameStepSyncVectorEnv`` is ``gymnasium.vector.SyncVectorEnv(env_fns,
autoreset_mode=AutoresetMode.SAME_STEP)``, the vector env the package's runner steps for every
env without a native vector env of its own (all but the car world), with its
``step`` and its info merging (``_add_info``) written for that one mode: the same loop over the
environments, the same returned arrays and the same info dict (keys in the same order, the same
dtypes, the ``_key`` masks, ``final_obs`` and ``final_info`` where an episode ended). What goes
is generic dispatch per step (over autoreset modes, space types and value types) that costs,
for four cars, about a quarter of the physics. A test compares the two step by step.
"""
from __future__ import annotations

from copy import deepcopy
from typing import Any, Callable, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.vector.utils import concatenate, iterate

#: Python types whose values ``_add_info`` keeps in an array of that type (as gymnasium does).
_SCALAR_TYPES = (int, float, bool)


class SameStepSyncVectorEnv(SyncVectorEnv):
    """``SyncVectorEnv`` with ``autoreset_mode=AutoresetMode.SAME_STEP``, stepped with less overhead.

    Args:
        env_fns: functions that make the environments.
        copy: return a copy of the observations (as gymnasium's class does).
        observation_mode: "same" or "different", as for gymnasium's class.

    When an episode ends, ``step`` returns the next episode's first observation; the finished
    one's last observation and info are in ``info["final_obs"]`` and ``info["final_info"]``.
    """

    def __init__(self, env_fns: Sequence[Callable[[], Any]], copy: bool = True, observation_mode: str = "same"):
        super().__init__(env_fns, copy=copy, observation_mode=observation_mode, autoreset_mode=AutoresetMode.SAME_STEP)

    def step(self, actions):
        """``SyncVectorEnv.step`` in SAME_STEP mode: (obs, rewards, terminations, truncations, infos)."""
        infos = {}
        for i, (action, env) in enumerate(zip(iterate(self.action_space, actions), self.envs)):
            obs, self._rewards[i], self._terminations[i], self._truncations[i], info = env.step(action)
            if self._terminations[i] or self._truncations[i]:
                infos = self._add_info(infos, {"final_obs": obs, "final_info": info}, i)
                obs, info = env.reset()
            self._env_obs[i] = obs
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        obs = self._observations
        if self.copy:
            obs = obs.copy() if isinstance(obs, np.ndarray) else deepcopy(obs)
        return obs, np.copy(self._rewards), np.copy(self._terminations), np.copy(self._truncations), infos

    def _add_info(self, vector_infos: dict, env_info: dict, env_num: int) -> dict:
        """``VectorEnv._add_info``: env ``env_num``'s info into the vector info, key by key.

        Each key holds an array with one entry per env (of the first value's type: a Python or
        NumPy number type, the array's dtype and shape, or objects), and ``_key`` a bool mask of
        the envs that had the key; nested dicts are merged the same way.
        """
        n = self.num_envs
        for key, value in env_info.items():
            if key == "final_obs":  # kept as objects, one observation per env
                array = vector_infos.get(key)
                if array is None:
                    array = np.full(n, fill_value=None, dtype=object)
                array[env_num] = value
            elif isinstance(value, dict):
                array = self._add_info(vector_infos.get(key, {}), value, env_num)
            else:
                array = vector_infos.get(key)
                if array is None:
                    kind = type(value)
                    if kind in _SCALAR_TYPES or issubclass(kind, np.number):
                        array = np.zeros(n, dtype=kind)
                    elif isinstance(value, np.ndarray):
                        array = np.zeros((n, *value.shape), dtype=value.dtype)
                    else:
                        array = np.full(n, fill_value=None, dtype=object)
                array[env_num] = value
            mask_key = "_" + key
            mask = vector_infos.get(mask_key)
            if mask is None:
                mask = np.zeros(n, dtype=np.bool_)
            mask[env_num] = True
            vector_infos[key], vector_infos[mask_key] = array, mask
        return vector_infos
