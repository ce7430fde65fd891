"""PPO's policy step does not depend on the scale of the value loss.

The value loss grows with the square of the returns; the policy loss does not (its advantages are
normalised). A reward multiplied by 10^5 (IBRL's eq. (6) bonus with a narrow clone is that large)
must leave the policy's first update about as it is: the same parameter change, the same approx_kl,
within a factor of a few. With one gradient norm clipped over policy and value together it does
not: the clip factor falls to ~10^-6 and the policy's step under Adam's eps.
"""
import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import TransformReward

from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.core import ReturnScale, clip_factor, discounted_running_returns, grad_norm
from igrl_edu.envs import FAKE_CARLA_ID
from igrl_edu.policies import make_policy, make_value

from .conftest import TINY, far_policy, mlp

SCALE = 1e5


def scaled_env(scale: float, num_envs: int = 2) -> SyncVectorEnv:
    def make():
        env = gym.make(FAKE_CARLA_ID, **TINY)
        return TransformReward(env, lambda r: scale * r) if scale != 1.0 else env

    return SyncVectorEnv([make for _ in range(num_envs)], autoreset_mode=AutoresetMode.SAME_STEP)


def first_update(scale: float, **changes) -> tuple:
    """(|delta theta| of the policy's parameters, approx_kl, the history row) after one PPO epoch."""
    policy = far_policy(gym.make(FAKE_CARLA_ID, **TINY))
    config = ppo.PPOConfig(epochs=1, steps_per_epoch=400, num_envs=2, minibatch_size=100, update_epochs=4, lr=1e-3,
                           network=mlp(32, 32), **changes)
    result = ppo.train(scaled_env(scale), config, policy=policy, quiet=True)
    before = torch.nn.utils.parameters_to_vector(policy.parameters())
    after = torch.nn.utils.parameters_to_vector(result.policy.parameters())
    row = result.history[0]
    return float((after - before).detach().norm()), row["approx_kl"], row


@pytest.mark.parametrize("changes", [{}, {"norm_reward": True}], ids=["separate clipping", "and reward normalisation"])
def test_a_reward_scaled_by_1e5_leaves_the_policys_first_update_within_a_factor_of_3(changes):
    step, kl, _ = first_update(1.0, **changes)
    step_scaled, kl_scaled, row = first_update(SCALE, **changes)
    assert step > 1e-3 and kl > 1e-6  # the unscaled run moves
    assert 1 / 3 < step_scaled / step < 3, (step, step_scaled)
    assert 1 / 3 < kl_scaled / kl < 3, (kl, kl_scaled)
    assert row["value_grad_norm"] > 1e3 * row["policy_grad_norm"] or changes  # the value's gradient is the large one


def test_one_global_norm_starves_the_policy_when_the_reward_is_large():
    # what the separate clip prevents, measured: the policy hardly moves and the log says why
    step, kl, _ = first_update(1.0, clip_grad="global")
    step_scaled, kl_scaled, row = first_update(SCALE, clip_grad="global")
    assert step_scaled < 0.05 * step  # measured: 0.6% of the unscaled run's step
    assert kl_scaled < 0.01 * kl  # measured: 0.03%
    assert row["policy_clip_factor"] < 1e-3 and row["policy_clip_factor"] == row["value_clip_factor"]


def test_the_history_logs_both_gradient_norms_before_clipping_and_the_clip_factors():
    _, _, row = first_update(1.0)
    for key in ppo.GRAD_KEYS + ("reward_scale",):
        assert np.isfinite(row[key]), key
    assert row["policy_grad_norm"] > 0 and row["value_grad_norm"] > 0
    assert 0 < row["policy_clip_factor"] <= 1 and 0 < row["value_clip_factor"] <= 1
    assert row["reward_scale"] == 1.0


def test_clip_gradients_by_hand():
    a, b = torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(1))
    a.grad, b.grad = torch.tensor([3.0, 4.0]), torch.tensor([12.0])  # ||g_a|| = 5, ||g_b|| = 12, together 13
    n_a, n_b, c_a, c_b = ppo.clip_gradients([a], [b], 1.0, "separate")
    assert (n_a.item(), n_b.item()) == pytest.approx((5.0, 12.0))
    assert (c_a.item(), c_b.item()) == pytest.approx((1 / 5, 1 / 12), rel=1e-5)
    assert grad_norm([a]).item() == pytest.approx(1.0, rel=1e-5) and grad_norm([b]).item() == pytest.approx(1.0, rel=1e-5)
    a.grad, b.grad = torch.tensor([3.0, 4.0]), torch.tensor([12.0])
    *_, c_a, c_b = ppo.clip_gradients([a], [b], 1.0, "global")
    assert c_a.item() == c_b.item() == pytest.approx(1 / 13, rel=1e-5)
    assert a.grad.tolist() == pytest.approx([3 / 13, 4 / 13], rel=1e-5)
    assert clip_factor(torch.tensor(0.2), 1.0).item() == 1.0  # a small gradient is left alone


def test_running_returns_and_their_scale_by_hand():
    rew = torch.tensor([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]])
    done = torch.tensor([[False, False], [True, False], [False, False]])
    ret = discounted_running_returns(rew, done, 0.5, torch.tensor([0.0, 4.0]))
    assert ret[:, 0].tolist() == [1.0, 1.5, 1.0]  # restarts after the episode end
    assert ret[:, 1].tolist() == [4.0, 4.0, 4.0]  # 0.5 * 4 + 2 = 4, and on
    scale = ReturnScale(2, 0.5)
    scale.returns = torch.tensor([0.0, 4.0], dtype=torch.float64)  # what an earlier epoch left
    out = scale(rew, done)
    values = ret.flatten().double()
    count = 1e-4 + 6
    mean = values.mean().item() * 6 / count
    var = (1.0 * 1e-4 + values.var(unbiased=False).item() * 6 + values.mean().item() ** 2 * 1e-4 * 6 / count) / count
    assert scale.var == pytest.approx(var) and scale.mean == pytest.approx(mean)
    assert torch.allclose(out, rew / (var + 1e-8) ** 0.5)
    # the running return goes on into the next epoch: env 0's episode ended at t = 1, not at the last step
    assert scale.returns.tolist() == pytest.approx([1.0, 4.0])


def test_a_resumed_run_with_reward_normalisation_equals_an_uninterrupted_one():
    config = ppo.PPOConfig(epochs=4, steps_per_epoch=200, num_envs=2, minibatch_size=100, update_epochs=2,
                           network=mlp(16), norm_reward=True)
    whole = ppo.train(FAKE_CARLA_ID, config, env_kwargs=TINY, quiet=True)
    half = ppo.train(FAKE_CARLA_ID, ppo.PPOConfig(**{**config.__dict__, "epochs": 2}), env_kwargs=TINY, quiet=True)
    state = dict(half.checkpoint)
    resumed = ppo.train(FAKE_CARLA_ID, config, env_kwargs=TINY, quiet=True, resume=state)
    assert resumed.column("reward_scale").tolist() == whole.column("reward_scale").tolist()
    assert resumed.column("policy_loss").tolist() == whole.column("policy_loss").tolist()


def test_value_function_of_its_own():
    # the separate clip rests on pi and V sharing no parameter
    policy = make_policy(gym.make(FAKE_CARLA_ID, **TINY).observation_space, gym.make(FAKE_CARLA_ID, **TINY).action_space,
                         arch="mlp", hidden=(8,))
    value = make_value(policy)
    assert not {id(p) for p in policy.parameters()} & {id(p) for p in value.parameters()}
