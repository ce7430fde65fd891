import gymnasium as gym
import numpy as np
import pytest
import torch

from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.core import clipped_surrogate, policy_gradient_loss
from igrl_edu.envs import FAKE_CARLA_ID, OPTIMAL_ACTION
from igrl_edu.policies import make_policy, make_value

from igrl_edu.algorithms.rollout import Batch, RolloutBuffer
from igrl_edu.algorithms.env_adapters import make_vector_env
from igrl_edu.algorithms.runner import PolicyActor, Runner

from .conftest import FAR_FROM_OPTIMUM, TINY, far_policy, mlp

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
    batch = Batch(obs, act, policy.log_prob(obs, act).detach(), torch.randn(32), torch.randn(32))
    out = ppo.ppo_losses(policy, value, batch, ppo.PPOConfig())
    assert out["approx_kl"].item() == pytest.approx(0.0, abs=1e-7)
    assert out["clip_frac"].item() == 0.0
    # normalised advantages have mean 0, so at R = 1 the surrogate is 0
    assert out["policy_loss"].item() == pytest.approx(0.0, abs=1e-6)


def test_ppo_moves_the_mean_action_to_a_star(tiny_env):
    policy = far_policy(tiny_env)
    cfg = ppo.PPOConfig(epochs=20, steps_per_epoch=500, num_envs=5, lr=1e-3, network=mlp(32, 32))
    result = ppo.train(FAKE_CARLA_ID, cfg, policy=policy, env_kwargs=TINY, quiet=True)
    first, last = result.history[0], result.history[-1]
    start_gap = np.abs(np.clip(FAR_FROM_OPTIMUM, [-1, 0, 0], 1) - A_STAR).sum()
    end_gap = np.abs(np.array(last["mean_action"]) - A_STAR).sum()
    assert end_gap < 0.4 * start_gap, last["mean_action"]
    assert last["reward_per_step"] > first["reward_per_step"] + 0.3
    assert max(last["policy_std"]) < 0.6  # the std shrinks from exp(-0.5) = 0.61
    assert len(result.history) == 20 and last["env_steps"] == 20 * 500


def test_ppo_is_deterministic_for_a_seed():
    cfg = ppo.PPOConfig(epochs=2, steps_per_epoch=200, num_envs=2, seed=3, network=mlp(16))
    r1 = ppo.train(FAKE_CARLA_ID, cfg, env_kwargs=TINY, quiet=True)
    r2 = ppo.train(FAKE_CARLA_ID, cfg, env_kwargs=TINY, quiet=True)
    assert r1.column("reward_per_step").tolist() == r2.column("reward_per_step").tolist()
    assert r1.history[-1]["policy_loss"] == r2.history[-1]["policy_loss"]


def _rollout(venv, policy, value, n_steps, seed=0, update_obs_norm=False):
    runner = Runner(venv, policy.obs_norm)
    runner.reset(seed=seed)
    buffer = RolloutBuffer(n_steps, venv.num_envs, venv.single_observation_space.shape, 3, value)
    return buffer.collect(runner, PolicyActor(policy, value), update_obs_norm), runner


def test_ppo_bootstraps_on_truncation_not_termination():
    venv = make_vector_env(FAKE_CARLA_ID, 1, dict(image_shape=(1, 4, 5), max_episode_steps=10))
    policy = make_policy(venv.single_observation_space, venv.single_action_space, arch="mlp", hidden=(8,))
    value = make_value(policy)
    roll, _ = _rollout(venv, policy, value, 40)
    assert roll.truncated[9, 0] and not roll.terminated.any()
    assert roll.episode_lengths == [10, 10, 10, 10]
    # the bootstrap after step 9 is V(final obs of episode 1), not V(first obs of episode 2)
    assert roll.next_val[9, 0] != roll.val[10, 0]
    assert roll.next_val[8, 0] == roll.val[9, 0]


def test_ppo_works_on_a_standard_gymnasium_task():
    cfg = ppo.PPOConfig(epochs=2, steps_per_epoch=256, num_envs=2, minibatch_size=64)
    result = ppo.train("Pendulum-v1", cfg, quiet=True)
    assert len(result.history) == 2 and np.isfinite(result.history[-1]["value_loss"])


