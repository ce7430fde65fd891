"""The engine of the homework checkers: cases, known mistakes, diagnosis and messages.

The function exercises (``returns``, ``advantages``, ``surrogate``, ``bonus``, ``reward_hook``)
each define their cases and their typical mistakes, and call ``run_cases``; ``update`` (PPO's
whole update, which changes networks rather than returning a tensor) has its own loop on the
same pieces.

Each ``check_*`` function calls the student's function on a list of cases (hand-made ones
first, then random ones of several shapes), compares every answer with the reference in
``igrl_edu.algorithms`` and either prints ``✓ ... passed N cases`` and returns True, or raises
an ``ExerciseError`` that names the failing case, shows its inputs, the expected and the
received answer, and gives a HINT.

How the hint is found. Every checker keeps a short list of plausible wrong answers (a
``Mistake``: the reference with one typical slip, such as forgetting to reset at episode ends).
When the student's function fails, it is compared with each wrong answer on all cases: a
wrong answer that reproduces the student's output everywhere names the slip. Otherwise the
hint is a checklist for that exercise.

The reference is off limits. Before any case runs, a function that is the reference, holds it or
holds a copy of its code is refused; while the student's function runs, every Python frame it
starts is checked, so that the reference, the library functions that compute the same answer
and the checkers' own code cannot run inside it; both give a one-line ``ReferenceUsedError``
(``igrl_edu.exercises.reference``). The cases are drawn afresh on every run (``fresh_seed``): a
table of answers prepared for one run fails the next. The expected answers are computed by the
checker itself, after it has checked that the library in memory is the library on disk
(``igrl_edu.exercises.integrity``).

Calling convention (the same positional order as the library function, so the student's
function can be plugged into the trainers, see ``igrl_edu.exercises.plug``):

============================  =================================================  ===========================
checker                       student function                                   reference
============================  =================================================  ===========================
``check_discounted_returns``  ``fn(rew, gamma, done) -> ret``                    ``core.discounted_returns``
``check_gae``                 ``fn(rew, val, next_val, terminated, truncated,    ``core.gae_advantages``
                              gamma, gae_lambda) -> adv``
``check_clipped_surrogate``   ``fn(ratio, adv, clip_eps) -> objective``          ``core.clipped_surrogate``
``check_imitation_bonus``     ``fn(logp_il, logp_theta, bonus_lambda) -> bonus`` ``ibrl.imitation_bonus``
============================  =================================================  ===========================

Tensors are float32 (bool for ``done``, ``terminated``, ``truncated``), time first: (T,) or
(T, N). Answers must be tensors of the reference's shape; float64 answers are accepted.
"""
from __future__ import annotations

import secrets
import textwrap
from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

import numpy as np
import torch

from igrl_edu.exercises.integrity import require_intact
from igrl_edu.exercises.reference import Forbidden, Guard, Violation


#: Tolerances for comparing a student's answer with the reference (float32 arithmetic).
RTOL, ATOL = 1e-4, 1e-5
#: The seed the case functions use when none is given (the tests' cases); the checkers draw a
#: fresh one on every run (``fresh_seed``).
CASE_SEED = 2024


def fresh_seed() -> int:
    """A seed for this run's random cases, new every time: answers prepared for one run fail the next."""
    return secrets.randbits(31)


class ExerciseError(AssertionError):
    """A student's function gave a wrong answer; the message says where and suggests why.

    Attributes:
        exercise: the checker's name (e.g. ``"check_gae"``).
        case: the name of the failing case.
        mistake: the name of the diagnosed ``Mistake``, or None when no known slip explains it.
    """

    def __init__(self, message: str, exercise: str = "", case: str = "", mistake: Optional[str] = None):
        super().__init__(message)
        self.exercise, self.case, self.mistake = exercise, case, mistake


class ReferenceUsedError(ExerciseError):
    """The student's function uses the library's reference it is checked against (``mistake`` = "calls_reference")."""


def display_name(obj) -> str:
    """``core.gae_advantages`` for ``igrl_edu.algorithms.core.gae_advantages``: how the notebooks name it."""
    module = (getattr(obj, "__module__", "") or "").rsplit(".", 1)[-1]
    return f"{module}.{getattr(obj, '__qualname__', getattr(obj, '__name__', repr(obj)))}"


