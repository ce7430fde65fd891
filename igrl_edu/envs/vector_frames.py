"""The last k camera frames of every car of a vector env, stacked along the channels.

:class:`VectorCameraFrames` is, for a vector env in ``AutoresetMode.SAME_STEP``, what a
frame-stacking wrapper around each single env gives (``CameraFrames`` of the from-pixels task):
observations ``(N, k C, H, W)``, oldest frame first; at a reset the first frame fills every
slot (the car has not moved yet). A car whose episode ends in a step starts its new stack from
its new first frame in that same step, and ``info["final_obs"]`` holds the finished episode's
stack (its last k frames), as a ``SyncVectorEnv`` of per-env stacks reports it.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

from igrl_edu.envs.vector_info import objects



class VectorCameraFrames(VectorWrapper):
    """Stacks each car's last ``k`` frames (C, H, W) along the channels: (N, k C, H, W).

    Args:
        env: a vector env of image observations in ``AutoresetMode.SAME_STEP`` (such as
            ``gym.make_vec("igrl_edu/CarWorld-v0", ..., vectorization_mode="vector_entry_point",
            observation="camera")``).
        k: frames per observation (>= 1).

    ``get_state()`` / ``set_state()`` hold the stacks (``{"frames": (N, k C, H, W) array}``); the
    world's snapshot is the env's (``env.unwrapped.get_state()``): a run's checkpoint saves both,
    so that a restored run continues bit for bit.
    """

    def __init__(self, env: VectorEnv, k: int = 2):
        super().__init__(env)
        space = env.single_observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 3:
            raise ValueError(f"VectorCameraFrames stacks images (C, H, W); got observations of shape "
                             f"{getattr(space, 'shape', None)}")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"VectorCameraFrames needs k >= 1 frames; got {k!r}")
        if env.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
            raise ValueError(f"VectorCameraFrames needs a vector env with autoreset_mode=AutoresetMode.SAME_STEP; "
                             f"got {env.metadata.get('autoreset_mode')}")
        c, h, w = space.shape
        self.k, self._channels = k, c
        self.single_observation_space = spaces.Box(np.repeat(space.low, k, axis=0), np.repeat(space.high, k, axis=0),
                                                   (k * c, h, w), space.dtype)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._stack = np.zeros(self.observation_space.shape, dtype=space.dtype)  # (N, k C, H, W)

    def _fill(self, cars: np.ndarray, first: np.ndarray) -> None:
        """Start the stacks of ``cars`` from their first frames ``first`` (len(cars), C, H, W)."""
        self._stack[cars] = np.concatenate([first] * self.k, axis=1)

    def reset(self, *, seed=None, options=None):
        mask = (options or {}).get("reset_mask")  # read first: SyncVectorEnv pops it
        obs, info = self.env.reset(seed=seed, options=options)
        cars = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        self._fill(cars, obs[cars])
        return self._stack.copy(), info

    def step(self, actions):
        obs, rewards, terminated, truncated, info = self.env.step(actions)
        c, stack = self._channels, self._stack
        done = np.flatnonzero(terminated | truncated)
        if len(done):
            # The finished episodes' stacks end with their last frames (obs holds the new first ones).
            finals = [np.concatenate([stack[i, c:], info["final_obs"][i]], axis=0) for i in done.tolist()]
            info = dict(info)
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_obs[done] = objects(finals)
            info["final_obs"] = final_obs
        stack[:, :-c] = stack[:, c:].copy()  # drop the oldest frame
        stack[:, -c:] = obs
        if len(done):
            self._fill(done, obs[done])
        return stack.copy(), rewards, terminated, truncated, info

    # ------------------------------------------------------------------ snapshots
    def get_state(self) -> dict:
        """Every car's stack: ``{"frames": (N, k C, H, W) array}``."""
        return {"frames": self._stack.copy()}

    def set_state(self, state: dict) -> None:
        """Put back the stacks of :meth:`get_state`."""
        if not isinstance(state, dict) or set(state) != {"frames"}:
            got = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"VectorCameraFrames.set_state needs a dict with the key 'frames' (from get_state()); "
                             f"got {got}")
        frames = np.asarray(state["frames"], dtype=self._stack.dtype)
        if frames.shape != self._stack.shape:
            raise ValueError(f"VectorCameraFrames.set_state: frames must have shape {self._stack.shape}; "
                             f"got {frames.shape}")
        self._stack[:] = frames