def test_ppo_accepts_an_env_instance():
    env = gym.make(FAKE_CARLA_ID, **TINY)
    result = ppo.train(env, ppo.PPOConfig(epochs=1, steps_per_epoch=100, minibatch_size=50, network=mlp(8)), quiet=True)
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
    ],
)
def test_invalid_config_values_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ppo.PPOConfig(**kwargs)


def test_unknown_env_id_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown environment id"):
        ppo.train("NoSuchEnv-v9", ppo.PPOConfig(epochs=1), quiet=True)


def test_interrupt_keeps_history_and_policy():
    calls = {"n": 0}

    def update_then_interrupt(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return ppo.update(*args, **kwargs)

    cfg = ppo.PPOConfig(epochs=10, steps_per_epoch=100, minibatch_size=50, network=mlp(8))
    with pytest.warns(UserWarning, match="interrupted after 2 epochs"):
        result = ppo.train(FAKE_CARLA_ID, cfg, env_kwargs=TINY, quiet=True, update_fn=update_then_interrupt)
    assert result.interrupted and len(result.history) == 2 and result.stage == "rl"
    assert result.policy is not None and result.value_fn is not None


# --------------------------------------------------------------------------------------------
# The ratio at theta = theta_old (bug: observation statistics moved between collection and update)
# --------------------------------------------------------------------------------------------


def test_ratio_is_exactly_one_at_theta_old_with_observation_normalisation():
    seen = []

    def spy_update(policy, value_fn, optimizer, batch, config, generator, surrogate_fn, train_policy=True):
        # Before any gradient step of this epoch: theta = theta_old, phi = phi_old.
        with torch.no_grad():
            ratio = (policy.log_prob(batch.obs, batch.act) - batch.logp).exp()
            stored_val = batch.ret - batch.adv  # G_t - A_t = V_old(x_t) as collected
            seen.append(((ratio - 1).abs().max().item(), (value_fn(batch.obs) - stored_val).abs().max().item()))
            out = ppo.ppo_losses(policy, value_fn, batch, config)
            assert out["clip_frac"].item() == 0.0 and abs(out["approx_kl"].item()) < 1e-10
        return ppo.update(policy, value_fn, optimizer, batch, config, generator, surrogate_fn, train_policy)

    # Lane observations have very different scales (speed ~ 8 m/s, offset ~ 0.1 m), and a small
    # sigma makes log-probabilities sensitive: any drift of the statistics shows in the ratio.
    network = mlp(32, 32, obs_norm=True, init_log_std=-2.5)
    cfg = ppo.PPOConfig(epochs=3, steps_per_epoch=400, num_envs=2, minibatch_size=100, lr=1e-3, network=network)
    result = ppo.train("igrl_edu/CarWorld-v0", cfg, env_kwargs=dict(observation="lane", reward="lane"), quiet=True,
                       update_fn=spy_update)
    assert len(seen) == 3
    for ratio_gap, value_gap in seen:
        assert ratio_gap < 1e-5 and value_gap < 1e-5
    # the statistics were learnt (not left at mean 0, var 1)
    norm = result.policy.obs_norm
    assert norm.count.item() > 700 and (norm.var - 1).abs().max() > 0.5 and norm.mean.abs().max() > 0.05


def test_the_buffer_stores_what_the_policy_saw():
    venv = make_vector_env("igrl_edu/CarWorld-v0", 2, dict(observation="lane", reward="lane"))
    policy = make_policy(venv.single_observation_space, venv.single_action_space, arch="mlp", hidden=(8,), obs_norm=True)
    roll, _ = _rollout(venv, policy, make_value(policy), 30, update_obs_norm=True)
    # normalised inputs (about unit scale), not raw speeds of several m/s
    assert roll.obs[5:, :, 2].abs().max() < 5.0
    assert torch.allclose(policy.log_prob(roll.obs.flatten(0, 1), roll.act.flatten(0, 1)), roll.logp.flatten(), atol=1e-6)


# --------------------------------------------------------------------------------------------
# What a trainer may and may not change; configs
# --------------------------------------------------------------------------------------------


def test_train_leaves_the_given_policy_and_value_untouched(tiny_env):
    policy = far_policy(tiny_env)
    value = make_value(policy)
    before = [p.clone() for p in list(policy.parameters()) + list(value.parameters())]
    cfg = ppo.PPOConfig(epochs=2, steps_per_epoch=200, num_envs=2, network=mlp(32, 32))
    result = ppo.train(FAKE_CARLA_ID, cfg, policy=policy, value_fn=value, env_kwargs=TINY, quiet=True)
    after = list(policy.parameters()) + list(value.parameters())
    assert all(torch.equal(a, b) for a, b in zip(before, after))
    assert result.policy is not policy and not torch.equal(result.policy.mu_head.bias, policy.mu_head.bias)


def test_an_ibrl_config_is_not_silently_run_as_plain_ppo():
    from igrl_edu.algorithms import ibrl

    with pytest.raises(TypeError, match="ppo.train takes a PPOConfig; got IBRLConfig"):
        ppo.train(FAKE_CARLA_ID, ibrl.IBRLConfig(), env_kwargs=TINY, quiet=True)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lr="1e-3"), "PPOConfig.lr must be a finite number"),
        (dict(epochs=True), "PPOConfig.epochs must be an integer"),
        (dict(epochs=2.0), "PPOConfig.epochs must be an integer"),
        (dict(seed=-1), "PPOConfig.seed must be an integer >= 0"),
        (dict(seed=1.5), "PPOConfig.seed must be an integer"),
        (dict(seed=10**20), "PPOConfig.seed must be an integer >= 0 and <= 4294967295"),
        (dict(gamma=float("nan")), "PPOConfig.gamma"),
        (dict(anneal_lr="yes"), "PPOConfig.anneal_lr must be True or False"),
        (dict(target_kl=-0.1), "PPOConfig.target_kl"),
        (dict(network=dict(arch="mlp")), "PPOConfig.network must be a NetworkConfig"),
    ],
)
def test_every_field_is_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ppo.PPOConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(arch="transformer"), "NetworkConfig.arch must be one of"),
        (dict(activation="gelu"), "NetworkConfig.activation must be one of"),
        (dict(hidden=(0,)), "NetworkConfig.hidden must be a tuple of positive integers"),
        (dict(hidden=64), "NetworkConfig.hidden must be a tuple of positive integers"),
        (dict(hidden=(64, 1.5)), "NetworkConfig.hidden"),
        (dict(init_log_std=float("nan")), "NetworkConfig.init_log_std must be a finite number"),
        (dict(obs_norm=1), "NetworkConfig.obs_norm must be True or False"),
        (dict(device="tpu"), "NetworkConfig.device must be one of"),
    ],
)
def test_network_config_is_validated(kwargs, match):
    from igrl_edu.algorithms.config import NetworkConfig

    with pytest.raises(ValueError, match=match):
        NetworkConfig(**kwargs)