def reference_message(exercise: str, name: str, how: str) -> str:
    """The one-line refusal: what is not allowed, and why."""
    return (f"{exercise}: your function uses the library's {name} ({how}); that is not allowed here: the exercise "
            f"is to write it yourself, and {name} computes the very answer yours is compared with.")


def violation_error(exercise: str, violation: Violation) -> "ReferenceUsedError":
    """The ``ReferenceUsedError`` for what the run-time guard saw (one line)."""
    kind, name, detail = violation.kind, violation.name, violation.detail
    if kind == "reference":
        message = reference_message(exercise, name, "it called it while being checked")
    elif kind == "copy":
        message = reference_message(exercise, name, f"it ran a copy of its code, {detail}")
    elif kind == "checker":
        message = (f"{exercise}: your function runs the checkers' own code ({detail}); that is not allowed here: the "
                   f"checkers' helpers and wrong answers are the library's answer with one switch turned.")
    elif kind == "switched_off":
        message = (f"{exercise}: your function switched off the trace function the checker watches it with "
                   f"(sys.settrace); run it without a tracer or debugger of its own.")
    else:
        message = f"{exercise}: your function went past its limit ({detail} x {name})."
    return ReferenceUsedError(message, exercise, "while running", "calls_reference")


def forbidding(forbidden) -> Forbidden:
    """``Forbidden`` from a dict ``display name -> library object`` (or one already made)."""
    return forbidden if isinstance(forbidden, Forbidden) else Forbidden(forbidden)


def refuse_reference(exercise: str, fn: Callable, forbidden) -> None:
    """Raise ``ReferenceUsedError`` if ``fn`` is, holds or copies forbidden code (found before running it)."""
    found = forbidding(forbidden).find(fn)
    if found is not None:
        name, how = found
        raise ReferenceUsedError(reference_message(exercise, name, how), exercise, "before the cases", "calls_reference")


def guard_for(exercise: str, forbidden, **kwargs) -> Guard:
    """A ``Guard`` whose refusals are this exercise's ``ReferenceUsedError`` (keywords: ``Guard``'s)."""
    return Guard(forbidding(forbidden), lambda violation: violation_error(exercise, violation), **kwargs)


def without_reference(exercise: str, fn: Callable, forbidden) -> Callable:
    """``fn`` refused at once if it holds forbidden code, and run under the exercise's ``Guard`` on every call."""
    forbidden = forbidding(forbidden)
    refuse_reference(exercise, fn, forbidden)
    return guard_for(exercise, forbidden).wrap(fn)


@dataclass(frozen=True)
class Case:
    """One set of inputs for the student's function.

    Attributes:
        name: what the case tests, shown in the failure message.
        args: the positional arguments, in the order of the library function.
        arg_names: their names, for the message.
    """

    name: str
    args: tuple
    arg_names: tuple


@dataclass(frozen=True)
class Mistake:
    """A plausible wrong answer and the hint to give when a student's function behaves like it.

    Attributes:
        name: short id (e.g. ``"no_reset"``), stored in ``ExerciseError.mistake``.
        wrong: a function with the reference's signature that makes the slip.
        hint: what to tell the student.
    """

    name: str
    wrong: Callable[..., torch.Tensor]
    hint: str


# --------------------------------------------------------------------------------------------
# The engine shared by all checkers
# --------------------------------------------------------------------------------------------


def format_value(x: Any) -> str:
    """A compact, readable rendering of an input or output for a checker's messages."""
    if isinstance(x, torch.Tensor):
        arr = x.detach().cpu().numpy()
        text = np.array2string(arr, precision=4, threshold=24, edgeitems=3, separator=", ", max_line_width=88)
        text = text.replace("\n", "\n" + " " * 16)
        return f"{text}  (shape {tuple(arr.shape)})" if arr.ndim else text
    return repr(x)


def format_hint(text: str) -> str:
    """``HINT: text``, wrapped to a readable width: how every checker ends a failure message."""
    return textwrap.fill(text, width=96, initial_indent="HINT: ", subsequent_indent="      ", break_on_hyphens=False)


def _clone(x: Any) -> Any:
    return x.clone() if isinstance(x, torch.Tensor) else x


