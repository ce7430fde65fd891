"""igrl_edu.exercises: the references pass, typical wrong answers fail with a useful hint,
and the plug-in trainers run the real trainers with the student's function.

The wrong answers below are written the way a student would write them (loops, small slips),
independently of the checker's own list of mistakes.
"""
import types

import numpy as np
import pytest
import torch

from igrl_edu import exercises
from igrl_edu.algorithms import core, ibrl, policy_gradient, ppo
from igrl_edu.exercises import ExerciseError, advantages, bonus, engine, returns, surrogate



def flat(err: Exception) -> str:
    """The message on one line (the hints are wrapped)."""
    return " ".join(str(err).split())


# --------------------------------------------------------------------------------------------
# Student-style answers: right ones
# --------------------------------------------------------------------------------------------


def rtg_right(rew, gamma, done):
    ret = torch.zeros_like(rew)
    running = torch.zeros_like(rew[0])
    for t in range(rew.shape[0] - 1, -1, -1):
        running = rew[t] + gamma * (~done[t]).float() * running
        ret[t] = running
    return ret


def gae_right(rew, val, next_val, terminated, truncated, gamma, lam):
    delta = rew + gamma * next_val * (~terminated).float() - val
    not_done = (~(terminated | truncated)).float()
    adv = torch.zeros_like(rew)
    last = torch.zeros_like(rew[0])
    for t in reversed(range(len(rew))):
        last = delta[t] + gamma * lam * not_done[t] * last
        adv[t] = last
    return adv


def surrogate_right(ratio, adv, clip_eps):
    return torch.min(ratio * adv, torch.clamp(ratio, 1 - clip_eps, 1 + clip_eps) * adv)


def bonus_right(logp_il, logp_theta, lam):
    return lam * (logp_il - logp_theta)


@pytest.mark.parametrize(
    "checker, fn",
    [
        (exercises.check_discounted_returns, rtg_right),
        (exercises.check_gae, gae_right),
        (exercises.check_clipped_surrogate, surrogate_right),
        (exercises.check_imitation_bonus, bonus_right),
    ],
)
def test_reference_solutions_pass(checker, fn, capsys):
    assert checker(fn) is True
    out = capsys.readouterr().out
    assert out.startswith("✓ ") and "passed" in out and "cases" in out


def test_float64_answers_are_accepted():
    assert exercises.check_imitation_bonus(lambda a, b, lam: lam * (a.double() - b.double()), quiet=True)


def test_quiet_prints_nothing(capsys):
    exercises.check_gae(gae_right, quiet=True)
    assert capsys.readouterr().out == ""


# --------------------------------------------------------------------------------------------
# Student-style answers: wrong ones
# --------------------------------------------------------------------------------------------


def rtg_off_by_one(rew, gamma, done):  # gamma^(k-t+1): discounts r_t too
    ret, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in reversed(range(len(rew))):
        running = gamma * (rew[t] + (~done[t]).float() * running)
        ret[t] = running
    return ret


def rtg_no_reset(rew, gamma, done):
    ret, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in reversed(range(len(rew))):
        running = rew[t] + gamma * running
        ret[t] = running
    return ret


def rtg_reset_after_storing(rew, gamma, done):  # zeroes the sum after storing G_t: cuts G_(t-1) off
    ret, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in reversed(range(len(rew))):
        running = rew[t] + gamma * running
        ret[t] = running
        running = running * (~done[t]).float()
    return ret


def rtg_no_gamma(rew, gamma, done):
    ret, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in reversed(range(len(rew))):
        running = rew[t] + (~done[t]).float() * running
        ret[t] = running
    return ret


def rtg_forward(rew, gamma, done):  # sums the past
    ret, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in range(len(rew)):
        running = rew[t] + gamma * running * (~done[t - 1]).float() if t > 0 else rew[t]
        ret[t] = running
    return ret


