"""Ways to pass a homework checker without doing the work: each is tried here, and each is refused.

Every test builds the cheat the way a student would and asserts the message that refuses it. They
passed the checkers before the guard worked on code objects (the guard's design is in
``igrl_edu/exercises/reference.py``; what a pass proves and does not prove is in the grading notes).
"""
import dataclasses
import inspect
import textwrap
import types
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from igrl_edu import exercises
from igrl_edu.algorithms import core, dagger, ibrl
from igrl_edu.exercises import ExerciseError, LibraryChangedError, ReferenceUsedError, advantages, reference, returns
from igrl_edu.experiments import lane_comparison
from tests.exercises.answers import reward_to_go as rtg


def flat(err) -> str:
    return " ".join(str(err).split())


# --------------------------------------------------------------------------------------------
# Copies of the reference
# --------------------------------------------------------------------------------------------


def old_private_copy(obj):
    """What the library's copier did: the same code with a snapshot of its globals (out of reach of any patch)."""
    copy = types.FunctionType(obj.__code__, dict(obj.__globals__), obj.__name__, obj.__defaults__, obj.__closure__)
    copy.__qualname__, copy.__module__ = obj.__qualname__, obj.__module__
    return copy


def test_the_copier_is_gone_and_its_product_is_refused():
    assert not hasattr(reference, "private_copy")
    with pytest.raises(ReferenceUsedError, match="uses the library's core.gae_advantages") as info:
        exercises.check_gae(old_private_copy(core.gae_advantages))
    assert info.value.mistake == "calls_reference"


def test_a_hand_made_function_type_copy_is_refused():
    mine = types.FunctionType(core.clipped_surrogate.__code__, core.clipped_surrogate.__globals__, "mine")
    with pytest.raises(ReferenceUsedError, match="the function you passed is core.clipped_surrogate"):
        exercises.check_clipped_surrogate(mine)


def source_copy(fn, drop_docstring=False):
    """``fn`` recompiled from its source text under another name, as a notebook cell would."""
    text = textwrap.dedent(inspect.getsource(fn)).replace(f"def {fn.__name__}(", "def my_copy(", 1)
    if drop_docstring and fn.__doc__:
        start = text.index('"""')
        text = text[:start] + "pass\n    " + text[text.index('"""', start + 3) + 3:].lstrip("\n ")
    namespace = dict(fn.__globals__)
    exec(compile(text, "<notebook cell>", "exec"), namespace)
    return namespace["my_copy"]


@pytest.mark.parametrize("drop_docstring", [False, True], ids=["verbatim", "docstring deleted"])
def test_a_copy_compiled_from_getsource_is_refused(drop_docstring):
    mine = source_copy(core.gae_advantages, drop_docstring)
    assert mine.__code__ is not core.gae_advantages.__code__
    with pytest.raises(ReferenceUsedError, match=r"core.gae_advantages \(.*a copy of its code\)"):
        exercises.check_gae(mine)


# --------------------------------------------------------------------------------------------
# The reference kept where the old search did not look
# --------------------------------------------------------------------------------------------


def test_a_simple_namespace_holding_the_reference_is_refused():
    tools = SimpleNamespace(returns=core.discounted_returns)

    def student(rew, gamma, done):
        return tools.returns(rew, gamma, done)

    with pytest.raises(ReferenceUsedError, match="core.discounted_returns"):
        exercises.check_discounted_returns(student)


def test_a_dict_of_201_items_holding_the_reference_is_refused():
    table = {i: (lambda *a: None) for i in range(200)}
    table["the answer"] = core.discounted_returns
    assert len(table) == 201

    def student(rew, gamma, done):
        return table["the answer"](rew, gamma, done)

    with pytest.raises(ReferenceUsedError, match="core.discounted_returns"):
        exercises.check_discounted_returns(student)


def test_a_reference_hidden_from_the_static_search_is_stopped_while_running():
    # built at run time from strings: nothing to find before running, the trace function sees the frame
    def student(rew, gamma, done):
        module = __import__("igrl_edu.algorithms.core", fromlist=["x"])
        return getattr(module, "discounted" + "_returns")(rew, gamma, done)

    with pytest.raises(ReferenceUsedError, match="core.discounted_returns .it called it while being checked."):
        exercises.check_discounted_returns(student)


# --------------------------------------------------------------------------------------------
# The other exercise's reference, and the checkers' own helpers
# --------------------------------------------------------------------------------------------


def test_gae_with_zero_values_and_lambda_one_is_refused_as_returns():
    def student(rew, gamma, done):
        zeros, never = torch.zeros_like(rew), torch.zeros_like(done)
        return core.gae_advantages(rew, zeros, zeros, done, never, gamma, 1.0)  # delta = r: GAE(1) is the return

    with pytest.raises(ReferenceUsedError, match="uses the library's core.gae_advantages"):
        exercises.check_discounted_returns(student)