def test_a_linear_policy_trains():
    result = ppo.train(FAKE_CARLA_ID, ppo.PPOConfig(epochs=1, steps_per_epoch=100, minibatch_size=50, network=mlp()),
                       env_kwargs=TINY, quiet=True)
    assert sorted(n for n, _ in result.policy.named_parameters()) == ["log_std", "mu_head.bias", "mu_head.weight"]
    assert [n for n, _ in result.value_fn.named_parameters()] == ["head.weight", "head.bias"]


# --------------------------------------------------------------------------------------------
# Interrupt and resume
# --------------------------------------------------------------------------------------------


def _interrupting_update(at_call):
    calls = {"n": 0}

    def update_fn(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == at_call:
            raise KeyboardInterrupt
        return ppo.update(*args, **kwargs)

    return update_fn


@pytest.mark.parametrize("env_id, env_kwargs", [
    (FAKE_CARLA_ID, TINY),
    ("igrl_edu/CarWorld-v0", dict(observation="lane", reward="lane", max_episode_steps=30)),
])
def test_a_resumed_run_matches_an_uninterrupted_one(env_id, env_kwargs):
    cfg = ppo.PPOConfig(epochs=5, steps_per_epoch=120, num_envs=2, minibatch_size=60, update_epochs=2,
                        network=mlp(16, obs_norm=True), seed=7)
    whole = ppo.train(env_id, cfg, env_kwargs=env_kwargs, quiet=True)
    with pytest.warns(UserWarning, match="interrupted after 2 epochs"):
        cut = ppo.train(env_id, cfg, env_kwargs=env_kwargs, quiet=True, update_fn=_interrupting_update(3))
    assert cut.interrupted and len(cut.history) == 2
    # the interrupted result's policy is the one after its last finished epoch
    x = torch.randn(4, *whole.policy.spec["obs_shape"])
    rest = ppo.train(env_id, cfg, env_kwargs=env_kwargs, quiet=True, resume=cut.checkpoint)
    assert [r["epoch"] for r in rest.history] == [0, 1, 2, 3, 4]
    for key in ("reward_per_step", "policy_loss", "value_loss", "approx_kl"):
        assert rest.column(key).tolist() == whole.column(key).tolist(), key
    assert torch.equal(rest.policy(x), whole.policy(x))
    assert torch.equal(rest.policy.obs_norm.mean, whole.policy.obs_norm.mean)


def test_a_saved_run_holds_what_resuming_needs(tmp_path):
    from igrl_edu.algorithms import ibrl, rri
    from igrl_edu.runs.configs import config_from_dict

    cfg = ppo.PPOConfig(epochs=2, steps_per_epoch=100, minibatch_size=50, network=mlp(8, obs_norm=True), seed=3)
    result = ppo.train(FAKE_CARLA_ID, cfg, env_kwargs=TINY, quiet=True)
    result.save(str(tmp_path / "run"), record={"env_id": FAKE_CARLA_ID})
    files = sorted(p.name for p in (tmp_path / "run").iterdir())
    assert files == ["config.json", "history.json", "policy.pt", "trainer.pt", "value.pt"]
    import json

    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["env_id"] == FAKE_CARLA_ID
    assert config_from_dict(saved, (ppo.PPOConfig, rri.RRIConfig, ibrl.IBRLConfig)) == cfg
    state = torch.load(tmp_path / "run" / "trainer.pt", weights_only=True)
    assert state["epoch"] == 2
    with pytest.raises(FileExistsError, match="not empty"):
        result.save(str(tmp_path / "run"))
    nested = rri.RRIConfig(ppo=cfg, freeze=("body.net.0",), value_warmup_epochs=1)
    from igrl_edu.runs.configs import config_to_dict

    assert config_from_dict(json.loads(json.dumps(config_to_dict(nested))), (ppo.PPOConfig, rri.RRIConfig)) == nested


# --------------------------------------------------------------------------------------------
# The fast paths of the update and the buffer give what the plain forms give
# --------------------------------------------------------------------------------------------


def test_clip_gradients_equals_torchs_clip_grad_norm():
    # "separate": torch's clip_grad_norm_ of each network's parameters on its own, bit for bit;
    # "global": torch's of all of them together, to rounding (the total norm is summed in another order)
    torch.manual_seed(0)
    shapes = [(64, 3), (64,), (64, 64), (3,), (1, 64)]
    for mode in ("separate", "global"):
        for max_norm in (0.5, 1e3):  # clipped, and left as it is
            grads = [5 * torch.randn(s) for s in shapes]
            ours = [torch.zeros(s, requires_grad=True) for s in shapes]
            ref = [torch.zeros(s, requires_grad=True) for s in shapes]
            for p, q, g in zip(ours, ref, grads):
                p.grad, q.grad = g.clone(), g.clone()
            frozen = torch.zeros(2, requires_grad=True)  # no gradient: skipped, as torch skips it
            ppo.clip_gradients(ours[:2] + [frozen], ours[2:], max_norm, mode)
            if mode == "separate":
                torch.nn.utils.clip_grad_norm_(ref[:2], max_norm, foreach=True)
                torch.nn.utils.clip_grad_norm_(ref[2:], max_norm, foreach=True)
                assert all(torch.equal(p.grad, q.grad) for p, q in zip(ours, ref))
            else:
                torch.nn.utils.clip_grad_norm_(ref, max_norm, foreach=True)
                assert all(torch.allclose(p.grad, q.grad, rtol=1e-6, atol=0) for p, q in zip(ours, ref))
            assert frozen.grad is None


def test_minibatches_are_the_indexed_minibatches():
    batch = Batch(torch.randn(10, 2), torch.randn(10, 3), torch.randn(10), torch.randn(10), torch.randn(10))
    perm = torch.randperm(10)
    got = list(batch.minibatches(perm, 4))
    assert [len(mb) for mb in got] == [4, 4, 2]
    for k, mb in enumerate(got):
        ref = batch[perm[4 * k : 4 * k + 4]]
        assert all(torch.equal(getattr(mb, f), getattr(ref, f)) for f in ("obs", "act", "logp", "adv", "ret"))


@pytest.mark.parametrize("ent_coef", [0.0, 0.05])
def test_ppo_losses_by_hand(ent_coef, tiny_env):
    policy = make_policy(tiny_env.observation_space, tiny_env.action_space, arch="mlp", hidden=(16,))
    value = make_value(policy)
    obs, act = torch.rand(32, 1, 4, 5), torch.randn(32, 3)
    batch = Batch(obs, act, policy.log_prob(obs, act).detach() + 0.1 * torch.randn(32), torch.randn(32), torch.randn(32))
    cfg = ppo.PPOConfig(ent_coef=ent_coef)
    out = ppo.ppo_losses(policy, value, batch, cfg)
    dist = policy.distribution(obs)
    ratio = (dist.log_prob(act) - batch.logp).exp()
    adv = (batch.adv - batch.adv.mean()) / (batch.adv.std() + 1e-8)
    policy_loss = -clipped_surrogate(ratio, adv, cfg.clip_eps).mean()
    value_loss = 0.5 * ((value(obs) - batch.ret) ** 2).mean()
    loss = policy_loss + cfg.vf_coef * value_loss - ent_coef * dist.entropy().mean()
    assert torch.allclose(out["loss"], loss) and torch.allclose(out["entropy"], dist.entropy().mean())
    # the entropy term's gradient reaches log sigma only when c_e > 0
    g_out = torch.autograd.grad(out["loss"], policy.log_std)[0]
    g_ref = torch.autograd.grad(loss, policy.log_std)[0]
    assert torch.allclose(g_out, g_ref, atol=1e-6)


def test_what_the_buffer_computes_after_the_epoch_equals_what_each_step_gives():
    venv = make_vector_env(FAKE_CARLA_ID, 3, dict(image_shape=(3, 11, 13), max_episode_steps=9))
    policy = make_policy(venv.single_observation_space, venv.single_action_space, arch="small_cnn")
    value = make_value(policy)
    rolls = []
    # V(x_t) and log-probs per step; V after the epoch; both after the epoch (what ppo.train does)
    for actor in (PolicyActor(policy, value), PolicyActor(policy), PolicyActor(policy, log_probs=False)):
        runner = Runner(venv)
        runner.reset(seed=2)
        torch.manual_seed(0)
        buffer = RolloutBuffer(20, 3, venv.single_observation_space.shape, 3, value)
        rolls.append(buffer.collect(runner, actor))
    each = rolls[0]
    assert each.truncated.any()
    for later in rolls[1:]:
        assert torch.equal(each.obs, later.obs) and torch.equal(each.act, later.act)
        for name in ("val", "next_val", "logp", "mean_action"):
            assert torch.allclose(getattr(each, name), getattr(later, name), atol=1e-6), name


def test_epoch_values_in_several_passes(monkeypatch):
    from igrl_edu.algorithms import rollout

    policy = make_policy(gym.spaces.Box(0, 1, (3, 11, 13), np.float32), gym.spaces.Box(-1, 1, (3,), np.float32))
    value = make_value(policy)
    obs = torch.rand(5, 4, 3, 11, 13)
    with torch.no_grad():
        whole = rollout.epoch_values(value, obs)
        monkeypatch.setattr(rollout, "PASS_NUMBERS", 3 * 429)  # three observations per pass
        parts = rollout.epoch_values(value, obs)
        ref = value(obs.flatten(0, 1)).view(5, 4)
    assert whole.shape == (5, 4) and torch.allclose(whole, ref, atol=1e-6) and torch.allclose(parts, ref, atol=1e-6)