def same_values(a: Any, b: Any) -> bool:
    """True when ``a`` and ``b`` are tensors of the same shape with (nearly) the same values."""
    if not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor)) or a.shape != b.shape:
        return False
    if a.dtype == torch.bool or b.dtype == torch.bool:
        return bool(torch.equal(a, b))
    return bool(torch.allclose(a.detach().double(), b.detach().double(), rtol=RTOL, atol=ATOL, equal_nan=True))


def _problem(got: Any, expected: torch.Tensor) -> Optional[tuple]:
    """None if ``got`` is right; else (what is wrong, a hint for type/shape errors or None)."""
    if not isinstance(got, torch.Tensor):
        kind = type(got).__name__
        hint = f"Return a torch.Tensor (you returned a {kind})."
        if isinstance(got, np.ndarray):
            hint += " Build the answer with torch operations (torch.zeros_like, torch.minimum, ...), not NumPy."
        elif isinstance(got, (float, int)):
            hint += " Return one value per element, not a single number."
        elif got is None:
            hint += " Did you forget the `return` statement?"
        return f"the answer is a {kind}, not a torch.Tensor", hint
    if got.shape != expected.shape:
        hint = f"The answer must have the same shape as the inputs, {tuple(expected.shape)}: one value per element."
        if got.dim() == 0 or got.numel() == 1:
            hint += " Don't sum or average: the trainer takes the mean itself."
        elif tuple(got.shape) == tuple(expected.shape)[::-1]:
            hint += " Did you swap time and environments? Time is the first dimension."
        return f"the answer has shape {tuple(got.shape)}, expected {tuple(expected.shape)}", hint
    if got.is_complex() or got.dtype == torch.bool:
        return f"the answer has dtype {got.dtype}", "Return a floating-point tensor."
    if torch.isnan(got).any() and not torch.isnan(expected).any():
        return "the answer contains NaN", None
    if not same_values(got, expected):
        return "wrong values", None
    return None


def _first_difference(got: torch.Tensor, expected: torch.Tensor) -> str:
    bad = ~torch.isclose(got.detach().double(), expected.double(), rtol=RTOL, atol=ATOL, equal_nan=True)
    idx = tuple(int(i) for i in bad.nonzero()[0])
    return f"first difference at index {idx}: expected {float(expected[idx]):.6g}, got {float(got[idx]):.6g}"


def diagnose_mistake(answers: list, cases: Sequence[Case], mistakes: Sequence[Mistake], failing: int) -> Optional[Mistake]:
    """The mistake that reproduces the student's answers on every case, else on the failing one."""

    def outputs(mistake: Mistake, indices) -> list:
        outs = []
        for i in indices:
            try:
                outs.append(mistake.wrong(*[_clone(a) for a in cases[i].args]))
            except Exception:  # a wrong answer may be undefined on some inputs
                outs.append(None)
        return outs

    usable = [i for i, a in enumerate(answers) if isinstance(a, torch.Tensor)]
    for mistake in mistakes:
        if all(same_values(answers[i], out) for i, out in zip(usable, outputs(mistake, usable))):
            return mistake
    for mistake in mistakes:
        if same_values(answers[failing], outputs(mistake, [failing])[0]):
            return mistake
    return None


def _message(exercise, case, index, n_cases, expected, got, what, hint, detail=None) -> str:
    lines = [f"{exercise}: case {index + 1} of {n_cases} failed: {case.name}", "  inputs:"]
    for name, value in zip(case.arg_names, case.args):
        lines.append(f"    {name:<11} = {format_value(value)}")
    lines.append(f"  expected:     {format_value(expected)}")
    lines.append(f"  got:          {format_value(got)}")
    lines.append(f"  problem:      {what}" + (f"; {detail}" if detail else ""))
    if index:
        lines.append(f"  ({index} case{'s' if index > 1 else ''} passed before this one.)")
    lines.append(format_hint(hint))
    return "\n".join(lines)


