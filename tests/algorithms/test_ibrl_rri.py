import numpy as np
import pytest
import torch
from torch.distributions import Normal, kl_divergence

from igrl_edu.algorithms import ibrl, imitation, ppo, rri
from igrl_edu.envs import FAKE_CARLA_ID
from igrl_edu.envs.experts import GaussianExpert
from igrl_edu.policies import ArchitectureMismatchError, save_policy

from .conftest import TINY, mlp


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
    return imitation.train(demos, imitation.ImitationConfig(epochs=5, network=mlp(*hidden)), quiet=True).policy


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
    cfg = ppo.PPOConfig(epochs=15, steps_per_epoch=500, num_envs=5, lr=1e-3, network=mlp(32, 32))
    strong = ibrl.train(FAKE_CARLA_ID, clone, ibrl.IBRLConfig(ppo=cfg, bonus_lambda=1.0), env_kwargs=TINY, quiet=True)
    plain = ibrl.train(FAKE_CARLA_ID, clone, ibrl.IBRLConfig(ppo=cfg, bonus_lambda=0.0), env_kwargs=TINY, quiet=True)
    assert np.all(plain.column("bonus_per_step") == 0.0)
    assert np.all(np.isfinite(strong.column("bonus_per_step"))) and strong.column("bonus_per_step").std() > 0
    # a strong pull towards pi_IL moves pi_theta's spread towards the clone's, plain PPO does not
    clone_std = clone.std.detach().numpy()
    gap_strong = np.abs(np.array(strong.history[-1]["policy_std"]) - clone_std).mean()
    gap_plain = np.abs(np.array(plain.history[-1]["policy_std"]) - clone_std).mean()
    assert gap_strong < gap_plain


def test_rri_starts_from_the_clone():
    clone = _clone()
    cfg = rri.RRIConfig(ppo=ppo.PPOConfig(epochs=1, steps_per_epoch=200, num_envs=2, lr=1e-9, network=mlp(32, 32)))
    result = rri.train(FAKE_CARLA_ID, clone, cfg, env_kwargs=TINY, quiet=True)
    obs = torch.rand(5, 1, 4, 5)
    assert torch.allclose(result.policy(obs), clone(obs), atol=1e-5)  # tiny lr: still the clone
    assert result.policy is not clone  # the clone itself is left untouched


def test_rri_freezes_layers_and_warms_up_the_value():
    clone = _clone()
    cfg = rri.RRIConfig(
        ppo=ppo.PPOConfig(epochs=2, steps_per_epoch=200, num_envs=2, network=mlp(32, 32)),
        freeze=("body.net.0",), value_warmup_epochs=1,
    )
    result = rri.train(FAKE_CARLA_ID, clone, cfg, env_kwargs=TINY, quiet=True)
    assert torch.equal(result.policy.body.net[0].weight, clone.body.net[0].weight)
    assert not torch.equal(result.policy.mu_head.weight, clone.mu_head.weight)
    # one history: the warm-up epoch, then the K = 2 RL epochs; env steps count through both
    assert [row["phase"] for row in result.history] == ["value_warmup", "rl", "rl"]
    assert [row["env_steps"] for row in result.history] == [200, 400, 600]
    # frozen for the run only: a later trainer can train every layer of the result
    assert all(p.requires_grad for p in result.policy.parameters())


def test_rri_architecture_mismatch_names_both():
    clone = _clone(hidden=(16,))
    with pytest.raises(ArchitectureMismatchError, match=r"hidden=\[16\].*hidden=\[64, 64, 64\]"):
        rri.train(FAKE_CARLA_ID, clone, rri.RRIConfig(ppo=ppo.PPOConfig(epochs=1, network=mlp(64, 64, 64))), env_kwargs=TINY, quiet=True)


def test_rri_unknown_layer_is_named():
    clone = _clone()
    cfg = rri.RRIConfig(ppo=ppo.PPOConfig(epochs=1, steps_per_epoch=200, network=mlp(32, 32)), freeze=("conv9",))
    with pytest.raises(ValueError, match="no layer 'conv9'"):
        rri.train(FAKE_CARLA_ID, clone, cfg, env_kwargs=TINY, quiet=True)