def rtg_time_last(rew, gamma, done):  # loops over the last dimension
    ret, running = torch.zeros_like(rew), torch.zeros_like(rew[..., 0])
    for t in reversed(range(rew.shape[-1])):
        running = rew[..., t] + gamma * (~done[..., t]).float() * running
        ret[..., t] = running
    return ret


def _gae_student(rew, val, next_val, cut_bootstrap, cut_sum, decay):
    delta = rew + next_val * (1.0 - cut_bootstrap.float()) - val
    adv, last = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in reversed(range(len(rew))):
        last = delta[t] + decay * (1.0 - cut_sum[t].float()) * last
        adv[t] = last
    return adv


def gae_no_reset(rew, val, next_val, terminated, truncated, gamma, lam):
    return _gae_student(rew, val, gamma * next_val, terminated, torch.zeros_like(terminated), gamma * lam)


def gae_truncation_as_termination(rew, val, next_val, terminated, truncated, gamma, lam):
    done = terminated | truncated
    return _gae_student(rew, val, gamma * next_val, done, done, gamma * lam)


def gae_bootstrap_at_termination(rew, val, next_val, terminated, truncated, gamma, lam):
    return _gae_student(rew, val, gamma * next_val, torch.zeros_like(terminated), terminated | truncated, gamma * lam)


def gae_no_lambda(rew, val, next_val, terminated, truncated, gamma, lam):
    return _gae_student(rew, val, gamma * next_val, terminated, terminated | truncated, gamma)


def gae_next_row(rew, val, next_val, terminated, truncated, gamma, lam):  # V(s_{t+1}) from val[t+1]
    nxt = torch.cat([val[1:], next_val[-1:]])
    return _gae_student(rew, val, gamma * nxt, terminated, terminated | truncated, gamma * lam)


def gae_returns(rew, val, next_val, terminated, truncated, gamma, lam):
    return gae_right(rew, val, next_val, terminated, truncated, gamma, lam) + val


def surrogate_printed_eq5(ratio, adv, clip_eps):  # clip(R A, 1 +- eps): the paper's misprint
    return torch.min(ratio * adv, torch.clamp(ratio * adv, 1 - clip_eps, 1 + clip_eps))


def surrogate_max(ratio, adv, clip_eps):
    return torch.max(ratio * adv, torch.clamp(ratio, 1 - clip_eps, 1 + clip_eps) * adv)


def surrogate_clip_only(ratio, adv, clip_eps):
    return torch.clamp(ratio, 1 - clip_eps, 1 + clip_eps) * adv


def surrogate_unclipped(ratio, adv, clip_eps):
    return ratio * adv


def surrogate_as_loss(ratio, adv, clip_eps):
    return -surrogate_right(ratio, adv, clip_eps)


def bonus_wrong_sign(logp_il, logp_theta, lam):  # lam * log(pi_theta / pi_IL)
    return lam * (logp_theta - logp_il)


def bonus_no_lambda(logp_il, logp_theta, lam):
    return logp_il - logp_theta


def bonus_plain_ratio(logp_il, logp_theta, lam):
    return lam * torch.exp(logp_il) / torch.exp(logp_theta)


def bonus_cross_entropy_only(logp_il, logp_theta, lam):
    return lam * logp_il


