import dataclasses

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


# --------------------------------------------------------------------------------------------
# The clone's sigma: held-out pairs, whole episodes, DART noise and the floor
# --------------------------------------------------------------------------------------------


def test_calibrated_std_by_hand():
    # sqrt(0.4^2 + 0.3^2) = 0.5; sqrt(0.4^2 + 0) = 0.4; a floor of (1, 0.1) lifts the first only
    assert imitation.calibrated_std(torch.tensor([0.3, 0.0]), 0.4).tolist() == pytest.approx([0.5, 0.4])
    assert imitation.calibrated_std(torch.tensor([0.3, 0.0]), 0.4, torch.tensor([1.0, 0.1])).tolist() == pytest.approx([1.0, 0.4])
    assert imitation.calibrated_std(torch.tensor([0.3, 0.0]), 0.0, 0.01).tolist() == pytest.approx([0.3, 0.01])
    with pytest.raises(ValueError, match="sigma_DART"):
        imitation.calibrated_std(torch.tensor([0.3]), -0.1)


def test_fit_std_by_hand_with_a_floor_per_component(tiny_env):
    from igrl_edu.policies import make_policy

    policy = make_policy(tiny_env.observation_space, tiny_env.action_space, arch="mlp", hidden=())
    with torch.no_grad():
        for p in policy.parameters():
            p.zero_()  # mu(x) = 0
    x = torch.rand(2, 1, 4, 5)
    act = torch.tensor([[0.3, 0.0, 0.1], [-0.3, 0.0, 0.1]])  # residuals: RMS 0.3, 0, 0.1
    assert imitation.fit_std(policy, x, act, floor=0.0).tolist() == pytest.approx([0.3, 0.0, 0.1], abs=1e-6)
    floor = torch.tensor([0.5, 0.02, 0.01])
    assert imitation.fit_std(policy, x, act, floor=floor).tolist() == pytest.approx([0.5, 0.02, 0.1], abs=1e-6)


def test_demonstrations_number_their_episodes():
    # 2 envs, 125 steps each, episodes of 100 steps: env 0 has episodes 0 (100 pairs) and 1 (25), env 1 has 2 and 3
    demos = imitation.collect_demonstrations("igrl_edu/FakeCarla-v0", GaussianExpert(seed=0), 250, seed=0, num_envs=2,
                                             env_kwargs=dict(image_shape=(1, 4, 5), max_episode_steps=100))
    counts = torch.bincount(demos.episode).tolist()
    assert counts == [100, 25, 100, 25] and demos.episode[:101].tolist() == [0] * 100 + [1]
    both = demos + demos
    assert torch.bincount(both.episode).tolist() == counts * 2  # the second set's episodes numbered after the first's
    assert demos.exec_noise_std == 0.0


def _numbered(sizes):
    import gymnasium as gym

    n = sum(sizes)
    episode = torch.cat([torch.full((s,), i) for i, s in enumerate(sizes)])
    box = gym.spaces.Box(-1, 1, (2,))
    return imitation.Demonstrations(torch.rand(n, 2), torch.rand(n, 2), box, box, {}, episode)


def test_an_episode_split_holds_out_whole_episodes():
    demos = _numbered([10, 10, 10, 10])
    cfg = imitation.ImitationConfig(val_fraction=0.3, val_split="episodes")
    val, train = imitation.held_out_split(demos, cfg, torch.Generator().manual_seed(0))
    held = set(demos.episode[val].tolist())
    # the fewest episodes holding >= 30% of the pairs: two; none of their pairs trains
    assert len(held) == 2 and len(val) == 20 and not held & set(demos.episode[train].tolist())
    assert sorted(torch.cat([val, train]).tolist()) == list(range(40))
    # at least one episode is held out, and one is left to train on
    tiny = imitation.ImitationConfig(val_fraction=0.01, val_split="episodes")
    assert len(imitation.held_out_split(demos, tiny, torch.Generator())[0]) == 10
    most = imitation.ImitationConfig(val_fraction=0.99, val_split="episodes")
    assert len(imitation.held_out_split(demos, most, torch.Generator())[1]) == 10


