"""check_ppo_update: a right update passes, each typical slip fails with its hint, and the update trains.

The updates below are written the way a student would write them (one loop, each slip a small
change), independently of the checker's own slips, which change what ``ppo.update`` is given.
"""
import types

import numpy as np
import pytest
import torch
from torch import nn

from igrl_edu import exercises
from igrl_edu.algorithms import ppo
from igrl_edu.envs import FAKE_CARLA_ID
from igrl_edu.exercises import ExerciseError, ReferenceUsedError, update
from igrl_edu.exercises.engine import same_values


def student_update(shuffle=True, norm="minibatch", half=True, clip=True, zero_grad=True, step="minibatch",
                   entropy_sign=-1.0, kl="k3", own_surrogate=False, value_only=True, early_stop=True, report="mean"):
    """A PPO update as a student writes it; each keyword is one slip away from the right one."""

    def my_update(policy, value_fn, optimizer, batch, config, generator, surrogate_fn, train_policy=True):
        params = [p for group in optimizer.param_groups for p in group["params"]]
        totals = {key: 0.0 for key in update.UPDATE_KEYS}
        steps = 0
        adv_all = (batch.adv - batch.adv.mean()) / (batch.adv.std() + 1e-8) if norm == "batch" else batch.adv
        for _ in range(config.update_epochs):
            order = torch.randperm(len(batch), generator=generator) if shuffle else torch.arange(len(batch))
            kls = []
            if step == "pass":
                optimizer.zero_grad()
            for start in range(0, len(batch), config.minibatch_size):
                idx = order[start:start + config.minibatch_size]
                adv = adv_all[idx]
                if norm == "minibatch" and config.norm_adv:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                dist = policy.distribution(batch.obs[idx])
                new_logp = dist.log_prob(batch.act[idx])
                log_ratio = new_logp - batch.logp[idx]
                ratio = torch.exp(log_ratio)
                objective = (torch.min(ratio * adv, torch.clamp(ratio, 1 - config.clip_eps, 1 + config.clip_eps) * adv)
                             if own_surrogate else surrogate_fn(ratio, adv, config.clip_eps))
                policy_loss = -objective.mean()
                value_loss = ((value_fn(batch.obs[idx]) - batch.ret[idx]) ** 2).mean() * (0.5 if half else 1.0)
                entropy = dist.entropy().mean()
                if train_policy or not value_only:
                    loss = policy_loss + config.vf_coef * value_loss + entropy_sign * config.ent_coef * entropy
                else:
                    loss = config.vf_coef * value_loss
                if step == "minibatch" and zero_grad:
                    optimizer.zero_grad()
                loss.backward()
                if step == "minibatch":
                    if clip:
                        nn.utils.clip_grad_norm_(params, config.max_grad_norm)
                    optimizer.step()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - log_ratio).mean() if kl == "k3" else (-log_ratio).mean()
                    clip_frac = ((ratio - 1).abs() > config.clip_eps).float().mean()
                values = dict(policy_loss=policy_loss.item(), value_loss=value_loss.item(), entropy=entropy.item(),
                              approx_kl=approx_kl.item(), clip_frac=clip_frac.item())
                if report == "last":
                    totals, steps = values, 1
                else:
                    totals = {key: totals[key] + values[key] for key in totals}
                    steps += 1
                kls.append(approx_kl.item())
            if step == "pass":
                if clip:
                    nn.utils.clip_grad_norm_(params, config.max_grad_norm)
                optimizer.step()
            if early_stop and config.target_kl is not None and np.mean(kls) > config.target_kl:
                break
        return {key: value / steps for key, value in totals.items()}

    return my_update


def test_a_right_update_passes(capsys):
    assert exercises.check_ppo_update(student_update()) is True
    assert capsys.readouterr().out.startswith("✓ check_ppo_update: passed 6 cases")


def test_the_update_may_compute_its_objective_itself_where_the_default_is_given():
    # own_surrogate ignores surrogate_fn: right on every case but the one that passes another surrogate
    with pytest.raises(ExerciseError) as info:
        exercises.check_ppo_update(student_update(own_surrogate=True))
    assert info.value.mistake == "ignores_surrogate_fn" and "surrogate_fn = unclipped" in str(info.value)


SLIPS = [
    (dict(shuffle=False), "no_shuffle", ["shuffle", "torch.randperm(len(batch), generator=generator)"]),
    (dict(norm="batch"), "adv_normalised_over_batch", ["whole batch", "per MINIBATCH"]),
    (dict(norm="none"), "adv_not_normalised", ["never normalise"]),
    (dict(half=False), "value_loss_without_half", ["HALF the mean squared error"]),
    (dict(clip=False), "no_grad_clipping", ["clip_grad_norm_"]),
    (dict(zero_grad=False), "no_zero_grad", ["zero_grad()", "ADDS"]),
    (dict(step="pass"), "step_per_pass", ["once per pass", "per MINIBATCH"]),
    (dict(entropy_sign=+1.0), "entropy_sign", ["SUBTRACTS ent_coef * entropy"]),
    (dict(value_only=False), "ignores_train_policy", ["train_policy=False"]),
    (dict(early_stop=False), "ignores_target_kl", ["target_kl"]),
    (dict(kl="k1"), "wrong_approx_kl", ["k1 estimator", "k3"]),
    (dict(report="last"), "wrong_policy_loss", ["LAST minibatch"]),
]


@pytest.mark.parametrize("slip, mistake, words", SLIPS, ids=[s[1] for s in SLIPS])
def test_each_slip_fails_with_its_hint(slip, mistake, words):
    with pytest.raises(ExerciseError) as info:
        exercises.check_ppo_update(student_update(**slip))
    err = info.value
    assert err.mistake == mistake, str(err)
    text = " ".join(str(err).split())
    for word in words:
        assert word in text, text
    for part in ("case ", "settings:", "problem:", "HINT:"):
        assert part in str(err)


