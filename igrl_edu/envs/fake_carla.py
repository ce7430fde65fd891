"""Fake CARLA: the paper's toy driving task (Sec. 4.1); its Gaussian expert is ``envs.experts.GaussianExpert``."""
from __future__ import annotations

from typing import Optional, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from igrl_edu.envs import FAKE_CARLA_ID
from igrl_edu.envs.common import (
    check_and_clip_action,
    check_open,
    check_image_shape,
    check_state_dict,
    driving_action_space,
    rng_state,
    set_rng_state,
)
from igrl_edu.envs.rewards import paper_reward_with_terms

#: The paper's image size: 3 colour channels of 88 x 200 pixels (errata.md, erratum 6).
PAPER_IMAGE_SHAPE = (3, 88, 200)


class FakeCarlaEnv(gym.Env):
    """
    ## Description

    The Fake CARLA task of the paper (Sec. 4.1). Every state is a fresh random "camera image"
    with pixels drawn uniformly from [0, 1]; it carries no information, so the best policy
    outputs the same action whatever it sees. The reward is the state-agnostic eq. (8), whose
    optimum is a* = (steer 0, brake 0, throttle 0.25). The task checks that a learner can find
    the maximally rewarding action from images, "regardless of the input".

    ## Action Space

    The action is a `ndarray` with shape `(3,)`, in the order eq. (8) indexes it.

    | Num | Action   | Min  | Max | Unit     |
    |-----|----------|------|-----|----------|
    | 0   | steer    | -1.0 | 1.0 | fraction |
    | 1   | brake    | 0.0  | 1.0 | fraction |
    | 2   | throttle | 0.0  | 1.0 | fraction |

    Finite values outside the box are clipped to it before the reward is computed; a wrong
    shape, NaN or inf raises ``ValueError``.

    ## Observation Space

    A `float32` image of shape `image_shape` (channels, height, width), by default
    (3, 88, 200) as in the paper (printed there as [0,1]^{200x88x33}, see erratum 6).

    | Num | Observation          | Min | Max | Unit     |
    |-----|----------------------|-----|-----|----------|
    | all | pixel intensity      | 0.0 | 1.0 | fraction |

    ## Rewards

    Eq. (8) with erratum 1 corrected, on the clipped action a:

    *r = 0.5 * [(1 - |steer|) + (1 - |brake|) - (0.25 - throttle)^2]*

    in [-9/32, 1]; r(a*) = 1. ``info["reward_terms"]`` holds the three bracketed terms.

    ## Starting State

    A random image, uniform in [0, 1] per pixel, from ``self.np_random``.

    ## Episode End

    Never terminates. Truncated by the time limit set at registration: 1000 steps, the paper's
    batch per epoch (``gymnasium.make(..., max_episode_steps=N)`` changes it).

    ``step()`` before ``reset()`` raises ``RuntimeError``.

    ## State snapshots

    ``env.unwrapped.get_state()`` returns plain Python values (the ``np_random`` generator's
    state and the current image as nested lists), safe for ``json`` and for
    ``torch.load(..., weights_only=True)``; ``set_state(state)`` on an env with the same
    ``image_shape`` continues bit for bit.

    ## Arguments

    - ``image_shape``: (channels, height, width) of the random images, three positive integers
      (a JSON list is fine); default (3, 88, 200). Lessons use small images, e.g. (3, 22, 50),
      to run fast on a CPU.
    - ``render_mode``: ``None`` or ``"rgb_array"`` (the current image as uint8 HxWx3).

    ```python
    >>> import gymnasium as gym, igrl_edu
    >>> env = gym.make("igrl_edu/FakeCarla-v0", image_shape=(3, 22, 50))
    >>> env.reset(seed=0)[0].shape
    (3, 22, 50)

    ```

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, image_shape: Sequence[int] = PAPER_IMAGE_SHAPE, render_mode: Optional[str] = None):
        image_shape = check_image_shape(image_shape)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None; got {render_mode!r}"
            )
        self.image_shape = image_shape
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0.0, 1.0, shape=image_shape, dtype=np.float32)
        self.action_space = driving_action_space()
        self._obs: Optional[np.ndarray] = None
        self._closed = False  # close() was called: reset, step and render refuse

    def _random_image(self) -> np.ndarray:
        # C_0 and C: a fresh image, independent of the past and of the action.
        return self.np_random.random(self.image_shape, dtype=np.float32)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        check_open(self, "reset", self._closed)
        super().reset(seed=seed)
        self._obs = self._random_image()
        return self._obs, {}

    def step(self, action):
        if self._obs is None:  # (close() clears it: one check on the hot path)
            check_open(self, "step", self._closed)
            raise RuntimeError("call reset() before step()")
        reward, terms = paper_reward_with_terms(check_and_clip_action(action))  # eq. (8)
        self._obs = self._random_image()
        info = {"reward_terms": terms}
        return self._obs, reward, False, False, info

    def get_state(self) -> dict:
        """A snapshot: the generator and the current image (None before reset), plain values."""
        return {"env": FAKE_CARLA_ID, "np_random": rng_state(self),
                "image": None if self._obs is None else self._obs.tolist()}

    def set_state(self, state: dict) -> None:
        """Continue exactly from a :meth:`get_state` snapshot of an env with this image_shape."""
        check_state_dict(state, FAKE_CARLA_ID, ("np_random", "image"))
        image = state["image"]
        if image is not None:
            image = np.array(image, dtype=np.float32)
            if image.shape != self.image_shape:
                raise ValueError(f"the state's image has shape {image.shape}; this env makes "
                                 f"image_shape {self.image_shape}")
        set_rng_state(self, state["np_random"])
        self._obs = image

    def render(self):
        check_open(self, "render", self._closed)
        if self.render_mode != "rgb_array" or self._obs is None:
            return None
        img = self._obs[:3] if self._obs.shape[0] >= 3 else np.repeat(self._obs[:1], 3, axis=0)
        return (np.transpose(img, (1, 2, 0)) * 255).astype(np.uint8)

    def close(self):
        self._obs, self._closed = None, True
