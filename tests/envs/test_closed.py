"""An environment used after ``close()`` says so, instead of quietly going on.

Each world (CarWorld, Fake CARLA, the native vector car world) raises a ``RuntimeError`` naming
the call and what to do (make a new one) for ``reset``, ``step`` and ``render`` after ``close()``;
closing twice is allowed, as gymnasium's own environments allow it.
"""
import gymnasium as gym
import numpy as np
import pytest

import igrl_edu  # noqa: F401
from igrl_edu.envs import CAR_WORLD_ID, FAKE_CARLA_ID

ACTION = np.array([0.0, 0.0, 0.3], dtype=np.float32)


def single(env_id):
    kwargs = {"image_shape": [3, 4, 5]} if env_id == FAKE_CARLA_ID else {}
    return gym.make(env_id, render_mode="rgb_array", **kwargs)


@pytest.mark.parametrize("env_id", [CAR_WORLD_ID, FAKE_CARLA_ID])
@pytest.mark.parametrize("call", ["reset", "step", "render"])
def test_a_closed_world_refuses_to_go_on(env_id, call):
    env = single(env_id)
    env.reset(seed=0)
    env.step(ACTION)
    env.close()
    env.close()  # twice is fine
    name = type(env.unwrapped).__name__
    with pytest.raises(RuntimeError, match=rf"^{name}\.{call}\(\) after close\(\): make a new environment"):
        {"reset": lambda: env.reset(seed=1), "step": lambda: env.step(ACTION), "render": env.render}[call]()


@pytest.mark.parametrize("call", ["reset", "step", "render"])
def test_a_closed_vector_world_refuses_to_go_on(call):
    envs = gym.make_vec(CAR_WORLD_ID, num_envs=2, vectorization_mode="vector_entry_point", render_mode="rgb_array")
    envs.reset(seed=0)
    envs.step(np.stack([ACTION, ACTION]))
    envs.close()
    envs.close()
    with pytest.raises(RuntimeError, match=rf"^CarWorldVectorEnv\.{call}\(\) after close\(\): make a new environment"):
        {"reset": lambda: envs.reset(seed=1), "step": lambda: envs.step(np.stack([ACTION, ACTION])),
         "render": envs.render}[call]()