def test_the_counters_show_in_the_message():
    with pytest.raises(ExerciseError) as info:
        exercises.check_ppo_update(student_update(step="pass"))
    assert "optimizer.step() calls: expected 3, yours 1" in str(info.value)


def test_an_update_with_its_own_optimizer_is_told_to_use_the_given_one():
    right = student_update()

    def own_optimizer(policy, value_fn, optimizer, batch, config, generator, surrogate_fn, train_policy=True):
        mine = torch.optim.Adam(list(policy.parameters()) + list(value_fn.parameters()), lr=config.lr)
        return right(policy, value_fn, mine, batch, config, generator, surrogate_fn, train_policy)

    with pytest.raises(ExerciseError, match="never stepped the optimizer it was given") as info:
        exercises.check_ppo_update(own_optimizer)
    assert info.value.mistake == "optimizer_not_used"


def test_shuffling_with_the_global_generator_is_named():
    right = student_update()

    def global_rng(policy, value_fn, optimizer, batch, config, generator, surrogate_fn, train_policy=True):
        return right(policy, value_fn, optimizer, batch, config, torch.Generator().manual_seed(123), surrogate_fn,
                     train_policy)

    with pytest.raises(ExerciseError, match="never drew from `generator`") as info:
        exercises.check_ppo_update(global_rng)
    assert info.value.mistake == "wrong_rng"


@pytest.mark.parametrize("bad, words", [(lambda stats: None, "not a dict"),
                                        (lambda stats: {k: v for k, v in stats.items() if k != "clip_frac"}, "lacks clip_frac"),
                                        (lambda stats: {**stats, "approx_kl": float("nan")}, "'approx_kl' is nan")])
def test_a_bad_return_value_is_named(bad, words):
    right = student_update()

    def student(*args, **kwargs):
        return bad(right(*args, **kwargs))

    with pytest.raises(ExerciseError, match=words) as info:
        exercises.check_ppo_update(student)
    assert info.value.mistake == "bad_return"


def test_the_library_update_and_its_losses_are_off_limits():
    with pytest.raises(ReferenceUsedError, match="ppo.update"):
        exercises.check_ppo_update(ppo.update)
    # ppo.update's own code under another name is ppo.update
    copied = types.FunctionType(ppo.update.__code__, ppo.update.__globals__, "my_update", ppo.update.__defaults__)
    with pytest.raises(ReferenceUsedError, match="the function you passed is ppo.update"):
        exercises.check_ppo_update(copied)

    def with_the_losses(policy, value_fn, optimizer, batch, config, generator, surrogate_fn, train_policy=True):
        return ppo.ppo_losses(policy, value_fn, batch, config, surrogate_fn)  # the losses are part of the exercise

    with pytest.raises(ReferenceUsedError, match="ppo.ppo_losses"):
        exercises.check_ppo_update(with_the_losses)


def test_not_implemented_passes_through():
    def stub(*args, **kwargs):
        raise NotImplementedError("write the update")

    with pytest.raises(NotImplementedError, match="write the update"):
        exercises.check_ppo_update(stub)


def test_the_cases_tell_every_known_slip_apart():
    cases = update.update_cases()
    rows = [("reference", [update.run_update(ppo.update, c).params for c in cases])]
    rows += [(m.name, [m.wrong(c) for c in cases]) for m in update.UPDATE_MISTAKES]
    for i, (name_i, out_i) in enumerate(rows):
        for name_j, out_j in rows[i + 1:]:
            assert not all(same_values(a, b) for a, b in zip(out_i, out_j)), f"{name_i} and {name_j} look the same"


def test_the_cases_exercise_what_they_claim():
    cases = {c.name.split(" ")[0]: c for c in update.update_cases()}
    outcomes = {key: update.run_update(ppo.update, c) for key, c in cases.items()}
    early = next(c for c in update.update_cases() if c.config.target_kl is not None)
    run = update.run_update(ppo.update, early)
    per_pass = -(-early.n_samples // early.config.minibatch_size)
    assert 0 < run.steps < early.config.update_epochs * per_pass  # target_kl really stops the passes early
    clipped = next(c for c in update.update_cases() if c.stale_logp > 0 and c.surrogate is None)
    assert update.run_update(ppo.update, clipped).stats["clip_frac"] > 0.1  # the clip is active
    value_only = next(c for c in update.update_cases() if not c.train_policy)
    before = update.make_problem(value_only)
    after = update.run_update(ppo.update, value_only)
    n_policy = sum(p.numel() for p in before.policy.parameters())
    assert torch.equal(after.params[:n_policy], update.flat_parameters(before)[0][:n_policy])  # the policy did not move
    assert all(o.drew_from_generator for o in outcomes.values())


def test_the_student_update_trains_like_the_library(one_thread):
    config = exercises.tiny_ppo_config(epochs=3, steps_per_epoch=200, num_envs=2)
    plain = ppo.train(FAKE_CARLA_ID, config, env_kwargs=exercises.TINY_ENV_KWARGS, quiet=True)
    mine = exercises.train_with_student_update(student_update(), config)
    for key in ("reward_per_step", "policy_loss", "approx_kl", "clip_frac"):
        assert np.allclose(mine.column(key), plain.column(key), rtol=1e-4, atol=1e-6), key


def test_a_bad_return_stops_training_clearly(one_thread):
    config = exercises.tiny_ppo_config(epochs=1, steps_per_epoch=100, num_envs=1, minibatch_size=50)
    with pytest.raises(ExerciseError, match=r"plugged in for ppo.update\): it returned a NoneType"):
        exercises.train_with_student_update(lambda *args, **kwargs: None, config)