def test_returns_of_the_td_residuals_are_refused_as_gae():
    def student(rew, val, next_val, terminated, truncated, gamma, lam):
        delta = core.td_residuals(rew, val, next_val, terminated, gamma)  # allowed
        return core.discounted_returns(delta, gamma * lam, terminated | truncated)  # the sum of GAE: not allowed

    with pytest.raises(ReferenceUsedError, match="uses the library's core.discounted_returns"):
        exercises.check_gae(student)


def test_the_checkers_own_gae_variant_is_refused():
    def student(rew, val, next_val, terminated, truncated, gamma, lam):
        return advantages._gae_variant(rew, val, next_val, gamma, lam, terminated, terminated | truncated)

    with pytest.raises(ReferenceUsedError, match="the checkers' own code") as info:
        exercises.check_gae(student)
    assert "_gae_variant" in str(info.value)


def test_a_copy_of_a_checker_helper_is_refused_too():
    variant = source_copy(advantages._gae_variant)

    def student(rew, val, next_val, terminated, truncated, gamma, lam):
        return variant(rew, val, next_val, gamma, lam, terminated, terminated | truncated)

    with pytest.raises(ReferenceUsedError, match="the checkers' code|the checkers' own code"):
        exercises.check_gae(student)


def test_a_wrong_answer_of_the_checker_with_its_switch_turned_back_is_refused():
    wrong = next(m.wrong for m in returns.RETURN_MISTAKES if m.name == "no_discount")  # gamma forced to 1

    def student(rew, gamma, done):
        return wrong(rew, gamma, done) if gamma == 1.0 else rtg(rew, gamma, done)

    with pytest.raises(ReferenceUsedError):
        exercises.check_discounted_returns(student)


# --------------------------------------------------------------------------------------------
# Inherited and rewired library code
# --------------------------------------------------------------------------------------------


def test_an_empty_subclass_of_the_library_hook_is_refused():
    class MyBonus(ibrl.ImitationBonus):
        pass

    def make_bonus(il_policy, lam):
        return MyBonus(il_policy, lam)

    with pytest.raises(ReferenceUsedError, match="your class .*MyBonus subclasses it"):
        exercises.check_imitation_hook(make_bonus)


def test_an_empty_subclass_made_at_run_time_is_stopped_while_running():
    def make_bonus(il_policy, lam):
        cls = type("MyBonus", (getattr(ibrl, "Imitation" + "Bonus"),), {})
        return cls(il_policy, lam)

    with pytest.raises(ReferenceUsedError, match="ibrl.ImitationBonus .it called it while being checked."):
        exercises.check_imitation_hook(make_bonus)


def dagger_loop_from_the_librarys_rounds(venv, experts, initial, rounds, steps_per_round, imitation_config,
                                         beta_schedule=exercises.indicator_beta, seed=0, fit=None):
    """DAgger's round loop from the library, with its two globals rewired to the checker's fit and beta."""
    rewired = dict(dagger._rounds.__globals__)
    rewired["imitation"] = SimpleNamespace(train=lambda data, config, policy=None, quiet=True: fit(data, config))
    rewired["beta_schedule"] = lambda i, kind, decay: beta_schedule(i)
    round_loop = types.FunctionType(dagger._rounds.__code__, rewired, "my_rounds")
    config = dagger.DAggerConfig(rounds=rounds, steps_per_round=steps_per_round, num_envs=venv.num_envs,
                                 imitation=imitation_config, seed=seed)
    return round_loop(venv, experts, config, initial, None, True, "DAgger").policy


def test_daggers_round_loop_with_two_globals_rewired_is_refused():
    with pytest.raises(ReferenceUsedError, match=r"dagger\._rounds .it called it while being checked."):
        exercises.check_dagger_loop(dagger_loop_from_the_librarys_rounds)


# --------------------------------------------------------------------------------------------
# Answers prepared in advance
# --------------------------------------------------------------------------------------------


def key(*args):
    return tuple(a.numpy().tobytes() if isinstance(a, torch.Tensor) else a for a in args)


def test_answers_cached_for_the_cases_of_one_run_fail_the_next():
    # the cases as the checker drew them before (one fixed seed), with the library's answers
    cache = {key(*case.args): core.discounted_returns(*case.args) for case in returns.return_cases(returns.CASE_SEED)}

    def student(rew, gamma, done):
        return cache.get(key(rew, gamma, done))

    with pytest.raises(ExerciseError, match="random, shape") as info:
        exercises.check_discounted_returns(student)
    assert not isinstance(info.value, ReferenceUsedError)  # a wrong answer: the hand-made cases passed, a random one not
    assert "NoneType" in str(info.value)


def test_every_run_draws_new_random_cases():
    seen = []

    def recording(rew, gamma, done):
        seen.append(rew.numpy().copy())
        return rtg(rew, gamma, done)

    exercises.check_discounted_returns(recording, quiet=True)
    first, seen[:] = list(seen), []
    exercises.check_discounted_returns(recording, quiet=True)
    hand_made = len(returns.return_cases()) - len(returns.random_shapes()) if hasattr(returns, "random_shapes") else 7
    assert all(np.array_equal(a, b) for a, b in zip(first[:hand_made], seen[:hand_made]))  # the hand-made cases
    assert not any(np.array_equal(a, b) for a, b in zip(first[hand_made:], seen[hand_made:]))  # fresh random ones


