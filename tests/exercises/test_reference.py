"""The guard on code objects: what it refuses, what it allows, and that it leaves the library as it was.

Two ways in: the forbidden code held by the function (by name, in a closure, a default, a partial,
a helper, a class, a stash), refused before anything runs; and forbidden code run while the
student's function runs (through a module attribute looked up at run time, say), stopped by the
trace function. The cheats of the homework are in ``test_cheats.py``.
"""
import functools
import sys
import threading

import pytest
import torch

from igrl_edu import exercises
from igrl_edu.algorithms import core, ibrl, policy_gradient, ppo
from igrl_edu.algorithms.core import clipped_surrogate as imported_surrogate
from igrl_edu.exercises import ExerciseError, ReferenceUsedError, reference
from igrl_edu.exercises.engine import guard_for, refuse_reference
from tests.exercises.answers import reward_to_go as rtg_right

CHECKERS = [
    (exercises.check_discounted_returns, core.discounted_returns, "core.discounted_returns"),
    (exercises.check_gae, core.gae_advantages, "core.gae_advantages"),
    (exercises.check_clipped_surrogate, core.clipped_surrogate, "core.clipped_surrogate"),
    (exercises.check_imitation_bonus, ibrl.imitation_bonus, "ibrl.imitation_bonus"),
]
IDS = [c[2] for c in CHECKERS]


def library_attributes():
    """Every attribute of every loaded igrl_edu module: to prove that nothing was left changed."""
    return {(name, attr): value for name, module in list(sys.modules.items())
            if module is not None and name.startswith("igrl_edu") for attr, value in vars(module).items()}


def unchanged(before: dict) -> bool:
    """Every attribute that was there is the same object (modules loaded meanwhile may add new ones)."""
    after = library_attributes()
    return all(key in after and after[key] is value for key, value in before.items())


def one_line(err) -> str:
    return str(err).splitlines()[0]


@pytest.mark.parametrize("checker, ref, name", CHECKERS, ids=IDS)
def test_passing_the_reference_itself_is_refused(checker, ref, name):
    with pytest.raises(ReferenceUsedError) as info:
        checker(ref)
    err = info.value
    assert err.mistake == "calls_reference" and isinstance(err, ExerciseError)
    assert str(err).count("\n") == 0  # one line
    assert f"uses the library's {name}" in str(err) and "not allowed" in str(err) and "write it yourself" in str(err)


@pytest.mark.parametrize("checker, ref, name", CHECKERS, ids=IDS)
def test_calling_it_through_its_module_is_stopped_while_running(checker, ref, name):
    module_name, attr = ref.__module__, ref.__name__  # strings: the function holds no reference

    def student(*args):
        return getattr(sys.modules[module_name], attr)(*args)  # core.gae_advantages(...) at run time

    before = library_attributes()
    with pytest.raises(ReferenceUsedError, match="called it while being checked") as info:
        checker(student)
    assert name in one_line(info.value)
    assert unchanged(before)


def test_the_reference_imported_by_name_is_refused_before_running():
    calls = []

    def student(ratio, adv, clip_eps):
        calls.append(1)
        return imported_surrogate(ratio, adv, clip_eps)

    with pytest.raises(ReferenceUsedError, match="the name `imported_surrogate` in") as info:
        exercises.check_clipped_surrogate(student)
    assert calls == []  # refused before any case ran
    assert "core.clipped_surrogate" in str(info.value)


@pytest.mark.parametrize("how", ["closure", "default", "partial", "helper", "class", "stash", "bound method"])
def test_the_reference_is_found_wherever_the_function_keeps_it(how):
    ref = core.gae_advantages
    if how == "closure":
        student = (lambda f: (lambda *a: f(*a)))(ref)
    elif how == "default":
        def student(*a, _f=ref):
            return _f(*a)
    elif how == "partial":
        student = functools.partial(ref)
    elif how == "helper":
        namespace = {"ref": ref}
        exec("def helper(*a):\n    return ref(*a)\ndef student(*a):\n    return helper(*a)\n", namespace)
        student = namespace["student"]
    elif how == "class":
        class Student:
            def __call__(self, *a):
                return self.inner(*a)

            inner = staticmethod(ref)
        student = Student()
    elif how == "stash":
        namespace = {"TABLE": {"gae": ref}}
        exec("def student(*a):\n    return TABLE['gae'](*a)\n", namespace)
        student = namespace["student"]
    else:
        class Holder:
            def __init__(self):
                self.f = ref

            def run(self, *a):
                return self.f(*a)
        student = Holder().run
    with pytest.raises(ReferenceUsedError):
        exercises.check_gae(student)