def test_rri_warm_up_and_rl_see_fresh_data():
    # One seed stream through warm-up and RL: the first RL epoch does not repeat the warm-up's rollout.
    clone = _clone()
    batches = []

    def spy(policy, value_fn, optimizer, batch, *args, **kwargs):
        batches.append(batch.obs.clone())
        return ppo.update(policy, value_fn, optimizer, batch, *args, **kwargs)

    cfg = rri.RRIConfig(ppo=ppo.PPOConfig(epochs=1, steps_per_epoch=200, num_envs=2, network=mlp(32, 32)), value_warmup_epochs=1)
    policy_before = {k: v.clone() for k, v in clone.state_dict().items()}
    # rri.train passes no update_fn; drive the same run through ppo.train to watch the batches
    from igrl_edu.algorithms.env_adapters import make_vector_env
    from igrl_edu.algorithms.training import policy_for
    from igrl_edu.policies import copy_weights

    venv = make_vector_env(FAKE_CARLA_ID, 2, TINY)
    start = copy_weights(clone, policy_for(venv, cfg.ppo.network))
    ppo.train(venv, cfg.ppo, policy=start, quiet=True, value_warmup_epochs=1, update_obs_norm=False, update_fn=spy)
    assert len(batches) == 2 and not torch.equal(batches[0], batches[1])
    assert all(torch.equal(v, clone.state_dict()[k]) for k, v in policy_before.items())


def test_rri_history_epochs_do_not_repeat():
    clone = _clone()
    cfg = rri.RRIConfig(ppo=ppo.PPOConfig(epochs=1, steps_per_epoch=200, num_envs=2, network=mlp(32, 32)), value_warmup_epochs=1)
    result = rri.train(FAKE_CARLA_ID, clone, cfg, env_kwargs=TINY, quiet=True)
    # the policy does not move in the warm-up, so an identical reseeded rollout would repeat these exactly
    assert result.history[0]["reward_per_step"] != result.history[1]["reward_per_step"]


def test_rri_and_ibrl_accept_a_path(tmp_path):
    clone = _clone()
    save_policy(clone, tmp_path / "policy.pt")
    cfg = ppo.PPOConfig(epochs=1, steps_per_epoch=200, num_envs=2, network=mlp(32, 32))
    r = rri.train(FAKE_CARLA_ID, str(tmp_path / "policy.pt"), rri.RRIConfig(ppo=cfg), env_kwargs=TINY, quiet=True)
    i = ibrl.train(FAKE_CARLA_ID, str(tmp_path / "policy.pt"), ibrl.IBRLConfig(ppo=cfg), env_kwargs=TINY, quiet=True)
    assert len(r.history) == 1 and len(i.history) == 1


def test_ibrl_leaves_the_imitation_policy_as_it_was():
    clone = _clone()
    clone.train()  # as a user may have left it
    before = {k: v.clone() for k, v in clone.state_dict().items()}
    cfg = ppo.PPOConfig(epochs=1, steps_per_epoch=200, num_envs=2, network=mlp(32, 32))
    ibrl.train(FAKE_CARLA_ID, clone, ibrl.IBRLConfig(ppo=cfg), env_kwargs=TINY, quiet=True)
    assert clone.training
    assert all(torch.equal(v, clone.state_dict()[k]) for k, v in before.items())


