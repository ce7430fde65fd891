import pytest
import torch

from igrl_edu.algorithms import policy_gradient as pg
from igrl_edu.algorithms.rollout import EpisodeTracker, collect_rollout, make_vector_env
from igrl_edu.envs import FAKE_CARLA_ID
from igrl_edu.policies import make_policy, make_value

from .conftest import TINY, far_policy


def _rollout(n=20, episode=10):
    venv = make_vector_env(FAKE_CARLA_ID, 1, dict(image_shape=(1, 4, 5), max_episode_steps=episode))
    policy = make_policy(venv.single_observation_space, venv.single_action_space, arch="mlp", hidden=(8,))
    obs, _ = venv.reset(seed=0)
    roll, _ = collect_rollout(venv, policy, obs, n, EpisodeTracker(1), make_value(policy))
    return roll, policy


def test_psi_choices_on_a_rollout():
    roll, _ = _rollout()
    rew = roll.rew[:, 0]
    total = pg.psi_weights(roll, "total", 1.0)[:, 0]
    rtg = pg.psi_weights(roll, "reward_to_go", 1.0)[:, 0]
    base = pg.psi_weights(roll, "baseline", 1.0)[:, 0]
    assert torch.allclose(total[:10], rew[:10].sum().expand(10)) and torch.allclose(total[10:], rew[10:].sum().expand(10))
    assert torch.allclose(rtg[0], rew[:10].sum()) and torch.allclose(rtg[9], rew[9]) and torch.allclose(rtg[19], rew[19])
    assert torch.allclose(base, rtg - roll.val[:, 0])


def test_gradient_estimate_is_a_flat_vector():
    roll, policy = _rollout()
    g = pg.gradient_estimate(policy, roll, pg.psi_weights(roll, "reward_to_go", 1.0))
    assert g.shape == (sum(p.numel() for p in policy.parameters()),) and torch.isfinite(g).all()


def test_policy_gradient_with_baseline_learns(tiny_env):
    policy = far_policy(tiny_env)
    cfg = pg.PGConfig(epochs=40, steps_per_epoch=500, num_envs=5, lr=3e-3, gamma=0.99, hidden=(32, 32), psi="baseline")
    result = pg.train(FAKE_CARLA_ID, cfg, policy=policy, env_kwargs=TINY, quiet=True)
    r = result.column("reward_per_step")
    assert r[-5:].mean() > r[:5].mean() + 0.15, r


def test_invalid_psi():
    with pytest.raises(ValueError, match="psi"):
        pg.PGConfig(psi="advantage")
