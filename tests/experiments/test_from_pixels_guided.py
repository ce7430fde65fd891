"""The from-pixels methods past the paper: the calibrated prior's rule by hand, and a tiny run of each new method."""
import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from igrl_edu.algorithms import imitation
from igrl_edu.experiments import from_pixels
from igrl_edu.experiments.from_pixels import guided, report, runs
from igrl_edu.experiments.from_pixels.preset import GUIDED_METHODS, sigma_method, sigma_of
from igrl_edu.policies import make_policy

TINY = from_pixels.PRESETS["tiny"]


def _constant_policy(mu, log_std=0.0):
    """A linear policy on 2-d observations with zero weights: mu(x) = mu everywhere."""
    obs_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    act_space = gym.spaces.Box(np.array([-1.0, 0.0, 0.0], np.float32), np.ones(3, np.float32))
    policy = make_policy(obs_space, act_space, arch="mlp", hidden=())
    with torch.no_grad():
        for p in policy.parameters():
            p.zero_()
        policy.mu_head.bias.copy_(torch.tensor(mu))
        policy.log_std.fill_(log_std)
    return policy, obs_space, act_space


def test_the_calibrated_rule_by_hand():
    # the clone says (0, 0, 0.5) everywhere; the held-out labels: steer +-0.3, brake 0, throttle 0.5 +- 0.4
    policy, obs_space, act_space = _constant_policy((0.0, 0.0, 0.5))
    act = torch.tensor([[0.3, 0.0, 0.9], [-0.3, 0.0, 0.1]])
    held_out = imitation.Demonstrations(torch.zeros(2, 2), act, obs_space, act_space)
    rule = guided.calibrated_sigma(policy, held_out, floor=1e-3)
    # r = (0.3, 0, 0.4); sigma_DART = sqrt((0.09 + 0 + 0.16) / 3) = 0.288675; sigma_j = sqrt(sigma_DART^2 + r_j^2)
    assert rule["residual"] == pytest.approx([0.3, 0.0, 0.4], abs=1e-6)
    assert rule["sigma_dart"] == pytest.approx(math.sqrt(0.25 / 3), abs=1e-6)
    assert rule["sigma"] == pytest.approx([math.sqrt(0.25 / 3 + 0.09), math.sqrt(0.25 / 3), math.sqrt(0.25 / 3 + 0.16)],
                                          abs=1e-6)
    # a floor above the rule's value lifts that component only
    lifted = guided.calibrated_sigma(policy, held_out, floor=(1e-3, 0.5, 1e-3))["sigma"]
    assert lifted[1] == pytest.approx(0.5) and lifted[0] == pytest.approx(rule["sigma"][0])


def test_with_sigma_copies_and_sets_sigma_only():
    policy, *_ = _constant_policy((0.1, 0.0, 0.5), log_std=-3.0)
    prior = guided.with_sigma(policy, [0.2, 0.1, 0.3])
    assert prior.std.tolist() == pytest.approx([0.2, 0.1, 0.3])
    assert policy.std.tolist() == pytest.approx([math.exp(-3.0)] * 3)  # the clone is left as it was
    x = torch.zeros(4, 2)
    assert torch.equal(prior(x), policy(x))
    assert guided.with_sigma(policy, 0.4).std.tolist() == pytest.approx([0.4] * 3)
    with pytest.raises(ValueError, match="sigma_IL must be > 0"):
        guided.with_sigma(policy, [0.2, 0.0, 0.3])


def test_sweep_method_names():
    assert sigma_method(0.2) == "ibrl_sigma0.2" and sigma_of("ibrl_sigma0.2") == 0.2
    assert sigma_of("ibrl") is None and sigma_of("ibrl_0.0005") is None and sigma_of("guided_dapg") is None
    assert runs.bonus_lambda("ibrl_sigma0.2", TINY) == TINY.ibrl.bonus_lambda
    assert runs.bonus_lambda("ibrl_calibrated", TINY) == TINY.ibrl.bonus_lambda
    assert runs.bonus_lambda("guided_dapg", TINY) is None and runs.bonus_lambda("ibrl_0.5", TINY) == 0.5