WRONG_ANSWERS = [
    # (checker, wrong function, diagnosed mistake, words the hint must contain)
    (exercises.check_discounted_returns, rtg_off_by_one, "off_by_one", ["gamma^(k-t+1)", "weight gamma^0 = 1"]),
    (exercises.check_discounted_returns, rtg_no_reset, "no_reset", ["episode boundaries", "(1 - done[t])"]),
    (exercises.check_discounted_returns, rtg_reset_after_storing, "reset_one_step_early", ["reset one step too early", "AFTER step t"]),
    (exercises.check_discounted_returns, rtg_no_gamma, "no_discount", ["ignores gamma"]),
    (exercises.check_discounted_returns, rtg_forward, "past_rewards", ["BEFORE step t", "loop backwards"]),
    (exercises.check_discounted_returns, rtg_time_last, "time_not_first", ["time is the FIRST dimension"]),
    (exercises.check_gae, gae_no_reset, "no_reset", ["across episode boundaries", "terminated_t | truncated_t"]),
    (exercises.check_gae, gae_truncation_as_termination, "no_bootstrap_at_truncation", ["truncation like termination", "gamma * next_val[t]"]),
    (exercises.check_gae, gae_bootstrap_at_termination, "bootstrap_at_termination", ["terminal state has value 0"]),
    (exercises.check_gae, gae_no_lambda, "no_lambda", ["forgot lambda", "gamma * lam"]),
    (exercises.check_gae, gae_next_row, "values_from_next_row", ["Use next_val[t]"]),
    (exercises.check_gae, gae_returns, "returned_returns", ["value target, not the advantage"]),
    (exercises.check_clipped_surrogate, surrogate_printed_eq5, "clipped_product", ["clipped the product R*A", "erratum 4", "clips the RATIO"]),
    (exercises.check_clipped_surrogate, surrogate_max, "max_instead_of_min", ["Use min, not max"]),
    (exercises.check_clipped_surrogate, surrogate_clip_only, "clip_only", ["minimum with the unclipped R * A"]),
    (exercises.check_clipped_surrogate, surrogate_unclipped, "no_clip", ["unclipped surrogate"]),
    (exercises.check_clipped_surrogate, surrogate_as_loss, "negated", ["wrong sign", "MAXIMISE"]),
    (exercises.check_imitation_bonus, bonus_wrong_sign, "wrong_sign", ["Wrong sign", "log(pi_theta / pi_IL)", "away from the expert"]),
    (exercises.check_imitation_bonus, bonus_no_lambda, "no_lambda", ["forgot lambda"]),
    (exercises.check_imitation_bonus, bonus_plain_ratio, "ratio_not_log", ["already LOG-probabilities"]),
    (exercises.check_imitation_bonus, bonus_cross_entropy_only, "only_expert_term", ["entropy"]),
]


@pytest.mark.parametrize("checker, fn, mistake, words", WRONG_ANSWERS, ids=[w[1].__name__ for w in WRONG_ANSWERS])
def test_wrong_answers_fail_with_a_hint(checker, fn, mistake, words):
    with pytest.raises(ExerciseError) as info:
        checker(fn)
    err = info.value
    assert isinstance(err, AssertionError)  # pytest and plain `assert` users see a failure
    assert err.mistake == mistake
    message = flat(err)
    for word in words:
        assert word in message, message
    # the message names the case and shows inputs, expected and received answers
    for part in ("case ", "inputs:", "expected:", "got:", "HINT:"):
        assert part in str(err), str(err)


def test_message_shows_the_failing_numbers():
    with pytest.raises(ExerciseError) as info:
        exercises.check_discounted_returns(rtg_no_reset)
    text = str(info.value)
    assert "the episode ends after step 1" in text
    assert "[1., 2., 3.]" in text and "[2., 2., 3.]" in text and "[2.75, 3.5 , 3.  ]" in text
    assert "first difference at index (0,): expected 2, got 2.75" in text
    assert "(2 cases passed before this one.)" in text


def test_an_unknown_mistake_gets_the_general_checklist():
    def odd(rew, gamma, done):
        return rtg_right(rew, gamma, done) + 0.01

    with pytest.raises(ExerciseError) as info:
        exercises.check_discounted_returns(odd)
    assert info.value.mistake is None
    assert "Go backwards in time" in str(info.value)


def test_summing_instead_of_per_sample_is_a_shape_error():
    with pytest.raises(ExerciseError) as info:
        exercises.check_clipped_surrogate(lambda r, a, e: surrogate_right(r, a, e).mean())
    assert "has shape (), expected (3,)" in flat(info.value) and "Don't sum or average" in flat(info.value)


def test_numpy_answers_are_refused_with_a_hint():
    def numpy_bonus(logp_il, logp_theta, lam):
        return lam * (logp_il.numpy() - logp_theta.numpy())

    with pytest.raises(ExerciseError) as info:
        exercises.check_imitation_bonus(numpy_bonus)
    assert "a ndarray" in flat(info.value) and "not NumPy" in flat(info.value)


