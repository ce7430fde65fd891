import numpy as np
import pytest
import torch
from torch.distributions import Normal, kl_divergence

from igrl_edu.algorithms import ibrl, imitation, rri
from igrl_edu.envs import FAKE_CARLA_ID
from igrl_edu.envs.fake_carla import GaussianExpert
from igrl_edu.policies import ArchitectureMismatchError

from .conftest import TINY


def test_bonus_by_hand():
    # lambda (log pi_IL - log pi_theta) = 0.05 * (-1 - (-3)) = 0.1
    assert ibrl.imitation_bonus(torch.tensor(-1.0), torch.tensor(-3.0), 0.05).item() == pytest.approx(0.1)


def test_bonus_of_two_gaussians_by_hand():
    # pi_IL = N(0, 1), pi_theta = N(1, 1), a = 0: log pi_IL - log pi_theta = 0 - (-(0 - 1)^2 / 2) = 0.5
    a = torch.tensor(0.0)
    bonus = ibrl.imitation_bonus(Normal(0.0, 1.0).log_prob(a), Normal(1.0, 1.0).log_prob(a), 0.05)
    assert bonus.item() == pytest.approx(0.025)


def test_bonus_expectation_is_minus_lambda_kl():
    # eq. (7): E_{a ~ pi_theta}[bonus] = -lambda KL(pi_theta || pi_IL)
    p_theta, p_il = Normal(0.3, 0.5), Normal(0.0, 0.2)
    a = p_theta.sample(torch.Size([400_000]))
    mc = ibrl.imitation_bonus(p_il.log_prob(a), p_theta.log_prob(a), 0.05).mean()
    assert mc.item() == pytest.approx(-0.05 * kl_divergence(p_theta, p_il).item(), rel=0.02)


def _clone(env_kwargs=TINY, hidden=(32, 32)):
    import gymnasium as gym

    env = gym.make(FAKE_CARLA_ID, **env_kwargs)
    demos = imitation.collect_demonstrations(env, GaussianExpert(seed=0), 2000, seed=0)
    return imitation.train(demos, imitation.ImitationConfig(epochs=5, arch="mlp", hidden=hidden), quiet=True).policy


def test_imitation_bonus_hook_matches_the_formula():
    clone = _clone()
    obs = torch.rand(10, 1, 4, 5)
    act = torch.randn(10, 3)
    logp_theta = torch.randn(10)
    hook = ibrl.ImitationBonus(clone, 0.05, batch=3)  # batches of 3: the concatenation is checked too
    expected = 0.05 * (clone.log_prob(obs, act) - logp_theta)
    assert torch.allclose(hook(obs, act, logp_theta), expected.detach(), atol=1e-6)


def test_ibrl_logs_bonus_apart_and_stays_near_the_clone():
    clone = _clone()
    cfg = dict(epochs=15, steps_per_epoch=500, num_envs=5, lr=1e-3, arch="mlp", hidden=(32, 32))
    strong = ibrl.train(FAKE_CARLA_ID, clone, ibrl.IBRLConfig(bonus_lambda=1.0, **cfg), env_kwargs=TINY, quiet=True)
    plain = ibrl.train(FAKE_CARLA_ID, clone, ibrl.IBRLConfig(bonus_lambda=0.0, **cfg), env_kwargs=TINY, quiet=True)
    assert np.all(plain.column("bonus_per_step") == 0.0)
    assert np.all(np.isfinite(strong.column("bonus_per_step"))) and strong.column("bonus_per_step").std() > 0
    # a strong pull towards pi_IL moves pi_theta's spread towards the clone's, plain PPO does not
    clone_std = clone.std.detach().numpy()
    gap_strong = np.abs(np.array(strong.history[-1]["policy_std"]) - clone_std).mean()
    gap_plain = np.abs(np.array(plain.history[-1]["policy_std"]) - clone_std).mean()
    assert gap_strong < gap_plain


def test_rri_starts_from_the_clone():
    clone = _clone()
    cfg = rri.RRIConfig(epochs=1, steps_per_epoch=200, num_envs=2, arch="mlp", hidden=(32, 32), lr=1e-9)
    result = rri.train(FAKE_CARLA_ID, clone, cfg, env_kwargs=TINY, quiet=True)
    obs = torch.rand(5, 1, 4, 5)
    assert torch.allclose(result.policy(obs), clone(obs), atol=1e-5)  # tiny lr: still the clone
    assert result.policy is not clone  # the clone itself is left untouched


def test_rri_freezes_layers_and_warms_up_the_value():
    clone = _clone()
    cfg = rri.RRIConfig(
        epochs=2, steps_per_epoch=200, num_envs=2, arch="mlp", hidden=(32, 32), freeze=("body.net.0",), value_warmup_epochs=1,
    )
    result = rri.train(FAKE_CARLA_ID, clone, cfg, env_kwargs=TINY, quiet=True)
    assert torch.equal(result.policy.body.net[0].weight, clone.body.net[0].weight)
    assert not torch.equal(result.policy.mu_head.weight, clone.mu_head.weight)
    assert len(result.history) == 2


def test_rri_architecture_mismatch_names_both():
    clone = _clone(hidden=(16,))
    with pytest.raises(ArchitectureMismatchError, match=r"hidden=\[16\].*hidden=\[64, 64, 64\]"):
        rri.train(FAKE_CARLA_ID, clone, rri.RRIConfig(epochs=1, arch="mlp"), env_kwargs=TINY, quiet=True)


def test_rri_unknown_layer_is_named():
    clone = _clone()
    cfg = rri.RRIConfig(epochs=1, steps_per_epoch=200, arch="mlp", hidden=(32, 32), freeze=("conv9",))
    with pytest.raises(ValueError, match="no layer 'conv9'"):
        rri.train(FAKE_CARLA_ID, clone, cfg, env_kwargs=TINY, quiet=True)