def test_ibrl_refuses_a_clone_of_another_env_before_training():
    clone = _clone()  # 1 x 4 x 5 observations
    cfg = ppo.PPOConfig(epochs=1, steps_per_epoch=200, num_envs=2, network=mlp(32, 32))
    with pytest.raises(ValueError, match=r"pi_IL expects observations of shape \(1, 4, 5\); the environment gives \(3,\)"):
        ibrl.train("igrl_edu/CarWorld-v0", clone, ibrl.IBRLConfig(ppo=cfg), quiet=True)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ibrl.IBRLConfig(bonus_lambda=float("inf")), "IBRLConfig.bonus_lambda must be a finite number >= 0"),
        (lambda: ibrl.IBRLConfig(bonus_lambda=-0.1), "IBRLConfig.bonus_lambda"),
        (lambda: rri.RRIConfig(freeze="body.net.0"), "RRIConfig.freeze must be a tuple of names"),
        (lambda: rri.RRIConfig(value_warmup_epochs=-1), "RRIConfig.value_warmup_epochs"),
        (lambda: rri.RRIConfig(init_log_std=float("nan")), "RRIConfig.init_log_std"),
        (lambda: rri.RRIConfig(ppo=ibrl.IBRLConfig()), "RRIConfig.ppo must be a PPOConfig"),
    ],
)
def test_ibrl_and_rri_configs_are_validated(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_actor_lr_factor_by_hand():
    assert [ppo.actor_lr_factor(j, 3) for j in range(5)] == [0.25, 0.5, 0.75, 1.0, 1.0]
    assert [ppo.actor_lr_factor(j, 0) for j in range(3)] == [1.0, 1.0, 1.0]  # no warm-up: eta from the start
    with pytest.raises(ValueError):
        ppo.actor_lr_factor(-1, 3)


def _watched_rri(cfg, clone):
    """rri.train, and the policy's weights after every epoch (through update_fn)."""
    after = []

    def watch(policy, *args, **kwargs):
        stats = ppo.update(policy, *args, **kwargs)
        after.append({k: v.clone() for k, v in policy.state_dict().items()})
        return stats

    return rri.train(FAKE_CARLA_ID, clone, cfg, env_kwargs=TINY, quiet=True, update_fn=watch), after


def test_rri_actor_warmup_schedule_and_the_actor_still_in_the_critic_phase():
    clone = _clone()
    cfg = rri.RRIConfig(ppo=ppo.PPOConfig(epochs=4, steps_per_epoch=200, num_envs=2, lr=1e-3, network=mlp(32, 32)),
                        value_warmup_epochs=2, actor_warmup_epochs=3)
    result, after = _watched_rri(cfg, clone)
    # eta of the actor: 0 in the two critic-only epochs, then 1/4, 2/4, 3/4, 1 of eta; the critic's eta throughout
    assert result.column("actor_lr").tolist() == pytest.approx([0.0, 0.0, 2.5e-4, 5e-4, 7.5e-4, 1e-3])
    assert result.column("lr").tolist() == pytest.approx([1e-3] * 6)
    start = {k: v for k, v in clone.state_dict().items()}
    for epoch in (0, 1):  # the actor does not move while the critic warms up
        assert all(torch.equal(after[epoch][k], start[k]) for k in start), epoch
    assert not torch.equal(after[2]["mu_head.weight"], start["mu_head.weight"])


def test_rri_actor_warmup_makes_the_first_steps_smaller_and_follows_the_annealing():
    clone = _clone()
    base = ppo.PPOConfig(epochs=2, steps_per_epoch=200, num_envs=2, lr=1e-3, anneal_lr=True, network=mlp(32, 32))

    def first_step(warmup):
        result, after = _watched_rri(rri.RRIConfig(ppo=base, value_warmup_epochs=1, actor_warmup_epochs=warmup), clone)
        return result, (after[1]["mu_head.weight"] - after[0]["mu_head.weight"]).abs().sum().item()

    ramped, small = first_step(3)
    plain, large = first_step(0)
    assert small < 0.5 * large  # Adam's steps scale with eta: a quarter of eta, about a quarter of the change
    # annealed eta of the RL epochs (1, 1/2 of eta), scaled by the ramp (1/4, 2/4) for the actor
    assert ramped.column("lr").tolist() == pytest.approx([1e-3, 1e-3, 5e-4])
    assert ramped.column("actor_lr").tolist() == pytest.approx([0.0, 2.5e-4, 2.5e-4])
    assert plain.column("actor_lr").tolist() == pytest.approx([0.0, 1e-3, 5e-4])
    with pytest.raises(ValueError, match="actor_warmup_epochs"):
        rri.RRIConfig(actor_warmup_epochs=-1)
