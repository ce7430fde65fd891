"""Snapshots of the envs a run steps: every stateful wrapper is saved with the world, or resuming is refused."""
import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

import igrl_edu  # noqa: F401
from igrl_edu.algorithms import checkpoint, ppo
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.experiments.from_pixels import preset as pixel_presets, runs as pixels
from tests.algorithms.test_ppo import _interrupting_update


def test_a_resumed_pixel_run_equals_the_uninterrupted_one():
    # The frame stack lives in a wrapper: a resume that kept only the world would feed the policy
    # a stack of its first frame again at the first step after resuming.
    preset = pixel_presets.PRESETS["tiny"]
    config = dataclasses.replace(pixels.ppo_config(preset, 2, "cpu"), epochs=3, steps_per_epoch=80, minibatch_size=40)
    n = preset.ppo.num_envs
    whole = ppo.train(pixels.training_env(preset, n), config, quiet=True)
    with pytest.warns(UserWarning, match="interrupted after 1 epoch"):
        cut = ppo.train(pixels.training_env(preset, n), config, quiet=True, update_fn=_interrupting_update(2))
    rest = ppo.train(pixels.training_env(preset, n), config, quiet=True, resume=cut.checkpoint)
    drop = lambda h: repr([{k: v for k, v in row.items() if k != "wall_time"} for row in h])  # noqa: E731
    assert drop(rest.history) == drop(whole.history)
    for x, y in zip(rest.policy.state_dict().values(), whole.policy.state_dict().values()):
        assert torch.equal(x, y)


class Counter(gym.Wrapper):
    """A wrapper with state of its own and no get_state."""

    def __init__(self, env):
        super().__init__(env)
        self.calls = 0

    def step(self, action):
        self.calls += 1
        return self.env.step(action)


def test_resuming_refuses_a_stateful_wrapper_without_get_state():
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    def venv():
        return SyncVectorEnv([lambda: Counter(gym.make(CAR_WORLD_ID, observation="lane", max_episode_steps=20))],
                             autoreset_mode=AutoresetMode.SAME_STEP)

    config = ppo.PPOConfig(epochs=2, steps_per_epoch=40, num_envs=1, minibatch_size=20, update_epochs=1, seed=1)
    with pytest.warns(UserWarning, match="interrupted"):
        cut = ppo.train(venv(), config, quiet=True, update_fn=_interrupting_update(2))
    with pytest.raises(ValueError, match="Counter keeps state of its own and has no get_state"):
        ppo.train(venv(), config, quiet=True, resume=cut.checkpoint)


def test_the_frame_stack_is_in_the_snapshot():
    preset = pixel_presets.PRESETS["tiny"]
    venv = pixels.training_env(preset, 2)
    venv.reset(seed=0)
    for _ in range(5):
        venv.step(np.tile([[0.0, 0.0, 0.6]], (2, 1)))
    state = checkpoint.from_saveable(checkpoint.to_saveable(checkpoint.env_state(venv)))
    again = pixels.training_env(preset, 2)
    again.reset(seed=9)
    checkpoint.set_env_state(again, state)
    a = np.tile([[0.1, 0.0, 0.5]], (2, 1))
    got, want = again.step(a), venv.step(a)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