def test_allowed_library_pieces_stay_allowed():
    # core.td_residuals is part of the way, not the answer: a GAE built on it passes
    def student(rew, val, next_val, terminated, truncated, gamma, lam):
        delta = core.td_residuals(rew, val, next_val, terminated, gamma)
        not_done = (~(terminated | truncated)).to(rew.dtype)
        adv, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
        for t in reversed(range(rew.shape[0])):
            running = delta[t] + gamma * lam * not_done[t] * running
            adv[t] = running
        return adv

    assert exercises.check_gae(student, quiet=True)


def test_a_one_liner_equal_to_the_library_instruction_for_instruction_passes():
    # the honest eq. (6) is the library's bytecode: only a copy with the library's docstring is refused
    def imitation_bonus(logp_il, logp_theta, bonus_lambda):
        return bonus_lambda * (logp_il - logp_theta)

    assert imitation_bonus.__code__.co_code == ibrl.imitation_bonus.__code__.co_code
    assert exercises.check_imitation_bonus(imitation_bonus, quiet=True)


def test_a_student_comprehension_like_the_librarys_is_not_a_copy():
    # ppo.update has [p for group in optimizer.param_groups for p in group["params"]]: so may the student
    forbidden = reference.Forbidden({"ppo.update": ppo.update})
    params = [[p for group in [{"params": [1]}] for p in group["params"]]]
    assert forbidden.find(lambda: params) is None


def test_refuse_reference_says_how_it_was_reached():
    with pytest.raises(ReferenceUsedError, match="the function you passed is core.gae_advantages"):
        refuse_reference("check", core.gae_advantages, {"core.gae_advantages": core.gae_advantages})
    assert refuse_reference("check", lambda x: x, {"core.gae_advantages": core.gae_advantages}) is None


def test_the_guard_restores_the_trace_function_and_chains_to_it():
    seen = []

    def outer_tracer(frame, event, arg):
        seen.append(frame.f_code.co_name)
        return None

    guard = guard_for("check", {"core.gae_advantages": core.gae_advantages})

    def student():
        return inner_helper()

    def inner_helper():
        return 3

    sys.settrace(outer_tracer)
    try:
        assert guard.call(student) == 3
        assert sys.gettrace() is outer_tracer and threading.gettrace() is None
    finally:
        sys.settrace(None)
    assert "inner_helper" in seen  # the tracer that was there (a coverage tool, a debugger) still saw every call


def test_a_refusal_caught_by_the_student_is_refused_all_the_same():
    def student(rew, gamma, done):
        try:
            core.discounted_returns(rew, gamma, done)
        except Exception:  # swallows the refusal, and the trace function is gone: carry on with the reference
            pass
        return core.discounted_returns(rew, gamma, done)

    with pytest.raises(ReferenceUsedError, match="called it while being checked"):
        exercises.check_discounted_returns(student)


def test_switching_the_trace_function_off_is_refused():
    def student(rew, gamma, done):
        sys.settrace(None)
        return rtg_right(rew, gamma, done)

    with pytest.raises(ReferenceUsedError, match="switched off the trace function"):
        exercises.check_discounted_returns(student)
    assert sys.gettrace() is None or sys.gettrace().__class__.__name__ != "function"


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_thread_started_by_the_student_is_watched_too():
    def student(rew, gamma, done):
        out = []
        worker = threading.Thread(target=lambda: out.append(core.discounted_returns(rew, gamma, done)))
        worker.start()
        worker.join()
        return out[0] if out else rtg_right(rew, gamma, done)

    with pytest.raises(ReferenceUsedError, match="called it while being checked"):
        exercises.check_discounted_returns(student)


def test_the_trainer_runs_refuse_the_reference_too(one_thread):
    config = exercises.tiny_ppo_config(epochs=1, steps_per_epoch=100, num_envs=1, minibatch_size=50)
    before = library_attributes()
    with pytest.raises(ReferenceUsedError, match="core.clipped_surrogate"):
        exercises.train_with_student_surrogate(lambda r, a, e: core.clipped_surrogate(r, a, e), config)
    with pytest.raises(ReferenceUsedError, match="core.gae_advantages"):
        exercises.train_with_student_gae(core.gae_advantages, config)
    with pytest.raises(ReferenceUsedError, match="core.discounted_returns"):
        exercises.train_pg_with_student_returns(
            lambda r, g, d: core.discounted_returns(r, g, d), exercises.tiny_pg_config(epochs=1, steps_per_epoch=100))
    with pytest.raises(ReferenceUsedError, match="ppo.update"):
        exercises.train_with_student_update(ppo.update, config)
    assert unchanged(before)
    assert policy_gradient.discounted_returns is core.discounted_returns