def test_missing_return_is_named():
    def forgot_return(rew, gamma, done):
        rtg_right(rew, gamma, done)

    with pytest.raises(ExerciseError) as info:
        exercises.check_discounted_returns(forgot_return)
    assert "forget the `return` statement" in flat(info.value)


def test_surrogate_must_keep_the_gradient():
    def detached(ratio, adv, clip_eps):
        return surrogate_right(ratio.detach(), adv, clip_eps)

    with pytest.raises(ExerciseError, match="no gradient flows") as info:
        exercises.check_clipped_surrogate(detached)
    assert info.value.mistake == "no_gradient"


def test_changing_the_inputs_in_place_is_caught():
    def in_place(rew, gamma, done):
        for t in reversed(range(len(rew) - 1)):
            rew[t] += gamma * (~done[t]).float() * rew[t + 1]
        return rew

    with pytest.raises(ExerciseError, match="in place") as info:
        exercises.check_discounted_returns(in_place)
    assert info.value.mistake == "modifies_inputs"


def test_a_crash_names_the_case():
    def only_1d(rew, val, next_val, terminated, truncated, gamma, lam):
        if rew.dim() > 1:
            raise IndexError("boom")
        return gae_right(rew, val, next_val, terminated, truncated, gamma, lam)

    with pytest.raises(ExerciseError, match="raised IndexError: boom") as info:
        exercises.check_gae(only_1d)
    assert "two environments" in str(info.value)
    assert isinstance(info.value.__cause__, IndexError)


def test_not_implemented_passes_through():
    def stub(ratio, adv, clip_eps):
        raise NotImplementedError("fill me in")

    with pytest.raises(NotImplementedError, match="fill me in"):
        exercises.check_clipped_surrogate(stub)


@pytest.mark.parametrize(
    "cases, reference, mistakes",
    [
        (returns.return_cases(), lambda r, g, d: core.discounted_returns(r, g, d), returns.RETURN_MISTAKES),
        (advantages.gae_cases(), core.gae_advantages, advantages.GAE_MISTAKES),
        (surrogate.surrogate_cases(), core.clipped_surrogate, surrogate.SURROGATE_MISTAKES),
        (bonus.bonus_cases(), ibrl.imitation_bonus, bonus.BONUS_MISTAKES),
    ],
    ids=["returns", "gae", "surrogate", "bonus"],
)
def test_the_cases_tell_every_known_mistake_apart(cases, reference, mistakes):
    def outputs(fn):
        result = []
        for case in cases:
            try:
                result.append(fn(*[engine._clone(a) for a in case.args]))
            except Exception:
                result.append(None)
        return result

    rows = [("reference", outputs(reference))] + [(m.name, outputs(m.wrong)) for m in mistakes]
    for i, (name_i, out_i) in enumerate(rows):
        for name_j, out_j in rows[i + 1 :]:
            assert not all(engine.same_values(a, b) for a, b in zip(out_i, out_j)), f"{name_i} and {name_j} look the same"


def test_cases_cover_the_required_situations():
    shapes = {tuple(c.args[0].shape) for c in advantages.gae_cases()}
    assert any(len(s) == 1 for s in shapes) and any(len(s) == 2 for s in shapes)
    assert any(c.args[3].any() for c in advantages.gae_cases()) and any(c.args[4].any() for c in advantages.gae_cases())
    ratios = torch.cat([c.args[0].flatten() for c in surrogate.surrogate_cases()])
    advs = torch.cat([c.args[1].flatten() for c in surrogate.surrogate_cases()])
    assert (ratios > 1.3).any() and (ratios < 0.7).any() and (advs > 0).any() and (advs < 0).any()


# --------------------------------------------------------------------------------------------
# Plugging into the trainers
# --------------------------------------------------------------------------------------------


