"""Exercise 1: the discounted reward-to-go G_t of Algorithm 2 (``core.discounted_returns``)."""
from __future__ import annotations

from typing import Callable

import torch

from igrl_edu.algorithms import core
from igrl_edu.exercises.engine import (
    CASE_SEED,
    Case,
    Mistake,
    bools,
    floats,
    fresh_seed,
    over_time_first,
    random_shapes,
    run_cases,
)

#: What a returns or advantages exercise may not run: the two references and the library functions
#: that compute the same sums (GAE with V = 0 and lambda = 1 IS the reward-to-go; the reward-to-go of
#: the TD residuals with gamma * lambda IS GAE; episode_totals and eq4_advantage are built on them).
RETURN_FAMILY = {
    "core.discounted_returns": core.discounted_returns,
    "core.gae_advantages": core.gae_advantages,
    "core.episode_totals": core.episode_totals,
    "core.eq4_advantage": core.eq4_advantage,
}

RETURN_ARGS = ("rew", "gamma", "done")


def _returns_with_shifted_done(shift: int) -> Callable:
    def wrong(rew, gamma, done):
        shifted = torch.zeros_like(done)
        if shift > 0:
            shifted[shift:] = done[:-shift]
        else:
            shifted[:shift] = done[-shift:]
        return core.discounted_returns(rew, gamma, shifted)

    return wrong


def _returns_of_the_past(rew, gamma, done):
    """Discounted sum of the rewards up to t (a forward loop): the wrong direction in time."""
    out, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    started = torch.ones_like(rew[0], dtype=torch.bool)
    for t in range(rew.shape[0]):
        running = rew[t] + gamma * (~started).to(rew.dtype) * running
        out[t] = running
        started = done[t]
    return out


RETURN_MISTAKES = (
    Mistake(
        "off_by_one",
        lambda rew, gamma, done: gamma * core.discounted_returns(rew, gamma, done),
        "Every reward is discounted one step too much: your G_t looks like sum_k gamma^(k-t+1) r_k. "
        "The reward of step t itself has weight gamma^0 = 1: G_t = r_t + gamma * G_(t+1), not "
        "gamma * (r_t + G_(t+1)). (The paper's eq. (4) has a similar exponent typo, errata.md, erratum 5.)",
    ),
    Mistake(
        "no_reset",
        lambda rew, gamma, done: core.discounted_returns(rew, gamma, None),
        "Your sums run across episode boundaries. done[t] = True means the episode ended after step t, so "
        "G_t = r_t there: nothing from the next episode may leak in. Multiply the running sum by "
        "(1 - done[t]) before adding r_t.",
    ),
    Mistake(
        "reset_one_step_early",
        _returns_with_shifted_done(-1),
        "You reset one step too early: done[t] means the episode ended AFTER step t, so G_t still holds r_t "
        "and G_(t+1) is the first return of the next episode. Cut the sum between t and t+1: "
        "G_t = r_t + gamma * (1 - done[t]) * G_(t+1).",
    ),
    Mistake(
        "reset_one_step_late",
        _returns_with_shifted_done(1),
        "You reset one step too late: use done[t] (not done[t-1]) when computing G_t = r_t + gamma * "
        "(1 - done[t]) * G_(t+1).",
    ),
    Mistake(
        "no_discount",
        lambda rew, gamma, done: core.discounted_returns(rew, 1.0, done),
        "Your answer ignores gamma: each step further into the future must be weighted by one more factor "
        "of gamma (G_t = r_t + gamma * G_(t+1)).",
    ),
    Mistake(
        "past_rewards",
        _returns_of_the_past,
        "Your G_t sums the rewards BEFORE step t. The reward-to-go looks forward: G_t = sum_(k>=t) "
        "gamma^(k-t) r_k, so loop backwards, from t = T-1 down to 0.",
    ),
    Mistake(
        "time_not_first",
        over_time_first(core.discounted_returns),
        "Your answer is right for (T,) inputs but not for (T, N): time is the FIRST dimension; index "
        "rew[t] (a row of N environments), not rew[:, t].",
    ),
)

RETURN_HINT = (
    "Go backwards in time with a running sum, from the last step to the first. Check: the weight of r_t "
    "itself is 1; each step further away costs one more factor gamma; the sum stops at every episode end "
    "(done[t]: the episode ended AFTER step t); (T, N) inputs work row by row (time first). Lesson 03, "
    "section 1, defines the reward-to-go."
)


def return_cases(seed: int = CASE_SEED) -> list:
    """Cases for ``check_discounted_returns``: hand-made ones, then random ones."""
    F, T = False, True
    cases = [
        Case(
            "one episode of three steps, gamma = 0.5 (G = 1.75, 1.5, 1)",
            (floats(1, 1, 1), 0.5, bools(F, F, F)),
            RETURN_ARGS,
        ),
        Case(
            "rewards 1, 2, 3 and gamma = 0.5 (G = 2.75, 3.5, 3)",
            (floats(1, 2, 3), 0.5, bools(F, F, F)),
            RETURN_ARGS,
        ),
        Case("the episode ends after step 1 (G = 2, 2, 3)", (floats(1, 2, 3), 0.5, bools(F, T, F)), RETURN_ARGS),
        Case("a single step", (floats(5.0), 0.9, bools(F)), RETURN_ARGS),
        Case("gamma = 0: G_t = r_t", (floats(1, -2, 3, 4), 0.0, bools(F, F, F, F)), RETURN_ARGS),
        Case("gamma = 1: undiscounted sums", (floats(1, -2, 3, 4), 1.0, bools(F, F, T, F)), RETURN_ARGS),
        Case(
            "two environments (T=3, N=2), time first",
            (torch.tensor([[1.0, 0.0], [1.0, 2.0], [1.0, 0.0]]), 0.9, torch.tensor([[F, F], [F, T], [F, F]])),
            RETURN_ARGS,
        ),
    ]
    gen = torch.Generator().manual_seed(seed)
    for shape, gamma in zip(random_shapes(), (0.9, 0.99, 0.95, 0.5, 0.9, 0.8, 0.99)):
        rew = torch.randn(shape, generator=gen)
        done = torch.rand(shape, generator=gen) < 0.2
        cases.append(Case(f"random, shape {shape}, gamma = {gamma}", (rew, gamma, done), RETURN_ARGS))
    return cases


def check_discounted_returns(fn: Callable, quiet: bool = False) -> bool:
    """Check a student's discounted reward-to-go against ``core.discounted_returns``.

    The function must compute G_t = sum_{k=t}^{end} gamma^(k-t) r_k, where "end" is the last
    step of the episode that step t belongs to.

    Args:
        fn: ``fn(rew, gamma, done) -> ret``; ``rew`` float (T,) or (T, N), ``gamma`` a float,
            ``done`` bool of the same shape (True where the episode ended after step t).
        quiet: don't print the success line.

    Returns:
        True if every case passes (and prints ``✓ ... passed N cases``).

    Raises:
        ExerciseError: the first failing case, with inputs, expected and received answer, hint.
        ReferenceUsedError: the function uses ``RETURN_FAMILY`` or the checkers' code.

    The random cases are new on every call; the hand-made ones come first.
    """
    return run_cases(
        "check_discounted_returns", fn, core.discounted_returns, return_cases(fresh_seed()), RETURN_MISTAKES, RETURN_HINT,
        quiet=quiet, forbidden=RETURN_FAMILY,
    )
