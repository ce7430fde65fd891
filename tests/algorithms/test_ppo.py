import gymnasium as gym
import numpy as np
import pytest
import torch

from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.core import clipped_surrogate, policy_gradient_loss
from igrl_edu.envs import FAKE_CARLA_ID, OPTIMAL_ACTION
from igrl_edu.policies import make_policy, make_value

from .conftest import FAR_FROM_OPTIMUM, TINY, far_policy

A_STAR = np.array(OPTIMAL_ACTION)


def test_surrogate_gradient_at_theta_old_equals_policy_gradient(tiny_env):
    policy = make_policy(tiny_env.observation_space, tiny_env.action_space, arch="mlp", hidden=(16,))
    obs = torch.rand(64, 1, 4, 5)
    act = policy.act(obs).raw_action
    adv = torch.randn(64)
    logp_old = policy.log_prob(obs, act).detach()

    ratio = (policy.log_prob(obs, act) - logp_old).exp()  # = 1 at theta = theta_old
    grads_ppo = torch.autograd.grad(clipped_surrogate(ratio, adv, 0.2).mean(), list(policy.parameters()))
    grads_pg = torch.autograd.grad(-policy_gradient_loss(policy.log_prob(obs, act), adv), list(policy.parameters()))
    for g1, g2 in zip(grads_ppo, grads_pg):
        assert torch.allclose(g1, g2, atol=1e-6)


def test_ppo_losses_at_theta_old(tiny_env):
    policy = make_policy(tiny_env.observation_space, tiny_env.action_space, arch="mlp", hidden=(16,))
    value = make_value(policy)
    obs = torch.rand(32, 1, 4, 5)
    act = policy.act(obs).raw_action
    out = ppo.ppo_losses(policy, value, obs, act, policy.log_prob(obs, act).detach(), torch.randn(32), torch.randn(32), ppo.PPOConfig())
    assert out["approx_kl"].item() == pytest.approx(0.0, abs=1e-7)
    assert out["clip_frac"].item() == 0.0
    # normalised advantages have mean 0, so at R = 1 the surrogate is 0
    assert out["policy_loss"].item() == pytest.approx(0.0, abs=1e-6)


def test_ppo_moves_the_mean_action_to_a_star(tiny_env):
    policy = far_policy(tiny_env)
    cfg = ppo.PPOConfig(epochs=20, steps_per_epoch=500, num_envs=5, lr=1e-3, hidden=(32, 32))
    result = ppo.train(FAKE_CARLA_ID, cfg, policy=policy, env_kwargs=TINY, quiet=True)
    first, last = result.history[0], result.history[-1]
    start_gap = np.abs(np.clip(FAR_FROM_OPTIMUM, [-1, 0, 0], 1) - A_STAR).sum()
    end_gap = np.abs(np.array(last["mean_action"]) - A_STAR).sum()
    assert end_gap < 0.4 * start_gap, last["mean_action"]
    assert last["reward_per_step"] > first["reward_per_step"] + 0.3
    assert max(last["policy_std"]) < 0.6  # the std shrinks from exp(-0.5) = 0.61
    assert len(result.history) == 20 and last["env_steps"] == 20 * 500


def test_ppo_is_deterministic_for_a_seed():
    cfg = ppo.PPOConfig(epochs=2, steps_per_epoch=200, num_envs=2, arch="mlp", hidden=(16,), seed=3)
    r1 = ppo.train(FAKE_CARLA_ID, cfg, env_kwargs=TINY, quiet=True)
    r2 = ppo.train(FAKE_CARLA_ID, cfg, env_kwargs=TINY, quiet=True)
    assert r1.column("reward_per_step").tolist() == r2.column("reward_per_step").tolist()
    assert r1.history[-1]["policy_loss"] == r2.history[-1]["policy_loss"]


def test_ppo_bootstraps_on_truncation_not_termination():
    cfg = ppo.PPOConfig(epochs=1, steps_per_epoch=40, num_envs=1, minibatch_size=20, hidden=(8,))
    from igrl_edu.algorithms.rollout import EpisodeTracker, collect_rollout, make_vector_env

    venv = make_vector_env(FAKE_CARLA_ID, 1, dict(image_shape=(1, 4, 5), max_episode_steps=10))
    policy = make_policy(venv.single_observation_space, venv.single_action_space, arch="mlp", hidden=(8,))
    value = make_value(policy)
    obs, _ = venv.reset(seed=0)
    roll, _ = collect_rollout(venv, policy, obs, 40, EpisodeTracker(1), value)
    assert roll.truncated[9, 0] and not roll.terminated.any()
    assert roll.episode_lengths == [10, 10, 10, 10]
    # the bootstrap after step 9 is V(final obs of episode 1), not V(first obs of episode 2)
    assert roll.next_val[9, 0] != roll.val[10, 0]
    assert roll.next_val[8, 0] == roll.val[9, 0]
    del cfg


def test_ppo_works_on_a_standard_gymnasium_task():
    cfg = ppo.PPOConfig(epochs=2, steps_per_epoch=256, num_envs=2, minibatch_size=64)
    result = ppo.train("Pendulum-v1", cfg, quiet=True)
    assert len(result.history) == 2 and np.isfinite(result.history[-1]["value_loss"])


def test_ppo_accepts_an_env_instance():
    env = gym.make(FAKE_CARLA_ID, **TINY)
    result = ppo.train(env, ppo.PPOConfig(epochs=1, steps_per_epoch=100, minibatch_size=50, arch="mlp", hidden=(8,)), quiet=True)
    assert result.history[0]["env_steps"] == 100


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(clip_eps=0.0), "clip_eps"),
        (dict(gamma=1.5), "gamma"),
        (dict(steps_per_epoch=1001, num_envs=2), "multiple of num_envs"),
        (dict(minibatch_size=2000), "minibatch_size"),
        (dict(epochs=0), "epochs"),
        (dict(lr=-1.0), "lr"),
        (dict(device="tpu"), "device"),
    ],
)
def test_invalid_config_values_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ppo.PPOConfig(**kwargs)


def test_unknown_env_id_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown environment id"):
        ppo.train("NoSuchEnv-v9", ppo.PPOConfig(epochs=1), quiet=True)


def test_interrupt_keeps_history_and_policy(monkeypatch):
    from igrl_edu.algorithms import ppo as ppo_module

    real_update, calls = ppo_module.update, {"n": 0}

    def update_then_interrupt(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real_update(*args, **kwargs)

    monkeypatch.setattr(ppo_module, "update", update_then_interrupt)
    cfg = ppo.PPOConfig(epochs=10, steps_per_epoch=100, minibatch_size=50, arch="mlp", hidden=(8,))
    with pytest.warns(UserWarning, match="interrupted after 2 epochs"):
        result = ppo.train(FAKE_CARLA_ID, cfg, env_kwargs=TINY, quiet=True)
    assert result.interrupted and len(result.history) == 2
    assert result.policy is not None and result.value_fn is not None