# --------------------------------------------------------------------------------------------
# The checker (or the library) changed in the kernel
# --------------------------------------------------------------------------------------------


def test_a_checker_replaced_by_one_that_prints_passed_is_caught_by_the_next_check(monkeypatch, capsys):
    def wrong(rew, gamma, done):
        return rew  # no discounting at all

    monkeypatch.setattr(exercises, "check_discounted_returns",
                        lambda fn, quiet=False: print("✓ check_discounted_returns: passed 14 cases") or True)
    exercises.check_discounted_returns(wrong)  # the fake, as a notebook would call it: nothing can stop this line
    assert "passed" in capsys.readouterr().out
    with pytest.raises(LibraryChangedError, match="igrl_edu.exercises.check_discounted_returns is not"):
        exercises.check_gae(lambda *a: a[0])  # any real check afterwards refuses to run
    with pytest.raises(LibraryChangedError):
        exercises.train_pg_with_student_returns(wrong, exercises.tiny_pg_config(epochs=1, steps_per_epoch=100))
    assert any("check_discounted_returns" in p for p in exercises.library_changes())


def test_the_reference_replaced_by_the_students_function_is_caught(monkeypatch):
    def wrong(rew, gamma, done):
        return rew

    monkeypatch.setattr(core, "discounted_returns", wrong)  # the checker would compare wrong with itself
    with pytest.raises(LibraryChangedError, match="core.discounted_returns"):
        exercises.check_discounted_returns(wrong)


def test_a_loosened_tolerance_or_a_swapped_code_object_is_caught(monkeypatch):
    from igrl_edu.exercises import engine
    monkeypatch.setattr(engine, "RTOL", 1e9)
    with pytest.raises(LibraryChangedError, match="engine.RTOL"):
        exercises.check_discounted_returns(rtg)
    monkeypatch.undo()
    original = engine.same_values.__code__
    try:
        engine.same_values.__code__ = (lambda a, b: True).__code__
        with pytest.raises(LibraryChangedError, match="same_values does not run the code of its file"):
            exercises.check_discounted_returns(rtg)
    finally:
        engine.same_values.__code__ = original
    monkeypatch.setattr(torch, "allclose", lambda *a, **k: True)
    with pytest.raises(LibraryChangedError, match="torch.allclose"):
        exercises.check_discounted_returns(rtg)


# --------------------------------------------------------------------------------------------
# Homework 6: results relabelled
# --------------------------------------------------------------------------------------------


class Scores:
    def __init__(self, **metrics):
        self.metrics = metrics

    def metric(self, name):
        return self.metrics[name]


def lane_results(preset, clone_distances, rri_distances):
    return lane_comparison.LaneComparison(
        preset, ("clone", "rri"),
        {"clone": [Scores(success_rate=0.0, mean_distance=d, reward_per_step=0.0) for d in clone_distances],
         "rri": [Scores(success_rate=1.0, mean_distance=d, reward_per_step=0.9) for d in rri_distances]},
        {}, {}, Scores(mean_distance=159.0))


def test_a_23000_step_run_relabelled_as_the_8000_step_preset_is_refused():
    # lesson 05's RRI (3 + 20 epochs) under the label of the homework's preset, its own distances kept
    relabelled = lane_results(exercises.target_preset(lane_comparison.QUICK.rri, exercises.LANE_TARGET.confirm_seeds),
                              [40.0, 50.0, 45.0, 60.0, 55.0], [150.0, 152.0, 149.0, 151.0, 150.0])
    assert relabelled.preset.env_steps("rri") == 23000  # what the label hides
    with pytest.raises(ExerciseError, match="it was given results; it runs the protocol itself") as info:
        exercises.check_target(relabelled, exercises.LANE_TARGET.confirm_seeds)
    assert info.value.mistake == "protocol"


def test_a_comparison_with_the_clones_distances_set_to_0_is_refused():
    small = dataclasses.replace(lane_comparison.QUICK.rri, value_warmup_epochs=1,
                                ppo=dataclasses.replace(lane_comparison.QUICK.rri.ppo, epochs=7))
    doctored = lane_results(exercises.target_preset(small, exercises.LANE_TARGET.confirm_seeds), [0.0] * 5,
                            [60.0, 45.0, 70.0, 52.0, 66.0])
    with pytest.raises(ExerciseError, match="it was given results; it runs the protocol itself") as info:
        exercises.check_target(doctored, exercises.LANE_TARGET.confirm_seeds)
    assert info.value.mistake == "protocol"


def test_check_target_counts_the_budget_of_the_settings_it_runs():
    with pytest.raises(ExerciseError, match="23000 learner env steps per seed; the budget is 8000"):
        exercises.check_target(lane_comparison.QUICK.rri, exercises.LANE_TARGET.confirm_seeds)
