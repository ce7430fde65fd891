"""Wrappers put around the worlds: what a policy sees (a stack of camera frames), what a drive records.

- ``CameraFrames``: the last ``k`` camera frames stacked along the channels. One frame shows
  where the road goes but not how fast the car moves; two show the motion (CIL, the paper's
  ref. [4], feeds the speed to its network as a measurement instead).
- ``newest_frame``: the newest frame of such a stack, as a picture.
- ``FrameInInfo``: ``render()`` in the info of every reset and step, so that the last frame of
  an episode survives a vector env's autoreset; ``VectorFrameInInfo`` the same for every car of
  the native vector car world.

A wrapper that keeps state between steps (the frame stack) has ``get_state()`` and
``set_state(state)`` for its own state, beside the world's snapshot (``env.unwrapped.get_state()``):
a training run's checkpoint saves both, so that a resumed run continues bit for bit.
"""
from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper


class CameraFrames(gym.ObservationWrapper):
    """The last ``k`` camera frames, oldest first, stacked along the channels: (k C, H, W).

    At a reset the first frame fills every slot (the car has not moved yet). The stack lives in
    this wrapper: ``get_state()`` returns it (the world's snapshot, ``env.unwrapped.get_state()``,
    does not hold it) and ``set_state`` puts it back.
    """

    def __init__(self, env: gym.Env, k: int = 2):
        super().__init__(env)
        space = env.observation_space
        if len(space.shape) != 3:
            raise ValueError(f"CameraFrames stacks images (C, H, W); got observations of shape {space.shape}")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"CameraFrames needs k >= 1 frames; got {k!r}")
        c, h, w = space.shape
        self.k = k
        self.observation_space = gym.spaces.Box(
            np.repeat(space.low, k, axis=0), np.repeat(space.high, k, axis=0), (k * c, h, w), space.dtype)
        self._frames: deque = deque(maxlen=k)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._frames.clear()
        self._frames.extend([obs] * self.k)
        return self.observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._frames.append(obs)
        return self.observation(obs), reward, terminated, truncated, info

    def observation(self, obs) -> np.ndarray:
        return np.concatenate(self._frames, axis=0)

    def get_state(self) -> dict:
        """The stack: ``{"frames": (k C, H, W) array, oldest frame first}`` (empty before the first reset)."""
        return {"frames": np.concatenate(self._frames, axis=0) if self._frames else None}

    def set_state(self, state: dict) -> None:
        """Put back a stack from :meth:`get_state`."""
        frames = state.get("frames") if isinstance(state, dict) else None
        if frames is None:
            self._frames.clear()
            return
        frames = np.asarray(frames, dtype=self.observation_space.dtype)
        if frames.shape != self.observation_space.shape:
            raise ValueError(f"CameraFrames.set_state: frames must have shape {self.observation_space.shape}; "
                             f"got {frames.shape}")
        self._frames.clear()
        self._frames.extend(np.split(frames, self.k, axis=0))


def newest_frame(obs: np.ndarray, channels: int = 3) -> np.ndarray:
    """The newest camera frame of a stacked observation (k C, H, W) as an (H, W, C) picture."""
    return np.moveaxis(np.asarray(obs)[-channels:], 0, -1)


class FrameInInfo(gym.Wrapper):
    """Puts ``render()`` into the info of every reset and step (so the last frame of an episode survives
    the vector env's autoreset). It keeps no state (``get_state()`` is empty)."""

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, {**info, "frame": self.env.render()}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "frame": self.env.render()}


class VectorFrameInInfo(VectorWrapper):
    """``FrameInInfo`` for every car of the native vector car world: ``info["frame"]`` after every reset
    and step, and the last frame of a finished episode in ``info["final_info"]["frame"]``.

    The info is what gymnasium's ``SyncVectorEnv(autoreset_mode=SAME_STEP)`` of ``FrameInInfo``-wrapped
    single envs gives: an (N, H, W, 3) uint8 array of frames (zeros for the cars without one) and its
    ``_frame`` mask. The env must be made with ``render_mode="rgb_array"``.
    """

    def __init__(self, env):
        super().__init__(env)
        if getattr(env, "render_mode", None) != "rgb_array":
            raise ValueError(f"VectorFrameInInfo needs a vector env made with render_mode='rgb_array'; "
                             f"got {getattr(env, 'render_mode', None)!r}")
        if not hasattr(env.unwrapped, "final_frames"):
            raise ValueError(f"VectorFrameInInfo needs the native vector car world (final_frames); "
                             f"got {type(env.unwrapped).__name__}")

    def reset(self, *, seed=None, options=None):
        mask = (options or {}).get("reset_mask")
        obs, info = self.env.reset(seed=seed, options=options)
        cars = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        return obs, self._with_frames(dict(info), cars)

    def step(self, actions):
        obs, rewards, terminated, truncated, info = self.env.step(actions)
        info = self._with_frames(dict(info), np.arange(self.num_envs))
        finals = self.env.unwrapped.final_frames()
        if finals:
            info["final_info"] = self._column(dict(info["final_info"]), list(finals), list(finals.values()))
        return obs, rewards, terminated, truncated, info

    def _with_frames(self, info: dict, cars: np.ndarray) -> dict:
        frames = self.env.render()
        return self._column(info, cars.tolist(), [frames[i] for i in cars.tolist()])

    def _column(self, info: dict, cars: list, frames: list) -> dict:
        """``info`` with ``frame``: frames[j] for car cars[j], zeros elsewhere; and its ``_frame`` mask."""
        column = np.zeros((self.num_envs, *frames[0].shape), dtype=frames[0].dtype)
        column[cars] = frames
        info["frame"], info["_frame"] = column, np.isin(np.arange(self.num_envs), cars)
        return info

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass
