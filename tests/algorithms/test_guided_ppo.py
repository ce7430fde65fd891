import math

import numpy as np
import pytest
import torch
from torch.distributions import Normal, kl_divergence

from igrl_edu.algorithms import guided_ppo, imitation, ppo
from igrl_edu.algorithms.guided_ppo import GuidedPPOConfig, cross_entropy, guide_weight
from igrl_edu.algorithms.rollout import Batch
from igrl_edu.envs import FAKE_CARLA_ID, OPTIMAL_ACTION
from igrl_edu.envs.experts import GaussianExpert
from igrl_edu.policies import make_policy

from .conftest import TINY, far_policy, mlp

HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


# --------------------------------------------------------------------------------------------
# The loss, by hand
# --------------------------------------------------------------------------------------------


def test_cross_entropy_of_two_samples_by_hand():
    # sample 1: a label (sigma_G = 0) at 0, pi_theta = N(1, 1):  log 1 + (1 + 0) / 2 + 1/2 log 2 pi = 0.5 + 0.91894
    # sample 2: guide N(1, 1), pi_theta = N(0, 2^2):            log 2 + (1 + 1) / 8 + 1/2 log 2 pi = 0.69315 + 0.25 + 0.91894
    h = cross_entropy(torch.tensor([[0.0], [1.0]]), torch.tensor([[0.0], [1.0]]),
                      torch.tensor([[1.0], [0.0]]), torch.tensor([[1.0], [2.0]]))
    assert h.tolist() == pytest.approx([0.5 + HALF_LOG_2PI, math.log(2) + 0.25 + HALF_LOG_2PI], abs=1e-6)
    assert h.mean().item() == pytest.approx((0.5 + 0.69315 + 0.25) / 2 + HALF_LOG_2PI, abs=1e-5)  # 1.64051


def test_cross_entropy_sums_the_components_and_takes_a_shared_std():
    # two components of one state: N(0,1) -> N(0,1) is the entropy 1/2 + 1/2 log 2 pi; a label 2 under N(0, 1): 2 + ...
    h = cross_entropy(torch.tensor([[0.0, 2.0]]), torch.tensor([[1.0, 0.0]]), torch.zeros(1, 2), torch.ones(2))
    assert h.item() == pytest.approx(0.5 + 2.0 + 2 * HALF_LOG_2PI, abs=1e-6)


def test_cross_entropy_is_kl_plus_the_guides_entropy_and_its_monte_carlo_mean():
    torch.manual_seed(0)
    guide, learner = Normal(0.3, 0.2), Normal(-0.1, 0.7)
    h = cross_entropy(torch.tensor([[0.3]]), torch.tensor([[0.2]]), torch.tensor([[-0.1]]), torch.tensor([[0.7]])).item()
    assert h == pytest.approx((kl_divergence(guide, learner) + guide.entropy()).item(), abs=1e-6)
    a = guide.sample((400_000,))
    assert (-learner.log_prob(a)).mean().item() == pytest.approx(h, rel=0.01)


def test_a_label_is_the_log_likelihood_of_the_label():
    mu, std, label = torch.tensor([[0.2, -0.4]]), torch.tensor([0.5, 0.1]), torch.tensor([[0.0, 0.3]])
    h = cross_entropy(label, torch.zeros_like(label), mu, std)
    assert h.item() == pytest.approx(-Normal(mu, std).log_prob(label).sum().item(), abs=1e-5)


def test_the_forward_direction_stays_bounded_as_the_guide_narrows_the_reverse_does_not():
    # pi_theta = N(0.1, 0.6^2), the guide N(0, s^2) with s -> 0
    mu, std = torch.tensor([[0.1]]), torch.tensor([[0.6]])
    forward, reverse = [], []
    for s in (1e-1, 1e-2, 1e-3, 1e-4):
        forward.append(cross_entropy(torch.zeros(1, 1), torch.full((1, 1), s), mu, std).item())
        reverse.append(cross_entropy(mu, std, torch.zeros(1, 1), torch.full((1, 1), s)).item())  # E_{pi_theta}[-log pi_G]
    limit = -Normal(0.1, 0.6).log_prob(torch.tensor(0.0)).item()  # behaviour cloning on the guide's mean
    assert forward[-1] == pytest.approx(limit, abs=1e-6) and max(forward) < limit + 0.02
    assert reverse[-1] > 1e6 and all(b > 90 * a for a, b in zip(reverse, reverse[1:]))  # ~ 1/s^2


def test_guide_weight_by_hand():
    assert [guide_weight(k, 2.0, 0.5) for k in range(4)] == [2.0, 1.0, 0.5, 0.25]
    assert guide_weight(2, 1.0, 0.95) == pytest.approx(0.9025)
    with pytest.raises(ValueError):
        guide_weight(-1, 1.0, 0.95)


def _constant_policy(env, mu, log_std):
    """A linear policy with zero weights: mu(x) = mu for every x."""
    policy = make_policy(env.observation_space, env.action_space, arch="mlp", hidden=())
    with torch.no_grad():
        for p in policy.parameters():
            p.zero_()
        policy.mu_head.bias.copy_(torch.tensor(mu))
        policy.log_std.fill_(log_std)
    return policy


def test_the_kickstarting_term_on_two_states_by_hand(tiny_env):
    # teacher N((0, 0, 0.25), 0.5^2 I), learner N((1, 0, 0.25), 1 I), weight 0.9025 at k = 2:
    # per state: [log 1 + (1 + 0.25)/2] + 2 [log 1 + 0.25/2] + 3 * 1/2 log 2 pi = 0.625 + 0.25 + 2.75682
    teacher = _constant_policy(tiny_env, (0.0, 0.0, 0.25), math.log(0.5))
    learner = _constant_policy(tiny_env, (1.0, 0.0, 0.25), 0.0)
    term = guided_ppo.GuideTerm(GuidedPPOConfig(guide="teacher"), teacher=teacher, teacher_input=teacher.normalize)
    term.k = 2
    obs = torch.rand(2, *tiny_env.observation_space.shape)
    batch = Batch(obs, torch.zeros(2, 3), torch.zeros(2), torch.zeros(2), torch.zeros(2))
    loss = term(learner, batch, torch.Generator().manual_seed(0))
    per_state = 0.625 + 0.25 + 3 * HALF_LOG_2PI
    assert loss.item() == pytest.approx(0.9025 * per_state, abs=1e-5)
    assert term.sum == pytest.approx(per_state, abs=1e-5) and term.count == 1


def test_the_dapg_term_draws_demonstrations_and_uses_the_labels(tiny_env):
    # two pairs with labels (0, 0, 0) and (1, 0, 0); learner N(0, I): -log pi(a*) = 3/2 log 2 pi + |a*|^2 / 2
    obs = torch.rand(2, *tiny_env.observation_space.shape)
    demos = imitation.Demonstrations(obs, torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
                                     tiny_env.observation_space, tiny_env.action_space)
    learner = _constant_policy(tiny_env, (0.0, 0.0, 0.0), 0.0)
    term = guided_ppo.GuideTerm(GuidedPPOConfig(guide="demos", guide_coef=1.0, guide_batch_size=4), demos=demos)
    gen = torch.Generator().manual_seed(3)
    drawn = torch.randint(2, (4,), generator=torch.Generator().manual_seed(3))  # the same draw
    loss = term(learner, Batch(obs, obs, obs, obs, obs), gen)  # (the minibatch is not read for demonstrations)
    expected = 3 * HALF_LOG_2PI + 0.5 * drawn.float().mean().item()  # label 1 gives 1/2 more
    assert loss.item() == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("guide_std", [True, False])
def test_guide_std_says_whether_the_term_moves_sigma(tiny_env, guide_std):
    teacher = _constant_policy(tiny_env, (0.0, 0.0, 0.25), math.log(0.05))
    learner = _constant_policy(tiny_env, (0.5, 0.0, 0.25), 0.0)
    term = guided_ppo.GuideTerm(GuidedPPOConfig(guide="teacher", guide_std=guide_std), teacher=teacher,
                                teacher_input=teacher.normalize)
    obs = torch.rand(3, *tiny_env.observation_space.shape)
    term(learner, Batch(obs, obs, obs, obs, obs), torch.Generator()).backward()
    assert learner.mu_head.bias.grad.abs().sum() > 0
    moved = learner.log_std.grad is not None and learner.log_std.grad.abs().sum() > 0
    assert moved == guide_std


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------


def _data(n=1000):
    import gymnasium as gym

    env = gym.make(FAKE_CARLA_ID, **TINY)
    demos = imitation.collect_demonstrations(env, GaussianExpert(seed=0), n, seed=0)
    clone = imitation.train(demos, imitation.ImitationConfig(epochs=5, network=mlp(32, 32)), quiet=True).policy
    return env, demos, clone


CFG = ppo.PPOConfig(epochs=3, steps_per_epoch=500, num_envs=5, lr=1e-3, network=mlp(32, 32))


@pytest.mark.parametrize("guide", guided_ppo.GUIDES)
def test_guided_ppo_reaches_the_expert_faster_than_ppo(guide):
    # From a policy far from a* = (0, 0, 0.25), 3 epochs of PPO barely move; the guide term pulls
    # the mean to the expert's within an epoch (it would not if the term or its gradient broke).
    env, demos, clone = _data()
    start = far_policy(env)
    plain = ppo.train(FAKE_CARLA_ID, CFG, policy=start, env_kwargs=TINY, quiet=True)
    guided = guided_ppo.train(FAKE_CARLA_ID, GuidedPPOConfig(ppo=CFG, guide=guide), demos=demos, teacher=clone,
                              policy=start, env_kwargs=TINY, quiet=True)
    gap = lambda r: np.abs(np.array(r.history[-1]["mean_action"]) - np.array(OPTIMAL_ACTION)).max()  # noqa: E731
    assert gap(guided) < 0.1 < 0.3 < gap(plain), (gap(guided), gap(plain))
    assert guided.history[-1]["reward_per_step"] > plain.history[-1]["reward_per_step"] + 0.15
    assert guided.column("guide_weight").tolist() == pytest.approx([1.0, 0.95, 0.9025])
    assert guided.column("guide_loss")[-1] < guided.column("guide_loss")[0]


