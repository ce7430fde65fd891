import gymnasium as gym
import numpy as np
import pytest
import torch

from igrl_edu.algorithms import imitation
from igrl_edu.envs.experts import GaussianExpert

from .conftest import mlp



def test_mse_loss_by_hand():
    # ((1-0)^2 + (2-0)^2 + (0-0)^2 + (0-1)^2) / 4 = 1.5
    assert imitation.mse_loss(torch.tensor([[0.0, 0.0], [0.0, 1.0]]), torch.tensor([[1.0, 2.0], [0.0, 0.0]])).item() == 1.5


def test_collect_demonstrations_records_expert_labels(tiny_env):
    demos = imitation.collect_demonstrations(tiny_env, GaussianExpert(seed=0), 250, seed=0)
    assert len(demos) == 250 and demos.obs.shape == (250, 1, 4, 5) and demos.act.shape == (250, 3)
    assert demos.act[:, 1].min() >= 0  # clipped expert


def test_noise_injection_changes_states_not_labels():
    env = gym.make("igrl_edu/CarWorld-v0", observation="lane", reward="lane")
    from igrl_edu.envs.experts import LaneExpert

    driver = LaneExpert()
    clean = imitation.collect_demonstrations(env, lambda o, e: driver.act(e), 50, seed=0)
    driver = LaneExpert()
    noisy = imitation.collect_demonstrations(env, lambda o, e: driver.act(e), 50, seed=0, exec_noise_std=0.3)
    assert torch.equal(clean.obs[0], noisy.obs[0]) and not torch.equal(clean.obs[-1], noisy.obs[-1])


def test_clone_learns_the_clipped_expert_mean_and_fits_a_std(tiny_env):
    expert = GaussianExpert(seed=1)
    demos = imitation.collect_demonstrations(tiny_env, expert, 3000, seed=1)
    cfg = imitation.ImitationConfig(epochs=8, seed=1, network=mlp(32, 32))
    result = imitation.train(demos, cfg, quiet=True)
    target = expert.expected_clipped_mean()  # (0, 0.089, 0.265): clipping moves the mean
    mean = np.array(result.history[-1]["mean_action"])
    assert np.abs(mean - target).max() < 0.05, mean
    assert result.history[-1]["train_loss"] < result.history[0]["train_loss"] + 1e-9
    # sigma fitted to the residuals: close to the clipped expert's spread, not the initial exp(-0.5)
    clipped_std = expert.sample(100_000, np.random.default_rng(0)).std(0)
    assert np.allclose(result.policy.std.detach().numpy(), clipped_std, atol=0.04)


def test_sigma_is_the_rms_residual_of_the_held_out_pairs(tiny_env):
    demos = imitation.collect_demonstrations(tiny_env, GaussianExpert(seed=2), 500, seed=2)
    result = imitation.train(demos, imitation.ImitationConfig(epochs=3, seed=2, network=mlp(32, 32)), quiet=True)
    held = result.held_out
    assert held.shape == (50,) and len(set(held.tolist())) == 50  # val_fraction 0.1 of 500, no repeats
    policy = result.policy
    with torch.no_grad():
        residual = demos.act - policy(policy.normalize(demos.obs))
    mask = torch.zeros(len(demos), dtype=torch.bool)
    mask[held] = True
    assert torch.allclose(policy.std, residual[mask].pow(2).mean(0).sqrt(), rtol=1e-5)
    assert not torch.allclose(policy.std, residual[~mask].pow(2).mean(0).sqrt(), rtol=1e-3)  # not the training pairs'


def test_fixed_std(tiny_env):
    demos = imitation.collect_demonstrations(tiny_env, GaussianExpert(), 200)
    result = imitation.train(demos, imitation.ImitationConfig(epochs=1, std=0.1, network=mlp(64, 64, 64)), quiet=True)
    assert torch.allclose(result.policy.std, torch.full((3,), 0.1))


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(std=-1.0), "std"), (dict(std="wide"), "std"), (dict(optimizer="sgd", lr=2.0), "eta"),
     (dict(val_fraction=1.0), "val_fraction"), (dict(batch_size=0), "batch_size")],
)
def test_invalid_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        imitation.ImitationConfig(**kwargs)


def test_deterministic(tiny_env):
    demos = imitation.collect_demonstrations(tiny_env, GaussianExpert(), 300)
    cfg = imitation.ImitationConfig(epochs=2, network=mlp(8))
    a = imitation.train(demos, cfg, quiet=True)
    b = imitation.train(demos, cfg, quiet=True)
    assert a.column("train_loss").tolist() == b.column("train_loss").tolist()


def test_several_envs_give_contiguous_episodes():
    demos = imitation.collect_demonstrations("igrl_edu/FakeCarla-v0", GaussianExpert(seed=0), 60, seed=3, num_envs=3,
                                             env_kwargs=dict(image_shape=(1, 4, 5), max_episode_steps=100))
    assert len(demos) == 60 and demos.source["num_envs"] == 3 and demos.source["pairs"] == 60
    # env i's 20 pairs are together: its first image is the one a reset with its demonstration seed draws
    import gymnasium as gym

    from igrl_edu.seeding import reset_seeds

    env = gym.make("igrl_edu/FakeCarla-v0", image_shape=(1, 4, 5))
    first_of_env1, _ = env.reset(seed=reset_seeds(3, "demonstrations", 3)[1])
    assert np.array_equal(demos.obs[20].numpy(), first_of_env1)


def test_a_normalising_clone_fits_its_statistics_to_the_demonstrations():
    import gymnasium as gym

    from igrl_edu.envs.experts import LaneExpert

    env = gym.make("igrl_edu/CarWorld-v0", observation="lane", reward="lane")
    driver = LaneExpert()
    demos = imitation.collect_demonstrations(env, lambda o, e: driver.act(e), 300, seed=0)
    result = imitation.train(demos, imitation.ImitationConfig(epochs=3, network=mlp(16, obs_norm=True)), quiet=True)
    norm = result.policy.obs_norm
    n_train = 300 - 30  # val_fraction 0.1
    assert norm.count.item() == pytest.approx(n_train, abs=1e-3)
    assert norm.mean[2].item() == pytest.approx(demos.obs[:, 2].mean().item(), rel=0.2)  # the speed
