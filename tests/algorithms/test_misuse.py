"""Mistakes a student makes with the library, and the message each one gets.

Each mistake is refused before any training (or warned about), with a message that names what was
expected; none of them ends in a torch or gymnasium traceback.
"""
import pathlib

import gymnasium as gym
import numpy as np
import pytest

from igrl_edu.algorithms import ibrl, imitation, ppo, rri
from igrl_edu.algorithms.env_adapters import make_vector_env
from igrl_edu.algorithms.runner import evaluate_policy
from igrl_edu.algorithms.training import TrainResult
from igrl_edu.envs import CAR_WORLD_ID, FAKE_CARLA_ID
from igrl_edu.policies import make_policy, save_policy
from tests.algorithms.conftest import TINY, mlp

SMALL_PPO = ppo.PPOConfig(epochs=1, steps_per_epoch=100, minibatch_size=50, network=mlp(8))


@pytest.fixture
def tiny_policy():
    env = gym.make(FAKE_CARLA_ID, **TINY)
    return make_policy(env.observation_space, env.action_space, arch="mlp", hidden=(8,))


def test_a_history_field_that_does_not_exist_names_the_fields():
    result = ppo.train(FAKE_CARLA_ID, SMALL_PPO, env_kwargs=TINY, quiet=True)
    with pytest.raises(KeyError, match=r"the history has no field 'reward'; its fields are \[.*'reward_per_step'"):
        result.column("reward")


@pytest.mark.parametrize("trainer, config", [
    (rri.train, rri.RRIConfig(ppo=SMALL_PPO)),
    (ibrl.train, ibrl.IBRLConfig(ppo=SMALL_PPO)),
])
def test_a_train_result_given_as_the_clone_says_pass_result_policy(tiny_policy, trainer, config):
    with pytest.raises(TypeError, match=r"must be a GaussianPolicy; got TrainResult \(a TrainResult: pass result.policy\)"):
        trainer(FAKE_CARLA_ID, TrainResult(policy=tiny_policy), config, env_kwargs=TINY, quiet=True)


def test_evaluate_policy_names_a_train_result_too(tiny_policy):
    with pytest.raises(TypeError, match="pass result.policy"):
        evaluate_policy(FAKE_CARLA_ID, TrainResult(policy=tiny_policy), episodes=1, env_kwargs=TINY)


@pytest.mark.parametrize("trainer, config", [
    (rri.train, rri.RRIConfig(ppo=SMALL_PPO)),
    (ibrl.train, ibrl.IBRLConfig(ppo=SMALL_PPO)),
])
def test_rri_and_ibrl_take_a_path_of_either_kind(tiny_policy, tmp_path, trainer, config):
    save_policy(tiny_policy, tmp_path / "policy.pt")
    for path in (str(tmp_path / "policy.pt"), pathlib.Path(tmp_path / "policy.pt")):
        assert len(trainer(FAKE_CARLA_ID, path, config, env_kwargs=TINY, quiet=True).history) == 1


def test_a_policy_of_another_shape_is_refused_by_evaluate_and_ibrl():
    image = gym.spaces.Box(0, 1, (3, 11, 25), np.float32)
    other = make_policy(image, gym.make(FAKE_CARLA_ID).action_space, arch="small_cnn")
    with pytest.raises(ValueError, match=r"expects observations of shape \(3, 11, 25\); the environment gives \(1, 4, 5\)"):
        evaluate_policy(FAKE_CARLA_ID, other, episodes=1, env_kwargs=TINY)
    with pytest.raises(ValueError, match=r"pi_IL expects observations of shape \(3, 11, 25\); the environment gives \(3,\)"):
        ibrl.train(CAR_WORLD_ID, other, ibrl.IBRLConfig(ppo=SMALL_PPO), quiet=True)


def test_a_vector_env_of_another_size_than_the_config_is_refused():
    venv = make_vector_env(FAKE_CARLA_ID, 2, TINY)
    with pytest.raises(ValueError, match="holds 2 environments but num_envs = 1"):
        ppo.train(venv, SMALL_PPO, quiet=True)


def test_env_kwargs_with_an_env_instance_are_refused_by_the_trainers():
    with pytest.raises(ValueError, match="apply to an environment id only"):
        ppo.train(gym.make(FAKE_CARLA_ID, **TINY), SMALL_PPO, env_kwargs={"image_shape": (1, 4, 5)}, quiet=True)


def test_an_unwrapped_car_world_is_warned_about():
    from igrl_edu.envs.car_world import CarWorldEnv

    with pytest.warns(UserWarning, match="has no time limit"):
        ppo.train(CarWorldEnv(), SMALL_PPO, quiet=True)


@pytest.mark.parametrize("make, seed", [
    (lambda s: ppo.PPOConfig(seed=s), -1),
    (lambda s: ppo.PPOConfig(seed=s), 2**32),
    (lambda s: ppo.PPOConfig(seed=s), 12345678901234567890),
    (lambda s: imitation.ImitationConfig(seed=s), -1),
])
def test_seeds_outside_what_the_generators_take_are_refused(make, seed):
    with pytest.raises(ValueError, match=rf"seed must be an integer >= 0 and <= 4294967295; got {seed}"):
        make(seed)


def test_train_result_save_refuses_a_non_empty_directory(tiny_policy, tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="already exists and is not empty"):
        TrainResult(policy=tiny_policy).save(str(tmp_path / "run"))
    assert (tmp_path / "run" / "notes.txt").read_text() == "mine"


def test_car_world_step_before_reset_raises_like_fake_carla():
    from igrl_edu.envs.car_world import CarWorldEnv
    from igrl_edu.envs.fake_carla import FakeCarlaEnv

    action = np.zeros(3, np.float32)
    with pytest.raises(RuntimeError, match="reset"):
        FakeCarlaEnv().step(action)
    with pytest.raises(RuntimeError, match="reset"):
        CarWorldEnv().step(action)
