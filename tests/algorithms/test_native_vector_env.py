"""The trainers see no difference: PPO on the native vector car world learns what it learns on N single envs.

``make_vector_env`` builds the native env for the car world's id; here it is trained against
gymnasium's ``SyncVectorEnv`` of single envs (the trainers' env before), history and weights bit
for bit.
"""
import dataclasses

import gymnasium as gym
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import igrl_edu  # noqa: F401
from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.env_adapters import make_vector_env
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.envs.car_world_vector import CarWorldVectorEnv
from igrl_edu.envs.vector_frames import VectorCameraFrames
from igrl_edu.experiments.from_pixels import preset as pixel_presets, runs as pixels


def same_run(a, b):
    drop = lambda h: repr([{k: v for k, v in row.items() if k != "wall_time"} for row in h])  # noqa: E731
    assert drop(a.history) == drop(b.history)
    for x, y in zip(a.policy.state_dict().values(), b.policy.state_dict().values()):
        assert torch.equal(x, y)


def single_envs(n, wrapper=None, **kwargs):
    def make():
        env = gym.make(CAR_WORLD_ID, **kwargs)
        return wrapper(env) if wrapper is not None else env

    return SyncVectorEnv([make for _ in range(n)], autoreset_mode=AutoresetMode.SAME_STEP)


def test_the_trainers_step_the_native_env_for_the_car_world():
    venv = make_vector_env(CAR_WORLD_ID, 3, {"observation": "lane"})
    assert isinstance(venv, CarWorldVectorEnv) and venv.num_envs == 3
    assert venv.spec.kwargs["vectorization_mode"] == "vector_entry_point" and venv.spec.kwargs["observation"] == "lane"
    human = make_vector_env(CAR_WORLD_ID, 2, {"render_mode": "human"})  # a window per car: single envs
    assert isinstance(human, SyncVectorEnv) and human.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    other = make_vector_env("Pendulum-v1", 2)  # no native vector env: gymnasium's SyncVectorEnv
    assert isinstance(other, SyncVectorEnv) and other.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP


def test_ppo_on_the_native_vector_env_equals_ppo_on_single_envs():
    config = ppo.PPOConfig(epochs=2, steps_per_epoch=240, num_envs=3, minibatch_size=80, update_epochs=2, seed=4)
    kwargs = {"observation": "lane", "reward": "lane"}
    same_run(ppo.train(CAR_WORLD_ID, config, env_kwargs=kwargs, quiet=True),
             ppo.train(single_envs(3, **kwargs), config, quiet=True))


def test_pixel_ppo_on_the_native_vector_env_equals_ppo_on_single_envs_with_their_frame_stacks():
    preset = pixel_presets.PRESETS["tiny"]
    config = dataclasses.replace(pixels.ppo_config(preset, 1, "cpu"), epochs=2, steps_per_epoch=120, minibatch_size=60)
    n = preset.ppo.num_envs
    native = pixels.training_env(preset, n)
    assert isinstance(native, VectorCameraFrames) and isinstance(native.unwrapped, CarWorldVectorEnv)
    same_run(ppo.train(native, config, quiet=True),
             ppo.train(single_envs(n, preset.wrapper, **preset.env_kwargs), config, quiet=True))