def test_the_new_methods_are_in_the_comparison_and_the_sweep_is_not():
    quick = from_pixels.PRESETS["quick"]
    assert set(GUIDED_METHODS) <= set(quick.methods) and quick.methods[-len(GUIDED_METHODS):] == GUIDED_METHODS
    assert not set(quick.study_methods) & set(quick.methods)
    assert quick.sigma_methods == tuple(sigma_method(s) for s in quick.sigma_sweep) and len(quick.sigma_sweep) >= 3
    assert quick.study_methods == quick.sigma_methods + ("guided_kickstart",)
    geometric = guided.dagger_config(quick, "dagger_geometric")
    assert (geometric.beta, geometric.beta_decay) == ("geometric", quick.dagger_beta_decay)
    assert dataclasses.replace(geometric, beta=quick.dagger.beta, beta_decay=quick.dagger.beta_decay) == quick.dagger
    with pytest.raises(ValueError, match="sigma_sweep"):
        dataclasses.replace(TINY, sigma_sweep=(0.0,))
    with pytest.raises(ValueError, match="guided"):
        dataclasses.replace(TINY, guided=dataclasses.replace(TINY.guided, ppo=dataclasses.replace(TINY.ppo, lr=3e-4)))


@pytest.fixture(scope="module")
def tiny_clone():
    return runs.clone(TINY.demos, TINY, 0, "cpu")


@pytest.mark.parametrize("method", GUIDED_METHODS + TINY.study_methods)
def test_each_new_method_runs_end_to_end(method, tiny_clone):
    out = runs.run_method(method, 0, TINY)
    assert out["method"] == method and 0.0 <= out["route_completion"] <= 1.0
    assert len(out["completion"]) == len(TINY.eval_spawn_indices) * TINY.eval_repeats
    if method == "dagger_geometric":
        assert [p["beta"] for p in out["curve"]] == [TINY.dagger_beta_decay**i for i in range(TINY.dagger.rounds + 1)]
        assert out["expert_labels"] == TINY.demos.pairs + TINY.dagger.rounds * TINY.dagger.steps_per_round
        return
    assert out["env_steps"] == TINY.env_steps and out["curve"][0]["env_steps"] == 0
    if method.startswith("ibrl"):
        assert out["bonus_lambda"] == TINY.ibrl.bonus_lambda
    if method == "ibrl_calibrated":
        # the rule, applied to the same clone and the seed's held-out episodes, gives the run's sigma_IL
        rule = guided.calibrated_sigma(tiny_clone, guided.calibration_frames(TINY, 0), TINY.imitation.std_floor)
        assert out["sigma_il"] == pytest.approx(rule["sigma"], rel=1e-5)
        assert out["expert_labels"] == TINY.demos.pairs + TINY.calibration.pairs
        assert all(s > 0.01 for s in out["sigma_il"])  # no component at the fit's floor
    elif sigma_of(method) is not None:
        assert out["sigma_il"] == [sigma_of(method)] * 3 and out["expert_labels"] == TINY.demos.pairs
    else:  # guided PPO: lambda_k = lambda_0 rho^k per epoch, and the clone's labels only
        k = np.arange(TINY.ppo.epochs)
        assert out["guide_weight"] == pytest.approx((TINY.guided.guide_coef * TINY.guided.guide_decay**k).tolist())
        assert all(np.isfinite(out["guide_loss"])) and out["expert_labels"] == TINY.demos.pairs
        assert out["guide"] == {"guided_dapg": "demos", "guided_kickstart": "teacher"}[method]


def test_the_report_names_the_new_methods():
    for method in GUIDED_METHODS + ("guided_kickstart", "ibrl_sigma0.2"):
        assert report.label(method) and "λ = " not in report.label(method).split("(")[0]
        assert report.USES.get(method) or method.startswith("ibrl_sigma")
    assert report.label("ibrl_sigma0.2") == "IBRL (σ_IL = 0.2)"
    assert report.label("ibrl_0.0005") == "IBRL (λ = 0.0005)"