def test_a_zero_weight_is_plain_ppo():
    env, demos, _ = _data(200)
    start = far_policy(env)
    cfg = ppo.PPOConfig(epochs=2, steps_per_epoch=200, num_envs=2, network=mlp(32, 32))
    plain = ppo.train(FAKE_CARLA_ID, cfg, policy=start, env_kwargs=TINY, quiet=True)
    guided = guided_ppo.train(FAKE_CARLA_ID, GuidedPPOConfig(ppo=cfg, guide_coef=0.0), demos=demos, policy=start,
                              env_kwargs=TINY, quiet=True)
    for key in ("reward_per_step", "policy_loss", "value_loss", "approx_kl"):
        assert guided.column(key).tolist() == plain.column(key).tolist(), key
    assert np.all(guided.column("guide_weight") == 0.0)


def test_a_resumed_guided_run_matches_an_uninterrupted_one():
    env, demos, _ = _data(200)
    cfg = GuidedPPOConfig(ppo=ppo.PPOConfig(epochs=4, steps_per_epoch=120, num_envs=2, minibatch_size=60,
                                            update_epochs=2, network=mlp(16), seed=5), guide_decay=0.5)
    whole = guided_ppo.train(FAKE_CARLA_ID, cfg, demos=demos, env_kwargs=TINY, quiet=True)
    calls = {"n": 0}

    def interrupt_third(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return ppo.update(*args, **kwargs)

    with pytest.warns(UserWarning, match="interrupted after 2 epochs"):
        cut = guided_ppo.train(FAKE_CARLA_ID, cfg, demos=demos, env_kwargs=TINY, quiet=True, update_fn=interrupt_third)
    assert cut.interrupted and len(cut.history) == 2
    rest = guided_ppo.train(FAKE_CARLA_ID, cfg, demos=demos, env_kwargs=TINY, quiet=True, resume=cut.checkpoint)
    assert rest.column("guide_weight").tolist() == [1.0, 0.5, 0.25, 0.125]
    for key in ("reward_per_step", "policy_loss", "guide_loss"):
        assert rest.column(key).tolist() == whole.column(key).tolist(), key
    x = torch.rand(3, *env.observation_space.shape)
    assert torch.equal(rest.policy(x), whole.policy(x))


def test_the_starting_policy_and_the_teacher_are_left_as_they_were():
    env, demos, clone = _data(200)
    before = {k: v.clone() for k, v in clone.state_dict().items()}
    cfg = GuidedPPOConfig(ppo=ppo.PPOConfig(epochs=1, steps_per_epoch=200, num_envs=2, network=mlp(32, 32)),
                          guide="teacher", init_log_std=-1.0)
    result = guided_ppo.train(FAKE_CARLA_ID, cfg, teacher=clone, policy=clone, env_kwargs=TINY, quiet=True)
    assert all(torch.equal(v, clone.state_dict()[k]) for k, v in before.items())
    assert result.policy is not clone and result.config is cfg


@pytest.mark.parametrize("kwargs, match", [
    (dict(guide="reverse"), "guide"), (dict(guide_coef=-1.0), "guide_coef"), (dict(guide_decay=1.5), "guide_decay"),
    (dict(guide_batch_size=0), "guide_batch_size"), (dict(guide_std="yes"), "guide_std"),
])
def test_the_config_is_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GuidedPPOConfig(**kwargs)


def test_missing_or_mismatched_guides_are_clear_errors():
    env, demos, clone = _data(200)
    with pytest.raises(ValueError, match="needs the expert's demonstrations"):
        guided_ppo.train(FAKE_CARLA_ID, GuidedPPOConfig(), env_kwargs=TINY, quiet=True)
    with pytest.raises(ValueError, match="needs the teacher"):
        guided_ppo.train(FAKE_CARLA_ID, GuidedPPOConfig(guide="teacher"), env_kwargs=TINY, quiet=True)
    with pytest.raises(TypeError, match="GuidedPPOConfig"):
        guided_ppo.train(FAKE_CARLA_ID, ppo.PPOConfig(), demos=demos, env_kwargs=TINY, quiet=True)
    # a normalising learner that does not share the teacher's statistics cannot read the teacher on its inputs
    cfg = GuidedPPOConfig(ppo=ppo.PPOConfig(epochs=1, steps_per_epoch=100, network=mlp(8, obs_norm=True)), guide="teacher")
    with pytest.raises(ValueError, match="statistics"):
        guided_ppo.train(FAKE_CARLA_ID, cfg, teacher=clone, env_kwargs=TINY, quiet=True)