def run_cases(
    exercise: str,
    fn: Callable,
    reference: Callable,
    cases: Sequence[Case],
    mistakes: Sequence[Mistake],
    general_hint: str,
    extra_checks: Sequence[Callable[[Callable], Optional[tuple]]] = (),
    quiet: bool = False,
    forbidden: Optional[dict] = None,
    guard: bool = True,
) -> bool:
    """Compare ``fn`` with ``reference`` on ``cases``; raise ``ExerciseError`` or return True.

    Args:
        exercise: the checker's name, for the messages.
        fn: the student's function.
        reference: the library's function (same signature).
        cases: inputs to try, in order.
        mistakes: known wrong answers, for the hint.
        general_hint: the hint when no known mistake explains the answers.
        extra_checks: more tests run after the cases (e.g. gradients); each returns None when
            passed, or (failure message, mistake name).
        quiet: don't print the success line.
        forbidden: display name -> library object that ``fn`` may not use (default: the
            reference itself, e.g. ``{"core.gae_advantages": core.gae_advantages}``).
        guard: run ``fn`` under the guard (False when ``fn`` is the checker's own wrapper, which
            guards the student's functions inside it itself).

    ``fn`` that is, holds, copies or runs forbidden code fails with a ``ReferenceUsedError`` (see
    ``igrl_edu.exercises.reference``); the expected answers are the reference's, computed here.
    ``NotImplementedError`` from ``fn`` is passed on unchanged (the homework stubs raise it);
    any other exception becomes an ``ExerciseError`` that names the case.
    """
    if not callable(fn):
        raise TypeError(f"{exercise} needs a function; got {type(fn).__name__}")
    require_intact(exercise)
    forbidden = {display_name(reference): reference} if forbidden is None else forbidden
    if guard:
        fn = without_reference(exercise, fn, forbidden)
    answers, errors = [], {}
    for i, case in enumerate(cases):
        args = [_clone(a) for a in case.args]
        try:
            answers.append(fn(*args))
        except (NotImplementedError, ExerciseError):
            raise
        except Exception as exc:  # report the case that broke the student's code
            answers.append(None)
            errors[i] = exc
            break
        changed = [
            name for name, a, b in zip(case.arg_names, args, case.args) if isinstance(b, torch.Tensor) and not same_values(a, b)
        ]
        if changed:
            raise ExerciseError(
                f"{exercise}: case {i + 1} of {len(cases)} ({case.name}): your function changed its input(s) "
                f"{', '.join(changed)} in place.\n"
                + format_hint("Work on a new tensor (torch.zeros_like(...), x.clone()) instead of writing into the inputs: "
                        "the trainer uses them again afterwards."),
                exercise, case.name, "modifies_inputs",
            )

    for i, case in enumerate(cases):
        if i in errors:
            exc = errors[i]
            raise ExerciseError(
                _message(exercise, case, i, len(cases), reference(*case.args), None,
                         f"your function raised {type(exc).__name__}: {exc}",
                         "Read the traceback above this message; check that your function works for both (T,) and "
                         "(T, N) inputs and for T = 1."),
                exercise, case.name,
            ) from exc
        expected = reference(*case.args)
        problem = _problem(answers[i], expected)
        if problem is None:
            continue
        what, type_hint = problem
        mistake = None if type_hint else diagnose_mistake(answers, cases, mistakes, i)
        hint = type_hint or (mistake.hint if mistake else general_hint)
        detail = _first_difference(answers[i], expected) if what == "wrong values" else None
        raise ExerciseError(
            _message(exercise, case, i, len(cases), expected, answers[i], what, hint, detail),
            exercise, case.name, mistake.name if mistake else None,
        )

    for extra in extra_checks:
        failure = extra(fn)
        if failure is not None:
            message, mistake_name = failure
            raise ExerciseError(f"{exercise}: {message}", exercise, extra.__name__, mistake_name)
    n_passed = len(cases) + len(extra_checks)
    if not quiet:
        print(f"✓ {exercise}: passed {n_passed} cases")
    return True


def bools(*xs) -> torch.Tensor:
    """A bool tensor of the values given: a case's ``terminated`` or ``done`` flags."""
    return torch.tensor(xs, dtype=torch.bool)


def floats(*xs) -> torch.Tensor:
    """A float32 tensor of the values given: a case's rewards, values, ratios..."""
    return torch.tensor(xs, dtype=torch.float32)


def random_shapes() -> list:
    """The shapes of the random cases: (T,) and (T, N), with T = 1 and T != N."""
    return [(1,), (8,), (23,), (1, 3), (6, 3), (15, 4), (40, 2)]


def over_time_first(fn: Callable) -> Callable:
    """``fn`` applied as if time were the LAST dimension (a (T, N) input read as (N, T))."""

    def wrong(*args):
        if args[0].dim() < 2:
            return fn(*args)
        flipped = [a.T if isinstance(a, torch.Tensor) else a for a in args]
        return fn(*flipped).T

    return wrong
