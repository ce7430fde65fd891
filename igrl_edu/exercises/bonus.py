"""Exercise 4: the IBRL bonus of eq. (6) (``ibrl.imitation_bonus``)."""
from __future__ import annotations

from typing import Callable

import torch

from igrl_edu.algorithms import ibrl
from igrl_edu.exercises.engine import (
    CASE_SEED,
    Case,
    Mistake,
    floats,
    fresh_seed,
    random_shapes,
    run_cases,
)

#: The formula and the library's hook that applies it.
BONUS_FORBIDDEN = {"ibrl.imitation_bonus": ibrl.imitation_bonus, "ibrl.ImitationBonus": ibrl.ImitationBonus}

BONUS_ARGS = ("logp_il", "logp_theta", "bonus_lambda")

BONUS_MISTAKES = (
    Mistake(
        "wrong_sign",
        lambda il, th, bonus_lambda: bonus_lambda * (th - il),
        "Wrong sign: eq. (6) is lambda * log(pi_IL / pi_theta) = lambda * (log pi_IL - log pi_theta); you computed "
        "log(pi_theta / pi_IL). With that sign the expected bonus is +lambda * KL(pi_theta || pi_IL): the agent "
        "would be PAID for moving away from the expert.",
    ),
    Mistake(
        "no_lambda",
        lambda il, th, bonus_lambda: il - th,
        "You forgot lambda: the bonus is lambda * (log pi_IL - log pi_theta). Lambda sets how strongly the "
        "expert pulls compared with the environment's reward (the paper uses 0.05).",
    ),
    Mistake(
        "divided_by_lambda",
        lambda il, th, bonus_lambda: (il - th) / bonus_lambda,
        "Multiply by lambda, don't divide: bonus = lambda * (log pi_IL - log pi_theta).",
    ),
    Mistake(
        "ratio_not_log",
        lambda il, th, bonus_lambda: bonus_lambda * torch.exp(il - th),
        "Your bonus is lambda * pi_IL / pi_theta, the plain ratio. The inputs are already LOG-probabilities, so "
        "the log of the ratio is a difference: lambda * (logp_il - logp_theta).",
    ),
    Mistake(
        "log_of_log_ratio",
        lambda il, th, bonus_lambda: bonus_lambda * torch.log(il / th),
        "You took the log of log-probabilities. logp_il and logp_theta are already logs: the log ratio is "
        "logp_il - logp_theta (log-densities can be positive, so log(logp_il / logp_theta) can be NaN).",
    ),
    Mistake(
        "ratio_of_logs",
        lambda il, th, bonus_lambda: bonus_lambda * il / th,
        "log(pi_IL / pi_theta) is log pi_IL MINUS log pi_theta, not log pi_IL divided by log pi_theta.",
    ),
    Mistake(
        "only_expert_term",
        lambda il, th, bonus_lambda: bonus_lambda * il,
        "You dropped the -log pi_theta term. In expectation it is the entropy of pi_theta (errata.md, erratum "
        "8): without it the bonus is only a cross-entropy and would push pi_theta's std to 0. Use "
        "lambda * (logp_il - logp_theta).",
    ),
    Mistake(
        "only_policy_term",
        lambda il, th, bonus_lambda: -bonus_lambda * th,
        "You dropped the log pi_IL term: that is the part that pulls pi_theta towards the expert. Use "
        "lambda * (logp_il - logp_theta).",
    ),
)

BONUS_HINT = (
    "Eq. (6), from log-probabilities, elementwise (lesson 06, section 1). The bonus is positive where the expert "
    "finds the action MORE likely than the current policy does, zero where they agree, and scales with lambda."
)


def bonus_cases(seed: int = CASE_SEED) -> list:
    """Cases for ``check_imitation_bonus``: equal policies, both signs, (T, N), positive log-densities."""
    cases = [
        Case("equal log-probabilities: no bonus", (floats(-1.0, -2.0), floats(-1.0, -2.0), 0.05), BONUS_ARGS),
        Case(
            "the expert finds the action more likely: 0.1 * (-0.5 + 2) = 0.15",
            (floats(-0.5), floats(-2.0), 0.1),
            BONUS_ARGS,
        ),
        Case(
            "the expert finds the action less likely: 0.05 * (-3 + 1) = -0.1",
            (floats(-3.0), floats(-1.0), 0.05),
            BONUS_ARGS,
        ),
        Case(
            "positive log-densities (narrow Gaussians), lambda = 0.5",
            (floats(1.5, 0.5), floats(0.5, 2.0), 0.5),
            BONUS_ARGS,
        ),
        Case(
            "a batch (T=2, N=3), lambda = 0.2",
            (
                torch.tensor([[-1.0, 0.5, -4.0], [2.0, -0.5, -1.0]]),
                torch.tensor([[-2.0, -1.0, -4.0], [1.0, 0.5, -3.0]]),
                0.2,
            ),
            BONUS_ARGS,
        ),
    ]
    gen = torch.Generator().manual_seed(seed)
    for shape, bonus_lambda in zip(random_shapes(), (0.05, 0.05, 0.2, 0.5, 0.05, 1.0, 0.1)):
        # log-densities of 3-D Gaussians: mostly negative, sometimes positive
        logp_il = 1.5 * torch.randn(shape, generator=gen) - 1.0
        logp_theta = 1.5 * torch.randn(shape, generator=gen) - 1.0
        cases.append(Case(f"random, shape {shape}, lambda = {bonus_lambda}", (logp_il, logp_theta, bonus_lambda), BONUS_ARGS))
    return cases


def check_imitation_bonus(fn: Callable, quiet: bool = False) -> bool:
    """Check a student's eq. (6) bonus against ``ibrl.imitation_bonus``.

    bonus_t = bonus_lambda * log( pi_IL(a_t|s_t) / pi_theta(a_t|s_t) ), from log-probabilities.

    Args:
        fn: ``fn(logp_il, logp_theta, bonus_lambda) -> bonus``; log pi_IL(a|s) and log pi_theta(a|s) of
            the same sampled actions, (T,) or (T, N), and lambda a float.
        quiet: don't print the success line.

    Returns:
        True if every case passes.

    Raises:
        ExerciseError: the first failing case, with a hint.
    """
    return run_cases(
        "check_imitation_bonus", fn, ibrl.imitation_bonus, bonus_cases(fresh_seed()), BONUS_MISTAKES, BONUS_HINT, quiet=quiet,
        forbidden=BONUS_FORBIDDEN,
    )