def test_an_episode_split_needs_numbered_episodes():
    demos = _numbered([5, 5])
    demos.episode = None
    with pytest.raises(ValueError, match="number their episodes"):
        imitation.held_out_split(demos, imitation.ImitationConfig(val_split="episodes"), torch.Generator())
    with pytest.raises(ValueError, match="at least 2 episodes"):
        imitation.held_out_split(_numbered([5]), imitation.ImitationConfig(val_split="episodes"), torch.Generator())


def _lane_demos(n, seed, noise=0.0, spawn=0):
    from igrl_edu.experiments.lane_task import expert_demonstrations

    return expert_demonstrations(n, (spawn,), seed=seed, exec_noise_std=noise, steps_per_episode=60)


def test_sigma_is_fitted_on_a_held_out_set_and_calibrated_by_the_dart_noise():
    demos, held_out = _lane_demos(2, 0, noise=0.2), _lane_demos(1, 10, spawn=6)
    assert demos.exec_noise_std == 0.2
    cfg = imitation.ImitationConfig(epochs=3, network=mlp(16), std_floor=(0.01, 0.02, 0.03))
    fit = imitation.train(demos, cfg, quiet=True, held_out=held_out).policy
    x = fit.normalize(held_out.obs)
    residual = imitation.fit_std(fit, x, held_out.act, floor=0.0)
    assert torch.allclose(fit.std, residual.clamp_min(torch.tensor([0.01, 0.02, 0.03])), atol=1e-6)
    calibrated = imitation.train(demos, dataclasses.replace(cfg, std="calibrated"), quiet=True, held_out=held_out).policy
    assert torch.allclose(calibrated.std, (residual**2 + 0.2**2).sqrt().clamp_min(torch.tensor([0.01, 0.02, 0.03])), atol=1e-6)
    assert calibrated.std.min() >= 0.2 - 1e-6  # never narrower than the noise the demonstrator drove with


def test_the_floor_is_explicit():
    # the clean lane expert never brakes here: every brake label is 0, the residual is the clone's small error
    demos = _lane_demos(2, 0)
    assert demos.act[:, 1].abs().max() == 0
    cfg = imitation.ImitationConfig(epochs=2, network=mlp(16), val_fraction=0.0, std_floor=1e-6)
    low = imitation.train(demos, cfg, quiet=True).policy.std
    high = imitation.train(demos, dataclasses.replace(cfg, std_floor=0.05), quiet=True).policy.std
    assert low[1] < 0.05 and high[1].item() == pytest.approx(0.05, rel=1e-6)  # the floor decides the brake's sigma
    assert torch.allclose(high, low.clamp_min(0.05))  # and changes nothing else than the components under it
    with pytest.raises(ValueError, match="std_floor has 2 components"):
        imitation.train(demos, imitation.ImitationConfig(epochs=1, network=mlp(8), std_floor=(0.1, 0.1)), quiet=True)


@pytest.mark.parametrize("kwargs, match", [
    (dict(std_floor=0.0), "std_floor"), (dict(std_floor=(0.1, -1.0)), "std_floor"), (dict(std_floor="small"), "std_floor"),
    (dict(val_split="frames"), "val_split"), (dict(std="dart"), "std"),
])
def test_invalid_sigma_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        imitation.ImitationConfig(**kwargs)


def test_a_held_out_set_of_another_shape_is_refused(tiny_env):
    demos = imitation.collect_demonstrations(tiny_env, GaussianExpert(), 100)
    other = imitation.Demonstrations(torch.rand(10, 2), torch.rand(10, 3), tiny_env.observation_space, tiny_env.action_space)
    with pytest.raises(ValueError, match="held_out demonstrations"):
        imitation.train(demos, imitation.ImitationConfig(epochs=1, network=mlp(8)), quiet=True, held_out=other)


def test_dart_noise_std_by_hand():
    # sqrt((0.01 + 0 + 0.04) / 3) = 0.1291
    assert imitation.dart_noise_std(torch.tensor([0.1, 0.0, 0.2])) == pytest.approx(0.129099, abs=1e-6)
    assert imitation.dart_noise_std(torch.tensor([0.3, 0.3])) == pytest.approx(0.3)