def counting(fn):
    """``fn`` with a call counter, to prove the trainer really called the student's function."""

    def wrapper(*args):
        wrapper.calls += 1
        return fn(*args)

    wrapper.calls = 0
    return wrapper


def test_nothing_in_the_library_is_patched(one_thread):
    # The student's function reaches the trainer as an argument; module attributes never change.
    originals = (ppo.clipped_surrogate, ppo.gae_advantages, ibrl.imitation_bonus, policy_gradient.discounted_returns)
    exercises.train_with_student_surrogate(surrogate_right, exercises.tiny_ppo_config(epochs=1, steps_per_epoch=100, num_envs=1, minibatch_size=50))
    assert (ppo.clipped_surrogate, ppo.gae_advantages, ibrl.imitation_bonus, policy_gradient.discounted_returns) == originals


def test_a_bad_function_stops_training_clearly_and_is_unplugged(one_thread):
    def scalar_surrogate(ratio, adv, clip_eps):
        return surrogate_right(ratio, adv, clip_eps).mean()

    config = exercises.tiny_ppo_config(epochs=1, steps_per_epoch=100, num_envs=1, minibatch_size=50)
    with pytest.raises(ExerciseError, match=r"plugged in for core.clipped_surrogate\) returned shape \(\)"):
        exercises.train_with_student_surrogate(scalar_surrogate, config)


def test_a_detached_surrogate_is_caught_during_training(one_thread):
    config = exercises.tiny_ppo_config(epochs=1, steps_per_epoch=100, num_envs=1, minibatch_size=50)
    with pytest.raises(ExerciseError, match="cut the autograd graph"):
        exercises.train_with_student_surrogate(lambda r, a, e: surrogate_right(r.detach(), a, e), config)


def test_student_surrogate_trains_and_learns(one_thread):
    student_surrogate = counting(surrogate_right)
    result = exercises.train_with_student_surrogate(student_surrogate, exercises.tiny_ppo_config(epochs=12))
    assert student_surrogate.calls == 12 * 10 * 5  # epochs x passes x minibatches
    reward = result.column("reward_per_step")
    assert len(reward) == 12
    assert reward[-3:].mean() > reward[:3].mean() + 0.05, reward


def test_a_right_gae_plugged_in_reproduces_plain_ppo(one_thread):
    # the same arithmetic in the same order as core.gae_advantages: the same run, bit for bit
    config = exercises.tiny_ppo_config(epochs=2, steps_per_epoch=200, num_envs=2)
    plain = ppo.train("igrl_edu/FakeCarla-v0", config, env_kwargs=exercises.TINY_ENV_KWARGS, quiet=True)
    student_gae = counting(gae_right)
    plugged = exercises.train_with_student_gae(student_gae, config)
    assert student_gae.calls == 2  # once per epoch
    assert plain.column("policy_loss").tolist() == plugged.column("policy_loss").tolist()


def test_student_returns_plug_into_algorithm_2(one_thread):
    student_rtg = counting(rtg_right)
    result = exercises.train_pg_with_student_returns(student_rtg, exercises.tiny_pg_config(epochs=2, steps_per_epoch=200))
    assert student_rtg.calls == 2 and len(result.history) == 2 and np.isfinite(result.column("policy_loss")).all()


def test_student_bonus_plugs_into_ibrl(one_thread):
    il_policy = exercises.tiny_il_policy(n_demos=500, epochs=2)
    config = exercises.tiny_ibrl_config(epochs=2, steps_per_epoch=200, bonus_lambda=0.2)
    student_bonus = counting(bonus_right)
    result = exercises.train_ibrl_with_student_bonus(student_bonus, il_policy, config)
    assert student_bonus.calls == 2 and len(result.history) == 2
    assert result.history[0]["bonus_per_step"] != 0.0  # the student's bonus was added


def test_public_api_has_docstrings():
    for name in exercises.__all__:
        obj = getattr(exercises, name)
        if callable(obj):
            assert obj.__doc__ and obj.__doc__.strip(), name
